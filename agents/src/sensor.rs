//! `decswarm agent sensor`: a static sensor with a local Kalman filter and the configured
//! fusion rule over its graph edges (one exchange per communication tick).

use std::collections::HashMap;
use std::time::Instant;

use anyhow::Result;
use decswarm_core::fusion::{self, FusionRule, Neighbour};
use decswarm_core::kalman::{Estimate, InfoEstimate};
use decswarm_core::target::TargetModel;
use decswarm_net::{publisher, send, tick_near, Delayed, Errors, LinkFilter, Liveness};
use decswarm_proto::{decode, SensorEstimate, SensorMeas};
use nalgebra::{DMatrix, DVector, Matrix2, Vector2};

use crate::common::{drain_ctl, from_wire, handle_ctl, neighbour_wait, start, to_wire, AgentArgs};

pub async fn run(args: AgentArgs) -> Result<()> {
    let j = start(&args).await?;
    let (session, keys, reply, sc) = (&j.session, &j.keys, &j.reply, &j.sc);
    let me = args.id;
    let f = &sc.fusion;
    anyhow::ensure!(me < f.sensors, "sensor id {me} is out of range (the run has {} sensors)", f.sensors);
    let rule = f.algorithm;
    let nbrs: Vec<usize> = reply
        .edges
        .iter()
        .filter_map(|&(a, b)| {
            if a as usize == me {
                Some(b as usize)
            } else if b as usize == me {
                Some(a as usize)
            } else {
                None
            }
        })
        .collect();
    let degree = |i: usize| reply.edges.iter().filter(|&&(a, b)| a as usize == i || b as usize == i).count();
    // The centralized bound hears every measurement; the others only their own.
    let meas = if rule == FusionRule::Centralized {
        session.declare_subscriber(keys.meas_all()).await
    } else {
        session.declare_subscriber(keys.meas(me)).await
    }
    .map_err(anyhow::Error::msg)?;
    let ests = session.declare_subscriber(keys.estimate_all()).await.map_err(anyhow::Error::msg)?;
    let ctl = session.declare_subscriber(keys.ctl()).await.map_err(anyhow::Error::msg)?;
    let mut live = Liveness::new(session, keys).await?;
    let est_pub = publisher(session, keys.estimate(me)).await?;
    let ack_pub = publisher(session, keys.ack(me)).await?;
    // The token goes last: once the orchestrator sees it, every subscription is in place.
    let _token = session.liveliness().declare_token(keys.alive("sensor", me)).await.map_err(anyhow::Error::msg)?;
    let model = TargetModel::new(f.target_model, sc.dt, f.q);
    let dim = model.dim();
    let mut x0 = model.state(f.target_start, f.target_velocity);
    x0[0] += f.x0_offset[0];
    x0[1] += f.x0_offset[1];
    let p0 = DMatrix::from_diagonal(&DVector::from_fn(dim, |i, _| match i {
        0 | 1 => f.p0_pos,
        2 | 3 => f.p0_vel,
        _ => f.p0_acc,
    }));
    let mut est = Estimate::new(x0.clone(), p0.clone());
    // ICF: the shared prior (last consensus estimate, predicted without measurements) and
    // the consensus variable during a communication phase.
    let mut prior = Estimate::new(x0, p0);
    let mut icf: Option<InfoEstimate> = None;
    let n = f.sensors;
    let wait = neighbour_wait(sc);
    let mut inbox: HashMap<(u64, usize), SensorEstimate> = HashMap::new();
    let mut meas_inbox: HashMap<u64, Vec<(usize, SensorMeas)>> = HashMap::new();
    let mut last_tick: Option<u64> = None;
    let mut links = LinkFilter::new(&format!("sensor-{me}"), sc.seed);
    let mut errors = Errors::new(keys, "sensor", me);
    let mut delayed: Delayed<SensorEstimate> = Delayed::default();
    let names: Vec<String> = (0..n).map(|i| format!("sensor-{i}")).collect();
    // An estimate from a graph neighbour: checked, then through the link filter.
    let take = |e: SensorEstimate,
                cur: u64,
                links: &LinkFilter,
                errors: &mut Errors,
                delayed: &mut Delayed<SensorEstimate>,
                inbox: &mut HashMap<(u64, usize), SensorEstimate>| {
        if e.id as usize >= n || e.id as usize == me {
            return;
        }
        if !tick_near(e.tick, cur, 1, 2) {
            errors.stale();
            return;
        }
        let from = &names[e.id as usize];
        if !links.allow(from, e.tick) {
            return;
        }
        match links.delay(from) {
            Some(d) => delayed.push(Instant::now() + d, e),
            None => {
                inbox.insert((e.tick, e.id as usize), e);
            }
        }
    };

    'run: loop {
        errors.report(session, false).await;
        // Wait for this tick's measurement (all of them for the centralized bound).
        let (k, zs) = loop {
            tokio::select! {
                s = meas.recv_async() => {
                    let Ok(s) = s else { break 'run };
                    let Some(from) = keys.parse_index(s.key_expr().as_str(), "sensor") else { continue };
                    if drain_ctl(&ctl, &mut links, &mut errors) { break 'run; }
                    let m = match decode::<SensorMeas>(&s.payload().to_bytes()) {
                        Ok(m) => m,
                        Err(e) => { errors.decode(&e); continue }
                    };
                    if !last_tick.map_or(m.tick <= 2, |t| m.tick > t && m.tick <= t + 2) { errors.stale(); continue; }
                    let k = m.tick;
                    let v = meas_inbox.entry(k).or_default();
                    v.push((from, m));
                    let need = if rule == FusionRule::Centralized { (0..n).filter(|&i| live.sensor_live(i)).count().max(1) } else { 1 };
                    if v.len() >= need || (rule == FusionRule::Centralized && v.iter().any(|(i, _)| *i == me) && v.len() >= n) {
                        let v = meas_inbox.remove(&k).unwrap_or_default();
                        meas_inbox.retain(|t, _| *t > k);
                        break (k, v);
                    }
                }
                s = ests.recv_async() => {
                    let Ok(s) = s else { break 'run };
                    match decode::<SensorEstimate>(&s.payload().to_bytes()) {
                        Ok(e) => take(e, last_tick.unwrap_or(0), &links, &mut errors, &mut delayed, &mut inbox),
                        Err(e) => errors.decode(&e),
                    }
                }
                s = ctl.recv_async() => {
                    let Ok(s) = s else { break 'run };
                    if handle_ctl(&s.payload().to_bytes(), &mut links, &mut errors) { break 'run; }
                }
                _ = live.next() => if live.world_gone() { break 'run },
            }
        };
        last_tick = Some(k);
        if k > 0 {
            est.predict(&model);
            prior.predict(&model);
        }
        let mut sensed = false;
        let mut zs = zs;
        zs.sort_by_key(|(i, _)| *i);
        for (_, m) in &zs {
            if let Some(z) = m.z {
                let r = Matrix2::new(m.r[0], m.r[1], m.r[2], m.r[3]);
                if est.update(&model, &Vector2::new(z[0], z[1]), &r).is_ok() {
                    sensed = true;
                }
            }
        }
        let comm = !sensed && zs.iter().all(|(_, m)| m.z.is_none());
        if comm && rule != FusionRule::Centralized {
            // One exchange with the graph neighbours.
            let outgoing = if rule == FusionRule::Icf {
                let v = match icf.take() {
                    Some(v) => {
                        // predicted through the tick: re-derive from its estimate
                        let e = fusion::icf_estimate(&v, n).ok();
                        e.and_then(|mut e| {
                            e.predict(&model);
                            fusion::icf_from_estimate(&e, n).ok()
                        })
                    }
                    None => fusion::icf_enter(&prior, &est, n).ok(),
                };
                let v = v.unwrap_or_else(|| InfoEstimate { y: est.x.clone(), yy: DMatrix::identity(dim, dim) });
                let out = SensorEstimate {
                    tick: k,
                    id: me as u32,
                    degree: nbrs.len() as u32,
                    info: true,
                    x: v.y.as_slice().to_vec(),
                    p: v.yy.transpose().as_slice().to_vec(),
                };
                icf = Some(v);
                out
            } else {
                let (x, p) = to_wire(&est);
                SensorEstimate { tick: k, id: me as u32, degree: nbrs.len() as u32, info: false, x, p }
            };
            send(&est_pub, &outgoing).await;
            let since = Instant::now();
            loop {
                for e in delayed.take_due(Instant::now()) {
                    inbox.insert((e.tick, e.id as usize), e);
                }
                // A neighbour whose message of this tick is lost on a faulty link is not waited for.
                let have = nbrs
                    .iter()
                    .filter(|&&j| !live.sensor_live(j) || !links.allow(&names[j], k) || inbox.contains_key(&(k, j)))
                    .count();
                if have == nbrs.len() || since.elapsed() >= wait {
                    break;
                }
                let mut sleep_for = wait.saturating_sub(since.elapsed());
                if let Some(d) = delayed.next_due() {
                    sleep_for = sleep_for.min(d.saturating_duration_since(Instant::now()));
                }
                tokio::select! {
                    s = ests.recv_async() => {
                        let Ok(s) = s else { break 'run };
                        match decode::<SensorEstimate>(&s.payload().to_bytes()) {
                            Ok(e) => take(e, k, &links, &mut errors, &mut delayed, &mut inbox),
                            Err(e) => errors.decode(&e),
                        }
                    }
                    _ = live.next() => if live.world_gone() { break 'run },
                    _ = tokio::time::sleep(sleep_for) => {}
                }
            }
            let got: Vec<(usize, SensorEstimate)> =
                nbrs.iter().filter_map(|&j| inbox.remove(&(k, j)).map(|e| (j, e))).collect();
            inbox.retain(|(t, _), _| *t > k);
            match rule {
                FusionRule::Icf => {
                    if let Some(v) = icf.as_ref() {
                        let infos: Vec<(InfoEstimate, usize)> = got
                            .iter()
                            .filter(|(_, e)| e.x.len() == dim && e.p.len() == dim * dim)
                            .map(|(j, e)| {
                                (
                                    InfoEstimate {
                                        y: DVector::from_column_slice(&e.x),
                                        yy: DMatrix::from_row_slice(dim, dim, &e.p),
                                    },
                                    degree(*j),
                                )
                            })
                            .collect();
                        let nb: Vec<Neighbour<'_, InfoEstimate>> =
                            infos.iter().map(|(e, d)| Neighbour { est: e, degree: *d }).collect();
                        let v2 = fusion::icf_consensus(v, nbrs.len(), &nb);
                        if let Ok(e) = fusion::icf_estimate(&v2, n) {
                            est = e.clone();
                            prior = e;
                        }
                        icf = Some(v2);
                    }
                }
                _ => {
                    let others: Vec<(Estimate, usize)> = got
                        .iter()
                        .filter_map(|(j, e)| {
                            from_wire(&e.x, &e.p).filter(|e| e.x.len() == dim).map(|e| (e, degree(*j)))
                        })
                        .collect();
                    let refs: Vec<&Estimate> = others.iter().map(|(e, _)| e).collect();
                    est = match rule {
                        FusionRule::Consensus => fusion::average_consensus(&est, &refs, f.alpha),
                        FusionRule::Bayesian => fusion::bayesian(&est, &refs).unwrap_or(est),
                        FusionRule::Metropolis => {
                            let nb: Vec<Neighbour<'_, Estimate>> =
                                others.iter().map(|(e, d)| Neighbour { est: e, degree: *d }).collect();
                            fusion::metropolis(&est, nbrs.len(), &nb)
                        }
                        FusionRule::CovarianceIntersection => {
                            fusion::covariance_intersection(&est, &refs).unwrap_or(est)
                        }
                        FusionRule::Icf | FusionRule::Centralized => est,
                    };
                }
            }
        } else if !comm {
            icf = None;
        }
        let (x, p) = to_wire(&est);
        send(&ack_pub, &SensorEstimate { tick: k, id: me as u32, degree: nbrs.len() as u32, info: false, x, p }).await;
    }
    errors.report(session, true).await;
    Ok(())
}
