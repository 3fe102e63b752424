//! Message types. Each carries the tick it belongs to; the codec adds the version.

use decswarm_core::fault::{Burst, Fault};
use decswarm_core::ids::{AgentId, EndReason};
use serde::{Deserialize, Serialize};

/// UAV navigation state (x, y, v, heading, z) on the wire; z is 0 in a 2D run.
pub type WireState = [f64; 5];

/// A goal (x, y, z) on the wire; z is 0 in a 2D formation.
pub type WireGoal = [f64; 3];

/// A state as the wire carries it.
pub fn wire_state(s: &decswarm_core::kinematics::UavState) -> WireState {
    [s.x, s.y, s.v, s.heading, s.z]
}

/// A state from the wire.
pub fn state_of(w: &WireState) -> decswarm_core::kinematics::UavState {
    let [x, y, v, heading, z] = *w;
    decswarm_core::kinematics::UavState { x, y, v, heading, z }
}

/// A position measurement of a target with its noise covariance R (row-major 2×2).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Measurement {
    pub target: u32,
    pub z: [f64; 2],
    pub r: [f64; 4],
}

/// `uav/<i>/nav`: UAV i's own state at tick k, and what its sensor saw (tracking): one
/// measurement of each target it measures (`tracking.measure`). With the neighbour-scoped
/// exchange, also which UAVs are within its range (`decswarm_mission::scope`): the world plays
/// the radio.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Nav {
    pub tick: u64,
    pub state: WireState,
    pub meas: Vec<Measurement>,
    pub scope: Option<NavScope>,
    /// The UAV's goal from this tick on (formation): the world's, which a goal input
    /// (`Ctl::Goals`) may have changed.
    pub goal: WireGoal,
}

/// The live UAVs within UAV i's use radius at the tick, whose states it waits for and may
/// use (`near`), and within its watch radius, to which it must be subscribed (`watch`, a
/// superset); both ascending, neither holding i.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct NavScope {
    pub near: Vec<u32>,
    pub watch: Vec<u32>,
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
    pub goal: WireGoal,
    /// The UAV's own filters' estimates, one per target it filters (per-UAV fusion).
    pub estimates: Vec<TargetEstimate>,
    /// This tick's measurements, for the fusion centre (central fusion).
    pub meas: Vec<Measurement>,
}

/// One Kalman filter's tick (tracking), as its owner ran it: the prediction, the
/// measurements it took, in order, and the estimate after them. Vectors are x̂, matrices
/// row-major.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrackRecord {
    pub target: u32,
    pub x_prior: Vec<f64>,
    pub p_prior: Vec<f64>,
    pub z: Vec<[f64; 2]>,
    pub r: Vec<[f64; 4]>,
    pub x: Vec<f64>,
    pub p: Vec<f64>,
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
    /// The climb rate (m/s; 0 in a 2D run).
    pub climb: f64,
    /// Wall time of the control computation, µs (for centralized runs, the central solve).
    pub solve_us: f64,
    /// CPU time of the thread that computed it, µs: what T_c is when processes share cores.
    pub cpu_us: f64,
    pub status: WireStatus,
    /// Ids of the UAVs optimised jointly with this one.
    pub neighbours: Vec<u32>,
    /// The UAV's own filters' tick (per-UAV tracking fusion), scored and recorded.
    pub tracks: Vec<TrackRecord>,
    /// The safety layer overrode NBO's control.
    pub safety: bool,
}

/// `central/plan`: every UAV's control for tick k from the command centre.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    pub tick: u64,
    pub controls: Vec<(u32, [f64; 2])>,
    pub solve_us: f64,
    pub cpu_us: f64,
    pub status: WireStatus,
    /// The fusion centre's filters' tick (central tracking fusion), scored and recorded.
    pub tracks: Vec<TrackRecord>,
    /// The UAVs whose NBO control the safety layer overrode.
    pub overridden: Vec<u32>,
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

/// One live UAV's row of a tick: the state it started the tick in, the control it flew,
/// its goal, and the UAVs it optimised jointly with (empty when its control was held).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct UavRow {
    pub id: u32,
    pub state: WireState,
    /// f, φ and the climb rate (0 in a 2D run).
    pub control: [f64; 3],
    pub goal: WireGoal,
    pub neighbours: Vec<u32>,
}

/// One target's truth at the start of a tick (tracking): position, speed and heading.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TargetRow {
    pub id: u32,
    pub pos: [f64; 2],
    pub speed: f64,
    pub heading: f64,
}

/// One sensor's estimate after a tick (fusion), with what it measured. `x_hat` and
/// row-major `p` are the sensor's (x̂, P).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SensorRow {
    pub id: u32,
    pub z: Option<[f64; 2]>,
    pub r: [f64; 4],
    pub x_hat: Vec<f64>,
    pub p: Vec<f64>,
}

/// One (tracker, target) filter's tick and the target's true state (`tracking.jsonl`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrackRow {
    pub tracker: AgentId,
    pub record: TrackRecord,
    pub truth: Vec<f64>,
}

/// Pairwise distances between the live UAVs of a tick (two or more live): the closest and
/// the mean at the end of the tick, and the closest pass during it, over each UAV's straight
/// segment from its state before the tick to its state after.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Separation {
    pub min_m: f64,
    pub mean_m: f64,
    pub min_segment_m: f64,
}

/// A tick's figures, by who the agents are: UAVs (every UAV mission; what a mission does
/// not score stays empty) or sensors.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum MissionTick {
    Uavs(UavTick),
    Sensors(SensorTick),
}

/// A UAV mission's tick.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct UavTick {
    pub uavs: Vec<UavRow>,
    pub separation: Option<Separation>,
    /// The UAVs whose control the safety layer overrode this tick.
    pub overridden: Vec<u32>,
    /// Every live UAV is within the arrival tolerance of its goal (a mission with goals).
    pub arrived: bool,
    /// The targets' truth (a mission with targets).
    pub targets: Vec<TargetRow>,
    /// The mission's figures of the tick, in the order of its list (tracking: the mean
    /// over the (tracker, target) pairs scored of ‖x̂ − x‖ in position).
    pub figures: Vec<Option<f64>>,
    /// Every filter's tick, with the target's true state.
    pub tracks: Vec<TrackRow>,
    /// The wind the UAVs flew in this tick (m/s), when the scenario has any.
    pub wind: Option<[f64; 2]>,
    /// The live UAVs' clearance from the obstacles this tick, when the scenario has any.
    pub obstacles: Option<ObstacleTick>,
}

/// The live UAVs against the obstacles over one tick, each flying its straight segment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObstacleTick {
    /// The least signed distance of any UAV from any obstacle over the tick (m; negative:
    /// inside).
    pub min_m: f64,
    /// The UAVs that entered an obstacle this tick (they were outside it the tick before).
    pub contacts: Vec<Contact>,
}

/// A UAV's entry into an obstacle.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Contact {
    pub uav: u32,
    /// Its index in `[[world.obstacles]]`.
    pub obstacle: u32,
    /// The least signed distance over the tick (m, ≤ 0).
    pub clearance_m: f64,
}

/// The sensors' tick (fusion).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SensorTick {
    /// The target's true state, the same for every sensor.
    pub truth: Vec<f64>,
    pub sensors: Vec<SensorRow>,
    /// The mission's figures of the tick, in the order of its list (fusion: the means over
    /// the sensors scored of ‖x̂ − x‖², of its position part and of NEES, and the target's
    /// distance from the field's centre).
    pub figures: Vec<Option<f64>>,
}

impl MissionTick {
    /// The mission's figures of the tick.
    pub fn figures(&self) -> &[Option<f64>] {
        match self {
            MissionTick::Uavs(u) => &u.figures,
            MissionTick::Sensors(s) => &s.figures,
        }
    }

    /// Whether the rows have the sizes the files are written from: a fusion truth of at
    /// least a position, and every estimate of its dimension. A report from the wire that
    /// fails this is dropped, so no row can index out of range.
    pub fn valid(&self) -> bool {
        match self {
            MissionTick::Uavs(u) => {
                u.tracks.iter().all(|t| t.truth.len() >= 2 && t.record.valid(t.truth.len()))
                    && u.obstacles.as_ref().is_none_or(|o| {
                        !o.min_m.is_nan()
                            && o.contacts.len() <= MAX_ITEMS
                            && o.contacts.iter().all(|c| c.clearance_m.is_finite())
                    })
            }
            MissionTick::Sensors(s) => {
                let d = s.truth.len();
                d >= 2 && s.sensors.iter().all(|r| r.x_hat.len() == d && r.p.len() == d * d)
            }
        }
    }
}

/// Per-tick figures from the world to the orchestrator (`metrics/world/0`). Only the
/// orchestrator turns them into files.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
// Tick is the message of every tick and the others are rare: boxing it would add an
// allocation per tick to shrink messages that are almost never sent.
#[allow(clippy::large_enum_variant)]
pub enum WorldReport {
    /// One tick integrated; `t` is the sim time it reached.
    Tick {
        tick: u64,
        t: f64,
        mission: MissionTick,
        /// Wall time of each control computation received this tick, µs.
        solve_us: Vec<f64>,
        /// The solving threads' CPU time of the same computations, µs.
        cpu_us: Vec<f64>,
        /// How many of those computations stopped at NBO's iteration cap.
        capped: u32,
        deadline_misses: u32,
    },
    /// The run ended (max ticks, arrival, or a stop).
    Done { ticks: u64, reason: EndReason },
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
    /// `killed`: the agents they killed, which the world counts dead from this tick on,
    /// whether or not its own liveliness subscriber has seen them go yet (it may see the
    /// token's end after this message: the tick's neighbour lists would then depend on the
    /// race).
    FaultsApplied { tick: u64, killed: Vec<AgentId> },
    /// A link fault: every receiver it concerns applies it to its link filter.
    Link(LinkCmd),
    /// New goals for the formation, goals[i] UAV i's (`decswarm bridge ros2 --goals`,
    /// through the orchestrator, which checked them): the world takes them before its next
    /// tick's inputs and tells each UAV its own in its navigation.
    Goals { goals: Vec<WireGoal> },
}

/// A link fault between two agents. Links are symmetric: `a` stops hearing `b` and `b`
/// stops hearing `a`. Enforced on receive.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum LinkCmd {
    Down {
        a: AgentId,
        b: AgentId,
    },
    Up {
        a: AgentId,
        b: AgentId,
    },
    /// Loss with probability p on one link, or on every link when `link` is None.
    Loss {
        link: Option<(AgentId, AgentId)>,
        p: f64,
    },
    /// Delay of every message on one link, in ms (0 clears it).
    Delay {
        a: AgentId,
        b: AgentId,
        ms: f64,
    },
    /// Bursty loss on one link, or on every link when `link` is None (both losses 0 clear it).
    Burst {
        link: Option<(AgentId, AgentId)>,
        chain: Burst,
    },
}

impl LinkCmd {
    /// The link command of a link fault; None for process faults (kill, pause, resume).
    pub fn of(f: &Fault) -> Option<LinkCmd> {
        match *f {
            Fault::LinkDown { link: [a, b] } => Some(LinkCmd::Down { a, b }),
            Fault::LinkUp { link: [a, b] } => Some(LinkCmd::Up { a, b }),
            Fault::Loss { link, p } => Some(LinkCmd::Loss { link: link.map(|[a, b]| (a, b)), p }),
            Fault::Delay { link: [a, b], ms } => Some(LinkCmd::Delay { a, b, ms }),
            Fault::Burst { link, .. } => {
                Some(LinkCmd::Burst { link: link.map(|[a, b]| (a, b)), chain: f.burst().expect("a burst") })
            }
            Fault::Kill { .. } | Fault::Pause { .. } | Fault::Resume { .. } => None,
        }
    }
}

/// A fault as `decswarm inject` asks for it (the `ctl/inject` queryable's payload): a
/// [`Fault`], carried as its JSON text. The fault's tagged form is what serde checks (a
/// field its kind does not take, or one missing, is refused on decode), and bincode cannot
/// read a tagged enum, so the one field is that form's text.
#[derive(Clone, Debug, PartialEq)]
pub struct InjectRequest(pub Fault);

impl Serialize for InjectRequest {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&serde_json::to_string(&self.0).map_err(serde::ser::Error::custom)?)
    }
}

impl<'de> Deserialize<'de> for InjectRequest {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let text = String::deserialize(d)?;
        serde_json::from_str(&text).map(InjectRequest).map_err(serde::de::Error::custom)
    }
}

/// `ctl/goals`'s request (`decswarm bridge ros2 --goals`): new goals for the formation,
/// goals[i] UAV i's. The orchestrator answers with an [`InjectReply`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GoalsRequest {
    pub goals: Vec<WireGoal>,
}

/// The orchestrator's answer to an [`InjectRequest`] or a [`GoalsRequest`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InjectReply {
    pub applied: bool,
    /// The tick the run was at, and what happened (or why nothing did).
    pub tick: u64,
    pub message: String,
}

/// Whether a message claiming tick `tick` is near enough to the current tick `cur` to be
/// taken: at most `back` ticks behind or `ahead` ticks ahead.
pub fn tick_near(tick: u64, cur: u64, back: u64, ahead: u64) -> bool {
    tick.saturating_add(back) >= cur && tick <= cur.saturating_add(ahead)
}

/// Whether every number is finite.
fn finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// Whether `x` and a row-major `p` are a finite estimate of dimension `dim`.
pub fn estimate_ok(x: &[f64], p: &[f64], dim: usize) -> bool {
    x.len() == dim && p.len() == dim * dim && finite(x) && finite(p)
}

/// The most records or measurements one message may carry: a UAV measures at most every
/// target, and a run has at most 1000 UAVs.
pub const MAX_ITEMS: usize = 1000;

impl Measurement {
    pub fn valid(&self) -> bool {
        finite(&self.z) && finite(&self.r)
    }
}

impl Nav {
    /// Finite state, goal and measurements; lists of UAVs below `n`, other than `me`,
    /// ascending, and near within watch.
    pub fn valid(&self, me: usize, n: usize) -> bool {
        finite(&self.state)
            && finite(&self.goal)
            && self.meas.len() <= MAX_ITEMS
            && self.meas.iter().all(Measurement::valid)
            && self.scope.as_ref().is_none_or(|s| s.valid(me, n))
    }
}

impl NavScope {
    fn valid(&self, me: usize, n: usize) -> bool {
        let ok =
            |l: &[u32]| l.windows(2).all(|w| w[0] < w[1]) && l.iter().all(|&j| (j as usize) < n && j as usize != me);
        ok(&self.near) && ok(&self.watch) && self.near.iter().all(|j| self.watch.binary_search(j).is_ok())
    }
}

impl UavStateMsg {
    /// Finite state and goal, finite estimates of dimension `dim`, finite measurements.
    pub fn valid(&self, dim: usize) -> bool {
        finite(&self.state)
            && finite(&self.goal)
            && self.estimates.len() <= MAX_ITEMS
            && self.estimates.iter().all(|e| estimate_ok(&e.x, &e.p, dim))
            && self.meas.len() <= MAX_ITEMS
            && self.meas.iter().all(Measurement::valid)
    }
}

impl TrackRecord {
    /// Both estimates finite and of dimension `dim`, one finite R per finite z.
    pub fn valid(&self, dim: usize) -> bool {
        estimate_ok(&self.x_prior, &self.p_prior, dim)
            && estimate_ok(&self.x, &self.p, dim)
            && self.z.len() == self.r.len()
            && self.z.len() <= MAX_ITEMS
            && self.z.iter().all(|z| finite(z))
            && self.r.iter().all(|r| finite(r))
    }
}

impl ControlMsg {
    /// A finite control and a finite, non-negative solve time; filter records of
    /// dimension `dim`, finite.
    pub fn valid(&self, dim: usize) -> bool {
        self.f.is_finite()
            && self.phi.is_finite()
            && self.climb.is_finite()
            && self.solve_us.is_finite()
            && self.solve_us >= 0.0
            && self.cpu_us.is_finite()
            && self.cpu_us >= 0.0
            && self.tracks.len() <= MAX_ITEMS
            && self.tracks.iter().all(|t| t.valid(dim))
    }
}

impl Plan {
    /// Finite controls, each for a UAV below `n`; filter records of dimension `dim`.
    pub fn valid(&self, n: usize, dim: usize) -> bool {
        self.solve_us.is_finite()
            && self.cpu_us.is_finite()
            && self.controls.iter().all(|(i, c)| (*i as usize) < n && finite(c))
            && self.overridden.iter().all(|&i| (i as usize) < n)
            && self.tracks.len() <= MAX_ITEMS
            && self.tracks.iter().all(|t| t.valid(dim))
    }
}

impl SensorMeas {
    pub fn valid(&self) -> bool {
        finite(&self.r) && self.z.is_none_or(|z| finite(&z))
    }
}

impl SensorEstimate {
    /// A finite estimate (or information pair) of dimension `dim`.
    pub fn valid(&self, dim: usize) -> bool {
        estimate_ok(&self.x, &self.p, dim)
    }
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
    /// Not a dropped message: a UAV had to wait for a neighbour's state before its
    /// subscription to it had delivered anything (scoped exchange), so that state may have
    /// been missed. The design makes this 0; a count shows where it did not hold.
    pub late: u64,
}

impl ErrorReport {
    pub fn total(&self) -> u64 {
        self.malformed.saturating_add(self.version).saturating_add(self.stale)
    }
    /// Counts one message that decoded but is not what its key says, or holds numbers out
    /// of range.
    pub fn add_malformed(&mut self) {
        self.malformed = self.malformed.saturating_add(1);
    }
    /// Counts one message of a tick too far from the current one.
    pub fn add_stale(&mut self) {
        self.stale = self.stale.saturating_add(1);
    }
    /// Counts one decode failure by its kind.
    pub fn count(&mut self, e: &crate::DecodeError) {
        match e {
            crate::DecodeError::Version(_) => self.version = self.version.saturating_add(1),
            _ => self.add_malformed(),
        }
    }
}

/// The reply of the `config` queryable.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConfigReply {
    /// The resolved scenario as TOML.
    pub scenario_toml: String,
    /// goals[i] is UAV i's goal (formation), with its altitude (0 in a 2D formation).
    pub goals: Vec<WireGoal>,
    /// observes[i] is the target UAV i tracks (tracking).
    pub observes: Vec<u32>,
    /// The sensor graph's edge list (fusion).
    pub edges: Vec<(u32, u32)>,
    /// starts[i] is UAV i's start state, [x, y, v, heading, z]: the set-up is computed once, by
    /// the orchestrator, and every process takes it from here.
    pub starts: Vec<WireState>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{decode, encode, DecodeError, WIRE_VERSION};
    use decswarm_core::ids::{AgentId, EndReason};

    /// Golden bytes pin the wire format: a change here is a protocol change and needs
    /// a new WIRE_VERSION.
    #[test]
    fn golden_bytes() {
        let v = WIRE_VERSION;
        let c = Ctl::Stop;
        assert_eq!(encode(&c), vec![v, 1]);
        // appended variants keep the earlier ones' bytes
        assert_eq!(encode(&Ctl::FaultsApplied { tick: 5, killed: vec![] }), vec![v, 2, 5, 0]);
        let applied = Ctl::FaultsApplied { tick: 5, killed: vec![AgentId::uav(1)] };
        assert_eq!(encode(&applied), vec![v, 2, 5, 1, 5, b'u', b'a', b'v', b'-', b'1']);
        // an agent id goes as its name: "uav-1" is a 5-byte string
        let l = Ctl::Link(LinkCmd::Down { a: AgentId::uav(1), b: AgentId::uav(2) });
        assert_eq!(encode(&l)[..9], [v, 3, 0, 5, b'u', b'a', b'v', b'-', b'1']);
        let r = WorldReport::Done { ticks: 7, reason: EndReason::Arrived };
        assert_eq!(encode(&r), vec![v, 1, 7, 1]);
        let m = UavStateMsg {
            tick: 300,
            id: 2,
            state: [0.0, 1.0, 2.0, -1.0, 3.0],
            goal: [0.5, 0.25, 4.0],
            estimates: vec![],
            meas: vec![],
        };
        let mut want = vec![v, 251, 44, 1, 2];
        for v in [0.0f64, 1.0, 2.0, -1.0, 3.0, 0.5, 0.25, 4.0] {
            want.extend_from_slice(&v.to_le_bytes());
        }
        want.extend([0, 0]); // two empty lists
        assert_eq!(encode(&m), want);
    }

    /// `golden/wire.json` pins every message a UAV agent sends or receives: each entry's
    /// value (serde's JSON form) encodes to its bytes and the bytes decode to the value.
    /// The Python package's wire test reads the same file. `DECSWARM_BLESS=1` writes the
    /// bytes from the values instead: only for a deliberate protocol change, with a new
    /// WIRE_VERSION.
    #[test]
    fn golden_fixture() {
        use serde_json::Value;
        /// The value's bytes, and what `fixture` (the file's bytes) decodes to.
        fn check<T: Serialize + serde::de::DeserializeOwned>(
            value: &Value,
            fixture: &[u8],
        ) -> (Vec<u8>, Option<Value>) {
            let msg: T = serde_json::from_value(value.clone()).expect("a fixture value of its type");
            let back = decode::<T>(fixture).ok().map(|m| serde_json::to_value(m).unwrap());
            (encode(&msg), back)
        }
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/golden/wire.json");
        let text = std::fs::read_to_string(path).expect("golden/wire.json");
        let mut entries: Vec<Value> = serde_json::from_str(&text).expect("golden/wire.json is JSON");
        let bless = std::env::var_os("DECSWARM_BLESS").is_some();
        let mut types = std::collections::BTreeSet::new();
        for e in &mut entries {
            let (ty, value) = (e["type"].as_str().expect("a type").to_string(), e["value"].clone());
            let hex = e["bytes"].as_str().unwrap_or_default();
            let fixture: Vec<u8> =
                (0..hex.len() / 2).map(|i| u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).unwrap()).collect();
            let (bytes, back) = match ty.as_str() {
                "Ctl" => check::<Ctl>(&value, &fixture),
                "UavStateMsg" => check::<UavStateMsg>(&value, &fixture),
                "Nav" => check::<Nav>(&value, &fixture),
                "ControlMsg" => check::<ControlMsg>(&value, &fixture),
                "Plan" => check::<Plan>(&value, &fixture),
                "ErrorReport" => check::<ErrorReport>(&value, &fixture),
                "ConfigReply" => check::<ConfigReply>(&value, &fixture),
                other => panic!("golden/wire.json: unknown type {other}"),
            };
            let hex: String = bytes.iter().map(|b| format!("{b:02x}")).collect();
            if bless {
                e["bytes"] = Value::String(hex);
            } else {
                assert_eq!(e["bytes"].as_str(), Some(hex.as_str()), "{ty} {value}");
                assert_eq!(back, Some(value), "{ty}: the fixture's bytes decode to its value");
            }
            types.insert(ty);
        }
        assert_eq!(types.len(), 7, "every message a UAV agent sends or receives");
        if bless {
            let lines: Vec<String> = entries.iter().map(|e| format!("  {e}")).collect();
            std::fs::write(path, format!("[\n{}\n]\n", lines.join(",\n"))).unwrap();
        }
    }

    /// The states a UAV must refuse, as a Rust UAV refuses them (`uav_node.rs`: decoded, its
    /// sender its key's and its numbers valid, then its tick near the current one):
    /// `golden/refused.json`, which the Python agent's test also reads, so that both refuse
    /// each for the same reason. `DECSWARM_BLESS=1` writes the file from the cases.
    #[test]
    fn golden_refusals() {
        use serde_json::{json, Value};
        let state = |tick: u64, id: u32, estimates: usize| UavStateMsg {
            tick,
            id,
            state: [1.0, 2.0, 3.0, 0.5, 0.0],
            goal: [4.0, 5.0, 0.0],
            estimates: vec![TargetEstimate { target: 0, x: vec![], p: vec![] }; estimates],
            meas: vec![],
        };
        let (key, cur) = (4u32, 10u64);
        let mut nan = state(cur, key, 0);
        nan.state[0] = f64::NAN;
        let cases: Vec<(&str, Vec<u8>, &str)> = vec![
            ("the last tick there is", encode(&state(u64::MAX, key, 0)), "stale"),
            ("three ticks ahead", encode(&state(cur + 3, key, 0)), "stale"),
            ("three ticks behind", encode(&state(cur - 3, key, 0)), "stale"),
            ("another UAV's id on this key", encode(&state(cur, key + 1, 0)), "malformed"),
            ("a NaN position", encode(&nan), "malformed"),
            ("more estimates than MAX_ITEMS", encode(&state(cur, key, MAX_ITEMS + 1)), "malformed"),
            (
                "a list longer than its bytes",
                [encode(&state(cur, key, 0))[..67].to_vec(), vec![0xfc, 0xff, 0xff, 0xff, 0x7f]].concat(),
                "malformed",
            ),
        ];
        let verdict = |b: &[u8]| match decode::<UavStateMsg>(b) {
            Err(_) => "malformed",
            Ok(m) if m.id != key || !m.valid(0) => "malformed",
            Ok(m) if !tick_near(m.tick, cur, 2, 2) => "stale",
            Ok(_) => "taken",
        };
        let hex = |b: &[u8]| b.iter().map(|x| format!("{x:02x}")).collect::<String>();
        let entries: Vec<Value> = cases
            .iter()
            .map(|(what, b, why)| {
                assert_eq!(verdict(b), *why, "{what}");
                json!({"what": what, "type": "UavStateMsg", "key_id": key, "current_tick": cur, "bytes": hex(b), "refused": why})
            })
            .collect();
        assert_eq!(verdict(&encode(&state(cur + 2, key, MAX_ITEMS))), "taken", "the bounds themselves pass");
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/golden/refused.json");
        let text = format!("[\n{}\n]\n", entries.iter().map(|e| format!("  {e}")).collect::<Vec<_>>().join(",\n"));
        if std::env::var_os("DECSWARM_BLESS").is_some() {
            std::fs::write(path, &text).unwrap();
        }
        assert_eq!(std::fs::read_to_string(path).expect("golden/refused.json"), text);
    }

    #[test]
    fn numbers_from_the_wire_are_checked() {
        let c = |f: f64| ControlMsg {
            tick: 0,
            id: 0,
            f,
            phi: 0.0,
            climb: 0.0,
            solve_us: 1.0,
            cpu_us: 1.0,
            status: WireStatus::Converged,
            neighbours: vec![],
            tracks: vec![],
            safety: false,
        };
        assert!(c(1.0).valid(4) && !c(f64::NAN).valid(4) && !c(f64::NEG_INFINITY).valid(4));
        assert!(!ControlMsg { climb: f64::NAN, ..c(1.0) }.valid(4), "a climb rate is checked too");
        let rec = |x: Vec<f64>, z: Vec<[f64; 2]>| TrackRecord {
            target: 0,
            x_prior: vec![0.0; 4],
            p_prior: vec![0.0; 16],
            z,
            r: vec![[1.0, 0.0, 0.0, 1.0]],
            x,
            p: vec![0.0; 16],
        };
        let with = |r: TrackRecord| ControlMsg { tracks: vec![r], ..c(1.0) };
        assert!(with(rec(vec![0.0; 4], vec![[1.0, 2.0]])).valid(4));
        assert!(!with(rec(vec![0.0; 6], vec![[1.0, 2.0]])).valid(4), "a record of the wrong dimension");
        assert!(!with(rec(vec![0.0; 4], vec![])).valid(4), "an R without its z");
        assert!(!with(rec(vec![0.0; 4], vec![[f64::NAN, 2.0]])).valid(4));
        let s = |x: Vec<f64>, p: Vec<f64>| UavStateMsg {
            tick: 0,
            id: 0,
            state: [0.0; 5],
            goal: [0.0; 3],
            estimates: vec![TargetEstimate { target: 0, x, p }],
            meas: vec![],
        };
        assert!(s(vec![0.0; 4], vec![0.0; 16]).valid(4));
        assert!(!s(vec![0.0; 3], vec![0.0; 9]).valid(4), "the wrong dimension");
        assert!(!s(vec![0.0; 4], vec![f64::NAN; 16]).valid(4));
        let plan = Plan {
            tick: 0,
            controls: vec![(5, [0.0, 0.0])],
            solve_us: 0.0,
            cpu_us: 0.0,
            status: WireStatus::Converged,
            tracks: vec![],
            overridden: vec![],
        };
        assert!(!plan.valid(3, 4), "a control for a UAV the run does not have");
    }

    #[test]
    fn round_trip_and_rejections() {
        let m = ControlMsg {
            tick: 9,
            id: 4,
            f: 1.0,
            phi: -0.2,
            climb: 0.5,
            solve_us: 33.0,
            cpu_us: 30.0,
            status: WireStatus::Converged,
            neighbours: vec![3],
            tracks: vec![],
            safety: true,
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
