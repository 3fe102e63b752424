//! The world process: integrates ground truth (UAV kinematics with process noise, target
//! motion), produces every measurement, runs the tick protocol, and reports the
//! truth-based figures to the orchestrator each tick.
//!
//! Lockstep: at tick k the world publishes each live UAV's navigation state (or each
//! sensor's measurement), waits for a control from every live UAV (an acknowledgement
//! from every live sensor) or `step_deadline_ms`, holds the last control for a miss, and
//! integrates to k + 1. Realtime: the same, but the wait ends at the tick's wall-clock
//! boundary, dt / speed after it started.

mod fusion;

mod uavs;

use anyhow::{Context, Result};
use decswarm_core::scenario::{Mission, Scenario};
use decswarm_proto::{decode, Ctl};

pub use decswarm_net::Liveness;

pub type WorldArgs = decswarm_net::RoleArgs;

pub async fn run(args: WorldArgs) -> Result<()> {
    let (session, keys, reply) = args.join().await?;
    let sc = Scenario::from_toml_str(&reply.scenario_toml).map_err(anyhow::Error::msg).context("scenario")?;
    let setup = sc.setup().map_err(anyhow::Error::msg)?;
    let ctl = session.declare_subscriber(keys.ctl()).await.map_err(anyhow::Error::msg)?;
    let mut live = Liveness::new(&session, &keys).await?;
    // The token goes last: once the orchestrator sees it, every subscription is in place.
    let _token = session.liveliness().declare_token(keys.alive("world", 0)).await.map_err(anyhow::Error::msg)?;
    // Wait for the orchestrator's start (every agent is up by then).
    loop {
        tokio::select! {
            s = ctl.recv_async() => {
                let s = s.map_err(anyhow::Error::msg)?;
                match decode::<Ctl>(&s.payload().to_bytes()) {
                    Ok(Ctl::Start) => break,
                    Ok(Ctl::Stop) => return Ok(()),
                    Ok(_) | Err(_) => {}
                }
            }
            _ = live.next() => {}
        }
    }
    let mut errors = decswarm_net::Errors::new(&keys, "world", 0);
    let r = match sc.mission {
        Mission::Formation | Mission::Tracking => {
            uavs::run(&session, &keys, &sc, &setup, &reply, &ctl, &mut live, &mut errors).await
        }
        Mission::Fusion => fusion::run(&session, &keys, &sc, &setup, &ctl, &mut live, &mut errors).await,
    };
    errors.report(&session, true).await;
    r
}
