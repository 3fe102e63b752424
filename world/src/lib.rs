//! The world process: integrates ground truth (UAV kinematics with process noise, target
//! motion), produces every measurement, runs the tick protocol, and reports the
//! truth-based figures to the orchestrator each tick.
//!
//! The missions' truth is pure ([`uavs::UavWorld`] for formation and tracking,
//! [`fusion::FusionWorld`]); [`driver`] is the one zenoh tick loop around them. The whole
//! per-tick sequence is in `docs/tick.md`.

mod driver;
pub mod fusion;
mod inbox;
pub mod uavs;

use anyhow::{Context, Result};
use decswarm_core::ids::AgentId;
use decswarm_core::kinematics::gauss;
use decswarm_mission::scenario::{Mission, Scenario, UavMission};
use decswarm_proto::{decode, Ctl};
use nalgebra::{Matrix2, Vector2};
use rand_chacha::ChaCha8Rng;

pub use decswarm_net::Liveness;

pub type WorldArgs = decswarm_net::RoleArgs;

pub async fn run(args: WorldArgs) -> Result<()> {
    let (session, keys, reply) = args.join().await?;
    let sc = Scenario::from_toml_str(&reply.scenario_toml).map_err(anyhow::Error::msg).context("scenario")?;
    let setup = sc.setup().map_err(anyhow::Error::msg)?;
    let ctl = session.declare_subscriber(keys.ctl()).await.map_err(anyhow::Error::msg)?;
    let mut live = Liveness::new(&session, &keys).await?;
    // The token goes last: once the orchestrator sees it, every subscription is in place.
    let _token = session.liveliness().declare_token(keys.alive(AgentId::WORLD)).await.map_err(anyhow::Error::msg)?;
    // Wait for the orchestrator's start (every agent is up by then).
    loop {
        tokio::select! {
            s = ctl.recv_async() => {
                let s = s.map_err(anyhow::Error::msg)?;
                match decode::<Ctl>(&s.payload().to_bytes()) {
                    Ok(Ctl::Start) => break,
                    Ok(Ctl::Stop) => return Ok(()),
                    Ok(Ctl::FaultsApplied { .. } | Ctl::Link(_)) | Err(_) => {}
                }
            }
            _ = live.next() => {}
        }
    }
    let mut errors = decswarm_net::Errors::new(&keys, AgentId::WORLD);
    let driver = driver::Driver {
        session: &session,
        keys: &keys,
        sc: &sc,
        ctl: &ctl,
        live: &mut live,
        errors: &mut errors,
        links: vec![],
        killed: Default::default(),
    };
    let (goals, observes) = (reply.goals.clone(), reply.observes.clone());
    let r = match sc.mission {
        Mission::Formation => {
            let world = uavs::UavWorld::new(&sc, UavMission::Formation, setup.uav_starts, goals, observes);
            driver.run(world).await
        }
        Mission::Tracking => {
            let world = uavs::UavWorld::new(&sc, UavMission::Tracking, setup.uav_starts, goals, observes);
            driver.run(world).await
        }
        Mission::Fusion => driver.run(fusion::FusionWorld::new(&sc)).await,
    };
    errors.report(&session, true).await;
    r
}

/// One draw of N(0, R) for a 2×2 covariance.
pub fn sample_gauss2(rng: &mut ChaCha8Rng, r: &Matrix2<f64>) -> Vector2<f64> {
    let l = r.cholesky().map(|c| c.l()).unwrap_or_else(Matrix2::zeros);
    l * Vector2::new(gauss(rng, 1.0), gauss(rng, 1.0))
}
