//! The world beyond the thesis: a communication range, bursty loss, wind, obstacles,
//! switching fusion graphs and 3D formations. Real runs of the real binary.

use std::collections::HashMap;
use std::time::Duration;

use crate::common::*;

const T: Duration = Duration::from_secs(120);

/// Per tick, each UAV's position and the neighbours it planned with, from ticks.csv.
type Tick = HashMap<u32, ([f64; 2], Vec<u32>)>;

fn uav_ticks(out: &std::path::Path) -> Vec<Tick> {
    let csv = Csv::read(&out.join("ticks.csv"));
    let (tick, agent, x, y, nb) =
        (csv.col("tick"), csv.col("agent"), csv.col("x"), csv.col("y"), csv.col("neighbours"));
    let mut ticks: Vec<Tick> = vec![];
    for r in &csv.rows {
        let Some(i) = r[agent].strip_prefix("uav-").and_then(|i| i.parse().ok()) else { continue };
        let k: usize = r[tick].parse().unwrap();
        ticks.resize_with(ticks.len().max(k + 1), HashMap::new);
        let nbrs = r[nb].split(';').filter(|s| !s.is_empty()).map(|s| s.parse().unwrap()).collect();
        ticks[k].insert(i, ([r[x].parse().unwrap(), r[y].parse().unwrap()], nbrs));
    }
    ticks
}

/// The distance from each UAV to each neighbour it planned with, over a run.
fn neighbour_distances(out: &std::path::Path) -> Vec<f64> {
    let mut d = vec![];
    for t in uav_ticks(out) {
        for (p, nbrs) in t.values() {
            for j in nbrs {
                let q = t[j].0;
                d.push((p[0] - q[0]).hypot(p[1] - q[1]));
            }
        }
    }
    d
}

/// With every UAV within reach taken (`neighbourhood_radius = "inf"`), a UAV plans with
/// UAVs as far as 60 m; with `[net] range_m = 30` never with one beyond 30 m, and it still
/// arrives.
#[test]
fn no_uav_plans_with_one_beyond_range_m() {
    let dir = tmpdir("range");
    let sc = variant("formation-circle.toml", &dir, &[("max_ticks", "120"), ("seed", "4")]);
    let all = dir.join("all");
    run(&sc, &all, T).assert_ok();
    let far = neighbour_distances(&all).into_iter().fold(0.0, f64::max);
    let near = dir.join("near");
    let f = wait(
        start_with(&sc, &near, &["--set", "nbo.neighbourhood_radius=\"inf\"", "--set", "net.range_m=30.0"]),
        &near,
        T,
    );
    f.assert_ok();
    let d = neighbour_distances(&near);
    assert!(!d.is_empty(), "the UAVs heard one another");
    let worst = d.iter().copied().fold(0.0, f64::max);
    assert!(worst <= 30.0, "a UAV planned with one {worst} m away, beyond range_m = 30");
    let wide = dir.join("wide");
    wait(start_with(&sc, &wide, &["--set", "nbo.neighbourhood_radius=\"inf\""]), &wide, T).assert_ok();
    let wide_far = neighbour_distances(&wide).into_iter().fold(0.0, f64::max);
    assert!(wide_far > 30.0 && far > 0.0, "without the range a UAV took one {wide_far} m away: the range cut it");
}

/// A range is refused where it cannot hold: under centralized control, and below the
/// safety layer's interaction radius. One sentence naming the key, exit 2.
#[test]
fn a_range_the_run_cannot_keep_is_refused() {
    let dir = tmpdir("range-refused");
    let sc = variant("formation-circle.toml", &dir, &[]);
    let out = dir.join("out");
    let cases: [(&[&str], &str); 3] = [
        (&["--set", "net.range_m=50.0", "--set", "control=\"centralized\""], "decentralized"),
        (&["--set", "net.range_m=50.0", "--set", "safety.min_separation=5.0"], "interaction radius"),
        (&["--set", "net.range_m=-1.0"], "net.range_m"),
    ];
    for (flags, says) in cases {
        let mut args = vec!["run", sc.to_str().unwrap(), "--out", out.to_str().unwrap()];
        args.extend_from_slice(flags);
        let (code, _, err) = decswarm(&args);
        assert_eq!(code, 2, "{flags:?}: {err}");
        assert!(err.contains("net.range_m") && err.contains(says), "{flags:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "one sentence: {err}");
    }
}

/// `[fusion] switch_every = 5`: graph.json lists a graph for each 5 ticks, each connected and
/// not all alike; the first is the fixed run's graph; the sensors follow them (the estimates
/// part from the fixed run's at the first exchange on a new graph, not before); and a rerun
/// gives the same bytes.
#[test]
fn a_switching_fusion_graph_is_drawn_every_k_ticks_and_the_sensors_follow_it() {
    let dir = tmpdir("switching");
    let sc = variant("fusion-consensus.toml", &dir, &[("max_ticks", "30")]);
    let fixed = dir.join("fixed");
    run(&sc, &fixed, T).assert_ok();
    let outs: Vec<_> = (0..2).map(|r| dir.join(format!("switch-{r}"))).collect();
    for o in &outs {
        wait(start_with(&sc, o, &["--set", "fusion.switch_every=5"]), o, T).assert_ok();
    }
    let read = |p: &std::path::Path, f: &str| std::fs::read_to_string(p.join(f)).unwrap();
    assert_eq!(read(&outs[0], "fusion.jsonl"), read(&outs[1], "fusion.jsonl"), "a lockstep rerun is byte-identical");
    let g: serde_json::Value = serde_json::from_str(&read(&outs[0], "graph.json")).unwrap();
    let graphs = g["graphs"].as_array().expect("graphs");
    let firsts: Vec<u64> = graphs.iter().map(|x| x["first_tick"].as_u64().unwrap()).collect();
    assert_eq!(firsts, [0, 5, 10, 15, 20, 25]);
    let fixed_graph: serde_json::Value = serde_json::from_str(&read(&fixed, "graph.json")).unwrap();
    assert_eq!(graphs[0]["edges"], fixed_graph["edges"], "the first graph is the fixed run's");
    assert!(fixed_graph.get("graphs").is_none(), "a fixed run lists one graph");
    let edge_sets: Vec<&serde_json::Value> = graphs.iter().map(|x| &x["edges"]).collect();
    assert!(edge_sets.iter().any(|e| *e != edge_sets[0]), "the graphs differ");
    for e in &edge_sets {
        let edges: Vec<(usize, usize)> = e
            .as_array()
            .unwrap()
            .iter()
            .map(|p| (p[0].as_u64().unwrap() as usize, p[1].as_u64().unwrap() as usize))
            .collect();
        let mut seen = [false; 10];
        let mut stack = vec![0];
        while let Some(a) = stack.pop() {
            if !std::mem::replace(&mut seen[a], true) {
                stack.extend(edges.iter().filter(|&&(x, y)| x == a || y == a).map(|&(x, y)| x + y - a));
            }
        }
        assert!(seen.iter().all(|&s| s), "each graph is connected: {e}");
    }
    // M = 3: ticks 3–5 exchange over graph 0 until tick 4, graph 1 from tick 5.
    let lines = |p: &std::path::Path| -> Vec<(u64, String)> {
        read(p, "fusion.jsonl")
            .lines()
            .map(|l| (serde_json::from_str::<serde_json::Value>(l).unwrap()["tick"].as_u64().unwrap(), l.to_string()))
            .collect()
    };
    let (a, b) = (lines(&fixed), lines(&outs[0]));
    assert_eq!(a.len(), b.len());
    let first_diff = a.iter().zip(&b).find(|(x, y)| x.1 != y.1).map(|(x, _)| x.0);
    assert_eq!(first_diff, Some(5), "the estimates part at the first exchange over graph 1");
}

/// The safety layer in a gusty 6 m/s wind under 30 % loss, with the mean wind known to the
/// UAVs and not: no pair comes within 5 m in continuous time, and the gust keeps to the
/// layer's 3 σ bound. (Whether they arrive is the wind sweep's question, not this test's.)
#[test]
fn the_safety_layer_keeps_its_separation_in_gusty_wind_under_loss() {
    let dir = tmpdir("wind-safety");
    let sc = variant("formation-wind.toml", &dir, &[]);
    for knows in ["true", "false"] {
        let out = dir.join(format!("knows-{knows}"));
        let knows_flag = format!("nbo.knows_wind={knows}");
        let loss = "faults=[{ at_tick = 0, kind = \"loss\", p = 0.3 }]";
        let flags = ["--set", "safety.min_separation=5.0", "--set", loss, "--set", &knows_flag];
        let f = wait(start_with(&sc, &out, &flags), &out, T);
        f.assert_ok();
        let s = f.summary();
        let d = s.min_pairwise_distance_m.expect("pairs");
        assert!(d >= 5.0, "knows_wind = {knows}: the closest pass is {d} m");
        assert!(s.safety_interventions > 0, "the layer worked: {s:?}");
        let wind = Csv::read(&out.join("wind.csv"));
        let gusts = wind.numbers("wind_x").iter().map(|w| (w + 6.0).abs()).fold(0.0, f64::max);
        assert!(gusts > 0.5 && gusts <= 3.0 * 1.5 + 1e-9, "the gust moved and kept to the 3 σ cut: {gusts}");
    }
}

/// The obstacles of a run, as its own scenario.toml gives them.
fn obstacles_of(out: &std::path::Path) -> Vec<decswarm_core::obstacle::Obstacle> {
    let text = std::fs::read_to_string(out.join("scenario.toml")).unwrap();
    let sc = decswarm_mission::scenario::Scenario::from_toml_str(&text).unwrap();
    sc.flight().unwrap().world().obstacles()
}

/// Per tick, the least clearance of any UAV's segment to the next tick from any obstacle,
/// recomputed from ticks.csv (its 6 decimals), tick by tick.
fn clearance_from_ticks(out: &std::path::Path) -> Vec<(u64, f64)> {
    let obstacles = obstacles_of(out);
    let ticks = uav_ticks(out);
    (0..ticks.len().saturating_sub(1))
        .map(|k| {
            let least = ticks[k]
                .iter()
                .filter_map(|(id, (a, _))| ticks[k + 1].get(id).map(|(b, _)| (*a, *b)))
                .flat_map(|(a, b)| obstacles.iter().map(move |o| o.segment_clearance(a, b)))
                .fold(f64::INFINITY, f64::min);
            (k as u64, least)
        })
        .collect()
}

/// Among obstacles (a gap narrower than the formation, goals around a disc): with the
/// safety layer no UAV comes within half the separation of one over any tick's segment;
/// with NBO blind to them (`w_obs = 0`) and no layer, UAVs fly in, and each entry is an
/// event. metrics.csv's column and the summary agree with the clearance recomputed from
/// ticks.csv.
#[test]
fn with_the_safety_layer_no_uav_enters_an_obstacle() {
    let dir = tmpdir("obstacles");
    let sc = variant("formation-obstacles.toml", &dir, &[("max_ticks", "160")]);
    for (name, flags, layer) in
        [("safe", ["--set", "safety.min_separation=5.0"], true), ("blind", ["--set", "nbo.w_obs=0.0"], false)]
    {
        let out = dir.join(name);
        let f = wait(start_with(&sc, &out, &flags), &out, T);
        f.assert_ok();
        let least = f.summary().min_obstacle_clearance_m.expect("a run among obstacles has a clearance");
        let metrics = Csv::read(&out.join("metrics.csv"));
        let column = metrics.numbers("min_obstacle_m");
        let per_tick = clearance_from_ticks(&out);
        for (k, c) in &per_tick {
            let m = column[*k as usize];
            assert!((m - c).abs() < 1e-4, "{name}, tick {k}: metrics.csv says {m}, ticks.csv gives {c}");
        }
        assert!((column.iter().copied().fold(f64::INFINITY, f64::min) - least).abs() < 1e-6, "{name}");
        let events = std::fs::read_to_string(out.join("events.jsonl")).unwrap();
        let contacts: Vec<serde_json::Value> = events
            .lines()
            .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
            .filter(|e| e["event"] == "obstacle_contact")
            .collect();
        if layer {
            assert!(least >= 2.5, "with the layer a UAV came {least} m from an obstacle");
            assert!(contacts.is_empty(), "{contacts:?}");
            // and a rerun gives the same bytes, the layer's overrides included
            let again = dir.join("safe-again");
            wait(start_with(&sc, &again, &flags), &again, T).assert_ok();
            let read = |d: &std::path::Path, f: &str| std::fs::read_to_string(d.join(f)).unwrap();
            assert!(read(&out, "ticks.csv") == read(&again, "ticks.csv"), "ticks.csv differs on a rerun");
            let overrides = |d: &std::path::Path| -> Vec<String> {
                read(d, "events.jsonl")
                    .lines()
                    .filter(|l| l.contains("\"event\":\"safety\""))
                    .map(String::from)
                    .collect()
            };
            let first = overrides(&out);
            assert!(!first.is_empty() && first == overrides(&again), "the layer's overrides differ on a rerun");
        } else {
            assert!(least < 0.0, "blind to the obstacles, no UAV entered one ({least} m): the case tests nothing");
            assert!(!contacts.is_empty(), "an entry without its event");
            for c in &contacts {
                let k = c["tick"].as_u64().unwrap() as usize;
                assert!(c["clearance_m"].as_f64().unwrap() < 0.0 && column[k] < 0.0, "{c}");
            }
        }
    }
}

/// A wrong obstacle, or one the run cannot keep, is refused with one sentence naming the key,
/// exit status 2.
#[test]
fn a_wrong_obstacle_is_refused_naming_its_key() {
    let dir = tmpdir("obstacles-refused");
    let out = dir.join("out");
    let concave =
        "world.obstacles=[{ polygon = [[0.0, 300.0], [10.0, 300.0], [5.0, 302.0], [10.0, 310.0], [0.0, 310.0]] }]";
    let cases: [(&str, &[&str], &str); 5] = [
        (
            "radius",
            &["--set", "world.obstacles=[{ center = [150.0, 150.0], radius = -3.0 }]"],
            "world.obstacles[0].radius",
        ),
        ("concave", &["--set", concave], "world.obstacles[0].polygon"),
        (
            "over a goal",
            &["--set", "world.obstacles=[{ center = [300.0, 300.0], radius = 60.0 }]"],
            "world.obstacles[0]",
        ),
        ("in wind", &["--set", "safety.min_separation=5.0", "--set", "world.wind.mean=[-2.0, 0.0]"], "world.obstacles"),
        ("cbf", &["--set", "safety.min_separation=5.0", "--set", "safety.method=\"cbf\""], "safety.method"),
    ];
    let sc = launch("formation-obstacles.toml");
    for (name, flags, key) in cases {
        let mut args = vec!["run", sc.to_str().unwrap(), "--out", out.to_str().unwrap()];
        args.extend_from_slice(flags);
        let (code, _, err) = decswarm(&args);
        assert_eq!(code, 2, "{name}: {err}");
        assert!(err.contains(key), "{name}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{name}: one sentence: {err}");
    }
}

/// A sphere formation (3D): the run arrives, ticks.csv has the altitude columns, every UAV
/// climbs to its goal's altitude, and the closest pass the summary gives is the one
/// recomputed in 3D from ticks.csv over each tick's straight segments.
#[test]
fn a_sphere_formation_arrives_in_3d() {
    let dir = tmpdir("sphere");
    let out = dir.join("out");
    let f = run(&launch("formation-sphere.toml"), &out, T);
    f.assert_ok();
    let s = f.summary();
    assert!(s.t_f_s.is_some(), "the sphere formation arrives: {s:?}");
    assert!(s.t_f_lower_bound_s.is_none(), "the plane's bound is not a 3D run's");
    let csv = Csv::read(&out.join("ticks.csv"));
    for c in ["z", "climb", "goal_z"] {
        csv.col(c);
    }
    let (tick, agent) = (csv.col("tick"), csv.col("agent"));
    let num = |r: &Vec<String>, c: &str| -> f64 { r[csv.col(c)].parse().unwrap() };
    // per UAV, its positions tick by tick
    let mut paths: HashMap<String, Vec<[f64; 3]>> = HashMap::new();
    let mut last: HashMap<String, (f64, f64)> = HashMap::new();
    for r in &csv.rows {
        assert_eq!(r[tick].parse::<usize>().unwrap(), paths.get(&r[agent]).map_or(0, Vec::len));
        paths.entry(r[agent].clone()).or_default().push([num(r, "x"), num(r, "y"), num(r, "z")]);
        last.insert(r[agent].clone(), (num(r, "z"), num(r, "goal_z")));
        assert!(num(r, "climb").abs() <= 5.0 + 1e-9, "the climb rate keeps its bound");
    }
    for (a, (z, gz)) in &last {
        assert!((z - gz).abs() < 5.0, "{a} ends at {z} m for a goal at {gz} m");
    }
    assert!(last.values().any(|(z, _)| *z > 80.0), "the sphere's upper goals are reached");
    // the closest pass in 3D, between the ticks
    let pass = |a0: [f64; 3], a1: [f64; 3], b0: [f64; 3], b1: [f64; 3]| {
        let d0: Vec<f64> = (0..3).map(|i| a0[i] - b0[i]).collect();
        let dd: Vec<f64> = (0..3).map(|i| (a1[i] - b1[i]) - d0[i]).collect();
        let l2: f64 = dd.iter().map(|v| v * v).sum();
        let t = if l2 > 0.0 { (-(0..3).map(|i| d0[i] * dd[i]).sum::<f64>() / l2).clamp(0.0, 1.0) } else { 0.0 };
        (0..3).map(|i| (d0[i] + t * dd[i]).powi(2)).sum::<f64>().sqrt()
    };
    let names: Vec<&String> = paths.keys().collect();
    let mut least = f64::INFINITY;
    for (i, a) in names.iter().enumerate() {
        for b in &names[i + 1..] {
            let (pa, pb) = (&paths[*a], &paths[*b]);
            for k in 0..pa.len().min(pb.len()).saturating_sub(1) {
                least = least.min(pass(pa[k], pa[k + 1], pb[k], pb[k + 1]));
            }
        }
    }
    let reported = s.min_pairwise_distance_m.expect("pairs");
    // the last tick's segment ends past ticks.csv's rows, so the run's may be lower
    assert!(reported <= least + 1e-3, "the summary's {reported} m is above the recomputed {least} m");
    assert!(least - reported < 3.0, "the summary's {reported} m and the recomputed {least} m");
}

/// What a 3D formation cannot have is refused with one sentence naming the key.
#[test]
fn a_three_d_formation_refuses_what_it_cannot_keep() {
    let dir = tmpdir("sphere-refused");
    let out = dir.join("out");
    let sc = launch("formation-sphere.toml");
    let cases: [(&[&str], &str); 4] = [
        (&["--set", "safety.min_separation=5.0"], "safety.min_separation"),
        (&["--set", "control=\"centralized\""], "control"),
        (&["--set", "formation.center=[300.0, 300.0]"], "formation.center"),
        (&["--set", "uav.climb_max=0.0"], "uav.climb_max"),
    ];
    for (flags, key) in cases {
        let mut args = vec!["run", sc.to_str().unwrap(), "--out", out.to_str().unwrap()];
        args.extend_from_slice(flags);
        let (code, _, err) = decswarm(&args);
        assert_eq!(code, 2, "{flags:?}: {err}");
        assert!(err.contains(key), "{flags:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "one sentence: {err}");
    }
}
