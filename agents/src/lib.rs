//! The agent roles, each its own process of the `decswarm` binary:
//! - [`uav`]: NBO over its nearest neighbour (or everyone within a radius), choosing from
//!   the neighbour states it actually received for this tick; in centralized runs it
//!   applies what the command centre sends.
//! - [`sensor`]: a local Kalman filter plus the configured fusion rule over its graph edges.
//! - [`uav_node`]: a UAV's per-tick logic as a state machine, without zenoh.
//! - [`central`]: the centralized command centre (one NBO over every UAV).
//! - [`decide`]: the decisions of both, as pure functions of what they know.
//! - [`track`]: the tracking filters that execute, a UAV's or the fusion centre's.

pub mod central;
mod common;
pub mod decide;
pub mod sensor;
pub mod track;
pub mod uav;
pub mod uav_node;

pub use common::AgentArgs;
