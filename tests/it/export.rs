//! `run.mcap`, which every run writes and `decswarm export` rewrites from a run's files:
//! read back with the mcap crate's reader, it holds the run's own values.

use std::collections::BTreeMap;
use std::time::Duration;

use crate::common::*;
use serde_json::Value;

const T: Duration = Duration::from_secs(120);

/// topic → [(log time, message)], in file order.
fn messages(path: &std::path::Path) -> BTreeMap<String, Vec<(u64, Value)>> {
    let bytes = std::fs::read(path).unwrap();
    let mut out: BTreeMap<String, Vec<(u64, Value)>> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        assert_eq!(m.channel.message_encoding, "json");
        let schema = m.channel.schema.as_ref().expect("every channel has a schema");
        assert_eq!(schema.encoding, "jsonschema");
        out.entry(m.channel.topic.clone()).or_default().push((m.log_time, serde_json::from_slice(&m.data).unwrap()));
    }
    out
}

#[test]
fn a_formation_run_exports_its_ticks_and_a_scene_per_tick_the_same_bytes_every_time() {
    let dir = tmpdir("export");
    let f = run(&variant("formation-circle.toml", &dir, &[("max_ticks", "30")]), &dir.join("out"), T);
    f.assert_ok();
    let mcap = f.out.join("run.mcap");
    let topics = messages(&mcap);
    let ticks = std::fs::read_to_string(f.out.join("ticks.csv")).unwrap();
    let mut rows = 0;
    for line in ticks.lines().skip(1) {
        let c: Vec<&str> = line.split(',').collect();
        let (k, agent): (u64, &str) = (c[0].parse().unwrap(), c[2]);
        let i = agent.strip_prefix("uav-").unwrap();
        let msgs = &topics[&format!("/uav/{i}/state")];
        let (t, m) = msgs.iter().find(|(_, m)| m["tick"] == k).unwrap_or_else(|| panic!("{agent} tick {k}"));
        assert_eq!(*t, (k as f64 * 0.5 * 1e9) as u64, "log time = tick × dt");
        for (name, col) in
            [("x", 3), ("y", 4), ("v", 5), ("heading", 6), ("f", 7), ("phi", 8), ("goal_x", 9), ("goal_y", 10)]
        {
            assert_eq!(m[name].as_f64().unwrap(), c[col].parse::<f64>().unwrap(), "{agent} tick {k} {name}");
        }
        rows += 1;
    }
    let per_uav: usize = topics.iter().filter(|(t, _)| t.starts_with("/uav/")).map(|(_, v)| v.len()).sum();
    assert_eq!(per_uav, rows, "one /uav/<i>/state message per UAV per tick");
    let scenes = &topics["/scene"];
    assert_eq!(scenes.len(), 30, "one foxglove.SceneUpdate per tick");
    for (k, (t, s)) in scenes.iter().enumerate() {
        assert_eq!(*t, (k as f64 * 0.5 * 1e9) as u64);
        assert_eq!(s["entities"][0]["spheres"].as_array().unwrap().len(), 9, "the 9 UAVs");
    }
    assert_eq!(topics["/metrics"].len(), 30);
    assert!(topics.contains_key("/events"));
    // a second export of the same directory is byte-identical
    let again = dir.join("again.mcap");
    let (code, _, stderr) = decswarm(&["export", f.out.to_str().unwrap(), "--out", again.to_str().unwrap()]);
    assert_eq!(code, 0, "{stderr}");
    assert!(std::fs::read(&mcap).unwrap() == std::fs::read(&again).unwrap(), "a second export differs");
    let (code, _, stderr) = decswarm(&["export", dir.to_str().unwrap()]);
    assert_eq!(code, 2, "not a run directory: {stderr}");
}

#[test]
fn a_fusion_run_exports_each_sensor_estimate_as_fusion_jsonl_has_it() {
    let dir = tmpdir("export-fusion");
    let f = run(&variant("fusion-consensus.toml", &dir, &[("max_ticks", "12")]), &dir.join("out"), T);
    f.assert_ok();
    let topics = messages(&f.out.join("run.mcap"));
    let lines = std::fs::read_to_string(f.out.join("fusion.jsonl")).unwrap();
    let mut n = 0;
    for l in lines.lines() {
        let v: Value = serde_json::from_str(l).unwrap();
        let topic = format!("/sensor/{}/estimate", v["sensor"]);
        let m = topics[&topic].iter().find(|(_, m)| m["tick"] == v["tick"]).map(|(_, m)| m).unwrap();
        for key in ["x_hat", "P", "z", "truth"] {
            assert_eq!(m[key], v[key], "{topic} tick {} {key}", v["tick"]);
        }
        n += 1;
    }
    let total: usize = topics.iter().filter(|(t, _)| t.starts_with("/sensor/")).map(|(_, v)| v.len()).sum();
    assert_eq!(total, n);
    assert_eq!(topics["/scene"].len(), 12);
}

/// A run among obstacles draws each in every scene: a closed line (LINE_LOOP) through a
/// polygon's vertices, or around a circle at its radius.
#[test]
fn a_run_among_obstacles_draws_them_in_every_scene() {
    let dir = tmpdir("export-obstacles");
    let f = run(&variant("formation-obstacles.toml", &dir, &[("max_ticks", "5")]), &dir.join("out"), T);
    f.assert_ok();
    let topics = messages(&f.out.join("run.mcap"));
    let scenes = &topics["/scene"];
    assert_eq!(scenes.len(), 5);
    for (_, s) in scenes {
        let loops: Vec<&Value> =
            s["entities"][0]["lines"].as_array().unwrap().iter().filter(|l| l["type"] == 1).collect();
        assert_eq!(loops.len(), 3, "two walls and a disc");
        let pts = |l: &Value| -> Vec<[f64; 2]> {
            l["points"]
                .as_array()
                .unwrap()
                .iter()
                .map(|p| [p["x"].as_f64().unwrap(), p["y"].as_f64().unwrap()])
                .collect()
        };
        assert!(pts(loops[0]).contains(&[190.61, 169.39]), "the first wall's vertices: {:?}", pts(loops[0]));
        assert_eq!(pts(loops[0]).len(), 4);
        for p in pts(loops[2]) {
            assert!(((p[0] - 300.0).hypot(p[1] - 300.0) - 20.0).abs() < 1e-9, "on the disc's edge: {p:?}");
        }
    }
}

/// A 3D run's messages carry each UAV's altitude as ticks.csv has it, and its scene puts the
/// UAVs and the goals at their heights.
#[test]
fn a_three_d_run_exports_its_altitudes() {
    let dir = tmpdir("export-sphere");
    let f = run(&variant("formation-sphere.toml", &dir, &[("max_ticks", "12")]), &dir.join("out"), T);
    f.assert_ok();
    let topics = messages(&f.out.join("run.mcap"));
    let ticks = Csv::read(&f.out.join("ticks.csv"));
    let (tick, agent, z) = (ticks.col("tick"), ticks.col("agent"), ticks.col("z"));
    for r in &ticks.rows {
        let (k, i): (u64, &str) = (r[tick].parse().unwrap(), r[agent].strip_prefix("uav-").unwrap());
        let (_, m) = topics[&format!("/uav/{i}/state")].iter().find(|(_, m)| m["tick"] == k).unwrap();
        assert_eq!(m["z"].as_f64().unwrap(), r[z].parse::<f64>().unwrap(), "uav-{i} tick {k}");
    }
    let (_, last) = topics["/scene"].last().unwrap();
    let heights: Vec<f64> = last["entities"][0]["spheres"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["pose"]["position"]["z"].as_f64().unwrap())
        .collect();
    assert!(heights.iter().any(|z| *z > 10.0), "the UAVs have climbed: {heights:?}");
    let goals: Vec<f64> = last["entities"][0]["cubes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["pose"]["position"]["z"].as_f64().unwrap())
        .collect();
    assert!(goals.iter().any(|z| *z > 60.0) && goals.iter().any(|z| *z < 60.0), "goals above and below: {goals:?}");
}
