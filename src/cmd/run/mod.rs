//! `decswarm run SCENARIO`: the orchestrator.
//!
//! It hosts the embedded Zenoh router on a free loopback port, serves the resolved
//! scenario on the `config` queryable, spawns the world and every agent as separate
//! processes (each in its own process group), waits for their liveliness tokens, starts
//! tick 0, writes the output files as rows arrive, and stops the swarm with the ladder
//! stop message → SIGTERM → SIGKILL, reaping every child before it exits.
//!
//! A run is closed by default: it writes per-run credentials and access rules to
//! `RUN_DIR/access/` ([`decswarm_net::access`]) before its router opens, the router admits
//! only those users and lets each put and read only its own keys, and every local child
//! gets its own credentials. `--open` opts out.
//!
//! Files: [`plan`] (what is decided before a process starts), [`orchestrator`] (the run),
//! [`children`] (spawning and the stop ladder), [`join`] (`--remote` and the wait
//! for the tokens), [`faults`], [`outputs`] (every file but the summary), [`summary`].

mod children;
mod faults;
mod handshake;
mod join;
mod live;
mod orchestrator;
mod outputs;
mod plan;
mod summary;

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use decswarm_core::fault::Fault;
use decswarm_core::ids::{AgentId, EndReason, Role};
use decswarm_mission::scenario::Scenario;
use decswarm_mission::{CpuSplit, Death};
use decswarm_net::zenoh::{
    handlers::{FifoChannel, FifoChannelHandler},
    query::Query,
    sample::Sample,
    sample::SampleKind,
    Session,
};
use decswarm_net::ConnectArgs;
use decswarm_proto::{
    decode, encode, ConfigReply, Ctl, ErrorReport, Event, FaultSource, GoalsRequest, InjectReply, InjectRequest, Keys,
    WorldReport,
};

use super::CmdError;
use children::{Children, Spawn};
use orchestrator::orchestrate;
use outputs::{Outputs, TickReport};
use plan::{process_units, processes, Plan};
pub use plan::{run, Args};
use summary::{Ending, Stats};

/// Prints a line; a closed stdout must not end the run: its output files are what counts.
fn say(line: &str) {
    let _ = writeln!(std::io::stdout(), "{line}");
    let _ = std::io::stdout().flush();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn local_uavs_go_in_blocks_of_consecutive_ids_and_a_remote_one_alone() {
        let sc = Scenario::from_toml_str("[uav]\ncount = 8\n[net]\nuavs_per_process = 3\n").unwrap();
        let names = |remote: &BTreeSet<AgentId>| -> Vec<String> {
            process_units(&sc, remote).iter().map(|u| decswarm_net::access::User::of_process(u).name()).collect()
        };
        assert_eq!(names(&BTreeSet::new()), ["world-0", "uavs-0-2", "uavs-3-5", "uavs-6-7"]);
        let remote: BTreeSet<AgentId> = [AgentId::uav(1), AgentId::uav(5)].into();
        assert_eq!(names(&remote), ["world-0", "uav-0", "uav-1", "uavs-2-4", "uav-5", "uavs-6-7"]);
        let sc = Scenario::from_toml_str("[uav]\ncount = 8\n").unwrap();
        assert_eq!(process_units(&sc, &BTreeSet::new()).len(), 9);
    }
}
