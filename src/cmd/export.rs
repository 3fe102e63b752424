//! `decswarm export RUN_DIR [--out FILE]`: one run's outputs as an MCAP file, the file
//! Foxglove, Rerun and the ROS tools open. Built from the run's own files alone, so it works
//! on any run directory; `decswarm run` writes `RUN_DIR/run.mcap` this way at the end.
//!
//! Channels (JSON messages, `jsonschema` schemas), every log time `tick × dt` in ns (no wall
//! clock, so a lockstep run exports to the same bytes every time):
//!
//! - `/uav/<i>/state`: one message per live UAV per tick, the values of `ticks.csv`;
//! - `/target/<j>/state` (tracking): the targets' truth rows of `ticks.csv`;
//! - `/sensor/<i>/estimate` (fusion): `tick`, `x_hat`, `P`, `z`, `truth` of `fusion.jsonl`;
//! - `/metrics`: each `metrics.csv` row;
//! - `/events`: `events.jsonl` as `foxglove.Log`;
//! - `/scene`: one `foxglove.SceneUpdate` per tick: UAVs, goals, targets, sensors, graph
//!   edges and short trails.

use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use decswarm_mission::scenario::{Agents, Scenario};
use decswarm_proto::{Event, Level};
use serde_json::{json, Value};

use super::figures::Csv;
use super::CmdError;

#[derive(clap::Args)]
pub struct Args {
    /// A run's output directory (it holds scenario.toml, ticks.csv, metrics.csv, …).
    run_dir: PathBuf,
    /// Where the MCAP file goes (default RUN_DIR/run.mcap).
    #[arg(long)]
    out: Option<PathBuf>,
}

pub fn run(args: Args) -> Result<(), CmdError> {
    if !args.run_dir.join("scenario.toml").is_file() {
        return Err(CmdError::input(format!("{}: not a run directory (no scenario.toml)", args.run_dir.display())));
    }
    let out = args.out.unwrap_or_else(|| args.run_dir.join("run.mcap"));
    let n = export(&args.run_dir, &out).map_err(|e| CmdError { message: format!("{e:#}"), code: 1 })?;
    println!("{} ({n} messages)", out.display());
    Ok(())
}

/// The messages of one channel: (log time in ns, JSON text). Each is serialized where it is
/// made: a `Value` tree costs several times its text (a 300-UAV run of 136 ticks held as
/// trees peaks at 1.4 GB, as text at 0.22 GB).
type Messages = Vec<(u64, String)>;

/// Nanoseconds of tick k.
pub(crate) fn at(k: u64, dt: f64) -> u64 {
    (k as f64 * dt * 1e9).round() as u64
}

pub(crate) fn num(s: &str) -> Value {
    s.parse::<f64>().ok().filter(|v| v.is_finite()).map_or(Value::Null, |v| json!(v))
}

/// A run file's text; a file that is not a regular file (a device, a FIFO) is refused, so
/// that an export never reads without end.
fn read(path: &Path) -> Result<String> {
    regular(path)?;
    std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))
}

fn regular(path: &Path) -> Result<()> {
    let meta = std::fs::metadata(path).with_context(|| format!("cannot read {}", path.display()))?;
    anyhow::ensure!(meta.is_file(), "{} is not a regular file", path.display());
    Ok(())
}

/// Writes the MCAP file of `run` to `out`; returns the number of messages.
pub fn export(run: &Path, out: &Path) -> Result<usize> {
    let text = read(&run.join("scenario.toml"))?;
    let sc =
        Scenario::from_toml_str(&text).map_err(|e| anyhow::anyhow!("{}", e.in_file(&run.join("scenario.toml"))))?;
    let dt = sc.dt;
    // topic → messages; BTreeMap keeps the channel order, and so the bytes, fixed.
    let mut topics: BTreeMap<String, Messages> = BTreeMap::new();
    let mut seen = Seen::default();
    regular(&run.join("ticks.csv"))?;
    let ticks = Csv::read(&run.join("ticks.csv"))?;
    if sc.flight().is_some() {
        uav_rows(&ticks, dt, &mut topics, &mut seen);
    }
    sensor_rows(run, dt, &mut topics, &mut seen)?;
    regular(&run.join("metrics.csv"))?;
    let metrics = Csv::read(&run.join("metrics.csv"))?;
    let tick_col = metrics.col("tick");
    for r in &metrics.rows {
        let Some(k) = tick_col.and_then(|c| r.get(c)).and_then(|v| v.parse::<u64>().ok()) else { continue };
        topics.entry("/metrics".into()).or_default().push((at(k, dt), metrics_msg(&metrics.header, r).to_string()));
    }
    if let Ok(text) = read(&run.join("events.jsonl")) {
        for l in text.lines().filter(|l| !l.is_empty()) {
            // A line that is not an event (a foreign or truncated file) is left out.
            let Ok(ev) = serde_json::from_str::<Event>(l) else { continue };
            let ns = ev.tick().map_or(0, |k| at(k, dt));
            topics.entry("/events".into()).or_default().push((ns, log_msg(ns, &ev, l).to_string()));
        }
    }
    scenes(run, &sc, &mut topics, seen);
    write(out, &topics)
}

/// What the scene needs of the rows, per tick.
#[derive(Default)]
struct Seen {
    uavs: BTreeMap<u64, Vec<Value>>,
    goals: BTreeMap<u64, Vec<[f64; 3]>>,
    targets: BTreeMap<u64, Vec<[f64; 2]>>,
    sensors: BTreeMap<u64, Vec<(u64, [f64; 2])>>,
    truth: BTreeMap<u64, [f64; 2]>,
}

/// ticks.csv's UAV and target rows: `/uav/<i>/state` and `/target/<j>/state`.
fn uav_rows(ticks: &Csv, dt: f64, topics: &mut BTreeMap<String, Messages>, seen: &mut Seen) {
    let col = |name: &str| ticks.col(name);
    let (tick, t, agent) = (col("tick"), col("t"), col("agent"));
    for r in &ticks.rows {
        let cell = |c: Option<usize>| c.and_then(|c| r.get(c)).map(String::as_str).unwrap_or("");
        let Ok(k) = cell(tick).parse::<u64>() else { continue };
        let who = cell(agent);
        if let Some(i) = who.strip_prefix("uav-") {
            let Ok(id) = i.parse::<u64>() else { continue };
            let f = |name: &str| num(cell(col(name)));
            let nbrs: Vec<u64> = cell(col("neighbours")).split(';').filter_map(|x| x.parse().ok()).collect();
            let vals = ["x", "y", "v", "heading", "f", "phi", "goal_x", "goal_y"].map(f);
            let mut m = uav_msg(k, id, num(cell(t)), vals, &nbrs);
            // a 3D run's altitude, climb rate and goal altitude
            for name in ["z", "climb", "goal_z"].into_iter().filter(|n| col(n).is_some()) {
                m[name] = f(name);
            }
            if let (Some(gx), Some(gy)) = (m["goal_x"].as_f64(), m["goal_y"].as_f64()) {
                seen.goals.entry(k).or_default().push([gx, gy, m["goal_z"].as_f64().unwrap_or(0.0)]);
            }
            topics.entry(format!("/uav/{i}/state")).or_default().push((at(k, dt), m.to_string()));
            seen.uavs.entry(k).or_default().push(m);
        } else if let Some(j) = who.strip_prefix("target-") {
            // target rows: x, y, then speed and heading in the v and heading columns
            let f = |name: &str| num(cell(col(name)));
            let m = target_msg(k, num(cell(t)), [f("x"), f("y"), f("v"), f("heading")]);
            if let (Some(x), Some(y)) = (m["x"].as_f64(), m["y"].as_f64()) {
                seen.targets.entry(k).or_default().push([x, y]);
            }
            topics.entry(format!("/target/{j}/state")).or_default().push((at(k, dt), m.to_string()));
        }
    }
}

/// fusion.jsonl's lines: `/sensor/<i>/estimate`.
fn sensor_rows(run: &Path, dt: f64, topics: &mut BTreeMap<String, Messages>, seen: &mut Seen) -> Result<()> {
    let Ok(text) = read(&run.join("fusion.jsonl")) else { return Ok(()) };
    for l in text.lines().filter(|l| !l.is_empty()) {
        let v: Value = serde_json::from_str(l).with_context(|| format!("{}", run.join("fusion.jsonl").display()))?;
        let (Some(k), Some(i)) = (v["tick"].as_u64(), v["sensor"].as_u64()) else { continue };
        let m = sensor_msg(k, &v["x_hat"], &v["P"], &v["z"], &v["truth"]);
        if let (Some(x), Some(y)) = (v["truth"][0].as_f64(), v["truth"][1].as_f64()) {
            seen.truth.insert(k, [x, y]);
        }
        if let (Some(x), Some(y)) = (v["x_hat"][0].as_f64(), v["x_hat"][1].as_f64()) {
            seen.sensors.entry(k).or_default().push((i, [x, y]));
        }
        topics.entry(format!("/sensor/{i}/estimate")).or_default().push((at(k, dt), m.to_string()));
    }
    Ok(())
}

/// The scene: one update per tick of the UAVs (or the sensors).
fn scenes(run: &Path, sc: &Scenario, topics: &mut BTreeMap<String, Messages>, mut seen: Seen) {
    let dt = sc.dt;
    let positions = sc.sensor_positions();
    let edges = graph_edges(run);
    let obstacles = obstacle_outlines(sc);
    let all_ticks: Vec<u64> = match sc.agents_kind() {
        Agents::Uavs(_) => seen.uavs.keys().copied().collect(),
        Agents::Sensors(_) => seen.truth.keys().copied().collect(),
    };
    let mut trail: BTreeMap<u64, Vec<[f64; 2]>> = BTreeMap::new();
    for k in all_ticks {
        // Each tick's UAV messages are needed for its scene only.
        let uavs = seen.uavs.remove(&k).unwrap_or_default();
        for u in &uavs {
            if let (Some(id), Some(x), Some(y)) = (u["id"].as_u64(), u["x"].as_f64(), u["y"].as_f64()) {
                let tr = trail.entry(id).or_default();
                tr.push([x, y]);
                if tr.len() > TRAIL {
                    tr.remove(0);
                }
            }
        }
        let scene = scene(
            k,
            dt,
            &uavs,
            seen.goals.get(&k),
            seen.targets.get(&k),
            &positions,
            &edges,
            &obstacles,
            &seen.sensors,
            seen.truth.get(&k),
            &trail,
        );
        topics.entry("/scene".into()).or_default().push((at(k, dt), scene.to_string()));
    }
}

/// The obstacles' outlines, for the scene (a circle as 72 points).
pub(crate) fn obstacle_outlines(sc: &Scenario) -> Vec<Vec<[f64; 2]>> {
    sc.flight().map(|f| f.world().obstacles().iter().map(|o| o.outline(72)).collect()).unwrap_or_default()
}

/// How many past positions a UAV's trail in the scene shows.
pub(crate) const TRAIL: usize = 20;

/// A `/uav/<i>/state` message: x, y, v, heading, f, phi, goal_x, goal_y in that order.
pub(crate) fn uav_msg(k: u64, id: u64, t: Value, v: [Value; 8], neighbours: &[u64]) -> Value {
    let [x, y, speed, heading, f, phi, gx, gy] = v;
    json!({
        "tick": k, "id": id, "t": t, "x": x, "y": y, "v": speed, "heading": heading,
        "f": f, "phi": phi, "goal_x": gx, "goal_y": gy, "neighbours": neighbours,
    })
}

/// A `/target/<j>/state` message: x, y, speed, heading.
pub(crate) fn target_msg(k: u64, t: Value, v: [Value; 4]) -> Value {
    let [x, y, speed, heading] = v;
    json!({"tick": k, "t": t, "x": x, "y": y, "speed": speed, "heading": heading})
}

/// A `/sensor/<i>/estimate` message.
pub(crate) fn sensor_msg(k: u64, x_hat: &Value, p: &Value, z: &Value, truth: &Value) -> Value {
    json!({"tick": k, "x_hat": x_hat, "P": p, "z": z, "truth": truth})
}

/// A `/metrics` message: a metrics.csv row under its header's names.
pub(crate) fn metrics_msg<S: AsRef<str>>(header: &[String], row: &[S]) -> Value {
    Value::Object(header.iter().zip(row).map(|(h, v)| (h.clone(), num(v.as_ref()))).collect())
}

/// An `/events` message: one events.jsonl line `line` (parsed: `ev`) as a `foxglove.Log`.
pub(crate) fn log_msg(ns: u64, ev: &Event, line: &str) -> Value {
    // foxglove.Log's levels: 2 INFO, 3 WARNING.
    let level = match ev.level() {
        Level::Info => 2,
        Level::Warning => 3,
    };
    let name = ev.name();
    json!({
        "timestamp": {"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000},
        "level": level, "message": line, "name": name, "file": "events.jsonl", "line": 0,
    })
}

fn graph_edges(run: &Path) -> Vec<(usize, usize)> {
    let Ok(text) = read(&run.join("graph.json")) else { return vec![] };
    let Ok(v) = serde_json::from_str::<Value>(&text) else { return vec![] };
    v["edges"]
        .as_array()
        .map(|a| a.iter().filter_map(|e| Some((e.get(0)?.as_u64()? as usize, e.get(1)?.as_u64()? as usize))).collect())
        .unwrap_or_default()
}

fn point(p: [f64; 2]) -> Value {
    json!({"x": p[0], "y": p[1], "z": 0.0})
}

fn point3(p: [f64; 3]) -> Value {
    json!({"x": p[0], "y": p[1], "z": p[2]})
}

fn pose(p: [f64; 2]) -> Value {
    json!({"position": point(p), "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}})
}

fn color(r: f64, g: f64, b: f64) -> Value {
    json!({"r": r, "g": g, "b": b, "a": 1.0})
}

/// One tick's `foxglove.SceneUpdate`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn scene(
    k: u64,
    dt: f64,
    uavs: &[Value],
    goals: Option<&Vec<[f64; 3]>>,
    targets: Option<&Vec<[f64; 2]>>,
    sensors: &[[f64; 2]],
    edges: &[(usize, usize)],
    obstacles: &[Vec<[f64; 2]>],
    estimates: &BTreeMap<u64, Vec<(u64, [f64; 2])>>,
    truth: Option<&[f64; 2]>,
    trails: &BTreeMap<u64, Vec<[f64; 2]>>,
) -> Value {
    let ns = at(k, dt);
    let stamp = json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000});
    let sphere = |p: [f64; 2], size: f64, c: Value| json!({"pose": pose(p), "size": {"x": size, "y": size, "z": size}, "color": c});
    let mut spheres: Vec<Value> = vec![];
    // a UAV at its altitude (a 3D run's messages carry z)
    let sphere3 = |p: [f64; 3], size: f64, c: Value| {
        json!({"pose": {"position": point3(p), "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
               "size": {"x": size, "y": size, "z": size}, "color": c})
    };
    for u in uavs {
        if let (Some(x), Some(y)) = (u["x"].as_f64(), u["y"].as_f64()) {
            match u["z"].as_f64() {
                Some(z) => spheres.push(sphere3([x, y, z], 4.0, color(0.12, 0.47, 0.71))),
                None => spheres.push(sphere([x, y], 4.0, color(0.12, 0.47, 0.71))),
            }
        }
    }
    for t in targets.into_iter().flatten() {
        spheres.push(sphere(*t, 5.0, color(0.84, 0.15, 0.16)));
    }
    if let Some(t) = truth {
        spheres.push(sphere(*t, 5.0, color(0.84, 0.15, 0.16)));
    }
    for (_, e) in estimates.get(&k).into_iter().flatten() {
        spheres.push(sphere(*e, 2.0, color(1.0, 0.5, 0.05)));
    }
    let cubes: Vec<Value> = goals
        .into_iter()
        .flatten()
        .map(|g| {
            let pose = json!({"position": point3(*g), "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}});
            json!({"pose": pose, "size": {"x": 2.0, "y": 2.0, "z": 2.0}, "color": color(0.17, 0.63, 0.17)})
        })
        .chain(sensors.iter().map(
            |s| json!({"pose": pose(*s), "size": {"x": 6.0, "y": 6.0, "z": 6.0}, "color": color(0.58, 0.4, 0.74)}),
        ))
        .collect();
    let line = |kind: u8, pts: Vec<Value>, c: Value| {
        json!({"type": kind, "pose": pose([0.0, 0.0]), "thickness": 1.0, "scale_invariant": false,
               "points": pts, "color": c, "colors": [], "indices": []})
    };
    let mut lines: Vec<Value> = vec![];
    // graph edges between the sensors (LINE_LIST = 2); the UAVs' optimisation partners
    let edge_pts: Vec<Value> = edges
        .iter()
        .filter(|(a, b)| *a < sensors.len() && *b < sensors.len())
        .flat_map(|(a, b)| [point(sensors[*a]), point(sensors[*b])])
        .collect();
    if !edge_pts.is_empty() {
        lines.push(line(2, edge_pts, color(0.5, 0.5, 0.5)));
    }
    let by_id: BTreeMap<u64, [f64; 2]> =
        uavs.iter().filter_map(|u| Some((u["id"].as_u64()?, [u["x"].as_f64()?, u["y"].as_f64()?]))).collect();
    let mut partner_pts = vec![];
    for u in uavs {
        let Some(me) = u["id"].as_u64().and_then(|i| by_id.get(&i)) else { continue };
        for n in u["neighbours"].as_array().into_iter().flatten().filter_map(Value::as_u64) {
            if let Some(p) = by_id.get(&n) {
                partner_pts.extend([point(*me), point(*p)]);
            }
        }
    }
    if !partner_pts.is_empty() {
        lines.push(line(2, partner_pts, color(0.6, 0.6, 0.6)));
    }
    // the obstacles' outlines (LINE_LOOP = 1)
    for o in obstacles {
        lines.push(line(1, o.iter().map(|p| point(*p)).collect(), color(0.15, 0.15, 0.15)));
    }
    // trails (LINE_STRIP = 0)
    for tr in trails.values().filter(|t| t.len() > 1) {
        lines.push(line(0, tr.iter().map(|p| point(*p)).collect(), color(0.12, 0.47, 0.71)));
    }
    json!({
        "deletions": [],
        "entities": [{
            "timestamp": stamp, "frame_id": "world", "id": "swarm", "lifetime": {"sec": 0, "nsec": 0},
            "frame_locked": false, "metadata": [], "arrows": [], "cubes": cubes, "spheres": spheres,
            "cylinders": [], "lines": lines, "triangles": [], "texts": [], "models": [],
        }],
    })
}

/// A JSON Schema for a channel's messages: its fields' types, as far as a viewer needs them.
pub(crate) fn schema_of(topic: &str) -> (&'static str, Value) {
    let obj = |props: Value| json!({"type": "object", "properties": props});
    let n = json!({"type": "number"});
    if topic == "/scene" {
        ("foxglove.SceneUpdate", obj(json!({"deletions": {"type": "array"}, "entities": {"type": "array"}})))
    } else if topic == "/events" {
        let props = json!({"timestamp": {"type": "object"}, "level": {"type": "integer"}, "message": {"type": "string"},
                           "name": {"type": "string"}, "file": {"type": "string"}, "line": {"type": "integer"}});
        ("foxglove.Log", obj(props))
    } else if topic == "/metrics" {
        ("decswarm.Metrics", json!({"type": "object", "additionalProperties": {"type": ["number", "null"]}}))
    } else if topic.starts_with("/uav/") {
        let props = json!({"tick": {"type": "integer"}, "id": {"type": "integer"}, "t": n, "x": n, "y": n, "v": n, "heading": n, "f": n, "phi": n,
                           "goal_x": n, "goal_y": n, "neighbours": {"type": "array", "items": {"type": "integer"}}});
        ("decswarm.UavState", obj(props))
    } else if topic.starts_with("/target/") {
        let props = json!({"tick": {"type": "integer"}, "t": n, "x": n, "y": n, "speed": n, "heading": n});
        ("decswarm.TargetState", obj(props))
    } else {
        let arr = json!({"type": "array", "items": {"type": "number"}});
        let props = json!({"tick": {"type": "integer"}, "x_hat": arr, "P": arr, "z": {"type": ["array", "null"]}, "truth": arr});
        ("decswarm.SensorEstimate", obj(props))
    }
}

/// Writes every channel's messages, in log-time order (ties: channel order), to `out`.
fn write(out: &Path, topics: &BTreeMap<String, Messages>) -> Result<usize> {
    let file = decswarm_plot::output::create(out).with_context(|| format!("cannot write {}", out.display()))?;
    let mut w = mcap::WriteOptions::new()
        .compression(None)
        .profile("")
        .create(BufWriter::new(file))
        .with_context(|| format!("cannot write {}", out.display()))?;
    let mut schemas: BTreeMap<&'static str, u16> = BTreeMap::new();
    let mut channels: Vec<(u16, &Messages)> = vec![];
    for (topic, msgs) in topics {
        let (name, schema) = schema_of(topic);
        let sid = match schemas.get(name) {
            Some(&id) => id,
            None => {
                let id = w.add_schema(name, "jsonschema", schema.to_string().as_bytes())?;
                schemas.insert(name, id);
                id
            }
        };
        let cid = w.add_channel(sid, topic, "json", &BTreeMap::new())?;
        channels.push((cid, msgs));
    }
    // Merge by log time so that readers that stream in order see the run in order.
    let mut all: Vec<(u64, u16, u32, &String)> = vec![];
    for (cid, msgs) in &channels {
        for (seq, (t, v)) in msgs.iter().enumerate() {
            all.push((*t, *cid, seq as u32, v));
        }
    }
    all.sort_by_key(|(t, c, s, _)| (*t, *c, *s));
    for (t, cid, seq, v) in &all {
        let header = mcap::records::MessageHeader { channel_id: *cid, sequence: *seq, log_time: *t, publish_time: *t };
        w.write_to_known_channel(&header, v.as_bytes())?;
    }
    w.finish()?;
    Ok(all.len())
}
