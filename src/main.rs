//! `decswarm`: one binary for every role. `main` only parses and dispatches.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod cmd;

#[derive(Parser)]
#[command(name = "decswarm", version, about = "Decentralized UAV-swarm experiments over Zenoh")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Solve NBO instances from a JSON file and print one JSON line per instance.
    Solve(cmd::solve::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Solve(a) => cmd::solve::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("decswarm: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
