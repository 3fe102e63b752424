//! `decswarm router --listen tcp/ADDR:PORT --access RUN_DIR/access`: a Zenoh router for a
//! host that runs agents but no orchestrator (one router per host), or a stand-in for
//! `zenohd`. It speaks the same protocol as zenohd and takes the same JSON5 configuration.
//!
//! It is closed by default: `--access` gives it a run's access directory, so that it
//! admits only that run's users, applies the run's rules to its own clients, and logs in
//! to the run's router (`--connect`) as the `router` user. `--open` (unsafe) admits anyone.
//! Either way it takes the guard of `decswarm_net::guard`: no sender can make it block,
//! and no put is larger than its key's cap (the run's, or the largest run's when open).

use std::path::PathBuf;

use decswarm_net::ConnectArgs;

use super::CmdError;

#[derive(clap::Args)]
pub struct Args {
    /// `--listen` where agents connect, `--connect` other routers, `--zenoh-config` for
    /// a lease or TLS.
    #[command(flatten)]
    net: ConnectArgs,
    /// A run's access directory (`RUN_DIR/access`, written by `decswarm run`).
    #[arg(long, conflicts_with = "open")]
    access: Option<PathBuf>,
    /// UNSAFE: no authentication and no access control; any client may do anything.
    #[arg(long)]
    open: bool,
}

pub fn run(args: Args) -> Result<(), CmdError> {
    if args.net.listen.is_empty() && args.net.zenoh_config.is_empty() {
        return Err(CmdError::input("give the router an endpoint with --listen, e.g. tcp/0.0.0.0:<port>"));
    }
    if args.access.is_none() && !args.open {
        return Err(CmdError::input(
            "a router is closed by default: give it the run's access directory with --access RUN_DIR/access, \
             or --open (unsafe: anyone may join)",
        ));
    }
    let mut config = decswarm_net::config(&args.net, "router").map_err(|e| CmdError::input(e.to_string()))?;
    if let Some(dir) = &args.access {
        decswarm_net::access::close(&mut config, dir, decswarm_net::access::Side::Host)
            .map_err(|e| CmdError::input(e.to_string()))?;
    } else {
        // An open router knows no run: it guards the largest one decswarm flies.
        decswarm_net::guard::apply(&mut config, decswarm_net::guard::Shape::LARGEST)
            .map_err(|e| CmdError::input(e.to_string()))?;
    }
    super::role(async move {
        let session = decswarm_net::open(config).await?;
        println!("router {} listening on {}", session.zid(), args.net.listen.join(", "));
        let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
        tokio::select! {
            _ = tokio::signal::ctrl_c() => {}
            _ = term.recv() => {}
        }
        let _ = session.close().await;
        Ok(())
    })
}
