//! The UAV missions (formation and tracking): truth, measurements and figures.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Result;
use decswarm_core::kinematics::{step_noisy, Control, UavState};
use decswarm_core::scenario::{Clock, Mission, Scenario, Setup};
use decswarm_core::target::TargetModel;
use decswarm_net::zenoh::{handlers::FifoChannelHandler, pubsub::Subscriber, sample::Sample, Session};
use decswarm_net::{lock, publisher, put, send, tick_near, Errors};
use decswarm_proto::{decode, ConfigReply, ControlMsg, Ctl, ErrorReport, Keys, Measurement, Nav, Tick, WorldReport};
use nalgebra::{DVector, Vector2};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tokio::sync::Notify;

use decswarm_net::Liveness;

type Sub = Subscriber<FifoChannelHandler<Sample>>;

/// This tick's controls, filled by the subscriber's callback.
struct Inbox {
    tick: u64,
    /// Whether the world still waits for `tick`'s controls.
    open: bool,
    /// The UAVs a control is expected from (the live ones).
    expect: Vec<bool>,
    got: HashMap<usize, ControlMsg>,
    dropped: ErrorReport,
}

impl Inbox {
    /// Takes one control message. Returns true when it completes the tick.
    fn take(&mut self, bytes: &[u8]) -> bool {
        let n = self.expect.len();
        match decode::<ControlMsg>(bytes) {
            Ok(c) if self.open && c.tick == self.tick && (c.id as usize) < n => {
                self.got.insert(c.id as usize, c);
                return self.complete();
            }
            // One tick late (or this tick's, once it is closed) is a deadline miss, already
            // counted; further off is stale.
            Ok(c) if (c.id as usize) < n && tick_near(c.tick, self.tick, 1, 0) => {}
            Ok(_) => self.dropped.stale += 1,
            Err(e) => self.dropped.count(&e),
        }
        false
    }
    fn complete(&self) -> bool {
        self.expect.iter().enumerate().all(|(i, &e)| !e || self.got.contains_key(&i))
    }
}

/// The truth of the targets (tracking).
struct Targets {
    model: TargetModel,
    x: Vec<DVector<f64>>,
}

impl Targets {
    fn new(sc: &Scenario) -> Self {
        let t = &sc.tracking;
        let model = TargetModel::new(t.target_model, sc.dt, t.q);
        let x = (0..t.targets)
            .map(|j| {
                // one target flies along 45°; three diverge at −spread, 0, +spread around it
                let off = if t.targets == 1 { 0.0 } else { (j as f64 - (t.targets as f64 - 1.0) / 2.0) * t.spread_deg };
                let a = (45.0 + off).to_radians();
                model.state([20.0 + 5.0 * j as f64, 20.0], [t.target_speed * a.cos(), t.target_speed * a.sin()])
            })
            .collect();
        Targets { model, x }
    }
}

pub async fn run(
    session: &Session,
    keys: &Keys,
    sc: &Scenario,
    setup: &Setup,
    reply: &ConfigReply,
    ctl: &Sub,
    live: &mut Liveness,
    errors: &mut Errors,
) -> Result<()> {
    let n = sc.n_uavs();
    let kin = sc.kinematics();
    // The controls are taken on zenoh's receive thread; this task wakes once per tick,
    // when the last one is in, rather than once per control.
    let inbox = Arc::new(Mutex::new(Inbox {
        tick: 0,
        open: false,
        expect: vec![false; n],
        got: HashMap::new(),
        dropped: ErrorReport::default(),
    }));
    let complete = Arc::new(Notify::new());
    let _controls = {
        let (inbox, complete) = (inbox.clone(), complete.clone());
        session
            .declare_subscriber(keys.control_all())
            .callback(move |s| {
                if lock(&inbox).take(&s.payload().to_bytes()) {
                    complete.notify_one();
                }
            })
            .await
            .map_err(anyhow::Error::msg)?
    };
    let report = publisher(session, keys.metrics("world", 0)).await?;
    let mut navs = Vec::with_capacity(n);
    for i in 0..n {
        navs.push(publisher(session, keys.nav(i)).await?);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(sc.seed ^ 0x0077_6f72_6c64);
    let mut states: Vec<UavState> = setup.uav_starts.clone();
    let mut held: Vec<Control> = vec![Control::default(); n];
    let mut dead = vec![false; n];
    let mut targets = (sc.mission == Mission::Tracking).then(|| Targets::new(sc));
    let tick_wall = Duration::from_secs_f64(sc.dt / sc.speed);
    let deadline = Duration::from_secs_f64(sc.step_deadline_ms / 1e3);
    let mut done_reason = "max_ticks".to_string();
    let mut ticks_done = 0;

    for k in 0..sc.max_ticks {
        let t = k as f64 * sc.dt;
        if sc.faults.iter().any(|f| f.at_tick == k) {
            send(&report, &WorldReport::FaultsDue { tick: k }).await;
            wait_for_faults(ctl, live, k, errors).await;
        }
        errors.report(session, false).await;
        let started = Instant::now();
        live.drain();
        for i in 0..n {
            if !dead[i] && !live.uav_live(i) {
                dead[i] = true;
            }
        }
        {
            let mut b = lock(&inbox);
            b.tick = k;
            b.open = true;
            b.got.clear();
            b.expect = dead.iter().map(|d| !d).collect();
        }
        put(session, &keys.tick(), &Tick { tick: k, t }).await;
        for i in 0..n {
            if dead[i] {
                continue;
            }
            let meas = targets.as_ref().map(|tg| {
                let j = reply.observes.get(i).copied().unwrap_or(0) as usize;
                let tx = &tg.x[j];
                let r = sc.tracking.sensor.r(states[i].pos(), [tx[0], tx[1]]);
                let z = sample_gauss2(&mut rng, &r) + Vector2::new(tx[0], tx[1]);
                Measurement { target: j as u32, z: [z[0], z[1]], r: [r[(0, 0)], r[(0, 1)], r[(1, 0)], r[(1, 1)]] }
            });
            let s = states[i];
            send(&navs[i], &Nav { tick: k, state: [s.x, s.y, s.v, s.heading], meas }).await;
        }

        // Collect this tick's controls.
        let wait_until = started + if sc.clock == Clock::Realtime { tick_wall } else { deadline };
        let mut stop = false;
        loop {
            if lock(&inbox).complete() && sc.clock == Clock::Lockstep {
                break;
            }
            let now = Instant::now();
            if now >= wait_until {
                break;
            }
            tokio::select! {
                _ = complete.notified() => {}
                _ = live.next() => {
                    for i in 0..n {
                        if !live.uav_live(i) {
                            dead[i] = true;
                        }
                    }
                    lock(&inbox).expect = dead.iter().map(|d| !d).collect();
                }
                s = ctl.recv_async() => {
                    if let Ok(s) = s {
                        match decode::<Ctl>(&s.payload().to_bytes()) {
                            Ok(Ctl::Stop) => { stop = true; break; }
                            Ok(_) => {}
                            Err(e) => errors.decode(&e),
                        }
                    }
                }
                _ = tokio::time::sleep_until((wait_until).into()) => break,
            }
        }
        let got = {
            let mut b = lock(&inbox);
            b.open = false;
            let d = std::mem::take(&mut b.dropped);
            errors.counts.malformed += d.malformed;
            errors.counts.version += d.version;
            errors.counts.stale += d.stale;
            std::mem::take(&mut b.got)
        };
        if stop {
            done_reason = "stopped".into();
            break;
        }

        // Integrate to k + 1.
        let mut misses = 0u32;
        let mut solve_us = vec![];
        let mut rows = Vec::with_capacity(n);
        let mut track_err = vec![];
        for i in 0..n {
            if dead[i] {
                continue;
            }
            let mut nbrs = String::new();
            let c = match got.get(&i) {
                Some(m) => {
                    let ids: Vec<String> = m.neighbours.iter().map(|j| j.to_string()).collect();
                    nbrs = ids.join(";");
                    solve_us.push(m.solve_us);
                    if let (Some(tg), Some(e)) = (&targets, m.estimate) {
                        let j = reply.observes.get(i).copied().unwrap_or(0) as usize;
                        track_err.push((e[0] - tg.x[j][0]).hypot(e[1] - tg.x[j][1]));
                    }
                    kin.clamp_control(Control { f: m.f, phi: m.phi })
                }
                None => {
                    misses += 1;
                    held[i]
                }
            };
            held[i] = c;
            let s = states[i];
            let g = reply.goals.get(i).copied().unwrap_or([0.0, 0.0]);
            rows.push(format!(
                "{k},{t:.3},uav-{i},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.3},{:.3},{nbrs}",
                s.x, s.y, s.v, s.heading, c.f, c.phi, g[0], g[1]
            ));
            states[i] = step_noisy(&s, &c, &kin, &sc.uav.noise, &mut rng);
        }
        if let Some(tg) = targets.as_mut() {
            // The targets' truth, as rows of their own (no control, goal or neighbours).
            for (j, x) in tg.x.iter().enumerate() {
                let (vx, vy) = (x[2], x[3]);
                rows.push(format!(
                    "{k},{t:.3},target-{j},{:.6},{:.6},{:.6},{:.6},,,,,",
                    x[0],
                    x[1],
                    vx.hypot(vy),
                    vy.atan2(vx)
                ));
            }
            // Constant speed, as the thesis and DESIGN.md have it: the truth moves without
            // process noise. The trackers' filters still model it as NCA with q (their
            // assumed noise); with that noise in the truth too, a target's speed random-walks
            // to over 100 m/s within the 75-s run and no 20-m/s UAV can follow.
            for x in tg.x.iter_mut() {
                *x = tg.model.predict(x);
            }
        }
        let alive: Vec<usize> = (0..n).filter(|&i| !dead[i]).collect();
        let (mut min_d, mut sum_d, mut pairs) = (f64::INFINITY, 0.0, 0usize);
        for (a, &i) in alive.iter().enumerate() {
            for &j in &alive[a + 1..] {
                let d = states[i].dist(&states[j]);
                min_d = min_d.min(d);
                sum_d += d;
                pairs += 1;
            }
        }
        let arrived = sc.mission == Mission::Formation
            && !alive.is_empty()
            && alive.iter().all(|&i| {
                let g = reply.goals[i];
                (states[i].x - g[0]).hypot(states[i].y - g[1]) <= sc.formation.arrive_tolerance
            });
        let tick_report = WorldReport::Tick {
            tick: k,
            t: (k + 1) as f64 * sc.dt,
            rows,
            min_pair_m: if pairs > 0 { min_d } else { f64::NAN },
            mean_pair_m: if pairs > 0 { sum_d / pairs as f64 } else { f64::NAN },
            arrived,
            solve_us,
            tracking_err_m: (!track_err.is_empty()).then(|| track_err.iter().sum::<f64>() / track_err.len() as f64),
            fusion_sq_err: None,
            fusion_pos_sq_err: None,
            nees: None,
            deadline_misses: misses,
            fusion_lines: vec![],
        };
        send(&report, &tick_report).await;
        ticks_done = k + 1;
        if arrived && sc.formation.stop_on_arrival {
            done_reason = "arrived".into();
            break;
        }
        if sc.clock == Clock::Realtime {
            tokio::time::sleep_until((started + tick_wall).into()).await;
        }
    }
    send(&report, &WorldReport::Done { ticks: ticks_done, reason: done_reason }).await;
    wait_for_stop(ctl).await;
    Ok(())
}

/// Waits (at most 5 s) for the orchestrator to apply the faults due at tick k.
pub async fn wait_for_faults(ctl: &Sub, live: &mut Liveness, k: u64, errors: &mut Errors) {
    let _ = tokio::time::timeout(Duration::from_secs(5), async {
        loop {
            tokio::select! {
                s = ctl.recv_async() => {
                    let Ok(s) = s else { return };
                    match decode::<Ctl>(&s.payload().to_bytes()) {
                        Ok(Ctl::FaultsApplied { tick }) if tick == k => return,
                        Ok(Ctl::FaultsApplied { .. }) => errors.stale(),
                        Ok(_) => {}
                        Err(e) => errors.decode(&e),
                    }
                }
                _ = live.next() => {}
            }
        }
    })
    .await;
}

/// After the last tick the world stays up (so the orchestrator sees it finish cleanly)
/// until the stop, or a few seconds.
pub async fn wait_for_stop(ctl: &Sub) {
    let _ = tokio::time::timeout(Duration::from_secs(10), async {
        while let Ok(s) = ctl.recv_async().await {
            if let Ok(Ctl::Stop) = decode::<Ctl>(&s.payload().to_bytes()) {
                return;
            }
        }
    })
    .await;
}

/// One draw of N(0, R) for a 2×2 covariance.
pub fn sample_gauss2(rng: &mut ChaCha8Rng, r: &nalgebra::Matrix2<f64>) -> Vector2<f64> {
    use decswarm_core::kinematics::gauss;
    let l = r.cholesky().map(|c| c.l()).unwrap_or_else(nalgebra::Matrix2::zeros);
    l * Vector2::new(gauss(rng, 1.0), gauss(rng, 1.0))
}
