//! Message types. Each carries the tick it belongs to; the codec adds the version.

use serde::{Deserialize, Serialize};

/// UAV navigation state (x, y, v, heading) on the wire.
pub type WireState = [f64; 4];

/// `world/tick`: tick k starts at sim time t.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Tick {
    pub tick: u64,
    pub t: f64,
}

/// A position measurement of a target with its noise covariance R (row-major 2×2).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Measurement {
    pub target: u32,
    pub z: [f64; 2],
    pub r: [f64; 4],
}

/// `uav/<i>/nav`: UAV i's own state at tick k, and what its sensor saw (tracking).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Nav {
    pub tick: u64,
    pub state: WireState,
    pub meas: Option<Measurement>,
}

/// A target estimate (x̂ and row-major P) as UAVs share it when tracking.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TargetEstimate {
    pub target: u32,
    pub x: Vec<f64>,
    pub p: Vec<f64>,
}

/// `uav/<i>/state`: the neighbour-state topic.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct UavStateMsg {
    pub tick: u64,
    pub id: u32,
    pub state: WireState,
    pub goal: [f64; 2],
    pub estimate: Option<TargetEstimate>,
}

/// Solver status on the wire.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum WireStatus {
    Converged,
    MaxIterations,
    Deadline,
    Failed,
}

/// `uav/<i>/control`: the control UAV i applies at tick k.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ControlMsg {
    pub tick: u64,
    pub id: u32,
    pub f: f64,
    pub phi: f64,
    /// Wall time of the control computation, µs (for centralized runs, the central solve).
    pub solve_us: f64,
    pub status: WireStatus,
    /// Ids of the UAVs optimised jointly with this one.
    pub neighbours: Vec<u32>,
    /// The UAV's own target estimate's position (tracking), for the tracking error.
    pub estimate: Option<[f64; 2]>,
}

/// `central/plan`: every UAV's control for tick k from the command centre.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    pub tick: u64,
    pub controls: Vec<(u32, [f64; 2])>,
    pub solve_us: f64,
    pub status: WireStatus,
}

/// `sensor/<i>/meas`: z at tick k, or None in a communication tick.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SensorMeas {
    pub tick: u64,
    pub z: Option<[f64; 2]>,
    pub r: [f64; 4],
}

/// `sensor/<i>/estimate` and `sensor/<i>/ack`: a sensor's estimate after tick k.
/// `info` says whether (x, p) hold an information pair (y, Y) rather than (x̂, P).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SensorEstimate {
    pub tick: u64,
    pub id: u32,
    pub degree: u32,
    pub info: bool,
    pub x: Vec<f64>,
    pub p: Vec<f64>,
}

/// Per-tick figures from the world to the orchestrator (`metrics/world/0`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum WorldReport {
    /// One tick integrated. `rows` are ticks.csv rows, already formatted and deterministic.
    Tick {
        tick: u64,
        t: f64,
        rows: Vec<String>,
        min_pair_m: f64,
        mean_pair_m: f64,
        arrived: bool,
        solve_us: Vec<f64>,
        tracking_err_m: Option<f64>,
        fusion_sq_err: Option<f64>,
        fusion_pos_sq_err: Option<f64>,
        nees: Option<f64>,
        deadline_misses: u32,
        fusion_lines: Vec<String>,
    },
    /// The run ended (max ticks, arrival, or a stop).
    Done { ticks: u64, reason: String },
    /// Scenario faults are due at the start of this tick; the world waits for
    /// `Ctl::FaultsApplied` before it publishes the tick, so lockstep runs stay reproducible.
    FaultsDue { tick: u64 },
}

/// `ctl`: commands from the orchestrator.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Ctl {
    /// All agents are up: tick 0 may start.
    Start,
    /// End the run; every process exits.
    Stop,
    /// The orchestrator applied the faults due at this tick (and saw the deaths they cause).
    FaultsApplied { tick: u64 },
    /// A link fault: every receiver it concerns applies it to its link filter.
    Link(LinkCmd),
}

/// A link fault between agents named like `uav-3`, `sensor-1`, `central-0`. Links are
/// symmetric: `a` stops hearing `b` and `b` stops hearing `a`. Enforced on receive.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum LinkCmd {
    Down {
        a: String,
        b: String,
    },
    Up {
        a: String,
        b: String,
    },
    /// Loss with probability p on one link, or on every link when `link` is None.
    Loss {
        link: Option<(String, String)>,
        p: f64,
    },
    /// Delay of every message on one link, in ms (0 clears it).
    Delay {
        a: String,
        b: String,
        ms: f64,
    },
}

/// A fault as `decswarm inject` asks for it (the `ctl/inject` queryable's payload).
/// `kind` is one of the `[[faults]]` kinds; the fields mean what they mean there.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InjectRequest {
    pub kind: String,
    pub target: Option<String>,
    pub link: Option<(String, String)>,
    pub p: Option<f64>,
    pub ms: Option<f64>,
}

/// The orchestrator's answer to an [`InjectRequest`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InjectReply {
    pub applied: bool,
    /// The tick the run was at, and what happened (or why nothing did).
    pub tick: u64,
    pub message: String,
}

/// `metrics/<role>/<i>/errors`: the messages a process counted and dropped so far.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ErrorReport {
    /// Did not decode (bad body, trailing bytes, empty).
    pub malformed: u64,
    /// Decoded the version byte, and it was not ours.
    pub version: u64,
    /// Decoded, but claimed a tick far from the current one.
    pub stale: u64,
}

impl ErrorReport {
    pub fn total(&self) -> u64 {
        self.malformed + self.version + self.stale
    }
    /// Counts one decode failure by its kind.
    pub fn count(&mut self, e: &crate::DecodeError) {
        match e {
            crate::DecodeError::Version(_) => self.version += 1,
            _ => self.malformed += 1,
        }
    }
}

/// The reply of the `config` queryable.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConfigReply {
    /// The resolved scenario as TOML.
    pub scenario_toml: String,
    /// goals[i] is UAV i's goal (formation).
    pub goals: Vec<[f64; 2]>,
    /// observes[i] is the target UAV i tracks (tracking).
    pub observes: Vec<u32>,
    /// The sensor graph's edge list (fusion).
    pub edges: Vec<(u32, u32)>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{decode, encode, DecodeError, WIRE_VERSION};

    /// Golden bytes pin the wire format: a change here is a protocol change and needs
    /// a new WIRE_VERSION.
    #[test]
    fn golden_bytes() {
        let t = Tick { tick: 3, t: 1.5 };
        assert_eq!(encode(&t), vec![1, 3, 0, 0, 0, 0, 0, 0, 248, 63]);
        let c = Ctl::Stop;
        assert_eq!(encode(&c), vec![1, 1]);
        // appended variants keep the earlier ones' bytes
        assert_eq!(encode(&Ctl::FaultsApplied { tick: 5 }), vec![1, 2, 5]);
        let l = Ctl::Link(LinkCmd::Down { a: "uav-1".into(), b: "uav-2".into() });
        assert_eq!(encode(&l)[..4], [1, 3, 0, 5]);
        let m = UavStateMsg { tick: 300, id: 2, state: [0.0, 1.0, 2.0, -1.0], goal: [0.5, 0.25], estimate: None };
        let mut want = vec![1, 251, 44, 1, 2];
        for v in [0.0f64, 1.0, 2.0, -1.0, 0.5, 0.25] {
            want.extend_from_slice(&v.to_le_bytes());
        }
        want.push(0);
        assert_eq!(encode(&m), want);
    }

    #[test]
    fn round_trip_and_rejections() {
        let m = ControlMsg {
            tick: 9,
            id: 4,
            f: 1.0,
            phi: -0.2,
            solve_us: 33.0,
            status: WireStatus::Converged,
            neighbours: vec![3],
            estimate: Some([1.0, 2.0]),
        };
        let b = encode(&m);
        assert_eq!(decode::<ControlMsg>(&b), Ok(m.clone()));
        let mut longer = b.clone();
        longer.push(0);
        assert_eq!(decode::<ControlMsg>(&longer), Err(DecodeError::Trailing(1)));
        let mut wrong = b.clone();
        wrong[0] = WIRE_VERSION + 1;
        assert_eq!(decode::<ControlMsg>(&wrong), Err(DecodeError::Version(WIRE_VERSION + 1)));
        assert_eq!(decode::<ControlMsg>(&[]), Err(DecodeError::Empty));
        assert!(matches!(decode::<ControlMsg>(&b[..b.len() - 3]), Err(DecodeError::Body(_))));
        // random bytes never panic
        let mut x: u64 = 0x9e3779b97f4a7c15;
        for _ in 0..2000 {
            let len = (x % 64) as usize;
            let bytes: Vec<u8> = (0..len)
                .map(|_| {
                    x ^= x << 13;
                    x ^= x >> 7;
                    x ^= x << 17;
                    x as u8
                })
                .collect();
            let _ = decode::<ControlMsg>(&bytes);
            let _ = decode::<WorldReport>(&bytes);
            let _ = decode::<ConfigReply>(&bytes);
        }
    }
}
