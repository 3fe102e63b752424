//! decswarm-core: the pure maths of decswarm.
//!
//! Nothing in this crate does I/O, spawns tasks or knows about Zenoh. Every input is
//! passed in explicitly (the RNG included), so the world process, every agent, the
//! benchmarks and the tests call exactly the same code.
//!
//! Module map:
//! - [`kinematics`]: the UAV model of thesis §2.4, nominal and noisy.
//! - [`target`]: nearly-constant-acceleration and constant-velocity target models.
//! - [`sensor`]: range- and bearing-dependent measurement noise R.
//! - [`kalman`]: Kalman filter in covariance and information form.
//! - [`formation`]: formation shapes and goal assignment (random, bottleneck-optimal).
//! - [`ids`]: agent names, roles and end reasons, typed.
//! - [`error`]: typed errors of the scenario and its values.
//! - [`fault`]: the faults a run can be given, typed, and their checks.
//! - [`graph`]: seeded sensor-graph generators (thesis configurations I, II, III).
//! - [`fusion`]: fusion rules as pure functions of own and neighbour estimates.
//! - [`nbo`]: the NBO cost, its analytic gradient and the PANOC solver.
//! - [`safety`]: the safety filter over the UAVs' controls.
//! - [`wind`]: a mean wind and its gusts (ours).
//!
//! The scenario file and the missions are `decswarm-mission`'s.

pub mod error;
pub mod fault;
pub mod formation;
pub mod fusion;
pub mod graph;
pub mod ids;
pub mod kalman;
pub mod kinematics;
pub mod nbo;
pub mod obstacle;
pub mod safety;
pub mod sensor;
pub mod target;
pub mod wind;

pub use kinematics::{Control, UavParams, UavState};

/// FNV-1a of a string: a stable 64-bit hash (seeds derived from names, run ids).
pub fn fnv(s: &str) -> u64 {
    s.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ b as u64).wrapping_mul(0x0100_0000_01b3))
}
