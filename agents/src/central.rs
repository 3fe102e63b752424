//! `decswarm agent central`: the centralized command centre. It hears every UAV's state,
//! solves one NBO over all of them, and sends every UAV its control.

use std::collections::HashMap;
use std::time::Instant;

use anyhow::Result;
use decswarm_core::nbo::{pursuit_guess, shifted_guess, NboProblem, NboSolver, Objective, TrackingObjective};
use decswarm_core::scenario::Mission;
use decswarm_core::target::TargetModel;
use decswarm_core::UavState;
use decswarm_net::{publisher, send, tick_near, Errors, LinkFilter, Liveness};
use decswarm_proto::{decode, Plan, UavStateMsg};

use crate::common::{drain_ctl, from_wire, handle_ctl, start, wire_status, AgentArgs};
use crate::uav::{solver_options, tracking_prior};

pub async fn run(args: AgentArgs) -> Result<()> {
    let j = start(&args).await?;
    let (session, keys, reply, sc) = (&j.session, &j.keys, &j.reply, &j.sc);
    let states = session.declare_subscriber(keys.state_all()).await.map_err(anyhow::Error::msg)?;
    let ctl = session.declare_subscriber(keys.ctl()).await.map_err(anyhow::Error::msg)?;
    let mut live = Liveness::new(session, keys).await?;
    let plan_pub = publisher(session, keys.plan()).await?;
    // The token goes last: once the orchestrator sees it, every subscription is in place.
    let _token = session.liveliness().declare_token(keys.alive("central", 0)).await.map_err(anyhow::Error::msg)?;
    let model = TargetModel::new(sc.tracking.target_model, sc.dt, sc.tracking.q);
    let mut solver = NboSolver::new(solver_options(sc));
    let mut prev: Option<(Vec<usize>, Vec<f64>)> = None;
    let mut latest: HashMap<usize, UavStateMsg> = HashMap::new();
    let mut done_tick: Option<u64> = None;
    let mut errors = Errors::new(keys, "central", 0);
    let mut links = LinkFilter::new("central-0", sc.seed);
    let names: Vec<String> = (0..sc.n_uavs()).map(|i| format!("uav-{i}")).collect();
    loop {
        errors.report(session, false).await;
        tokio::select! {
            s = states.recv_async() => {
                let Ok(s) = s else { break };
                if drain_ctl(&ctl, &mut links, &mut errors) { break; }
                match decode::<UavStateMsg>(&s.payload().to_bytes()) {
                    Ok(m) if (m.id as usize) < sc.n_uavs() => {
                        let newer = latest.get(&(m.id as usize)).is_some_and(|o| o.tick > m.tick);
                        // Far behind is stale; ahead is allowed a long way: a central solve slower than a
                        // realtime tick lets the UAVs run ahead, and it must be able to catch up.
                        if newer || !tick_near(m.tick, done_tick.map_or(0, |d| d + 1), 2, 10_000) {
                            errors.stale();
                        } else if links.allow(&names[m.id as usize], m.tick) {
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
        let expected = (0..sc.n_uavs()).filter(|&i| live.uav_live(i) && links.allow(&names[i], k)).count();
        if ids.len() < expected || ids.is_empty() {
            continue;
        }
        let started = Instant::now();
        let uavs: Vec<UavState> = ids
            .iter()
            .map(|i| {
                let s = latest[i].state;
                UavState { x: s[0], y: s[1], v: s[2], heading: s[3] }
            })
            .collect();
        let objective = match sc.mission {
            Mission::Tracking => {
                let nt = sc.tracking.targets;
                let targets = (0..nt)
                    .map(|t| {
                        ids.iter()
                            .filter_map(|i| latest[i].estimate.as_ref())
                            .find(|e| e.target as usize == t)
                            .and_then(|e| from_wire(&e.x, &e.p))
                            .unwrap_or_else(|| tracking_prior(sc, &model, [uavs[0].x, uavs[0].y]))
                    })
                    .collect();
                let observes = ids.iter().map(|&i| reply.observes.get(i).copied().unwrap_or(0) as usize).collect();
                Objective::Tracking(TrackingObjective {
                    model: model.clone(),
                    noise: sc.tracking.sensor,
                    targets,
                    observes,
                })
            }
            _ => Objective::Formation { goals: ids.iter().map(|i| latest[i].goal).collect() },
        };
        let problem = NboProblem { kin: sc.kinematics(), weights: sc.nbo.weights(), uavs, objective };
        let sol = match prev.as_ref() {
            Some((p, u)) if *p == ids => solver.solve_warm(&problem, &shifted_guess(u, ids.len(), sc.nbo.horizon)),
            _ => {
                let zero = vec![0.0; problem.n_vars()];
                solver.solve_best(&problem, &[&zero, &pursuit_guess(&problem)])
            }
        };
        prev = Some((ids.clone(), sol.u.clone()));
        let controls =
            ids.iter().enumerate().map(|(m, &i)| (i as u32, [sol.controls[m][0].f, sol.controls[m][0].phi])).collect();
        let plan = Plan {
            tick: k,
            controls,
            solve_us: started.elapsed().as_secs_f64() * 1e6,
            status: wire_status(sol.status),
        };
        send(&plan_pub, &plan).await;
        done_tick = Some(k);
    }
    errors.report(session, true).await;
    Ok(())
}
