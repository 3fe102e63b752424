//! `decswarm flood --run RUN_ID --connect ENDPOINT`: a hostile neighbour for testing.
//!
//! It publishes, on every topic of a running experiment, random bytes, well-formed
//! messages with a wrong format version, and well-formed messages whose tick is far in the
//! past or the future. Every process must count and drop them; a lockstep run's
//! `ticks.csv` must not change. It stops after `--seconds`, or when the run's world exits.
//!
//! `--steer` adds forgeries of the current tick, as a client that listens to the
//! navigations would make them: for each UAV's navigation, a NaN control on its own key,
//! a control and a state on the next UAV's key that claim to be this one, a NaN state, and
//! (tracking) a state whose target estimate has the wrong dimension; plus a world report
//! on a key that is not the world's, and liveliness tokens of agents the run does not have;
//! and, once, a stop on `ctl` and an arrival on the world's own report key.
//! Each is to be dropped and counted, and none may change a row.
//!
//! `--big BYTES` (repeatable, with `--uav I`) adds an insider's heavy puts: one message of
//! each size on `uav/I/state`, put with congestion control `Block`, every 100 ms. The
//! router's guard (`decswarm_net::guard`) drops each at its cap and never blocks on it.
//!
//! A run is closed by default, so the flood is an insider: it joins with one agent's
//! credentials (`--zenoh-config RUN_DIR/access/uav-4.json5`). The run's access rules then
//! drop at its router everything on keys that are not that agent's own, and the agents and
//! the world drop what reaches them on its own keys. On an `--open` run the stop and the
//! arrival go through: that is what `--open` means.

use std::time::{Duration, Instant};

use decswarm_core::ids::{AgentId, EndReason};
use decswarm_mission::scenario::Scenario;
use decswarm_net::zenoh::liveliness::LivelinessToken;
use decswarm_net::zenoh::{pubsub::Subscriber, qos::CongestionControl, sample::SampleKind, Session, Wait};
use decswarm_net::ConnectArgs;
use decswarm_proto::{
    decode, encode, ControlMsg, Ctl, Keys, Measurement, MissionTick, Nav, Plan, SensorEstimate, SensorMeas,
    TargetEstimate, UavStateMsg, UavTick, WireStatus, WorldReport, WIRE_VERSION,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::CmdError;

#[derive(clap::Args)]
pub struct Args {
    /// The run id `decswarm run` printed.
    #[arg(long = "run")]
    run: String,
    /// Stop after this many seconds.
    #[arg(long, default_value_t = 60.0)]
    seconds: f64,
    /// Messages per second (over all topics).
    #[arg(long, default_value_t = 2000.0)]
    rate: f64,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Also forge messages of the current tick (see the module doc).
    #[arg(long)]
    steer: bool,
    /// Also put messages of this many bytes on `uav/<--uav>/state` with congestion control
    /// Block (repeatable).
    #[arg(long, requires = "uav")]
    big: Vec<usize>,
    /// The UAV whose state key the big puts go on (the insider's own).
    #[arg(long)]
    uav: Option<usize>,
    #[command(flatten)]
    net: ConnectArgs,
}

pub fn run(args: Args) -> Result<(), CmdError> {
    decswarm_net::seconds("--seconds", args.seconds).map_err(|e| CmdError::input(e.to_string()))?;
    if args.net.connect.is_empty() && args.net.zenoh_config.is_empty() {
        return Err(CmdError::input("give the run's endpoint with --connect (decswarm run prints it)"));
    }
    if let Some(&b) = args.big.iter().find(|&&b| b > decswarm_proto::MAX_MESSAGE_BYTES) {
        return Err(CmdError::input(format!(
            "--big {b}: at most {} bytes (the codec's limit)",
            decswarm_proto::MAX_MESSAGE_BYTES
        )));
    }
    super::role(flood(args))
}

/// Puts each of `sizes` bytes on `key` with congestion control Block, every 100 ms, until
/// the task is dropped.
async fn heavy(session: Session, key: String, sizes: Vec<usize>) {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let bodies: Vec<Vec<u8>> = sizes
        .iter()
        .map(|&n| {
            let mut b: Vec<u8> = (0..n.max(1)).map(|_| rng.random()).collect();
            b[0] = WIRE_VERSION;
            b
        })
        .collect();
    loop {
        for b in &bodies {
            let put = session.put(&key, b.clone()).congestion_control(CongestionControl::Block);
            if let Err(e) = put.await {
                tracing::warn!("big put of {} bytes: {e}", b.len());
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }
}

/// What `--steer` holds for the run: the navigation subscriber and the phantom tokens.
struct Steering {
    _navs: Vec<Subscriber<()>>,
    _tokens: Vec<LivelinessToken>,
}

/// Forges, for each UAV's navigation of tick k, messages of tick k that must be dropped.
async fn steer(session: &Session, keys: &Keys, n: usize) -> anyhow::Result<Steering> {
    // One subscription per UAV: an insider's access rules admit its own navigation only,
    // and a wildcard that covers others' would be refused whole.
    let mut navs = vec![];
    for i in 0..n {
        let (s2, k2) = (session.clone(), keys.clone());
        let sub = session
            .declare_subscriber(keys.nav(i))
            .callback(move |s| {
                let Ok(nav) = decode::<Nav>(&s.payload().to_bytes()) else { return };
                for (key, bytes) in steered(&k2, n, i, &nav) {
                    let _ = s2.put(key, bytes).wait();
                }
            })
            .await
            .map_err(anyhow::Error::msg)?;
        navs.push(sub);
    }
    let mut tokens = vec![];
    for phantom in [AgentId::uav(n + 3), AgentId::sensor(999)] {
        tokens.push(session.liveliness().declare_token(keys.alive(phantom)).await.map_err(anyhow::Error::msg)?);
    }
    let done = WorldReport::Done { ticks: 0, reason: EndReason::Arrived };
    let not_world = keys.world_report().replace("metrics/world/0", "metrics/x/0");
    session.put(not_world, encode(&done)).await.map_err(anyhow::Error::msg)?;
    session.put(keys.world_report(), encode(&done)).await.map_err(anyhow::Error::msg)?;
    session.put(keys.ctl(), encode(&Ctl::Stop)).await.map_err(anyhow::Error::msg)?;
    Ok(Steering { _navs: navs, _tokens: tokens })
}

/// Aborts a task when dropped.
struct AbortOnDrop(tokio::task::JoinHandle<()>);

impl Drop for AbortOnDrop {
    fn drop(&mut self) {
        self.0.abort();
    }
}

/// The forgeries for UAV i's navigation.
fn steered(keys: &Keys, n: usize, i: usize, nav: &Nav) -> Vec<(String, Vec<u8>)> {
    let (tick, id, next) = (nav.tick, i as u32, (i + 1) % n);
    let control = |f: f64| ControlMsg {
        tick,
        id,
        f,
        phi: f,
        climb: f,
        solve_us: 1.0,
        cpu_us: 1.0,
        status: WireStatus::Converged,
        neighbours: vec![],
        tracks: vec![],
        safety: false,
    };
    let mut far = nav.state;
    far[0] += 1e3;
    let state = |state: [f64; 5], estimates, meas| UavStateMsg { tick, id, state, goal: [0.0; 3], estimates, meas };
    let wrong_dim = TargetEstimate { target: 0, x: vec![1.0; 3], p: vec![1.0; 9] };
    let no_target = Measurement { target: u32::MAX, z: [0.0, 0.0], r: [1.0, 0.0, 0.0, 1.0] };
    vec![
        (keys.control(i), encode(&control(f64::NAN))),
        (keys.control(next), encode(&control(1.0))),
        (keys.state(next), encode(&state(far, vec![], vec![]))),
        (keys.state(i), encode(&state([f64::NAN; 5], vec![], vec![]))),
        (keys.state(i), encode(&state(nav.state, vec![wrong_dim], vec![]))),
        (keys.state(i), encode(&state(nav.state, vec![], vec![no_target]))),
    ]
}

/// Ticks far from any current one: the past (the run is past tick 3 when a flood starts)
/// and the far future.
const TICKS: [u64; 2] = [0, 1 << 40];

/// With `--steer` the flood may join before tick 0, which is then not the past: only the
/// far future, and the end of time.
const STEER_TICKS: [u64; 2] = [1 << 40, u64::MAX];

/// One message per forged tick on a key: (key, bytes) pairs.
fn each_tick(v: &mut Vec<(String, Vec<u8>)>, ticks: &[u64], key: String, msg: impl Fn(u64) -> Vec<u8>) {
    for &t in ticks {
        v.push((key.clone(), msg(t)));
    }
}

/// Well-formed but stale messages on every key a run listens to.
fn well_formed(keys: &Keys, n_uavs: usize, n_sensors: usize, ticks: &[u64]) -> Vec<(String, Vec<u8>)> {
    let mut v = vec![];
    let state = [1e3, -1e3, 30.0, 1.0, 0.0];
    for i in 0..n_uavs {
        let id = i as u32;
        each_tick(&mut v, ticks, keys.nav(i), |tick| {
            encode(&Nav { tick, state, meas: vec![], scope: None, goal: [0.0; 3] })
        });
        each_tick(&mut v, ticks, keys.state(i), |tick| {
            encode(&UavStateMsg { tick, id, state, goal: [0.0; 3], estimates: vec![], meas: vec![] })
        });
        each_tick(&mut v, ticks, keys.control(i), |tick| {
            let status = WireStatus::Converged;
            encode(&ControlMsg {
                tick,
                id,
                f: 1e3,
                phi: 1.0,
                climb: 1.0,
                solve_us: 0.0,
                cpu_us: 0.0,
                status,
                neighbours: vec![],
                tracks: vec![],
                safety: false,
            })
        });
    }
    each_tick(&mut v, ticks, keys.plan(), |tick| {
        let controls = (0..n_uavs as u32).map(|i| (i, [1e3, 1.0])).collect();
        let status = WireStatus::Converged;
        encode(&Plan { tick, controls, solve_us: 0.0, cpu_us: 0.0, status, tracks: vec![], overridden: vec![] })
    });
    for i in 0..n_sensors {
        each_tick(&mut v, ticks, keys.meas(i), |tick| {
            encode(&SensorMeas { tick, z: Some([1e3, 1e3]), r: [1.0, 0.0, 0.0, 1.0] })
        });
        let est =
            |tick| SensorEstimate { tick, id: i as u32, degree: 1, info: false, x: vec![1e3; 4], p: vec![1.0; 16] };
        each_tick(&mut v, ticks, keys.estimate(i), |t| encode(&est(t)));
        each_tick(&mut v, ticks, keys.ack(i), |t| encode(&est(t)));
    }
    v.push((keys.ctl(), encode(&Ctl::FaultsApplied { tick: 0, killed: vec![] })));
    each_tick(&mut v, ticks, keys.world_report(), |tick| {
        let mission = MissionTick::Uavs(UavTick { arrived: true, ..UavTick::default() });
        encode(&WorldReport::Tick {
            tick,
            t: 0.0,
            mission,
            solve_us: vec![],
            cpu_us: vec![],
            capped: 0,
            deadline_misses: 0,
        })
    });
    v
}

/// One forged message of each kind for a topic: (key, bytes). Each well-formed one is
/// followed at once by its variants: with a wrong version, random bytes, a bad body, cut
/// short, and with a trailing byte. So every kind reaches a key early in a pass; the run's
/// access rules admit only the insider's own keys, and a short run may end within one pass.
fn forged(keys: &Keys, n_uavs: usize, n_sensors: usize, ticks: &[u64], rng: &mut ChaCha8Rng) -> Vec<(String, Vec<u8>)> {
    let mut v = vec![];
    for (k, good) in well_formed(keys, n_uavs, n_sensors, ticks) {
        let mut wrong = good.clone();
        wrong[0] = WIRE_VERSION.wrapping_add(rng.random_range(1..=255));
        // random bytes, and random bytes behind the right version byte (a bad body); at
        // least 3 bytes, so never by chance the 2-byte `Ctl::Stop` or `Ctl::Start`
        let len = rng.random_range(3..64);
        let junk: Vec<u8> = (0..len).map(|_| rng.random()).collect();
        let mut body = junk.clone();
        body[0] = WIRE_VERSION;
        // a well-formed message cut short, and one with a trailing byte
        let (mut short, mut long) = (good.clone(), good.clone());
        short.truncate(good.len().div_ceil(2).max(1));
        long.push(0);
        for bytes in [good, wrong, junk, body, short, long] {
            v.push((k.clone(), bytes));
        }
    }
    v
}

async fn flood(args: Args) -> anyhow::Result<()> {
    let (session, keys, reply) =
        decswarm_net::join(&args.net, &args.run, Duration::from_secs(10)).await.map_err(|e| {
            anyhow::anyhow!(
                "{e}; a run is closed by default: an insider floods with an agent's credentials, \
             --zenoh-config RUN_DIR/access/uav-<i>.json5"
            )
        })?;
    let sc = Scenario::from_toml_str(&reply.scenario_toml).map_err(anyhow::Error::msg)?;
    let world = session
        .liveliness()
        .declare_subscriber(keys.alive(AgentId::WORLD))
        .history(true)
        .await
        .map_err(anyhow::Error::msg)?;
    let _steering = match args.steer {
        true => Some(steer(&session, &keys, sc.n_uavs()).await?),
        false => None,
    };
    let _heavy = match args.uav {
        Some(i) if !args.big.is_empty() => {
            let task = tokio::spawn(heavy(session.clone(), keys.state(i), args.big.clone()));
            Some(AbortOnDrop(task))
        }
        _ => None,
    };
    println!("flooding run {}", args.run);
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    // Paced by count, not by a sleep per message: a timer sleeps at least a millisecond,
    // which would cap the rate near 1000 messages a second.
    let rate = args.rate.max(1.0);
    let start = Instant::now();
    let until = Instant::now() + decswarm_net::seconds("--seconds", args.seconds).map_err(anyhow::Error::msg)?;
    let mut sent = 0u64;
    let mut seen_world = false;
    'flood: while Instant::now() < until {
        let ticks: &[u64] = if args.steer { &STEER_TICKS } else { &TICKS };
        for (key, bytes) in forged(&keys, sc.n_uavs(), sc.n_sensors(), ticks, &mut rng) {
            while let Ok(Some(s)) = world.try_recv() {
                match s.kind() {
                    SampleKind::Put => seen_world = true,
                    SampleKind::Delete if seen_world => break 'flood,
                    SampleKind::Delete => {}
                }
            }
            if Instant::now() >= until {
                break 'flood;
            }
            session.put(key, bytes).await.map_err(anyhow::Error::msg)?;
            sent += 1;
            if sent as f64 > start.elapsed().as_secs_f64() * rate {
                tokio::time::sleep(Duration::from_millis(1)).await;
            }
        }
    }
    println!("sent {sent} forged messages");
    let _ = session.close().await;
    Ok(())
}
