//! The router's guard: what it enforces on every message it takes in, whoever sent it.
//!
//! A message put with congestion control `Block` that the router cannot forward at once
//! holds the router's queue towards each subscriber; at 128 KB and above one such put
//! stalled a whole run (the router closed a transport every 5 s). So the router:
//!
//! - overwrites the congestion control of every put, delete and query it takes in to
//!   `Drop` (zenoh's `qos/network` overwrite, on ingress), so that no sender can make the
//!   router wait, whatever it asked for; every decswarm process puts with `Drop` already;
//! - drops any put larger than its key class's cap (zenoh's `low_pass_filter`, on
//!   ingress): twice the largest message a process of this run can legitimately send on
//!   that key, plus [`SLACK`] bytes, as the codec encodes it at its widest (every integer
//!   at its longest varint, every list at its longest for the run's UAVs, targets and
//!   sensors), and never more than the codec's own limit; a query's payload is capped at
//!   [`QUERY_BYTES`].
//!
//! The caps are functions of the run's size only, so the run's router, a host router of a
//! closed run (both from the access directory) and an open run's router apply the same
//! ones. Keys are matched with the run's id as a wildcard.

use decswarm_core::ids::AgentId;
use decswarm_mission::scenario::Scenario;
use decswarm_proto::{
    encode, ControlMsg, Ctl, ErrorReport, Measurement, MissionTick, Nav, NavScope, Plan, SensorEstimate, SensorMeas,
    SensorRow, SensorTick, Separation, TargetEstimate, TargetRow, TrackRecord, TrackRow, UavRow, UavStateMsg, UavTick,
    WireStatus, WorldReport, MAX_MESSAGE_BYTES,
};
use serde_json::{json, Value};

/// Bytes added to every cap beyond twice the largest message.
pub const SLACK: usize = 256;

/// The least cap on a query's payload: `decswarm inject`'s request, a fault as JSON text,
/// is under 1 KB; the `config` query carries none ([`query_cap`]).
pub const QUERY_BYTES: usize = 16 << 10;

/// Links a router holds in their handshake at once. Each is one file descriptor for at
/// most `accept_timeout`; a run of 1000 agents needs 1000 more.
pub const ACCEPT_PENDING: usize = 4096;

/// What a run's message sizes depend on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shape {
    pub uavs: usize,
    /// Targets the UAVs track (0 without tracking).
    pub targets: usize,
    pub sensors: usize,
    /// The state dimension of a filter's estimate (UAV trackers or sensors; 0 without).
    pub dim: usize,
}

impl Shape {
    pub fn of(sc: &Scenario) -> Shape {
        let (targets, dim) = sc.flight().map_or((0, 0), |f| {
            let (t, d) = f.targets();
            (t as usize, d)
        });
        let sensors = sc.n_sensors();
        let dim = match sc.mission.agents() {
            decswarm_mission::Agents::Sensors(f) => {
                decswarm_core::target::TargetModel::new(f.fusion.target_model, sc.dt, 0.0).dim()
            }
            decswarm_mission::Agents::Uavs(_) => dim,
        };
        Shape { uavs: sc.n_uavs(), targets, sensors, dim }
    }

    /// The largest run a router without a scenario (`decswarm router --open`) must carry:
    /// 1000 UAVs and as many sensors, no targets (a formation), estimates of dimension 6.
    pub const LARGEST: Shape = Shape { uavs: 1000, targets: 0, sensors: 1000, dim: 6 };
}

/// The widest value of each number: the longest varint, a finite float.
const TICK: u64 = u64::MAX;
const ID: u32 = u32::MAX;
const X: f64 = 1.0;

fn estimate(dim: usize) -> (Vec<f64>, Vec<f64>) {
    (vec![X; dim], vec![X; dim * dim])
}

fn measurement() -> Measurement {
    Measurement { target: ID, z: [X; 2], r: [X; 4] }
}

/// A filter's tick that took one measurement from each of `z` UAVs.
fn record(dim: usize, z: usize) -> TrackRecord {
    let (x, p) = estimate(dim);
    TrackRecord { target: ID, x_prior: x.clone(), p_prior: p.clone(), z: vec![[X; 2]; z], r: vec![[X; 4]; z], x, p }
}

fn ids(n: usize) -> Vec<u32> {
    vec![ID; n]
}

/// The largest message a process of a run of this shape sends on each key class it puts,
/// in encoded bytes: (the key under `swarm/<run>/`, bytes).
pub fn largest(s: Shape) -> Vec<(&'static str, usize)> {
    let (n, t, d) = (s.uavs, s.targets, s.dim);
    let (x, p) = estimate(d);
    let state = UavStateMsg {
        tick: TICK,
        id: ID,
        state: [X; 5],
        goal: [X; 3],
        estimates: vec![TargetEstimate { target: ID, x: x.clone(), p: p.clone() }; t],
        meas: vec![measurement(); t],
    };
    let control = ControlMsg {
        tick: TICK,
        id: ID,
        f: X,
        phi: X,
        climb: X,
        solve_us: X,
        cpu_us: X,
        status: WireStatus::MaxIterations,
        neighbours: ids(n),
        tracks: vec![record(d, n); t],
        safety: true,
    };
    let nav = Nav {
        tick: TICK,
        state: [X; 5],
        meas: vec![measurement(); t],
        scope: Some(NavScope { near: ids(n), watch: ids(n) }),
        goal: [X; 3],
    };
    let plan = Plan {
        tick: TICK,
        controls: vec![(ID, [X; 2]); n],
        solve_us: X,
        cpu_us: X,
        status: WireStatus::MaxIterations,
        tracks: vec![record(d, n); t],
        overridden: ids(n),
    };
    let sensor_estimate = SensorEstimate { tick: TICK, id: ID, degree: ID, info: true, x: x.clone(), p: p.clone() };
    let sensor_meas = SensorMeas { tick: TICK, z: Some([X; 2]), r: [X; 4] };
    let mission = if s.sensors > 0 {
        let row = SensorRow { id: ID, z: Some([X; 2]), r: [X; 4], x_hat: x.clone(), p: p.clone() };
        MissionTick::Sensors(SensorTick { truth: x.clone(), sensors: vec![row; s.sensors], figures: vec![Some(X); 8] })
    } else {
        let row = UavRow { id: ID, state: [X; 5], control: [X; 3], goal: [X; 3], neighbours: ids(n) };
        let target = TargetRow { id: ID, pos: [X; 2], speed: X, heading: X };
        let track = TrackRow { tracker: AgentId::uav(ID as usize), record: record(d, n), truth: x.clone() };
        MissionTick::Uavs(UavTick {
            uavs: vec![row; n],
            separation: Some(Separation { min_m: X, mean_m: X, min_segment_m: X }),
            overridden: ids(n),
            arrived: true,
            targets: vec![target; t],
            figures: vec![Some(X); 8],
            // every UAV's filters and the fusion centre's
            tracks: vec![track; (n + 1) * t],
            wind: Some([X; 2]),
            obstacles: Some(decswarm_proto::ObstacleTick {
                min_m: X,
                contacts: vec![decswarm_proto::Contact { uav: ID, obstacle: ID, clearance_m: X }; n],
            }),
        })
    };
    let agents = n.max(s.sensors);
    let report = WorldReport::Tick {
        tick: TICK,
        t: X,
        mission,
        solve_us: vec![X; agents + 1],
        cpu_us: vec![X; agents + 1],
        capped: ID,
        deadline_misses: ID,
    };
    let killed = Ctl::FaultsApplied { tick: TICK, killed: vec![AgentId::uav(ID as usize); agents + 1] };
    let goals = Ctl::Goals { goals: vec![[X; 3]; n] };
    let errors = ErrorReport { malformed: TICK, version: TICK, stale: TICK, late: TICK };
    vec![
        ("uav/*/state", encode(&state).len()),
        ("uav/*/control", encode(&control).len()),
        ("uav/*/nav", encode(&nav).len()),
        ("central/plan", encode(&plan).len()),
        ("sensor/*/meas", encode(&sensor_meas).len()),
        ("sensor/*/estimate", encode(&sensor_estimate).len()),
        ("sensor/*/ack", encode(&sensor_estimate).len()),
        ("metrics/world/0", encode(&report).len()),
        ("metrics/*/*/errors", encode(&errors).len()),
        ("ctl", encode(&killed).len().max(encode(&goals).len())),
    ]
}

/// The cap on a query's payload: [`QUERY_BYTES`], or a goal input's for every UAV of the
/// run (`decswarm run --goals-input`) where that is larger.
pub fn query_cap(s: Shape) -> usize {
    let goals = decswarm_proto::GoalsRequest { goals: vec![[X; 3]; s.uavs] };
    QUERY_BYTES.max(cap(encode(&goals).len()))
}

/// The cap on a key class whose largest message is `bytes`.
pub fn cap(bytes: usize) -> usize {
    (2 * bytes + SLACK).min(MAX_MESSAGE_BYTES)
}

/// The guard's sections of a router's zenoh configuration (`qos`, `low_pass_filter` and
/// the handshake limit),
/// for a run of this shape.
pub fn section(s: Shape) -> Value {
    let root = decswarm_proto::Keys::new("*");
    let key = |rest: &str| root.all().replace("**", rest);
    let mut filters: Vec<Value> = largest(s)
        .into_iter()
        .map(|(k, bytes)| {
            json!({"id": format!("cap {k}"), "flows": ["ingress"], "messages": ["put"],
                "key_exprs": [key(k)], "size_limit": cap(bytes)})
        })
        .collect();
    filters.push(json!({"id": "cap query", "flows": ["ingress"], "messages": ["query"],
        "key_exprs": [root.all()], "size_limit": query_cap(s)}));
    json!({
        "qos": {"network": [{
            "id": "no sender may block the router",
            "flows": ["ingress"],
            "messages": ["put", "delete", "query"],
            "overwrite": {"congestion_control": "drop"},
        }]},
        "low_pass_filter": filters,
        "transport": {"unicast": {"accept_pending": ACCEPT_PENDING}},
    })
}

/// Adds the guard to a router's configuration.
pub fn apply(config: &mut zenoh::Config, s: Shape) -> Result<(), crate::NetError> {
    crate::layer(config, &section(s))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cap_is_twice_the_widest_message_and_zenoh_takes_the_sections() {
        let s = Shape { uavs: 9, targets: 3, sensors: 0, dim: 4 };
        let sizes = largest(s);
        let state = sizes.iter().find(|(k, _)| *k == "uav/*/state").unwrap().1;
        // 1 version byte, tick 10 (u64 varint at its widest: 1 + 8), id 5, state 40, goal 24,
        // 3 estimates of 5 + 1 + 32 + 1 + 128 bytes, 3 measurements of 5 + 16 + 32 bytes.
        assert_eq!(state, 1 + 9 + 5 + 40 + 24 + 1 + 3 * (5 + 1 + 32 + 1 + 128) + 1 + 3 * (5 + 16 + 32));
        assert_eq!(cap(state), 2 * state + SLACK);
        assert!(sizes.iter().all(|&(_, b)| cap(b) < 128 << 10), "a 9-UAV run's caps are under 128 KB: {sizes:?}");
        // A message of any run never needs more than the codec takes.
        for (_, b) in largest(Shape::LARGEST) {
            assert!(cap(b) <= MAX_MESSAGE_BYTES);
        }
        let mut c = zenoh::Config::default();
        apply(&mut c, s).unwrap();
        let mut c = zenoh::Config::default();
        apply(&mut c, Shape::LARGEST).unwrap();
    }
}
