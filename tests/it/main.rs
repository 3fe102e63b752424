//! decswarm's integration tests, one binary: each module starts the real `decswarm` binary,
//! which hosts a real Zenoh router on a free loopback port and spawns real child processes.
//! `common` holds the helpers they share (scenario variants, runs, CSV, exit codes).

mod common;

mod echo;
mod export;
mod faults;
mod foxglove;
mod golden;
mod launch_files;
mod multihost;
mod remote;
mod safety;
mod scope;
mod slurm;
mod solve_cli;
mod swarm;
mod sweep;
mod tracking;
mod world;
