//! The run's figures as ticks arrive, and `summary.json` at the end.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;
use std::time::Instant;

use decswarm_core::ids::EndReason;
use decswarm_mission::scenario::Scenario;
use decswarm_mission::{CpuSplit, Death, Summary};
use decswarm_proto::{ErrorReport, MissionTick};

use super::outputs::TickReport;

/// What the ticks add up to.
pub struct Stats {
    pub ticks: u64,
    solve_us: Vec<f64>,
    cpu_us: Vec<f64>,
    t_f: Option<f64>,
    min_pair: f64,
    min_segment: f64,
    /// The least obstacle clearance over the ticks that had obstacles.
    min_obstacle: Option<f64>,
    mean_pair_sum: f64,
    mean_pair_n: u64,
    /// figures[i]: the values of the mission's figure i over the ticks that had one.
    figures: Vec<Vec<f64>>,
    misses: u64,
    /// Control computations that stopped at the iteration cap.
    capped: u64,
    interventions: u64,
    /// Goal inputs applied and refused.
    pub goals_applied: u64,
    pub goals_refused: u64,
    pub first_tick_at: Option<Instant>,
}

impl Default for Stats {
    fn default() -> Self {
        Stats {
            ticks: 0,
            solve_us: vec![],
            cpu_us: vec![],
            t_f: None,
            min_pair: f64::INFINITY,
            min_segment: f64::INFINITY,
            min_obstacle: None,
            mean_pair_sum: 0.0,
            mean_pair_n: 0,
            figures: vec![],
            misses: 0,
            capped: 0,
            interventions: 0,
            goals_applied: 0,
            goals_refused: 0,
            first_tick_at: None,
        }
    }
}

fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

fn percentile(v: &[f64], q: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    Some(s[((s.len() - 1) as f64 * q).round() as usize])
}

impl Stats {
    pub fn add(&mut self, r: &TickReport) {
        self.first_tick_at.get_or_insert_with(Instant::now);
        self.ticks = r.tick + 1;
        self.solve_us.extend_from_slice(r.solve_us);
        self.cpu_us.extend_from_slice(r.cpu_us);
        self.misses += r.deadline_misses as u64;
        self.capped += r.capped as u64;
        let sep = match r.mission {
            MissionTick::Uavs(u) => {
                self.interventions += u.overridden.len() as u64;
                if u.arrived && self.t_f.is_none() {
                    self.t_f = Some(r.t);
                }
                if let Some(o) = u.obstacles.as_ref().filter(|o| o.min_m.is_finite()) {
                    self.min_obstacle = Some(self.min_obstacle.map_or(o.min_m, |m: f64| m.min(o.min_m)));
                }
                u.separation
            }
            MissionTick::Sensors(_) => None,
        };
        let figures = r.mission.figures();
        if self.figures.len() < figures.len() {
            self.figures.resize(figures.len(), vec![]);
        }
        for (all, v) in self.figures.iter_mut().zip(figures) {
            all.extend(*v);
        }
        if let Some(s) = sep {
            if s.min_m.is_finite() {
                self.min_pair = self.min_pair.min(s.min_m);
            }
            if s.min_segment_m.is_finite() {
                self.min_segment = self.min_segment.min(s.min_segment_m);
            }
            if s.mean_m.is_finite() {
                self.mean_pair_sum += s.mean_m;
                self.mean_pair_n += 1;
            }
        }
    }
}

/// How the run went, besides its ticks.
pub struct Ending {
    pub run_id: String,
    pub endpoint: String,
    pub reason: EndReason,
    pub interrupted: bool,
    pub deaths: Vec<Death>,
    /// Dropped messages: the orchestrator's own, and each process's latest report.
    pub own_errors: ErrorReport,
    pub agent_errors: BTreeMap<String, ErrorReport>,
    pub startup_s: f64,
    pub t_f_lower_bound_s: Option<f64>,
    /// From the start message to the end of the loop.
    pub wall_s: f64,
    /// From the first tick's report to the end of the loop.
    pub ticking_s: f64,
    /// CPU time from the start message to the end of the loop, by process kind.
    pub cpu_s: Option<CpuSplit>,
}

pub fn summary(sc: &Scenario, st: &Stats, e: Ending) -> Summary {
    let t_c: Vec<f64> = st.solve_us.iter().map(|u| u / 1e3).collect();
    let cpu: Vec<f64> = st.cpu_us.iter().map(|u| u / 1e3).collect();
    let mut by_process: BTreeMap<String, u64> = e.agent_errors.iter().map(|(k, v)| (k.clone(), v.total())).collect();
    if e.own_errors.total() > 0 {
        by_process.insert("orchestrator".into(), e.own_errors.total());
    }
    Summary {
        name: sc.name.clone(),
        run_id: e.run_id,
        endpoint: e.endpoint,
        mission: sc.kind(),
        control: sc.control,
        clock: sc.clock,
        seed: sc.seed,
        n_uavs: sc.n_uavs(),
        n_sensors: sc.n_sensors(),
        ticks: st.ticks,
        end_reason: e.reason,
        interrupted: e.interrupted,
        t_c_ms: mean(&t_c),
        t_c_p50_ms: percentile(&t_c, 0.5),
        t_c_p99_ms: percentile(&t_c, 0.99),
        t_c_cpu_ms: mean(&cpu),
        t_c_cpu_p50_ms: percentile(&cpu, 0.5),
        t_f_s: st.t_f,
        min_pairwise_distance_m: st.min_segment.is_finite().then_some(st.min_segment),
        min_pairwise_distance_sampled_m: st.min_pair.is_finite().then_some(st.min_pair),
        mean_pairwise_distance_m: (st.mean_pair_n > 0).then(|| st.mean_pair_sum / st.mean_pair_n as f64),
        min_obstacle_clearance_m: st.min_obstacle,
        // The bound is for the goals the run started with.
        t_f_lower_bound_s: e.t_f_lower_bound_s.filter(|_| st.goals_applied == 0),
        figures: decswarm_mission::summary_figures(sc.kind(), &st.figures),
        deaths: e.deaths,
        deadline_misses: st.misses,
        nbo_capped_fraction: (!st.solve_us.is_empty()).then(|| st.capped as f64 / st.solve_us.len() as f64),
        safety_interventions: st.interventions,
        goals_applied: st.goals_applied,
        goals_refused: st.goals_refused,
        decode_errors: e.own_errors.total() + e.agent_errors.values().map(|x| x.total()).sum::<u64>(),
        decode_errors_by_process: by_process,
        late_subscriptions: e.agent_errors.values().map(|x| x.late).sum(),
        startup_s: e.startup_s,
        wall_s: e.wall_s,
        ticks_per_s: if e.ticking_s > 0.0 { st.ticks as f64 / e.ticking_s } else { 0.0 },
        cpu_s: e.cpu_s,
        nbo_cpu_s: (!st.cpu_us.is_empty()).then(|| st.cpu_us.iter().sum::<f64>() / 1e6),
    }
}

/// Writes `summary.json`, its keys in alphabetical order, and prints the short table (the
/// run's mission's figures only), and a warning when two UAVs passed closer than
/// [`close_pass`] says.
pub fn write(s: &Summary, out: &Path, sc: &Scenario) -> anyhow::Result<()> {
    let v = serde_json::to_value(s)?;
    decswarm_plot::output::write(&out.join("summary.json"), serde_json::to_string_pretty(&v)? + "\n")?;
    print_table(&v, out, s.mission);
    if let Some(w) = close_pass(sc, s.min_pairwise_distance_m) {
        eprintln!("decswarm: warning: {w}");
    }
    Ok(())
}

/// The warning for a closest pass `pass` (m) under the run's threshold: the safety layer's
/// `min_separation` when it is on, else NBO's collision distance `nbo.d_coll` (the
/// objective's; 10 m at the thesis's settings), naming the setting that keeps UAVs apart.
pub fn close_pass(sc: &Scenario, pass: Option<f64>) -> Option<String> {
    let (f, pass) = (sc.flight()?, pass?);
    let short = decswarm_core::error::short;
    let layer = f.safety().min_separation;
    if layer > 0.0 {
        return (pass < layer).then(|| {
            format!(
                "two UAVs passed {} m apart, closer than the safety layer's min_separation of {} m",
                short(pass),
                short(layer)
            )
        });
    }
    let d = f.nbo().d_coll;
    (pass < d).then(|| {
        format!(
            "two UAVs passed {} m apart, closer than NBO's collision distance (nbo.d_coll) of {} m; the safety layer keeps them apart: --set safety.min_separation={} (docs/safety.md)",
            short(pass),
            short(d),
            short(d / 2.0)
        )
    })
}

/// One value of the printed table: `-` for none, a count as a count, a number to four
/// decimals, a string bare.
fn cell(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::Null => "-".to_string(),
        serde_json::Value::Number(n) if n.is_u64() || n.is_i64() => n.to_string(),
        serde_json::Value::Number(n) => n.as_f64().map(|v| format!("{v:.4}")).unwrap_or_default(),
        v => v.to_string().trim_matches('"').to_string(),
    }
}

fn print_table(s: &serde_json::Value, out: &Path, mission: decswarm_mission::Mission) {
    let f = |k: &str| cell(&s[k]);
    let mut o = std::io::stdout().lock();
    let _ = writeln!(o, "{:<26} {}", "name", f("name"));
    let mut keys = vec![
        "mission",
        "control",
        "ticks",
        "end_reason",
        "t_c_ms",
        "t_c_p99_ms",
        "t_c_cpu_ms",
        "t_f_s",
        "t_f_lower_bound_s",
        "min_pairwise_distance_m",
        "min_pairwise_distance_sampled_m",
        "mean_pairwise_distance_m",
    ];
    if s.get("min_obstacle_clearance_m").is_some() {
        keys.push("min_obstacle_clearance_m");
    }
    keys.extend(decswarm_mission::summary_keys_of(mission));
    keys.extend(["nbo_capped_fraction", "deadline_misses", "safety_interventions", "startup_s", "ticks_per_s"]);
    for k in keys {
        let _ = writeln!(o, "{k:<26} {}", f(k));
    }
    let _ = writeln!(o, "{:<26} {}", "output", out.display());
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn counts_print_as_counts_and_figures_to_four_decimals() {
        assert_eq!(cell(&json!(55)), "55");
        assert_eq!(cell(&json!(1.73321)), "1.7332");
        assert_eq!(cell(&json!(2.0)), "2.0000");
        assert_eq!(cell(&json!(null)), "-");
        assert_eq!(cell(&json!("arrived")), "arrived");
    }

    #[test]
    fn a_close_pass_warns_naming_the_setting_that_prevents_it() {
        let sc = Scenario::from_toml_str("mission = \"formation\"\n").unwrap();
        let d = sc.flight().unwrap().nbo().d_coll;
        let w = close_pass(&sc, Some(d / 4.0)).expect("a pass under d_coll warns");
        assert!(w.contains("nbo.d_coll") && w.contains("--set safety.min_separation="), "{w}");
        assert_eq!(close_pass(&sc, Some(d + 1.0)), None);
        assert_eq!(close_pass(&sc, None), None);
        let layer = Scenario::from_toml_str("[safety]\nmin_separation = 4.0\n").unwrap();
        assert!(close_pass(&layer, Some(3.0)).unwrap().contains("min_separation of 4 m"));
        assert_eq!(close_pass(&layer, Some(5.0)), None);
        let fusion = Scenario::from_toml_str("mission = \"fusion\"\n").unwrap();
        assert_eq!(close_pass(&fusion, Some(0.1)), None);
    }

    #[test]
    fn the_table_lists_the_run_s_mission_s_figures_only() {
        use decswarm_mission::Mission;
        let formation = decswarm_mission::summary_keys_of(Mission::Formation);
        let fusion = decswarm_mission::summary_keys_of(Mission::Fusion);
        assert!(formation.iter().all(|k| !fusion.contains(k)), "{formation:?} {fusion:?}");
    }
}
