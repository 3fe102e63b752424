//! The run's files. Only the orchestrator formats them: the world sends typed rows. Every
//! row is flushed as it is written, so an interrupted run keeps what it did.
//!
//! `ticks.csv` keeps its own fixed-precision formatting (6 decimals for states and
//! controls, 3 for times and goals), which makes it byte-reproducible.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use decswarm_core::ids::AgentId;
use decswarm_mission::scenario::{Agents, Scenario};
use decswarm_mission::Death;
use decswarm_mission::{figure_columns, metric_columns};
use decswarm_proto::{Event, MissionTick, SensorTick, TargetRow, TrackRow, UavRow, UavTick};
use serde_json::json;

use super::summary::Stats;

pub struct Outputs {
    ticks: BufWriter<File>,
    metrics: BufWriter<File>,
    pub events: BufWriter<File>,
    /// `fusion.jsonl` (fusion) or `tracking.jsonl` (tracking).
    fusion: Option<BufWriter<File>>,
    /// Its name.
    fusion_name: &'static str,
    /// `wind.csv`, when the scenario has wind.
    wind: Option<BufWriter<File>>,
    /// The figure columns of metrics.csv, each with the index of its value in the run's
    /// figures (None: another mission's).
    figures: Vec<(&'static str, Option<usize>)>,
    dt: f64,
    dir: PathBuf,
    /// `--foxglove`: every row and event written is also served live.
    pub live: Option<super::live::Live>,
    /// The scenario has obstacles: metrics.csv has their column.
    obstacles: bool,
    /// A 3D run: ticks.csv has the altitude columns.
    three_d: bool,
}

/// An error writing one of the run's files, naming it (built only when there is one).
fn named(e: std::io::Error, dir: &Path, file: &str) -> std::io::Error {
    std::io::Error::new(e.kind(), format!("cannot write {}: {e}", dir.join(file).display()))
}

const UAV_HEADER: &str = "tick,t,agent,x,y,v,heading,f,phi,goal_x,goal_y,neighbours";
/// A 3D run's: the altitude, the climb rate and the goal's altitude beside their plane's.
const UAV_HEADER_3D: &str = "tick,t,agent,x,y,z,v,heading,f,phi,climb,goal_x,goal_y,goal_z,neighbours";
const WIND_HEADER: &str = "tick,t,wind_x,wind_y";
const SENSOR_HEADER: &str = "tick,t,agent,truth_x,truth_y,est_x,est_y,p_xx,p_yy";
/// metrics.csv's columns before the missions' figures.
const METRICS_FIRST: &str = "tick,t,live_uavs,min_pair_m,min_pass_m,mean_pair_m";
/// And after them. Wall-clock columns are last: everything before them is reproducible.
const METRICS_LAST: &str = "deadline_misses,safety_interventions,t_c_ms_mean,t_c_ms_max,t_c_cpu_ms_mean,t_c_cpu_ms_max";

/// metrics.csv's column after the separation's, when the scenario has obstacles.
const METRICS_OBSTACLES: &str = "min_obstacle_m";

/// metrics.csv's header: every mission's figure columns between the common ones, and the
/// obstacle clearance after the separation's in a scenario with obstacles.
pub fn metrics_header(obstacles: bool) -> String {
    let mut cols = vec![METRICS_FIRST];
    if obstacles {
        cols.push(METRICS_OBSTACLES);
    }
    cols.extend(metric_columns());
    cols.push(METRICS_LAST);
    cols.join(",")
}

/// One tick's report, as the world sent it.
pub struct TickReport<'a> {
    pub tick: u64,
    pub t: f64,
    pub mission: &'a MissionTick,
    pub solve_us: &'a [f64],
    pub cpu_us: &'a [f64],
    /// How many of the tick's control computations stopped at the iteration cap.
    pub capped: u32,
    pub deadline_misses: u32,
}

impl Outputs {
    /// Creates the files of a run in `out` (which exists), with their headers.
    pub fn create(out: &Path, sc: &Scenario, edges: &[(u32, u32)]) -> std::io::Result<Outputs> {
        decswarm_plot::output::write(&out.join("scenario.toml"), sc.to_toml())?;
        let mut ticks = BufWriter::new(decswarm_plot::output::create(&out.join("ticks.csv"))?);
        let fusion_name =
            if sc.kind() == decswarm_mission::Mission::Fusion { "fusion.jsonl" } else { "tracking.jsonl" };
        let fusion = match sc.agents_kind() {
            Agents::Uavs(m) => {
                writeln!(ticks, "{}", if m.three_d() { UAV_HEADER_3D } else { UAV_HEADER })?;
                match m.tracking() {
                    Some(_) => Some(BufWriter::new(decswarm_plot::output::create(&out.join("tracking.jsonl"))?)),
                    None => None,
                }
            }
            Agents::Sensors(f) => {
                writeln!(ticks, "{SENSOR_HEADER}")?;
                let edges: Vec<[u32; 2]> = edges.iter().map(|&(a, b)| [a, b]).collect();
                let mut graph = json!({"n": f.fusion.sensors, "edges": edges});
                // A switching graph: each graph of the run with its first tick.
                if f.fusion.switch_every.is_some() {
                    let graphs = f.graphs(sc.seed, sc.max_ticks).map_err(|e| std::io::Error::other(e.to_string()))?;
                    graph["graphs"] = graphs
                        .iter()
                        .map(|(first, g)| json!({"first_tick": first, "edges": g.edges()}))
                        .collect::<Vec<_>>()
                        .into();
                }
                decswarm_plot::output::write(&out.join("graph.json"), graph.to_string())?;
                Some(BufWriter::new(decswarm_plot::output::create(&out.join("fusion.jsonl"))?))
            }
        };
        ticks.flush()?;
        let wind = match sc.flight().filter(|f| f.world().wind.on()) {
            Some(_) => {
                let mut w = BufWriter::new(decswarm_plot::output::create(&out.join("wind.csv"))?);
                writeln!(w, "{WIND_HEADER}")?;
                w.flush()?;
                Some(w)
            }
            None => None,
        };
        let events = BufWriter::new(decswarm_plot::output::create(&out.join("events.jsonl"))?);
        let mut metrics = BufWriter::new(decswarm_plot::output::create(&out.join("metrics.csv"))?);
        let obstacles = has_obstacles(sc);
        writeln!(metrics, "{}", metrics_header(obstacles))?;
        metrics.flush()?;
        let figures = figure_columns(sc.kind());
        let dir = out.to_path_buf();
        let three_d = sc.flight().is_some_and(|f| f.mission.three_d());
        Ok(Outputs {
            ticks,
            metrics,
            events,
            fusion,
            fusion_name,
            wind,
            figures,
            dt: sc.dt,
            dir,
            live: None,
            obstacles,
            three_d,
        })
    }

    /// One line of `events.jsonl`, flushed.
    pub fn event(&mut self, ev: &Event) -> std::io::Result<()> {
        let value = serde_json::to_value(ev).expect("an event always serializes");
        let line = cut_strings(&value).to_string();
        let written = writeln!(self.events, "{line}")
            .and_then(|()| self.events.flush())
            .map_err(|e| named(e, &self.dir, "events.jsonl"));
        if let Some(live) = self.live.as_mut() {
            live.event(ev, &line);
        }
        written
    }

    /// One death: a line in events.jsonl and an entry of the summary's `deaths`, with the
    /// detection latency when the death followed a kill the orchestrator sent.
    pub fn death(&mut self, who: AgentId, tick: u64, wall_s: f64, latency: Option<f64>) -> std::io::Result<Death> {
        self.event(&Event::Death { agent: who, tick, wall_s, detection_latency_s: latency })?;
        Ok(Death { id: who, tick, detection_latency_s: latency })
    }

    /// Writes one tick: its ticks.csv rows, its fusion.jsonl lines, its metrics.csv row and
    /// a deadline-miss event; and adds it to the run's figures.
    pub fn tick(&mut self, r: &TickReport, st: &mut Stats) -> std::io::Result<()> {
        self.rows(r)?;
        if let Some(live) = self.live.as_mut() {
            live.tick(r);
        }
        self.metrics_row(r).map_err(|e| named(e, &self.dir, "metrics.csv"))?;
        st.add(r);
        if r.deadline_misses > 0 {
            self.event(&Event::DeadlineMiss { tick: r.tick, count: r.deadline_misses })?;
        }
        let overridden = match r.mission {
            MissionTick::Uavs(u) => &u.overridden[..],
            MissionTick::Sensors(_) => &[],
        };
        if !overridden.is_empty() {
            let uavs = overridden.iter().map(|&i| AgentId::uav(i as usize)).collect();
            self.event(&Event::Safety { tick: r.tick, uavs })?;
        }
        if let MissionTick::Uavs(UavTick { obstacles: Some(o), .. }) = r.mission {
            for c in &o.contacts {
                let (uav, obstacle, clearance_m) = (AgentId::uav(c.uav as usize), c.obstacle, c.clearance_m);
                self.event(&Event::ObstacleContact { tick: r.tick, uav, obstacle, clearance_m })?;
            }
        }
        Ok(())
    }

    /// The tick's rows of ticks.csv, tracking.jsonl or fusion.jsonl, and wind.csv; an
    /// error names the file it came from.
    fn rows(&mut self, r: &TickReport) -> std::io::Result<()> {
        let (k, row_t) = (r.tick, r.tick as f64 * self.dt);
        let (dir, fusion) = (self.dir.clone(), self.fusion_name);
        let ticks_err = |e| named(e, &dir, "ticks.csv");
        let fusion_err = |e| named(e, &dir, fusion);
        match r.mission {
            MissionTick::Uavs(u) => {
                self.uav_rows(k, row_t, &u.uavs).map_err(ticks_err)?;
                self.target_rows(k, row_t, &u.targets).map_err(ticks_err)?;
                self.track_lines(k, &u.tracks).map_err(fusion_err)?;
                if let (Some(f), Some([wx, wy])) = (self.wind.as_mut(), u.wind) {
                    writeln!(f, "{k},{row_t:.3},{wx:.6},{wy:.6}")
                        .and_then(|()| f.flush())
                        .map_err(|e| named(e, &dir, "wind.csv"))?;
                }
            }
            MissionTick::Sensors(s) => {
                self.sensor_rows(k, row_t, s).map_err(ticks_err)?;
                self.sensor_lines(k, s).map_err(fusion_err)?;
            }
        }
        self.ticks.flush().map_err(ticks_err)?;
        if let Some(f) = self.fusion.as_mut() {
            f.flush().map_err(fusion_err)?;
        }
        Ok(())
    }

    fn uav_rows(&mut self, k: u64, t: f64, uavs: &[UavRow]) -> std::io::Result<()> {
        for u in uavs {
            let ([x, y, v, h, z], [f, phi, c], [gx, gy, gz]) = (u.state, u.control, u.goal);
            let nbrs: Vec<String> = u.neighbours.iter().map(|j| j.to_string()).collect();
            let (id, nbrs) = (AgentId::uav(u.id as usize), nbrs.join(";"));
            if self.three_d {
                writeln!(
                    self.ticks,
                    "{k},{t:.3},{id},{x:.6},{y:.6},{z:.6},{v:.6},{h:.6},{f:.6},{phi:.6},{c:.6},{gx:.3},{gy:.3},{gz:.3},{nbrs}"
                )?;
            } else {
                writeln!(
                    self.ticks,
                    "{k},{t:.3},{id},{x:.6},{y:.6},{v:.6},{h:.6},{f:.6},{phi:.6},{gx:.3},{gy:.3},{nbrs}"
                )?;
            }
        }
        Ok(())
    }

    fn target_rows(&mut self, k: u64, t: f64, targets: &[TargetRow]) -> std::io::Result<()> {
        for g in targets {
            let ([x, y], j) = (g.pos, g.id);
            writeln!(self.ticks, "{k},{t:.3},target-{j},{x:.6},{y:.6},{:.6},{:.6},,,,,", g.speed, g.heading)?;
        }
        Ok(())
    }

    /// `tracking.jsonl`: one line per (tracker, target) filter of the tick.
    fn track_lines(&mut self, k: u64, tracks: &[TrackRow]) -> std::io::Result<()> {
        let Some(f) = self.fusion.as_mut() else { return Ok(()) };
        for t in tracks {
            let r = &t.record;
            let line = json!({
                "tick": k, "tracker": t.tracker, "target": r.target,
                "x_prior": r.x_prior, "P_prior": r.p_prior, "z": r.z, "R": r.r,
                "x_hat": r.x, "P": r.p, "truth": t.truth,
            });
            writeln!(f, "{line}")?;
        }
        Ok(())
    }

    /// Fusion rows; `MissionTick::valid` made sure every estimate has the truth's dimension.
    fn sensor_rows(&mut self, k: u64, t: f64, tick: &SensorTick) -> std::io::Result<()> {
        let truth = &tick.truth;
        let dim = truth.len();
        for s in &tick.sensors {
            let id = AgentId::sensor(s.id as usize);
            let (tx, ty, ex, ey) = (truth[0], truth[1], s.x_hat[0], s.x_hat[1]);
            let (pxx, pyy) = (s.p[0], s.p[dim + 1]);
            writeln!(self.ticks, "{k},{t:.3},{id},{tx:.6},{ty:.6},{ex:.6},{ey:.6},{pxx:.6},{pyy:.6}")?;
        }
        Ok(())
    }

    /// fusion.jsonl: one line per sensor of the tick.
    fn sensor_lines(&mut self, k: u64, tick: &SensorTick) -> std::io::Result<()> {
        let Some(f) = self.fusion.as_mut() else { return Ok(()) };
        let truth = &tick.truth;
        for s in &tick.sensors {
            let line =
                json!({"tick": k, "sensor": s.id, "z": s.z, "R": s.r, "x_hat": s.x_hat, "P": s.p, "truth": truth});
            writeln!(f, "{line}")?;
        }
        Ok(())
    }

    /// metrics.csv: the common figures, and the mission's, empty where it has none.
    fn metrics_row(&mut self, r: &TickReport) -> std::io::Result<()> {
        let cell = |v: Option<f64>| v.filter(|x| x.is_finite()).map(|x| format!("{x:.6}")).unwrap_or_default();
        let (live, sep, safety, clear) = match r.mission {
            MissionTick::Uavs(u) => {
                (u.uavs.len().to_string(), u.separation, u.overridden.len().to_string(), u.obstacles.as_ref())
            }
            MissionTick::Sensors(_) => (String::new(), None, String::new(), None),
        };
        let own = r.mission.figures();
        let figures = self.figures.iter().map(|&(_, i)| cell(i.and_then(|i| own.get(i).copied().flatten())));
        let (t_c_mean, t_c_max) = mean_max_ms(r.solve_us);
        let (cpu_mean, cpu_max) = mean_max_ms(r.cpu_us);
        let mut cells = vec![
            r.tick.to_string(),
            format!("{:.3}", r.t),
            live,
            cell(sep.map(|s| s.min_m)),
            cell(sep.map(|s| s.min_segment_m)),
            cell(sep.map(|s| s.mean_m)),
        ];
        if self.obstacles {
            cells.push(cell(clear.map(|o| o.min_m)));
        }
        cells.extend(figures);
        cells.extend([
            r.deadline_misses.to_string(),
            safety,
            cell(t_c_mean),
            cell(t_c_max),
            cell(cpu_mean),
            cell(cpu_max),
        ]);
        let line = cells.join(",");
        if let Some(l) = self.live.as_mut() {
            l.metrics(r.tick, &line);
        }
        writeln!(self.metrics, "{line}")?;
        self.metrics.flush()
    }

    pub fn flush(&mut self) -> std::io::Result<()> {
        self.ticks.flush()?;
        self.events.flush()
    }
}

/// Whether the scenario's UAVs fly among obstacles.
pub fn has_obstacles(sc: &Scenario) -> bool {
    sc.flight().is_some_and(|f| !f.world().obstacles.is_empty())
}

/// The longest string an `events.jsonl` value keeps, in characters: a message quoted from
/// the wire (an error, a name) never makes a line grow without bound.
const MAX_EVENT_STRING: usize = 256;

/// The mean and the largest of a tick's timings in µs, in ms (None when there are none).
fn mean_max_ms(us: &[f64]) -> (Option<f64>, Option<f64>) {
    let mean = (!us.is_empty()).then(|| us.iter().sum::<f64>() / us.len() as f64 / 1e3);
    (mean, us.iter().copied().reduce(f64::max).map(|u| u / 1e3))
}

/// The event as it is written: itself when no string in it is too long (every event but a
/// pathological one), a copy with the long ones cut otherwise.
fn cut_strings(ev: &serde_json::Value) -> std::borrow::Cow<'_, serde_json::Value> {
    fn too_long(v: &serde_json::Value) -> bool {
        match v {
            serde_json::Value::String(s) => s.chars().count() > MAX_EVENT_STRING,
            serde_json::Value::Array(a) => a.iter().any(too_long),
            serde_json::Value::Object(m) => m.values().any(too_long),
            _ => false,
        }
    }
    if !too_long(ev) {
        return std::borrow::Cow::Borrowed(ev);
    }
    let mut ev = ev.clone();
    truncate_strings(&mut ev);
    std::borrow::Cow::Owned(ev)
}

fn truncate_strings(v: &mut serde_json::Value) {
    match v {
        serde_json::Value::String(s) if s.chars().count() > MAX_EVENT_STRING => {
            let cut: String = s.chars().take(MAX_EVENT_STRING).collect();
            *s = format!("{cut}…");
        }
        serde_json::Value::Array(a) => a.iter_mut().for_each(truncate_strings),
        serde_json::Value::Object(m) => m.values_mut().for_each(truncate_strings),
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn event_strings_are_cut_to_a_bound() {
        let short = serde_json::json!({"event": "death", "agent": "uav-3"});
        assert!(matches!(super::cut_strings(&short), std::borrow::Cow::Borrowed(_)), "no copy when nothing is long");
        let long = serde_json::json!({"error": "x".repeat(300)});
        assert_eq!(super::cut_strings(&long)["error"].as_str().unwrap().chars().count(), super::MAX_EVENT_STRING + 1);
        let mut v = serde_json::json!({"error": "x".repeat(10_000), "list": ["y".repeat(300), "short"]});
        super::truncate_strings(&mut v);
        assert_eq!(v["error"].as_str().unwrap().chars().count(), super::MAX_EVENT_STRING + 1);
        assert_eq!(v["list"][0].as_str().unwrap().chars().count(), super::MAX_EVENT_STRING + 1);
        assert_eq!(v["list"][1], "short");
    }
}
