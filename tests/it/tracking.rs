//! Tracking's filters, from the files a run writes: the fusion centre's Kalman filter can be
//! recomputed from `scenario.toml` and `tracking.jsonl` alone, and the tracking error is the
//! mean over every (tracker, target) pair.

use std::collections::BTreeMap;
use std::time::Duration;

use crate::common::*;
use decswarm_core::kalman::Estimate;
use decswarm_core::target::TargetModel;
use decswarm_mission::scenario::Scenario;
use nalgebra::{Matrix2, Vector2};
use serde_json::Value;

const T: Duration = Duration::from_secs(120);

fn floats(v: &Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

fn lines(out: &std::path::Path) -> Vec<Value> {
    std::fs::read_to_string(out.join("tracking.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn close(label: &str, a: &[f64], b: &[f64]) {
    assert_eq!(a.len(), b.len(), "{label}");
    for (x, y) in a.iter().zip(b) {
        assert!((x - y).abs() <= 1e-9 * x.abs().max(1.0), "{label}: recomputed {x} vs logged {y}");
    }
}

/// metrics.csv's tracking error at each tick is the mean of ‖x̂ − truth‖ over the tick's lines.
fn error_is_the_mean_over_pairs(out: &std::path::Path, lines: &[Value]) {
    let mut by_tick: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
    for l in lines {
        let (x, t) = (floats(&l["x_hat"]), floats(&l["truth"]));
        by_tick.entry(l["tick"].as_u64().unwrap()).or_default().push((x[0] - t[0]).hypot(x[1] - t[1]));
    }
    let metrics = Csv::read(&out.join("metrics.csv"));
    let col = metrics.col("tracking_err_m");
    for cells in &metrics.rows {
        let tick: u64 = cells[0].parse().unwrap();
        let errs = &by_tick[&tick];
        let mean = errs.iter().sum::<f64>() / errs.len() as f64;
        let logged: f64 = cells[col].parse().unwrap();
        assert!((mean - logged).abs() < 1e-5, "tick {tick}: mean over pairs {mean} vs metrics {logged}");
    }
}

#[test]
fn the_fusion_centre_filter_is_recomputed_from_the_files() {
    let dir = tmpdir("central-track");
    let sc = variant("tracking-multi-central.toml", &dir, &[("max_ticks", "12"), ("tracking.measure", "\"all\"")]);
    let f = run(&sc, &dir.join("out"), T);
    f.assert_ok();
    let sc = Scenario::from_toml_str(&std::fs::read_to_string(f.out.join("scenario.toml")).unwrap()).unwrap();
    let tr = sc.flight().and_then(|f| f.tracking()).expect("a tracking run");
    let model = TargetModel::new(tr.target_model, sc.dt, tr.q);
    let lines = lines(&f.out);
    assert_eq!(lines.len(), 12 * 3, "one line per tick and target, from the centre alone");
    assert!(lines.iter().all(|l| l["tracker"] == "central-0"));
    for target in 0..3u64 {
        let mine: Vec<&Value> = lines.iter().filter(|l| l["target"] == target).collect();
        let mut est: Option<Estimate> = None;
        for (k, l) in mine.iter().enumerate() {
            assert_eq!(l["tick"].as_u64(), Some(k as u64));
            let zs: Vec<Vec<f64>> = l["z"].as_array().unwrap().iter().map(floats).collect();
            let rs: Vec<Vec<f64>> = l["R"].as_array().unwrap().iter().map(floats).collect();
            assert_eq!(zs.len(), 5, "tick {k}: every UAV's measurement of target {target}");
            let e = match est.as_mut() {
                Some(e) => {
                    e.predict(&model);
                    e
                }
                // the prior: P₀ from the scenario, around the first measurement
                None => est.insert(Estimate::new(
                    model.state([zs[0][0], zs[0][1]], [0.0, 0.0]),
                    model.p0(tr.p0_pos, tr.p0_vel, tr.p0_acc),
                )),
            };
            let label = format!("target {target}, tick {k}");
            close(&format!("{label}: x_prior"), e.x.as_slice(), &floats(&l["x_prior"]));
            close(&format!("{label}: P_prior"), e.p.transpose().as_slice(), &floats(&l["P_prior"]));
            for (z, r) in zs.iter().zip(&rs) {
                e.update(&model, &Vector2::new(z[0], z[1]), &Matrix2::new(r[0], r[1], r[2], r[3])).unwrap();
            }
            close(&format!("{label}: x_hat"), e.x.as_slice(), &floats(&l["x_hat"]));
            close(&format!("{label}: P"), e.p.transpose().as_slice(), &floats(&l["P"]));
        }
    }
    error_is_the_mean_over_pairs(&f.out, &lines);
}

#[test]
fn per_uav_filters_of_every_target_are_each_scored() {
    let dir = tmpdir("per-uav-track");
    let sc = variant("tracking-multi.toml", &dir, &[("max_ticks", "8"), ("tracking.measure", "\"all\"")]);
    let f = run(&sc, &dir.join("out"), T);
    f.assert_ok();
    let lines = lines(&f.out);
    assert_eq!(lines.len(), 8 * 5 * 3, "one line per tick, UAV and target");
    for l in &lines {
        assert!(l["tracker"].as_str().unwrap().starts_with("uav-"));
        assert_eq!(l["z"].as_array().unwrap().len(), 1, "a UAV's filter takes its own measurement only");
    }
    error_is_the_mean_over_pairs(&f.out, &lines);
}
