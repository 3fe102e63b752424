//! The fusion mission: one target, n static sensors, M sensing ticks then M
//! communication ticks; the world measures and scores every sensor's estimate.

use std::collections::HashMap;
use std::time::{Duration, Instant};

use anyhow::Result;
use decswarm_core::kalman::{spd_inverse, Estimate};
use decswarm_core::scenario::{Clock, Scenario, Setup};
use decswarm_core::target::TargetModel;
use decswarm_net::zenoh::{handlers::FifoChannelHandler, pubsub::Subscriber, sample::Sample, Session};
use decswarm_net::{publisher, put, send, tick_near, Errors};
use decswarm_proto::{decode, Ctl, Keys, SensorEstimate, SensorMeas, Tick, WorldReport};
use nalgebra::{DMatrix, DVector, Vector2};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::json;

use crate::uavs::{sample_gauss2, wait_for_faults, wait_for_stop};
use decswarm_net::Liveness;

type Sub = Subscriber<FifoChannelHandler<Sample>>;

/// Whether tick k is a sensing tick: ticks [0, M) sense, [M, 2M) communicate, and so on.
pub fn sensing(k: u64, m: usize) -> bool {
    (k / m as u64) % 2 == 0
}

pub async fn run(
    session: &Session,
    keys: &Keys,
    sc: &Scenario,
    _setup: &Setup,
    ctl: &Sub,
    live: &mut Liveness,
    errors: &mut Errors,
) -> Result<()> {
    let f = &sc.fusion;
    let n = f.sensors;
    let model = TargetModel::new(f.target_model, sc.dt, f.q);
    let sensors = sc.sensor_positions();
    let acks = session.declare_subscriber(keys.ack_all()).await.map_err(anyhow::Error::msg)?;
    let report = publisher(session, keys.metrics("world", 0)).await?;
    let mut meas = Vec::with_capacity(n);
    for i in 0..n {
        meas.push(publisher(session, keys.meas(i)).await?);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(sc.seed ^ 0x6675_7369_6f6e);
    let mut x = model.state(f.target_start, f.target_velocity);
    let deadline = Duration::from_secs_f64(sc.step_deadline_ms / 1e3);
    let tick_wall = Duration::from_secs_f64(sc.dt / sc.speed);
    let mut reason = "max_ticks".to_string();
    let mut done = 0;
    for k in 0..sc.max_ticks {
        if sc.faults.iter().any(|f| f.at_tick == k) {
            send(&report, &WorldReport::FaultsDue { tick: k }).await;
            wait_for_faults(ctl, live, k, errors).await;
        }
        errors.report(session, false).await;
        let started = Instant::now();
        if k > 0 {
            x = model.step_noisy(&x, &mut rng);
        }
        live.drain();
        put(session, &keys.tick(), &Tick { tick: k, t: k as f64 * sc.dt }).await;
        let sense = sensing(k, f.m);
        let mut zs = vec![None; n];
        let mut rs = vec![[0.0; 4]; n];
        for i in 0..n {
            let r = f.sensor.r(sensors[i], [x[0], x[1]]);
            rs[i] = [r[(0, 0)], r[(0, 1)], r[(1, 0)], r[(1, 1)]];
            // Draw for every sensor every tick, so the noise sequence does not depend on who is alive.
            let z = sample_gauss2(&mut rng, &r) + Vector2::new(x[0], x[1]);
            if sense {
                zs[i] = Some([z[0], z[1]]);
            }
            if live.sensor_live(i) {
                send(&meas[i], &SensorMeas { tick: k, z: zs[i], r: rs[i] }).await;
            }
        }
        let mut got: HashMap<usize, SensorEstimate> = HashMap::new();
        let wait_until = started + if sc.clock == Clock::Realtime { tick_wall } else { deadline };
        let mut stop = false;
        loop {
            if sc.clock == Clock::Lockstep && (0..n).all(|i| !live.sensor_live(i) || got.contains_key(&i)) {
                break;
            }
            tokio::select! {
                s = acks.recv_async() => {
                    let Ok(s) = s else { break };
                    match decode::<SensorEstimate>(&s.payload().to_bytes()) {
                        Ok(e) if e.tick == k && (e.id as usize) < n => { got.insert(e.id as usize, e); }
                        Ok(e) if tick_near(e.tick, k, 1, 0) && (e.id as usize) < n => {}
                        Ok(_) => errors.stale(),
                        Err(e) => errors.decode(&e),
                    }
                }
                _ = live.next() => {}
                s = ctl.recv_async() => {
                    if let Ok(s) = s {
                        match decode::<Ctl>(&s.payload().to_bytes()) {
                            Ok(Ctl::Stop) => { stop = true; break; }
                            Ok(_) => {}
                            Err(e) => errors.decode(&e),
                        }
                    }
                }
                _ = tokio::time::sleep_until(wait_until.into()) => break,
            }
        }
        if stop {
            reason = "stopped".into();
            break;
        }
        let dim = model.dim();
        let (mut sq, mut pos_sq, mut nees, mut cnt) = (0.0, 0.0, 0.0, 0usize);
        let mut rows = vec![];
        let mut lines = vec![];
        let mut misses = 0;
        for i in 0..n {
            let Some(e) = got.get(&i) else {
                if live.sensor_live(i) {
                    misses += 1;
                }
                continue;
            };
            if e.x.len() != dim || e.p.len() != dim * dim {
                continue;
            }
            let est = Estimate::new(DVector::from_column_slice(&e.x), DMatrix::from_row_slice(dim, dim, &e.p));
            let err = &est.x - &x;
            sq += err.norm_squared();
            pos_sq += err[0] * err[0] + err[1] * err[1];
            if let Ok(inv) = spd_inverse(&est.p) {
                nees += (err.transpose() * inv * &err)[(0, 0)];
            }
            cnt += 1;
            rows.push(format!(
                "{k},{:.3},sensor-{i},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6}",
                k as f64 * sc.dt,
                x[0],
                x[1],
                est.x[0],
                est.x[1],
                est.p[(0, 0)],
                est.p[(1, 1)]
            ));
            lines.push(
                json!({"tick": k, "sensor": i, "z": zs[i], "R": rs[i], "x_hat": e.x, "P": e.p, "truth": x.as_slice()})
                    .to_string(),
            );
        }
        let c = cnt.max(1) as f64;
        let tick_report = WorldReport::Tick {
            tick: k,
            t: k as f64 * sc.dt,
            rows,
            min_pair_m: f64::NAN,
            mean_pair_m: f64::NAN,
            arrived: false,
            solve_us: vec![],
            tracking_err_m: None,
            fusion_sq_err: (cnt > 0).then_some(sq / c),
            fusion_pos_sq_err: (cnt > 0).then_some(pos_sq / c),
            nees: (cnt > 0).then_some(nees / c),
            deadline_misses: misses,
            fusion_lines: lines,
        };
        send(&report, &tick_report).await;
        done = k + 1;
        if sc.clock == Clock::Realtime {
            tokio::time::sleep_until((started + tick_wall).into()).await;
        }
    }
    send(&report, &WorldReport::Done { ticks: done, reason }).await;
    wait_for_stop(ctl).await;
    Ok(())
}
