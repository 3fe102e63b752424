//! `events.jsonl`: what happened during a run, one JSON object a line, tagged by `event`.
//! The orchestrator writes these lines, and `decswarm export` and the live view read them,
//! all through [`Event`]. The schema is in `docs/user-guide.md` ("events.jsonl").

use decswarm_core::fault::Fault;
use decswarm_core::ids::AgentId;
use serde::{Deserialize, Serialize};

/// Where a fault came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultSource {
    /// A `[[faults]]` entry of the scenario.
    Scenario,
    /// `decswarm inject`, while the run flew.
    Inject,
}

/// One line of `events.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum Event {
    /// Whether the run is closed (its users' credentials in `dir`) or open.
    Access {
        closed: bool,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        dir: Option<String>,
    },
    /// Agents the orchestrator waits for from other hosts, and where they connect.
    Remote { agents: Vec<AgentId>, endpoint: String },
    /// The swarm did not join: who never did, and who exited before it.
    JoinFailed { missing: Vec<AgentId>, exited_early: Vec<AgentId> },
    /// A fault, applied or refused.
    Fault {
        #[serde(flatten)]
        fault: Fault,
        source: FaultSource,
        tick: u64,
        wall_s: f64,
        applied: bool,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        error: Option<String>,
    },
    /// An agent's liveliness token went away.
    Death {
        agent: AgentId,
        tick: u64,
        wall_s: f64,
        /// From the kill the orchestrator sent to the death it saw.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        detection_latency_s: Option<f64>,
    },
    /// `count` live agents missed the tick's deadline (lockstep).
    DeadlineMiss { tick: u64, count: u32 },
    /// The safety layer overrode NBO for these UAVs.
    Safety { tick: u64, uavs: Vec<AgentId> },
    /// A UAV entered obstacle `obstacle` (its index in `[[world.obstacles]]`) this tick,
    /// coming `clearance_m` (≤ 0) from its boundary.
    ObstacleContact { tick: u64, uav: AgentId, obstacle: u32, clearance_m: f64 },
    /// An agent dropped `new` more messages that failed to decode (running totals beside).
    DecodeErrors { agent: AgentId, tick: u64, new: u64, malformed: u64, version: u64, stale: u64 },
    /// An agent waited on `new` more neighbours whose subscription had not delivered yet.
    LateSubscription { agent: AgentId, tick: u64, new: u64 },
    /// New goals from the bridge (`decswarm run --goals-input`), asked for while the run
    /// was at `tick`: applied from the world's next tick, or refused with why.
    Goals {
        tick: u64,
        wall_s: f64,
        applied: bool,
        goals: Vec<[f64; 3]>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        error: Option<String>,
    },
}

/// How loud an event is, as a viewer's log shows it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Level {
    Info,
    Warning,
}

impl Event {
    /// The tag, as the `event` field spells it.
    pub fn name(&self) -> &'static str {
        match self {
            Event::Access { .. } => "access",
            Event::Remote { .. } => "remote",
            Event::JoinFailed { .. } => "join_failed",
            Event::Fault { .. } => "fault",
            Event::Death { .. } => "death",
            Event::DeadlineMiss { .. } => "deadline_miss",
            Event::Safety { .. } => "safety",
            Event::ObstacleContact { .. } => "obstacle_contact",
            Event::DecodeErrors { .. } => "decode_errors",
            Event::LateSubscription { .. } => "late_subscription",
            Event::Goals { .. } => "goals",
        }
    }

    /// The tick it happened at; None before the first tick.
    pub fn tick(&self) -> Option<u64> {
        match *self {
            Event::Fault { tick, .. }
            | Event::Death { tick, .. }
            | Event::DeadlineMiss { tick, .. }
            | Event::Safety { tick, .. }
            | Event::ObstacleContact { tick, .. }
            | Event::DecodeErrors { tick, .. }
            | Event::LateSubscription { tick, .. }
            | Event::Goals { tick, .. } => Some(tick),
            Event::Access { .. } | Event::Remote { .. } | Event::JoinFailed { .. } => None,
        }
    }

    pub fn level(&self) -> Level {
        match self {
            Event::Death { .. }
            | Event::DeadlineMiss { .. }
            | Event::Safety { .. }
            | Event::ObstacleContact { .. }
            | Event::JoinFailed { .. } => Level::Warning,
            Event::Fault { applied: false, .. } | Event::Goals { applied: false, .. } | Event::DecodeErrors { .. } => {
                Level::Warning
            }
            Event::Access { .. }
            | Event::Remote { .. }
            | Event::Fault { .. }
            | Event::Goals { .. }
            | Event::LateSubscription { .. } => Level::Info,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_event_round_trips_through_its_line() {
        let (a, b) = (AgentId::uav(1), AgentId::uav(2));
        let all = [
            Event::Access { closed: true, dir: Some("out/access".into()) },
            Event::Access { closed: false, dir: None },
            Event::Remote { agents: vec![a, b], endpoint: "tls/192.0.2.1:40123".into() },
            Event::JoinFailed { missing: vec![a], exited_early: vec![] },
            Event::Fault {
                fault: Fault::Loss { link: None, p: 0.3 },
                source: FaultSource::Scenario,
                tick: 0,
                wall_s: 0.5,
                applied: true,
                error: None,
            },
            Event::Fault {
                fault: Fault::Kill { target: a },
                source: FaultSource::Inject,
                tick: 4,
                wall_s: 1.5,
                applied: false,
                error: Some("no".into()),
            },
            Event::Death { agent: a, tick: 3, wall_s: 1.0, detection_latency_s: Some(0.01) },
            Event::DeadlineMiss { tick: 3, count: 2 },
            Event::Safety { tick: 3, uavs: vec![a, b] },
            Event::ObstacleContact { tick: 3, uav: a, obstacle: 1, clearance_m: -0.5 },
            Event::DecodeErrors { agent: a, tick: 3, new: 1, malformed: 1, version: 0, stale: 0 },
            Event::LateSubscription { agent: a, tick: 3, new: 1 },
        ];
        for e in all {
            let line = serde_json::to_string(&e).unwrap();
            let v: serde_json::Value = serde_json::from_str(&line).unwrap();
            assert_eq!(v["event"], e.name(), "{line}");
            assert_eq!(serde_json::from_str::<Event>(&line).unwrap(), e, "{line}");
        }
    }

    #[test]
    fn a_fault_line_holds_the_fault_flat() {
        let e = Event::Fault {
            fault: Fault::Delay { link: [AgentId::uav(0), AgentId::uav(1)], ms: 50.0 },
            source: FaultSource::Scenario,
            tick: 2,
            wall_s: 0.25,
            applied: true,
            error: None,
        };
        let v: serde_json::Value = serde_json::from_str(&serde_json::to_string(&e).unwrap()).unwrap();
        assert_eq!(v["kind"], "delay");
        assert_eq!(v["link"], serde_json::json!(["uav-0", "uav-1"]));
        assert_eq!(v["ms"], 50.0);
        assert_eq!(v["source"], "scenario");
        assert!(serde_json::from_str::<Event>(r#"{"event":"explode","tick":1}"#).is_err());
    }
}
