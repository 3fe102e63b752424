//! `decswarm inject KIND [AGENT…] --run RUN_ID --connect ENDPOINT`: inject a fault into a
//! running experiment from another terminal (or another machine).
//!
//! It asks the orchestrator's `ctl/inject` queryable, which checks the fault against the
//! run, applies it (signals to the agent's process group, link faults on `ctl`), records it
//! in `events.jsonl`, and answers. No answer means there is no such run at that endpoint.
//!
//! A closed run (the default) admits `inject` only with its credentials,
//! `--zenoh-config RUN_DIR/access/inject.json5`, and lets it do nothing but ask.

use std::time::Duration;

use decswarm_core::fault::Fault;
use decswarm_core::ids::AgentId;
use decswarm_net::ConnectArgs;
use decswarm_proto::{decode, encode, InjectReply, InjectRequest, Keys};

use super::CmdError;

#[derive(clap::Args)]
pub struct Args {
    /// kill | pause | resume | link_down | link_up | loss | delay | burst
    kind: String,
    /// The agent (kill, pause, resume: `uav-3`), or the two ends of a link (`uav-1 uav-2`).
    /// `loss` and `burst` without agents hit every link.
    agents: Vec<String>,
    /// The run id `decswarm run` printed.
    #[arg(long = "run")]
    run: String,
    /// Loss probability in [0, 1] (loss).
    #[arg(long)]
    p: Option<f64>,
    /// Delay in ms (delay).
    #[arg(long)]
    ms: Option<f64>,
    /// Loss probability in the good state (burst; default 0).
    #[arg(long)]
    loss_good: Option<f64>,
    /// Loss probability in the bad state (burst; default 1).
    #[arg(long)]
    loss_bad: Option<f64>,
    /// The bad state's mean length in ticks (burst).
    #[arg(long)]
    burst_ticks: Option<f64>,
    /// The good state's mean length in ticks (burst).
    #[arg(long)]
    gap_ticks: Option<f64>,
    /// How long to wait for the run to answer, in seconds.
    #[arg(long, default_value_t = 3.0)]
    timeout: f64,
    #[command(flatten)]
    net: ConnectArgs,
}

/// What a refused session most likely means.
const CLOSED: &str = "a run is closed by default and admits only its own users: give the run's \
    credentials with --zenoh-config RUN_DIR/access/inject.json5";

pub fn run(args: Args) -> Result<(), CmdError> {
    let req = request(&args).map_err(CmdError::input)?;
    if args.net.connect.is_empty() && args.net.zenoh_config.is_empty() {
        return Err(CmdError::input("give the run's endpoint with --connect (decswarm run prints it)"));
    }
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build()?;
    let reply = rt.block_on(ask(&args, &req))?;
    if reply.applied {
        println!("{}", reply.message);
        Ok(())
    } else {
        Err(CmdError::input(format!("run {} refused the fault: {}", args.run, reply.message)))
    }
}

/// The fault the command line asks for, read by the fault's own serde form: one agent is
/// its `target`, two are its `link`. So the kinds, and the fields each takes, are the
/// [`Fault`] enum's and no list here.
fn request(a: &Args) -> Result<InjectRequest, String> {
    let agents: Vec<AgentId> = a.agents.iter().map(|s| s.parse()).collect::<Result<_, _>>()?;
    let mut table = serde_json::Map::new();
    table.insert("kind".into(), a.kind.clone().into());
    match agents.as_slice() {
        [] => {}
        [t] => drop(table.insert("target".into(), t.to_string().into())),
        [x, y] => drop(table.insert("link".into(), serde_json::json!([x, y]))),
        more => return Err(format!("{} takes at most two agents (the ends of a link); got {}", a.kind, more.len())),
    }
    let numbers = [
        ("p", a.p),
        ("ms", a.ms),
        ("loss_good", a.loss_good),
        ("loss_bad", a.loss_bad),
        ("burst_ticks", a.burst_ticks),
        ("gap_ticks", a.gap_ticks),
    ];
    for (key, v) in numbers {
        if let Some(v) = v {
            if !v.is_finite() {
                let flag = key.replace('_', "-");
                return Err(format!("{}: --{flag} must be a finite number, not {v}", a.kind));
            }
            table.insert(key.into(), v.into());
        }
    }
    serde_json::from_value::<Fault>(table.into()).map(InjectRequest).map_err(|e| format!("{}: {}", a.kind, says(&e)))
}

/// serde's word on a fault, as this command line spells the fields.
fn says(e: &serde_json::Error) -> String {
    let m = e.to_string();
    // (field, what a missing one needs, what an extra one is)
    let fields = [
        ("target", "one agent, e.g. `uav-3`", "single agent"),
        ("link", "the two ends of a link, e.g. `uav-1 uav-2`", "link"),
        ("p", "--p, the loss probability", "--p"),
        ("ms", "--ms, the delay in ms", "--ms"),
        ("loss_good", "--loss-good", "--loss-good"),
        ("loss_bad", "--loss-bad", "--loss-bad"),
        ("burst_ticks", "--burst-ticks, the mean burst length in ticks", "--burst-ticks"),
        ("gap_ticks", "--gap-ticks, the mean length between bursts in ticks", "--gap-ticks"),
    ];
    for (f, needs, extra) in fields {
        if m.starts_with(&format!("missing field `{f}`")) {
            return format!("needs {needs}");
        }
        if m.starts_with(&format!("unknown field `{f}`")) {
            return format!("takes no {extra} ({m})");
        }
    }
    m
}

async fn ask(a: &Args, req: &InjectRequest) -> Result<InjectReply, CmdError> {
    let endpoint = a.net.connect.join(", ");
    let config = decswarm_net::config(&a.net, "client").map_err(|e| CmdError::input(e.to_string()))?;
    let session = decswarm_net::open(config).await.map_err(|e| {
        let hint = if a.net.zenoh_config.is_empty() {
            CLOSED
        } else {
            "the router refused the session: check that --zenoh-config is this run's \
                 RUN_DIR/access/inject.json5, and that the run is still up"
        };
        CmdError::input(format!("cannot reach {endpoint}: {e}; {hint}"))
    })?;
    let keys = Keys::new(&a.run);
    let timeout = decswarm_net::seconds("--timeout", a.timeout)
        .map_err(|e| CmdError::input(e.to_string()))?
        .max(Duration::from_millis(100));
    let replies = session
        .get(keys.inject())
        .payload(encode(req))
        .timeout(timeout)
        .await
        .map_err(|e| CmdError::input(format!("cannot query {endpoint}: {e}")))?;
    while let Ok(r) = replies.recv_async().await {
        if let Ok(sample) = r.result() {
            if let Ok(reply) = decode::<InjectReply>(&sample.payload().to_bytes()) {
                let _ = session.close().await;
                return Ok(reply);
            }
        }
    }
    let _ = session.close().await;
    Err(CmdError::input(format!("no run `{}` answers at {endpoint} (is it running, and is the id right?)", a.run)))
}
