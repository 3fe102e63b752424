//! `decswarm agent central`: the centralized command centre. It hears every UAV's state,
//! solves one NBO over all of them, and sends every UAV its control.

use std::collections::HashMap;

use anyhow::{Context, Result};
use decswarm_core::ids::AgentId;
use decswarm_core::scenario::Clock;
use decswarm_net::{outlet, send, tick_near, Errors, LinkFilter, Liveness};
use decswarm_proto::{decode, UavStateMsg};

use crate::common::{drain_ctl, handle_ctl, start, AgentArgs};
use crate::decide::CentralPlanner;
use crate::track::Trackers;

pub async fn run(args: AgentArgs) -> Result<()> {
    let j = start(&args).await?;
    let (session, keys, reply, sc) = (&j.session, &j.keys, &j.reply, &j.sc);
    let mission =
        sc.mission.uav().with_context(|| format!("a {} scenario has no UAVs to plan for", sc.mission.name()))?;
    let states = session.declare_subscriber(keys.state_all()).await.map_err(anyhow::Error::msg)?;
    let ctl = session.declare_subscriber(keys.ctl()).await.map_err(anyhow::Error::msg)?;
    let mut live = Liveness::new(session, keys).await?;
    let plan_pub = outlet(session, keys.plan()).await?;
    // The token goes last: once the orchestrator sees it, every subscription is in place.
    let _token = session.liveliness().declare_token(keys.alive(AgentId::CENTRAL)).await.map_err(anyhow::Error::msg)?;
    let mut planner = CentralPlanner::new(sc, mission, reply.observes.clone());
    // The fusion centre's filters (central tracking fusion).
    let mut centre = sc.fusion_centre().then(|| Trackers::new(sc));
    let n_targets = sc.tracking.targets as u32;
    // How far ahead of the last plan a state may be: two ticks in lockstep, a minute of
    // ticks in realtime.
    let ahead = match sc.clock {
        Clock::Lockstep => 2,
        Clock::Realtime => (60.0 * sc.speed / sc.dt).ceil() as u64,
    };
    let dim = decswarm_core::target::TargetModel::new(sc.tracking.target_model, sc.dt, sc.tracking.q).dim();
    let mut latest: HashMap<usize, UavStateMsg> = HashMap::new();
    let mut done_tick: Option<u64> = None;
    let mut errors = Errors::new(keys, AgentId::CENTRAL);
    let mut links = LinkFilter::new(AgentId::CENTRAL, sc.seed);
    loop {
        errors.report(session, false).await;
        tokio::select! {
            s = states.recv_async() => {
                let Ok(s) = s else { break };
                if drain_ctl(&ctl, &mut links, &mut errors) { break; }
                // The sender is who its key says, and its numbers are in range.
                let from = keys.parse_index(s.key_expr().as_str(), "uav");
                match decode::<UavStateMsg>(&s.payload().to_bytes()) {
                    Ok(m) if from != Some(m.id as usize) || !m.valid(dim) || m.meas.iter().any(|z| z.target >= n_targets) => {
                        errors.malformed()
                    }
                    Ok(m) if (m.id as usize) < sc.n_uavs() => {
                        let newer = latest.get(&(m.id as usize)).is_some_and(|o| o.tick > m.tick);
                        // Far behind is stale; ahead is allowed further in realtime, where a central
                        // solve slower than a tick lets the UAVs run ahead and it must catch up.
                        if newer || !tick_near(m.tick, done_tick.map_or(0, |d| d.saturating_add(1)), 2, ahead) {
                            errors.stale();
                        } else if links.allow(AgentId::uav(m.id as usize), m.tick) {
                            latest.insert(m.id as usize, m);
                        }
                    }
                    Ok(_) => errors.stale(),
                    Err(e) => errors.decode(&e),
                }
            }
            s = ctl.recv_async() => {
                let Ok(s) = s else { break };
                if handle_ctl(&s.payload().to_bytes(), &mut links, &mut errors) { break; }
            }
            _ = live.next() => if live.world_gone() { break },
        }
        let Some(k) = latest.values().map(|m| m.tick).max() else { continue };
        if done_tick.is_some_and(|d| d >= k) {
            continue;
        }
        // Plan once every live UAV whose state is not lost on a faulty link is in.
        let ids: Vec<usize> =
            (0..sc.n_uavs()).filter(|&i| live.uav_live(i) && latest.get(&i).is_some_and(|m| m.tick == k)).collect();
        let expected = (0..sc.n_uavs()).filter(|&i| live.uav_live(i) && links.allow(AgentId::uav(i), k)).count();
        if ids.len() < expected || ids.is_empty() {
            continue;
        }
        // The centre's filters take every measurement that came with the tick's states, UAV
        // by UAV, before the plan is made from them.
        let tracks = match centre.as_mut() {
            Some(c) => {
                let meas: Vec<_> = ids.iter().flat_map(|i| latest[i].meas.iter().cloned()).collect();
                c.step(k, &meas)
            }
            None => vec![],
        };
        let plan = planner.plan(k, &ids, &latest, centre.as_ref(), tracks, live.dead_uavs());
        send(&plan_pub, &plan).await;
        done_tick = Some(k);
    }
    errors.report(session, true).await;
    Ok(())
}
