//! `decswarm echo`: the tick protocol alone, with no model and no computation, as a floor
//! for `ticks_per_s`. It hosts a router on a free loopback port, spawns one world and N UAV
//! processes, and runs the formation's three hops per tick: the world sends every UAV its
//! navigation, each UAV sends its state to every other, and once it holds all N − 1 states
//! of the tick it sends its control; the world starts the next tick when it holds all N
//! controls. Messages are the size of the real ones.
//!
//! `--scope K` is the neighbour-scoped exchange's floor: each UAV subscribes to the states
//! of only K others (the K nearest on a ring of indices, one key each) and sends its control
//! once it holds those K, so a tick costs N·K state deliveries instead of N·(N − 1).
//!
//! `--delivery channel` hands each sample to the process's own task through a channel (as
//! the agents did before they took callbacks); `--delivery callback` handles it on zenoh's
//! receive thread.
//!
//! `--per-process K` hosts K UAVs (consecutive ids) in each UAV process, on one zenoh
//! session: the floor of a design in which a process flies several UAVs, which decswarm's
//! agents do not (DESIGN.md: each UAV is its own process). The router sends a process one
//! copy of a state that several of its UAVs take, and states between UAVs of one process
//! never leave it.

use std::process::Stdio;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use decswarm_net::zenoh::{pubsub::Subscriber, Session};
use decswarm_net::ConnectArgs;

use super::CmdError;

#[derive(clap::Args)]
pub struct Args {
    /// Number of UAV processes.
    #[arg(long, default_value_t = 9)]
    uavs: usize,
    /// Ticks to run (the first 10 warm up and are not timed).
    #[arg(long, default_value_t = 2000)]
    ticks: u64,
    /// How a process takes its samples: `channel` or `callback`.
    #[arg(long, default_value = "callback")]
    delivery: String,
    /// Each UAV takes the states of only this many others (0: all N − 1).
    #[arg(long, default_value_t = 0)]
    scope: usize,
    /// UAVs per process (consecutive ids on one zenoh session; 1: a process each, as the
    /// agents are).
    #[arg(long, default_value_t = 1)]
    per_process: usize,
}

#[derive(clap::Args)]
pub struct NodeArgs {
    #[arg(long)]
    role: String,
    #[arg(long, default_value_t = 0)]
    id: usize,
    #[arg(long)]
    uavs: usize,
    #[arg(long)]
    ticks: u64,
    #[arg(long)]
    delivery: String,
    #[arg(long)]
    prefix: String,
    #[arg(long, default_value_t = 0)]
    scope: usize,
    /// The UAVs id, id + 1, …, id + count − 1 in this process.
    #[arg(long, default_value_t = 1)]
    count: usize,
    #[command(flatten)]
    net: ConnectArgs,
}

const WARMUP: u64 = 10;

pub fn run(args: Args) -> Result<(), CmdError> {
    if args.uavs < 2 || args.ticks <= WARMUP {
        return Err(CmdError::input(format!("--uavs must be at least 2 and --ticks more than {WARMUP}")));
    }
    if args.scope >= args.uavs {
        return Err(CmdError::input(format!("--scope {} must be less than --uavs {}", args.scope, args.uavs)));
    }
    if args.per_process == 0 || args.per_process > args.uavs {
        return Err(CmdError::input(format!(
            "--per-process {} must be from 1 to --uavs {}",
            args.per_process, args.uavs
        )));
    }
    if !matches!(args.delivery.as_str(), "channel" | "callback") {
        return Err(CmdError::input(format!("--delivery `{}`: use `channel` or `callback`", args.delivery)));
    }
    super::role(async move {
        let port = decswarm_net::free_loopback_port()?;
        let endpoint = format!("tcp/127.0.0.1:{port}");
        let net = ConnectArgs { listen: vec![endpoint.clone()], ..Default::default() };
        let _router = decswarm_net::open(decswarm_net::config(&net, "router")?).await?;
        let prefix = format!("echo/{:08x}", rand::random::<u32>());
        let exe = std::env::current_exe()?;
        let mut children = vec![];
        let k = args.per_process;
        let nodes =
            std::iter::once(("world", 0, k)).chain((0..args.uavs).step_by(k).map(|i| ("uav", i, k.min(args.uavs - i))));
        for (role, id, count) in nodes {
            let mut c = tokio::process::Command::new(&exe);
            c.args(["echo-node", "--role", role, "--id", &id.to_string(), "--uavs", &args.uavs.to_string()])
                .args(["--count", &count.to_string()])
                .args(["--ticks", &args.ticks.to_string(), "--delivery", &args.delivery, "--prefix", &prefix])
                .args(["--scope", &args.scope.to_string()])
                .args(["--connect", &endpoint])
                .stdout(if role == "world" { Stdio::inherit() } else { Stdio::null() })
                .kill_on_drop(true)
                .process_group(0);
            children.push(c.spawn()?);
        }
        // The world prints the figure and exits; then the UAVs are stopped.
        let world = tokio::time::timeout(Duration::from_secs(120), children[0].wait()).await;
        for c in children.iter_mut() {
            let _ = c.start_kill();
            let _ = c.wait().await;
        }
        match world {
            Ok(Ok(status)) if status.success() => Ok(()),
            Ok(Ok(status)) => anyhow::bail!("the echo world failed ({status})"),
            _ => anyhow::bail!("the echo world did not finish within 120 s"),
        }
    })
}

/// Sizes of the real messages (bincode): nav ≈ 50 B, state ≈ 60 B, control ≈ 70 B.
fn payload(tick: u64, id: usize, len: usize) -> Vec<u8> {
    let mut v = vec![0u8; len];
    v[..8].copy_from_slice(&tick.to_le_bytes());
    v[8..16].copy_from_slice(&(id as u64).to_le_bytes());
    v
}

fn header(b: &[u8]) -> (u64, usize) {
    (u64::from_le_bytes(b[..8].try_into().unwrap()), u64::from_le_bytes(b[8..16].try_into().unwrap()) as usize)
}

pub fn node(args: NodeArgs) -> Result<(), CmdError> {
    // Exit with the parent, even if it was killed.
    decswarm_net::spawn_orphan_guard(std::os::unix::process::parent_id());
    super::role(async move {
        // Hundreds of nodes connect at once: retry, as an agent's join does.
        let session = decswarm_net::open_client(&args.net, Duration::from_secs(30)).await?;
        if args.role == "world" {
            echo_world(&session, &args).await
        } else {
            // Each UAV's subscriptions and token, held until the process is stopped.
            let mut _held = vec![];
            for me in args.id..args.id.saturating_add(args.count.max(1)).min(args.uavs) {
                _held.push(echo_uav(&session, &args, me).await?);
            }
            std::future::pending::<()>().await;
            Ok(())
        }
    })
}

/// Takes every sample on `key` into `f`: in zenoh's receive callback, or from a channel in
/// a task of its own. The returned subscriber (callback delivery) must be held.
async fn deliver(
    session: &Session,
    key: String,
    callback: bool,
    f: impl Fn(&[u8]) + Send + Sync + 'static,
) -> anyhow::Result<Option<Subscriber<()>>> {
    if callback {
        let sub = session.declare_subscriber(key).callback(move |s| f(&s.payload().to_bytes())).await;
        return Ok(Some(sub.map_err(anyhow::Error::msg)?));
    }
    let sub = session.declare_subscriber(key).await.map_err(anyhow::Error::msg)?;
    tokio::spawn(async move {
        while let Ok(s) = sub.recv_async().await {
            f(&s.payload().to_bytes());
        }
    });
    Ok(None)
}

/// The echo's world: publishes the navigations, counts the controls, times the ticks.
async fn echo_world(session: &Session, args: &NodeArgs) -> anyhow::Result<()> {
    let (p, n) = (&args.prefix, args.uavs);
    let ready = session.liveliness().declare_subscriber(format!("{p}/alive/*")).history(true).await;
    let ready = ready.map_err(anyhow::Error::msg)?;
    let mut navs = Vec::with_capacity(n);
    for i in 0..n {
        navs.push(decswarm_net::outlet(session, format!("{p}/nav/{i}")).await?);
    }
    let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel::<u64>();
    // The controls of the current tick, counted where they arrive; the tick's number goes
    // to the loop below when the last is in.
    let count = Arc::new(Mutex::new((0u64, 0usize)));
    let on_control = {
        let c = count.clone();
        move |b: &[u8]| {
            let (tick, _) = header(b);
            let mut g = decswarm_net::lock(&c);
            if tick == g.0 {
                g.1 += 1;
                if g.1 == n {
                    let _ = tx.send(tick);
                }
            }
        }
    };
    // One subscription per UAV's control key, as the real world's.
    let on_control = Arc::new(on_control);
    let mut _subs = Vec::with_capacity(n);
    for i in 0..n {
        let f = on_control.clone();
        _subs.push(deliver(session, format!("{p}/control/{i}"), args.delivery == "callback", move |b| f(b)).await?);
    }
    // Wait for every UAV's token.
    let mut seen = std::collections::BTreeSet::new();
    while seen.len() < n {
        let s = ready.recv_async().await.map_err(anyhow::Error::msg)?;
        seen.insert(s.key_expr().as_str().to_string());
    }
    tokio::time::sleep(Duration::from_millis(200)).await;
    let mut t0 = Instant::now();
    for k in 0..args.ticks {
        if k == WARMUP {
            t0 = Instant::now();
        }
        *decswarm_net::lock(&count) = (k, 0);
        for (i, nav) in navs.iter().enumerate() {
            nav.put_now(payload(k, i, 50)).map_err(anyhow::Error::msg)?;
        }
        loop {
            match tokio::time::timeout(Duration::from_secs(5), rx.recv()).await {
                Ok(Some(t)) if t == k => break,
                Ok(Some(_)) => continue,
                _ => anyhow::bail!("tick {k}: the controls did not arrive"),
            }
        }
    }
    let s = t0.elapsed().as_secs_f64();
    let ticks = (args.ticks - WARMUP) as f64;
    let scope = if args.scope == 0 { "all".to_string() } else { format!("{} each", args.scope) };
    let hosts = if args.count > 1 { format!(", {} UAVs a process", args.count) } else { String::new() };
    println!(
        "echo: {n} UAVs, {} ticks, states {scope}, delivery {}{hosts}: {:.0} ticks/s ({:.0} µs per tick)",
        args.ticks - WARMUP,
        args.delivery,
        ticks / s,
        s * 1e6 / ticks
    );
    Ok(())
}

/// An echo UAV: on its navigation it sends its state, and once it has every other UAV's
/// state of the tick, its control. Returns what must be held for it to go on.
async fn echo_uav(session: &Session, args: &NodeArgs, me: usize) -> anyhow::Result<Box<dyn std::any::Any + Send>> {
    let (p, n) = (&args.prefix, args.uavs);
    // The others it takes states from: all, or the `scope` nearest on the ring of indices.
    let others: Vec<usize> = if args.scope == 0 {
        (0..n).filter(|&j| j != me).collect()
    } else {
        (1..=n).flat_map(|d| [(me + d) % n, (me + n - d % n) % n]).filter(|&j| j != me).fold(vec![], |mut v, j| {
            if !v.contains(&j) && v.len() < args.scope {
                v.push(j);
            }
            v
        })
    };
    let need = others.len();
    let state_pub = decswarm_net::outlet(session, format!("{p}/state/{me}")).await?;
    let control_pub = decswarm_net::outlet(session, format!("{p}/control/{me}")).await?;
    let (state_pub, control_pub) = (Arc::new(state_pub), Arc::new(control_pub));
    // (tick, states of that tick, nav seen)
    let st = Arc::new(Mutex::new((u64::MAX, 0usize, false)));
    let on_nav = {
        let (st, sp, cp) = (st.clone(), state_pub.clone(), control_pub.clone());
        move |b: &[u8]| {
            let (tick, _) = header(b);
            let done = {
                let mut g = decswarm_net::lock(&st);
                if g.0 != tick {
                    *g = (tick, 0, true);
                } else {
                    g.2 = true;
                }
                g.1 == need
            };
            let _ = sp.put_now(payload(tick, me, 60));
            if done {
                let _ = cp.put_now(payload(tick, me, 70));
            }
        }
    };
    let on_state = {
        let (st, cp) = (st.clone(), control_pub.clone());
        move |b: &[u8]| {
            let (tick, from) = header(b);
            if from == me {
                return;
            }
            let done = {
                let mut g = decswarm_net::lock(&st);
                if g.0 != tick {
                    *g = (tick, 0, false);
                }
                g.1 += 1;
                g.1 == need && g.2
            };
            if done {
                let _ = cp.put_now(payload(tick, me, 70));
            }
        }
    };
    let callback = args.delivery == "callback";
    let nav = deliver(session, format!("{p}/nav/{me}"), callback, on_nav).await?;
    let mut states = vec![];
    if args.scope == 0 {
        states.push(deliver(session, format!("{p}/state/*"), callback, on_state).await?);
    } else {
        let on_state = Arc::new(on_state);
        for j in &others {
            let f = on_state.clone();
            states.push(deliver(session, format!("{p}/state/{j}"), callback, move |b| f(b)).await?);
        }
    }
    let token = session.liveliness().declare_token(format!("{p}/alive/{me}")).await;
    Ok(Box::new((nav, states, token)))
}
