//! `decswarm router --listen tcp/ADDR:PORT`: a plain Zenoh router, for a host that runs
//! agents but no orchestrator (one router per host), or as a stand-in for `zenohd`. It
//! speaks the same protocol as zenohd and takes the same JSON5 configuration.

use decswarm_net::ConnectArgs;

use super::CmdError;

#[derive(clap::Args)]
pub struct Args {
    /// `--listen` where agents connect, `--connect` other routers, `--zenoh-config` for
    /// authentication or TLS.
    #[command(flatten)]
    net: ConnectArgs,
}

pub fn run(args: Args) -> Result<(), CmdError> {
    if args.net.listen.is_empty() && args.net.zenoh_config.is_none() {
        return Err(CmdError::input("give the router an endpoint with --listen, e.g. tcp/0.0.0.0:<port>"));
    }
    super::role(async move {
        let config = decswarm_net::config(&args.net, "router")?;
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
