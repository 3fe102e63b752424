//! `decswarm flood --run RUN_ID --connect ENDPOINT`: a hostile neighbour for testing.
//!
//! It publishes, on every topic of a running experiment, random bytes, well-formed
//! messages with a wrong format version, and well-formed messages whose tick is far in the
//! past or the future. Every process must count and drop them; a lockstep run's
//! `ticks.csv` must not change. It stops after `--seconds`, or when the run's world exits.

use std::time::{Duration, Instant};

use decswarm_core::ids::AgentId;
use decswarm_core::scenario::Scenario;
use decswarm_net::zenoh::sample::SampleKind;
use decswarm_net::ConnectArgs;
use decswarm_proto::{
    encode, ControlMsg, Ctl, Keys, MissionTick, Nav, Plan, SensorEstimate, SensorMeas, UavStateMsg, WireStatus,
    WorldReport, WIRE_VERSION,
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
    #[command(flatten)]
    net: ConnectArgs,
}

pub fn run(args: Args) -> Result<(), CmdError> {
    if args.net.connect.is_empty() && args.net.zenoh_config.is_none() {
        return Err(CmdError::input("give the run's endpoint with --connect (decswarm run prints it)"));
    }
    super::role(flood(args))
}

/// Ticks far from any current one: the past (the run is past tick 3 when a flood starts)
/// and the far future.
const TICKS: [u64; 2] = [0, 1 << 40];

/// One message per forged tick on a key: (key, bytes) pairs.
fn each_tick(v: &mut Vec<(String, Vec<u8>)>, key: String, msg: impl Fn(u64) -> Vec<u8>) {
    for t in TICKS {
        v.push((key.clone(), msg(t)));
    }
}

/// Well-formed but stale messages on every key a run listens to.
fn well_formed(keys: &Keys, n_uavs: usize, n_sensors: usize) -> Vec<(String, Vec<u8>)> {
    let mut v = vec![];
    let state = [1e3, -1e3, 30.0, 1.0];
    for i in 0..n_uavs {
        let id = i as u32;
        each_tick(&mut v, keys.nav(i), |tick| encode(&Nav { tick, state, meas: None }));
        each_tick(&mut v, keys.state(i), |tick| {
            encode(&UavStateMsg { tick, id, state, goal: [0.0, 0.0], estimate: None })
        });
        each_tick(&mut v, keys.control(i), |tick| {
            let status = WireStatus::Converged;
            encode(&ControlMsg {
                tick,
                id,
                f: 1e3,
                phi: 1.0,
                solve_us: 0.0,
                status,
                neighbours: vec![],
                estimate: None,
            })
        });
    }
    each_tick(&mut v, keys.plan(), |tick| {
        let controls = (0..n_uavs as u32).map(|i| (i, [1e3, 1.0])).collect();
        encode(&Plan { tick, controls, solve_us: 0.0, status: WireStatus::Converged })
    });
    for i in 0..n_sensors {
        each_tick(&mut v, keys.meas(i), |tick| {
            encode(&SensorMeas { tick, z: Some([1e3, 1e3]), r: [1.0, 0.0, 0.0, 1.0] })
        });
        let est =
            |tick| SensorEstimate { tick, id: i as u32, degree: 1, info: false, x: vec![1e3; 4], p: vec![1.0; 16] };
        each_tick(&mut v, keys.estimate(i), |t| encode(&est(t)));
        each_tick(&mut v, keys.ack(i), |t| encode(&est(t)));
    }
    v.push((keys.ctl(), encode(&Ctl::FaultsApplied { tick: 0 })));
    each_tick(&mut v, keys.world_report(), |tick| {
        let mission = MissionTick::Formation { uavs: vec![], separation: None, arrived: true };
        encode(&WorldReport::Tick { tick, t: 0.0, mission, solve_us: vec![], deadline_misses: 0 })
    });
    v
}

/// One forged message of each kind for a topic: (key, bytes). The well-formed ones, then
/// each with a wrong version, random bytes, a bad body, cut short, and with a trailing byte.
fn forged(keys: &Keys, n_uavs: usize, n_sensors: usize, rng: &mut ChaCha8Rng) -> Vec<(String, Vec<u8>)> {
    let mut v = well_formed(keys, n_uavs, n_sensors);
    let n = v.len();
    for j in 0..n {
        let (k, mut b) = v[j].clone();
        b[0] = WIRE_VERSION.wrapping_add(rng.random_range(1..=255));
        v.push((k.clone(), b));
        // random bytes, and random bytes behind the right version byte (a bad body); at
        // least 3 bytes, so never by chance the 2-byte `Ctl::Stop` or `Ctl::Start`
        let len = rng.random_range(3..64);
        let mut junk: Vec<u8> = (0..len).map(|_| rng.random()).collect();
        v.push((k.clone(), junk.clone()));
        junk[0] = WIRE_VERSION;
        v.push((k.clone(), junk));
        // a well-formed message cut short, and one with a trailing byte
        let (_, good) = &v[j];
        let (mut short, mut long) = (good.clone(), good.clone());
        short.truncate(good.len().div_ceil(2).max(1));
        long.push(0);
        v.push((k.clone(), short));
        v.push((k, long));
    }
    v
}

async fn flood(args: Args) -> anyhow::Result<()> {
    let (session, keys, reply) = decswarm_net::join(&args.net, &args.run, Duration::from_secs(10)).await?;
    let sc = Scenario::from_toml_str(&reply.scenario_toml).map_err(anyhow::Error::msg)?;
    let world = session
        .liveliness()
        .declare_subscriber(keys.alive(AgentId::WORLD))
        .history(true)
        .await
        .map_err(anyhow::Error::msg)?;
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let gap = Duration::from_secs_f64(1.0 / args.rate.max(1.0));
    let until = Instant::now() + Duration::from_secs_f64(args.seconds);
    let mut sent = 0u64;
    let mut seen_world = false;
    'flood: while Instant::now() < until {
        for (key, bytes) in forged(&keys, sc.n_uavs(), sc.n_sensors(), &mut rng) {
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
            tokio::time::sleep(gap).await;
        }
    }
    println!("sent {sent} forged messages");
    let _ = session.close().await;
    Ok(())
}
