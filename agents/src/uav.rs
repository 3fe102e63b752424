//! `decswarm agent uav`: one UAV's on-board computer.

use std::collections::HashMap;
use std::time::Instant;

use anyhow::Result;
use decswarm_core::kalman::Estimate;
use decswarm_core::nbo::{
    pursuit_guess, shifted_guess, NboProblem, NboSolver, Objective, SolverOptions, TrackingObjective,
};
use decswarm_core::scenario::{Clock, ControlMode, Mission, Neighbourhood, Scenario};
use decswarm_core::target::TargetModel;
use decswarm_core::UavState;
use decswarm_net::{publisher, send, tick_near, Delayed, Errors, LinkFilter, Liveness};
use decswarm_proto::{decode, ControlMsg, Nav, Plan, TargetEstimate, UavStateMsg};
use nalgebra::{DMatrix, DVector, Matrix2, Vector2};

use crate::common::{drain_ctl, from_wire, handle_ctl, neighbour_wait, start, to_wire, wire_status, AgentArgs};

fn state_of(w: &[f64; 4]) -> UavState {
    UavState { x: w[0], y: w[1], v: w[2], heading: w[3] }
}

/// The solver options an agent uses: no wall-clock deadline in lockstep, so that the
/// same seed gives the same trajectory; half a tick's wall time in realtime.
pub fn solver_options(sc: &Scenario) -> SolverOptions {
    SolverOptions {
        max_iterations: sc.nbo.max_iterations,
        tolerance: sc.nbo.tolerance,
        deadline_ms: match sc.clock {
            Clock::Lockstep => 0.0,
            Clock::Realtime => 500.0 * sc.dt / sc.speed,
        },
        ..SolverOptions::default()
    }
}

/// The tracking prior of a target: truth-free, from the scenario's P₀ around the start.
pub fn tracking_prior(sc: &Scenario, model: &TargetModel, first_z: [f64; 2]) -> Estimate {
    let t = &sc.tracking;
    let x = model.state(first_z, [0.0, 0.0]);
    let diag = DVector::from_fn(model.dim(), |i, _| match i {
        0 | 1 => t.p0_pos,
        2 | 3 => t.p0_vel,
        _ => t.p0_acc,
    });
    Estimate::new(x, DMatrix::from_diagonal(&diag))
}

pub async fn run(args: AgentArgs) -> Result<()> {
    let j = start(&args).await?;
    let (session, keys, reply, sc) = (&j.session, &j.keys, &j.reply, &j.sc);
    let me = args.id;
    anyhow::ensure!(me < sc.n_uavs(), "uav id {me} is out of range (the run has {} UAVs)", sc.n_uavs());
    let nav = session.declare_subscriber(keys.nav(me)).await.map_err(anyhow::Error::msg)?;
    let states = session.declare_subscriber(keys.state_all()).await.map_err(anyhow::Error::msg)?;
    let plans = session.declare_subscriber(keys.plan()).await.map_err(anyhow::Error::msg)?;
    let ctl = session.declare_subscriber(keys.ctl()).await.map_err(anyhow::Error::msg)?;
    let mut live = Liveness::new(session, keys).await?;
    let state_pub = publisher(session, keys.state(me)).await?;
    let control_pub = publisher(session, keys.control(me)).await?;
    // The token goes last: once the orchestrator sees it, every subscription is in place.
    let _token = session.liveliness().declare_token(keys.alive("uav", me)).await.map_err(anyhow::Error::msg)?;
    let goal = reply.goals.get(me).copied().unwrap_or([0.0, 0.0]);
    let my_target = reply.observes.get(me).copied().unwrap_or(0);
    let centralized = sc.control == ControlMode::Centralized;
    let model = TargetModel::new(sc.tracking.target_model, sc.dt, sc.tracking.q);
    let mut kf: Option<Estimate> = None;
    let mut solver = NboSolver::new(solver_options(sc));
    let mut prev: Option<(Vec<usize>, Vec<f64>)> = None;
    let mut latest: HashMap<usize, UavStateMsg> = HashMap::new();
    let mut plan: Option<Plan> = None;
    let mut pending: Option<(u64, UavState, Instant)> = None;
    let wait = neighbour_wait(sc);
    let mut errors = Errors::new(keys, "uav", me);
    // Link faults are enforced here, on the receiving side.
    let mut links = LinkFilter::new(&format!("uav-{me}"), sc.seed);
    let names: Vec<String> = (0..sc.n_uavs()).map(|i| format!("uav-{i}")).collect();
    let mut delayed: Delayed<UavStateMsg> = Delayed::default();
    // The last tick of our own navigation: messages far from it are stale.
    let mut cur: Option<u64> = None;

    'run: loop {
        errors.report(session, false).await;
        for m in delayed.take_due(Instant::now()) {
            take_state(&mut latest, m, &mut errors);
        }
        // Decide as soon as this tick's inputs are complete, or the wait ran out.
        if let Some((k, me_state, since)) = pending {
            let expired = since.elapsed() >= wait;
            let ready = if centralized {
                plan.as_ref().is_some_and(|p| p.tick == k)
            } else {
                // A neighbour counts if it is alive and its message of this tick is not lost
                // on a faulty link (the filter knows that in advance; see LinkFilter).
                (0..sc.n_uavs())
                    .filter(|&i| i != me && live.uav_live(i) && links.allow(&names[i], k))
                    .all(|i| latest.get(&i).is_some_and(|m| m.tick == k))
            };
            let plan_lost = centralized && !links.allow("central-0", k);
            if ready || (expired && !centralized) {
                let msg = if centralized {
                    let p = plan.as_ref().filter(|p| p.tick == k);
                    p.and_then(|p| p.controls.iter().find(|(i, _)| *i as usize == me).map(|(_, c)| (p, *c))).map(
                        |(p, c)| ControlMsg {
                            tick: k,
                            id: me as u32,
                            f: c[0],
                            phi: c[1],
                            solve_us: p.solve_us,
                            status: p.status,
                            neighbours: vec![],
                            estimate: kf.as_ref().map(|e| [e.x[0], e.x[1]]),
                        },
                    )
                } else {
                    Some(decide(
                        sc,
                        me,
                        me_state,
                        goal,
                        my_target,
                        &kf,
                        &model,
                        &latest,
                        &live,
                        k,
                        &mut solver,
                        &mut prev,
                    ))
                };
                if let Some(m) = msg {
                    send(&control_pub, &m).await;
                }
                pending = None;
            } else if (expired || plan_lost) && centralized {
                pending = None; // no plan in time: the world holds the last control
            }
        }
        let mut sleep_for = pending.map(|(_, _, since)| wait.saturating_sub(since.elapsed())).unwrap_or(wait);
        if let Some(d) = delayed.next_due() {
            sleep_for = sleep_for.min(d.saturating_duration_since(Instant::now()));
        }
        tokio::select! {
            s = nav.recv_async() => {
                let Ok(s) = s else { break };
                // Link commands published before this tick apply to it (lockstep order).
                if drain_ctl(&ctl, &mut links, &mut errors) { break 'run; }
                let n = match decode::<Nav>(&s.payload().to_bytes()) {
                    Ok(n) => n,
                    Err(e) => { errors.decode(&e); continue }
                };
                if !cur.map_or(n.tick <= 2, |c| n.tick > c && n.tick <= c + 2) { errors.stale(); continue }
                cur = Some(n.tick);
                let st = state_of(&n.state);
                if let Some(m) = &n.meas {
                    let z = Vector2::new(m.z[0], m.z[1]);
                    let r = Matrix2::new(m.r[0], m.r[1], m.r[2], m.r[3]);
                    let e = kf.get_or_insert_with(|| tracking_prior(sc, &model, m.z));
                    if n.tick > 0 { e.predict(&model); }
                    if e.update(&model, &z, &r).is_err() { tracing::warn!("singular innovation at tick {}", n.tick); }
                }
                let estimate = kf.as_ref().map(|e| {
                    let (x, p) = to_wire(e);
                    TargetEstimate { target: my_target, x, p }
                });
                send(&state_pub, &UavStateMsg { tick: n.tick, id: me as u32, state: n.state, goal, estimate }).await;
                pending = Some((n.tick, st, Instant::now()));
            }
            s = states.recv_async() => {
                let Ok(s) = s else { break };
                if drain_ctl(&ctl, &mut links, &mut errors) { break 'run; }
                match decode::<UavStateMsg>(&s.payload().to_bytes()) {
                    Ok(m) if m.id as usize != me && (m.id as usize) < sc.n_uavs() => {
                        if !tick_near(m.tick, cur.unwrap_or(0), 2, 2) { errors.stale(); continue }
                        let from = &names[m.id as usize];
                        if !links.allow(from, m.tick) { continue }
                        match links.delay(from) {
                            Some(d) => delayed.push(Instant::now() + d, m),
                            None => take_state(&mut latest, m, &mut errors),
                        }
                    }
                    Ok(_) => {}
                    Err(e) => errors.decode(&e),
                }
            }
            s = plans.recv_async() => {
                let Ok(s) = s else { break };
                if drain_ctl(&ctl, &mut links, &mut errors) { break 'run; }
                match decode::<Plan>(&s.payload().to_bytes()) {
                    Ok(p) if !tick_near(p.tick, cur.unwrap_or(0), 2, 2) => errors.stale(),
                    Ok(p) => if links.allow("central-0", p.tick) { plan = Some(p) },
                    Err(e) => errors.decode(&e),
                }
            }
            s = ctl.recv_async() => {
                let Ok(s) = s else { break };
                if handle_ctl(&s.payload().to_bytes(), &mut links, &mut errors) { break; }
            }
            _ = live.next() => if live.world_gone() { break },
            _ = tokio::time::sleep(sleep_for) => {}
        }
    }
    errors.report(session, true).await;
    tracing::debug!("uav {me} exits ({} messages dropped)", errors.counts.total());
    Ok(())
}

/// Keeps a neighbour's state unless a newer one of that neighbour is already held.
fn take_state(latest: &mut HashMap<usize, UavStateMsg>, m: UavStateMsg, errors: &mut Errors) {
    match latest.get(&(m.id as usize)) {
        Some(old) if old.tick > m.tick => errors.stale(),
        _ => {
            latest.insert(m.id as usize, m);
        }
    }
}

/// The decentralized decision: pick the neighbours among the states received for tick k,
/// solve NBO over them jointly, apply only the own first control.
#[allow(clippy::too_many_arguments)]
fn decide(
    sc: &Scenario,
    me: usize,
    me_state: UavState,
    goal: [f64; 2],
    my_target: u32,
    kf: &Option<Estimate>,
    model: &TargetModel,
    latest: &HashMap<usize, UavStateMsg>,
    live: &Liveness,
    k: u64,
    solver: &mut NboSolver,
    prev: &mut Option<(Vec<usize>, Vec<f64>)>,
) -> ControlMsg {
    let started = Instant::now();
    let mut heard: Vec<(f64, usize)> = latest
        .iter()
        .filter(|(i, m)| m.tick == k && live.uav_live(**i))
        .map(|(&i, m)| (me_state.dist(&state_of(&m.state)), i))
        .collect();
    heard.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let nbrs: Vec<usize> = match sc.nbo.neighbourhood_radius {
        Neighbourhood::Nearest => heard.iter().take(1).map(|h| h.1).collect(),
        Neighbourhood::Radius(r) => heard.iter().filter(|h| h.0 <= r).map(|h| h.1).collect(),
        Neighbourhood::All => heard.iter().map(|h| h.1).collect(),
    };
    let mut uavs = vec![me_state];
    uavs.extend(nbrs.iter().map(|i| state_of(&latest[i].state)));
    let objective = match sc.mission {
        Mission::Tracking => {
            let mine = kf.clone().unwrap_or_else(|| tracking_prior(sc, model, [me_state.x, me_state.y]));
            let mut targets = vec![mine];
            let mut ids = vec![my_target];
            let mut observes = vec![0usize];
            for i in &nbrs {
                let m = &latest[i];
                let (t, est) = match &m.estimate {
                    Some(e) => (e.target, from_wire(&e.x, &e.p)),
                    None => (my_target, None),
                };
                match ids.iter().position(|&x| x == t) {
                    Some(p) => observes.push(p),
                    None => {
                        ids.push(t);
                        targets.push(est.unwrap_or_else(|| targets[0].clone()));
                        observes.push(targets.len() - 1);
                    }
                }
            }
            Objective::Tracking(TrackingObjective {
                model: model.clone(),
                noise: sc.tracking.sensor,
                targets,
                observes,
            })
        }
        _ => {
            let mut goals = vec![goal];
            goals.extend(nbrs.iter().map(|i| latest[i].goal));
            Objective::Formation { goals }
        }
    };
    let problem = NboProblem { kin: sc.kinematics(), weights: sc.nbo.weights(), uavs, objective };
    let h = sc.nbo.horizon;
    let sol = match prev.as_ref() {
        Some((ids, u)) if *ids == nbrs => solver.solve_warm(&problem, &shifted_guess(u, nbrs.len() + 1, h)),
        // A new neighbour set: keep the own plan (shifted), start the others from pursuit.
        Some((_, u)) => {
            let mut guess = pursuit_guess(&problem);
            let own = shifted_guess(&u[..2 * h], 1, h);
            guess[..2 * h].copy_from_slice(&own);
            solver.solve_warm(&problem, &guess)
        }
        None => {
            let zero = vec![0.0; problem.n_vars()];
            solver.solve_best(&problem, &[&zero, &pursuit_guess(&problem)])
        }
    };
    if !sol.cost.is_finite() || sol.status != decswarm_core::nbo::SolveStatus::Converged {
        tracing::debug!("tick {k}: solve {:?}, J = {}, nbrs {:?}", sol.status, sol.cost, nbrs);
    }
    *prev = Some((nbrs.clone(), sol.u.clone()));
    let c = sol.controls[0][0];
    ControlMsg {
        tick: k,
        id: me as u32,
        f: c.f,
        phi: c.phi,
        solve_us: started.elapsed().as_secs_f64() * 1e6,
        status: wire_status(sol.status),
        neighbours: nbrs.iter().map(|&i| i as u32).collect(),
        estimate: kf.as_ref().map(|e| [e.x[0], e.x[1]]),
    }
}
