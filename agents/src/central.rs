//! `decswarm agent central`: the centralized command centre. It hears every UAV's state,
//! solves one NBO over all of them, and sends every UAV its control.

use std::collections::HashMap;

use anyhow::{Context, Result};
use decswarm_core::ids::AgentId;
use decswarm_mission::scenario::{starts_of, Clock, Flight, Scenario};
use decswarm_net::{outlet, send, tick_near, Errors, LinkFilter, Liveness};
use decswarm_proto::{decode, Keys, UavStateMsg};

use crate::common::{drain_ctl, handle_ctl, start, AgentArgs};
use crate::decide::CentralPlanner;
use crate::track::Trackers;

pub async fn run(args: AgentArgs) -> Result<()> {
    let j = start(&args).await?;
    let (session, keys, reply, sc) = (&j.session, &j.keys, &j.reply, &j.sc);
    let flight = sc.flight().with_context(|| format!("a {} scenario has no UAVs to plan for", sc.kind().name()))?;
    let states = session.declare_subscriber(keys.state_all()).await.map_err(anyhow::Error::msg)?;
    let ctl = session.declare_subscriber(keys.ctl()).await.map_err(anyhow::Error::msg)?;
    let mut live = Liveness::new(session, keys).await?;
    let plan_pub = outlet(session, keys.plan()).await?;
    // The token goes last: once the orchestrator sees it, every subscription is in place.
    let _token = session.liveliness().declare_token(keys.alive(AgentId::CENTRAL)).await.map_err(anyhow::Error::msg)?;
    let mut planner = CentralPlanner::new(&flight, reply.observes.clone(), starts_of(reply));
    // The fusion centre's filters (central tracking fusion).
    let mut centre = flight.tracking().filter(|_| sc.fusion_centre()).map(|t| Trackers::new(t, sc.dt));
    let mut inbox = Inbox::new(&flight, keys);
    loop {
        inbox.errors.report(session, false).await;
        tokio::select! {
            s = states.recv_async() => {
                let Ok(s) = s else { break };
                if drain_ctl(&ctl, &mut inbox.links, &mut inbox.errors) { break; }
                let from = keys.parse_index(s.key_expr().as_str(), "uav");
                inbox.take(sc, from, &s.payload().to_bytes());
            }
            s = ctl.recv_async() => {
                let Ok(s) = s else { break };
                if handle_ctl(&s.payload().to_bytes(), &mut inbox.links, &mut inbox.errors) { break; }
            }
            _ = live.next() => if live.world_gone() { break },
        }
        let Inbox { latest, done_tick, links, .. } = &mut inbox;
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
        let plan = planner.plan(k, &ids, latest, centre.as_ref(), tracks, live.dead_uavs());
        send(&plan_pub, &plan).await;
        *done_tick = Some(k);
    }
    inbox.errors.report(session, true).await;
    Ok(())
}

/// What the centre has heard: each UAV's latest state, the last tick it planned, its
/// error counts and its link filter.
struct Inbox {
    latest: HashMap<usize, UavStateMsg>,
    done_tick: Option<u64>,
    errors: Errors,
    links: LinkFilter,
    /// The target model's dimension, and the run's number of targets.
    dim: usize,
    n_targets: u32,
    /// How far ahead of the last plan a state may be: two ticks in lockstep, a minute of
    /// ticks in realtime.
    ahead: u64,
}

impl Inbox {
    fn new(sc: &Flight, keys: &Keys) -> Self {
        let (n_targets, dim) = sc.targets();
        Inbox {
            latest: HashMap::new(),
            done_tick: None,
            errors: Errors::new(keys, AgentId::CENTRAL),
            links: LinkFilter::new(AgentId::CENTRAL, sc.seed),
            dim,
            n_targets,
            ahead: match sc.clock {
                Clock::Lockstep => 2,
                Clock::Realtime => (60.0 * sc.speed / sc.dt).ceil() as u64,
            },
        }
    }

    /// A UAV's state from UAV `from`'s key. The sender is who its key says, and its
    /// numbers are in range.
    fn take(&mut self, sc: &Scenario, from: Option<usize>, bytes: &[u8]) {
        match decode::<UavStateMsg>(bytes) {
            Ok(m)
                if from != Some(m.id as usize)
                    || !m.valid(self.dim)
                    || m.meas.iter().any(|z| z.target >= self.n_targets) =>
            {
                self.errors.malformed()
            }
            Ok(m) if (m.id as usize) < sc.n_uavs() => {
                let newer = self.latest.get(&(m.id as usize)).is_some_and(|o| o.tick > m.tick);
                // Far behind is stale; ahead is allowed further in realtime, where a central
                // solve slower than a tick lets the UAVs run ahead and it must catch up.
                let next = self.done_tick.map_or(0, |d| d.saturating_add(1));
                if newer || !tick_near(m.tick, next, 2, self.ahead) {
                    self.errors.stale();
                } else if self.links.allow(AgentId::uav(m.id as usize), m.tick) {
                    self.latest.insert(m.id as usize, m);
                }
            }
            Ok(_) => self.errors.stale(),
            Err(e) => self.errors.decode(&e),
        }
    }
}
