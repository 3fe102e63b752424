//! The world process: integrates ground truth (UAV kinematics with process noise, target
//! motion), produces every measurement, runs the tick protocol, and reports the
//! truth-based figures to the orchestrator each tick.
//!
//! The truth is pure: [`uavs::UavWorld`] flies the UAVs of every UAV mission, with the
//! mission's own part ([`decswarm_mission::uav::UavTruth`]); the fusion mission's sensors
//! have [`decswarm_mission::fusion::FusionWorld`]. [`driver`] is the one zenoh tick loop
//! around them. The whole
//! per-tick sequence is in `docs/tick.md`.

mod driver;
mod inbox;
pub mod uavs;

use anyhow::{Context, Result};
use decswarm_core::ids::AgentId;
use decswarm_mission::fusion::FusionWorld;
use decswarm_mission::scenario::{starts_of, Agents, Flight, Scenario};
use decswarm_proto::{decode, Ctl};

pub use decswarm_net::Liveness;

pub type WorldArgs = decswarm_net::RoleArgs;

pub async fn run(args: WorldArgs) -> Result<()> {
    let (session, keys, reply) = args.join().await?;
    let sc = Scenario::from_toml_str(&reply.scenario_toml).map_err(anyhow::Error::msg).context("scenario")?;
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
                    Ok(Ctl::FaultsApplied { .. } | Ctl::Link(_) | Ctl::Goals { .. }) | Err(_) => {}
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
        goals: None,
        killed: Default::default(),
    };
    let (goals, observes) = (reply.goals.clone(), reply.observes.clone());
    let r = match sc.agents_kind() {
        Agents::Uavs(mission) => {
            let flight = Flight { sc: &sc, mission };
            driver.run(uavs::UavWorld::new(&flight, starts_of(&reply), goals, observes)).await
        }
        Agents::Sensors(m) => driver.run(FusionWorld::new(&sc, &m.fusion)).await,
    };
    errors.report(&session, true).await;
    r
}
