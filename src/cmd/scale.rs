//! `decswarm scale`: ticks/s against the number of UAVs, the neighbour-scoped exchange
//! against the all-to-all one, each next to its protocol floor (`decswarm echo`, all to all
//! and with the scoped run's mean watch list), as a table, `scale.csv` and a figure.
//!
//! Each N flies formation-circle.toml's mission at the same density: N UAVs start in a box
//! of side 30·√N m (15 m apart) and fly to a circle of that radius (ours; 9 UAVs keep the
//! launch file's 100 m box and r = 50 m). Every run is lockstep, to arrival or `--max-ticks`.
//!
//! `--per-process K` (K > 1) adds the scoped exchange with K UAVs a process
//! (`net.uavs_per_process`) and its floor (`decswarm echo --per-process K`).

use std::path::{Path, PathBuf};
use std::process::Command;

use decswarm_core::UavState;
use decswarm_mission::scenario::Scenario;
use decswarm_mission::scope::Scope;
use decswarm_plot::{Chart, Point, Series, Style};

use super::CmdError;

#[derive(clap::Args)]
pub struct Args {
    /// The swarm sizes, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "9,30,100,300")]
    uavs: Vec<usize>,
    /// Runs per size and exchange (seeds 1, 2, …).
    #[arg(long, default_value_t = 3)]
    reps: u64,
    /// A run ends at arrival or after this many ticks.
    #[arg(long, default_value_t = 300)]
    max_ticks: u64,
    /// Where the runs and scale.csv go.
    #[arg(long, default_value = "results/scale")]
    out: PathBuf,
    /// The figure's path without extension (PNG and SVG), e.g. docs/figures/ticks-vs-n.
    #[arg(long)]
    figure: Option<PathBuf>,
    /// The scenario the swarm flies.
    #[arg(long, default_value = "launch/formation-circle.toml")]
    scenario: PathBuf,
    /// Above 1: also the scoped runs with this many UAVs a process, and their floor.
    #[arg(long, default_value_t = 1)]
    per_process: usize,
    /// The formation's assignment (`formation.assignment`).
    #[arg(long, default_value = "optimal")]
    assignment: String,
    /// The all-to-all runs only up to this many UAVs (their N² messages a tick make them
    /// slow beyond).
    #[arg(long, default_value_t = 100)]
    all_up_to: usize,
}

/// The scoped exchange with `--per-process` UAVs a process, as scale.csv names it.
const HOSTED: &str = "near-hosted";

/// One run's figures.
struct Measured {
    ticks_per_s: f64,
    /// From `decswarm run`'s start to the start message (every agent joined): to tick 0.
    startup_s: f64,
    ticks: u64,
    /// CPU over the ticks by process kind, and the NBO solves' share.
    cpu: Option<decswarm_mission::CpuSplit>,
    nbo_cpu_s: f64,
    t_c_cpu_ms: f64,
    mean_watch: f64,
    late: u64,
    /// The closest two UAVs came, in continuous time (m).
    min_pass_m: f64,
}

pub fn run(args: Args) -> Result<(), CmdError> {
    if args.uavs.iter().any(|&n| !(2..=1000).contains(&n)) || args.reps == 0 || args.per_process == 0 {
        return Err(CmdError::input("--uavs must lie in [2, 1000], and --reps and --per-process be at least 1"));
    }
    let text = std::fs::read_to_string(&args.scenario)
        .map_err(|e| CmdError::input(format!("cannot read {}: {e}", args.scenario.display())))?;
    Scenario::from_toml_str(&text).map_err(|e| CmdError::input(e.in_file(&args.scenario).to_string()))?;
    std::fs::create_dir_all(&args.out)?;
    let exe = std::env::current_exe()?;
    let mut t = Tables {
        csv: String::from("uavs,exchange,rep,ticks_per_s,t_c_cpu_ms,mean_watch,late_subscriptions,min_pass_m\n"),
        ..Tables::default()
    };
    for &n in &args.uavs {
        t.size(&exe, &args, n)?;
    }
    std::fs::write(args.out.join("scale.csv"), &t.csv)?;
    t.print(&args);
    if let Some(stem) = &args.figure {
        draw(&t.rows, &args, stem)?;
    }
    Ok(())
}

/// What `decswarm scale` measured, size by size: the CSV, the figure's points, and the
/// printed tables' rows.
#[derive(Default)]
struct Tables {
    csv: String,
    /// (N, series) → the reps' ticks/s.
    rows: Vec<(usize, &'static str, Vec<f64>)>,
    /// The scoped runs' T_c (CPU), per N.
    tc: Vec<(usize, Vec<f64>)>,
    lines: Vec<String>,
    hosted_lines: Vec<String>,
    ceiling_lines: Vec<String>,
    cpu_lines: Vec<String>,
    cis: Vec<String>,
}

impl Tables {
    /// Every run and floor of N UAVs, and their rows.
    fn size(&mut self, exe: &Path, args: &Args, n: usize) -> Result<(), CmdError> {
        let hosted = args.per_process > 1;
        let mut per: Vec<(&str, Vec<Measured>)> = vec![];
        for exchange in ["near", "all", HOSTED].into_iter().filter(|e| hosted || *e != HOSTED) {
            let mut v = vec![];
            if exchange == "all" && n > args.all_up_to {
                per.push((exchange, v)); // not run: the table shows a dash
                continue;
            }
            for rep in 0..args.reps {
                let dir = args.out.join(format!("n{n}-{exchange}-{rep}"));
                let m = one_run(exe, args, n, exchange, rep, &dir)
                    .map_err(|e| CmdError { message: format!("{n} UAVs, {exchange}, rep {rep}: {e:#}"), code: 1 })?;
                self.csv += &format!(
                    "{n},{exchange},{rep},{:.3},{:.5},{:.2},{},{:.3}\n",
                    m.ticks_per_s, m.t_c_cpu_ms, m.mean_watch, m.late, m.min_pass_m
                );
                v.push(m);
            }
            per.push((exchange, v));
        }
        let watch = mean(&per[0].1.iter().map(|m| m.mean_watch).collect::<Vec<_>>());
        let k = (watch.round() as usize).clamp(1, n - 1);
        let floors = self.floors(exe, args, n, k)?;
        self.summarize(args, n, k, watch, &per, &floors);
        Ok(())
    }

    /// The floors: the protocol alone, all to all and with the scoped runs' watch lists
    /// (`k` states a UAV), and that again hosted.
    fn floors(
        &mut self,
        exe: &Path,
        args: &Args,
        n: usize,
        k: usize,
    ) -> Result<Vec<(&'static str, Vec<f64>)>, CmdError> {
        let mut floors: Vec<(&str, Vec<f64>)> = vec![("echo, scoped", vec![]), ("echo, all", vec![])];
        let mut runs = vec![(k, 1), (0, 1)];
        let all = n <= args.all_up_to;
        if args.per_process > 1 {
            floors.push(("echo, scoped, hosted", vec![]));
            runs.push((k, args.per_process.min(n)));
        }
        for rep in 0..args.reps {
            for (f, &(scope, pp)) in floors.iter_mut().zip(&runs) {
                if scope == 0 && !all {
                    continue;
                }
                let t =
                    echo(exe, n, scope, pp).map_err(|e| CmdError { message: format!("echo {n}: {e:#}"), code: 1 })?;
                self.csv += &format!("{n},{},{rep},{t:.3},,,,\n", f.0.replace(", ", "-"));
                f.1.push(t);
            }
        }
        Ok(floors)
    }

    /// The rows of N UAVs: the table's line, the CIs, the figure's points.
    fn summarize(
        &mut self,
        args: &Args,
        n: usize,
        k: usize,
        watch: f64,
        per: &[(&str, Vec<Measured>)],
        floors: &[(&'static str, Vec<f64>)],
    ) {
        let tps = |i: usize| per[i].1.iter().map(|m| m.ticks_per_s).collect::<Vec<f64>>();
        let (near, all) = (tps(0), tps(1));
        let tcs: Vec<f64> = per[0].1.iter().map(|m| m.t_c_cpu_ms).collect();
        let late: u64 = per.iter().flat_map(|p| &p.1).map(|m| m.late).sum();
        let pass = per[0].1.iter().map(|m| m.min_pass_m).fold(f64::INFINITY, f64::min);
        self.lines.push(format!(
            "| {n} | {} | {} | {} | {} ({k} states) | {} | {:.3} | {watch:.1} | {late} | {pass:.2} |",
            span(&near),
            span(&all),
            if all.is_empty() { "–".to_string() } else { format!("{:.2} ×", median(&near) / median(&all)) },
            span(&floors[0].1),
            span(&floors[1].1),
            median(&tcs),
        ));
        self.ceiling(n, "one a process", &per[0].1, &floors[0].1);
        if args.per_process > 1 {
            self.ceiling(n, &format!("{} a process", args.per_process), &per[2].1, &floors[2].1);
        }
        let ((a, b), (c, d)) = (mean_ci(&near), mean_ci(&all));
        let verdict = if a > d {
            "faster"
        } else if b < c {
            "slower"
        } else {
            "unresolved (the intervals overlap)"
        };
        if !all.is_empty() {
            self.cis.push(format!(
                "{n} UAVs: scoped [{a:.1}, {b:.1}] against all-to-all [{c:.1}, {d:.1}] ticks/s: {verdict}"
            ));
        }
        if args.per_process > 1 {
            let h = tps(2);
            let htc: Vec<f64> = per[2].1.iter().map(|m| m.t_c_cpu_ms).collect();
            let (lo, hi) = mean_ci(&h);
            self.hosted_lines.push(format!(
                "| {n} | {} | [{lo:.1}, {hi:.1}] | {:.2} × | {} | {:.3} |",
                span(&h),
                median(&h) / median(&near),
                span(&floors[2].1),
                median(&htc)
            ));
            self.rows.push((n, "scoped, hosted", h));
            self.rows.push((n, "echo, scoped, hosted", floors[2].1.clone()));
        }
        self.rows.push((n, "scoped", near));
        self.rows.push((n, "all to all", all));
        self.rows.push((n, "echo, scoped", floors[0].1.clone()));
        self.rows.push((n, "echo, all", floors[1].1.clone()));
        self.tc.push((n, tcs));
    }

    /// The scoped runs of one layout against their ceiling, and where their ticks' CPU
    /// goes. A tick can go no faster than the protocol alone (`echo`, the same layout and
    /// watch lists) nor than the solves alone (the swarm's NBO CPU time spread over the
    /// cores): the ceiling is min(echo, cores / (N · T_c,cpu)), each run against its own
    /// T_c and the echo run of its repetition.
    fn ceiling(&mut self, n: usize, layout: &str, runs: &[Measured], echo: &[f64]) {
        let cores = std::thread::available_parallelism().map(|c| c.get()).unwrap_or(1) as f64;
        let solves = |m: &Measured| cores / (n as f64 * m.t_c_cpu_ms / 1e3);
        let ratios: Vec<f64> = runs.iter().zip(echo).map(|(m, &e)| m.ticks_per_s / e.min(solves(m))).collect();
        let startup: Vec<f64> = runs.iter().map(|m| m.startup_s).collect();
        let (slo, shi) = mean_ci(&startup);
        let (rlo, rhi) = mean_ci(&ratios);
        let tps: Vec<f64> = runs.iter().map(|m| m.ticks_per_s).collect();
        let ticks = runs.iter().map(|m| m.ticks).min().unwrap_or(0);
        self.ceiling_lines.push(format!(
            "| {n} | {layout} | {:.2} [{slo:.2}, {shi:.2}] | {ticks} | {} | {} | {} | {:.2} [{rlo:.2}, {rhi:.2}] |",
            mean(&startup),
            span(&tps),
            span(echo),
            span(&runs.iter().map(solves).collect::<Vec<_>>()),
            mean(&ratios),
        ));
        let per_tick = |f: &dyn Fn(&Measured) -> f64| {
            median(&runs.iter().map(|m| 1e3 * f(m) / m.ticks.max(1) as f64).collect::<Vec<_>>())
        };
        let cpu =
            |f: fn(&decswarm_mission::CpuSplit) -> f64| move |m: &Measured| m.cpu.as_ref().map(f).unwrap_or(f64::NAN);
        self.cpu_lines.push(format!(
            "| {n} | {layout} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} |",
            median(&tps.iter().map(|t| 1e3 / t).collect::<Vec<_>>()),
            per_tick(&cpu(|c| c.orchestrator)),
            per_tick(&cpu(|c| c.world)),
            per_tick(&cpu(|c| c.uavs)),
            per_tick(&|m| m.nbo_cpu_s),
            1e3 * cores / median(&tps),
        ));
    }

    fn print(&self, args: &Args) {
        let kp = args.per_process;
        println!(
            "| UAVs | scoped ticks/s | all-to-all ticks/s | ratio | echo scoped | echo all | T_c CPU (ms) | mean watch | late | closest pass (m) |"
        );
        println!("|---|---|---|---|---|---|---|---|---|---|");
        for l in &self.lines {
            println!("{l}");
        }
        println!(
            "medians [min–max] of {} runs each; closest pass: the scoped runs' least distance between two UAVs, in \
             continuous time; {}",
            args.reps,
            args.out.join("scale.csv").display()
        );
        if kp > 1 {
            println!("\nthe scoped runs again with {kp} UAVs a process (net.uavs_per_process = {kp}):");
            println!("| UAVs | scoped, {kp} a process | 95 % CI | against one a process | echo scoped, {kp} a process | T_c CPU (ms) |");
            println!("|---|---|---|---|---|---|");
            for l in &self.hosted_lines {
                println!("{l}");
            }
        }
        println!("\nthe scoped runs against their ceiling, min(echo, cores / (N · T_c,cpu)):");
        println!(
            "| UAVs | layout | start-up to tick 0 (s), mean [95 % CI] | ticks | ticks/s | echo | solves | ratio, mean [95 % CI] |"
        );
        println!("|---|---|---|---|---|---|---|---|");
        for l in &self.ceiling_lines {
            println!("{l}");
        }
        println!("\nwhere a tick's time goes (medians over the runs, ms a tick; CPU from /proc over the ticks):");
        println!("| UAVs | layout | wall | router and orchestrator CPU | world CPU | UAV processes CPU | of which NBO | CPU the cores had |");
        println!("|---|---|---|---|---|---|---|---|");
        for l in &self.cpu_lines {
            println!("{l}");
        }
        println!("95 % CIs of the mean ticks/s (Student's t over the runs):");
        for l in &self.cis {
            println!("  {l}");
        }
        // T_c's growth with N: each size against the smallest.
        let tc = &self.tc;
        for (a, b) in tc.first().into_iter().flat_map(|a| tc.iter().skip(1).map(move |b| (a, b))) {
            let (r, lo, hi) = ratio_ci(&b.1, &a.1);
            let verdict = if hi <= TC_RATIO_TARGET {
                "within"
            } else if lo > TC_RATIO_TARGET {
                "over"
            } else {
                "unresolved against" // also when the interval is NaN (one run)
            };
            println!(
                "T_c (CPU) ratio, {} to {} UAVs: {r:.2} (geometric means of the runs' means; 95 % CI [{lo:.2}, {hi:.2}]): \
                 {verdict} the bound of {TC_RATIO_TARGET}",
                b.0, a.0
            );
        }
    }
}

/// The figure: ticks/s against N, each floor dashed in its runs' colour.
fn draw(rows: &[(usize, &str, Vec<f64>)], args: &Args, stem: &Path) -> Result<(), CmdError> {
    let kp = args.per_process;
    // (label in rows, legend, colour, dashed)
    let mut kinds = vec![
        ("scoped", "scoped".to_string(), 0, false),
        ("all to all", "all to all".to_string(), 1, false),
        ("echo, scoped", "echo, scoped".to_string(), 0, true),
        ("echo, all", "echo, all".to_string(), 1, true),
    ];
    if kp > 1 {
        kinds.push(("scoped, hosted", format!("scoped, {kp} a process"), 2, false));
        kinds.push(("echo, scoped, hosted", format!("echo, scoped, {kp} a process"), 2, true));
    }
    let series = kinds
        .into_iter()
        .map(|(label, legend, colour, dashed)| {
            let points = rows
                .iter()
                .filter(|r| r.1 == label)
                .map(|r| {
                    let (lo, hi) = (min(&r.2), max(&r.2));
                    Point { x: r.0 as f64, y: median(&r.2), err: Some((lo, hi)) }
                })
                .collect();
            let style = if dashed { Style::Dashed } else { Style::LineMarkers };
            Series { color: Some(colour), ..Series::new(legend, style, points) }
        })
        .collect();
    let chart = Chart {
        title: "Lockstep ticks/s against the number of UAVs".into(),
        x_label: "UAVs".into(),
        y_label: "ticks/s (median; bars: lowest to highest)".into(),
        series,
        log_y: true,
        legend: true,
        ..Chart::default()
    };
    if let Some(p) = stem.parent() {
        std::fs::create_dir_all(p)?;
    }
    let (png, _) = decswarm_plot::draw(&chart, stem).map_err(|e| CmdError { message: format!("{e:#}"), code: 1 })?;
    println!("figure {}", png.display());
    Ok(())
}

fn one_run(exe: &Path, args: &Args, n: usize, exchange: &str, rep: u64, dir: &Path) -> anyhow::Result<Measured> {
    let _ = std::fs::remove_dir_all(dir);
    let mut c = Command::new(exe);
    c.arg("run").arg(&args.scenario).arg("--out").arg(dir);
    let mut set = |kv: String| {
        c.arg("--set").arg(kv);
    };
    set(format!("uav.count={n}"));
    set(format!("seed={}", rep + 1));
    set(format!("max_ticks={}", args.max_ticks));
    set(format!("formation.assignment=\"{}\"", args.assignment));
    let scope = if exchange == HOSTED { "near" } else { exchange };
    set(format!("net.state_scope=\"{scope}\""));
    if exchange == HOSTED {
        set(format!("net.uavs_per_process={}", args.per_process.min(n)));
    }
    if n > 9 {
        let side = 30.0 * (n as f64).sqrt();
        set(format!("uav.start={{ center = [0.0, 0.0], size = [{side:.1}, {side:.1}], min_separation = 15.0 }}"));
        set(format!("formation.radius={side:.1}"));
    }
    let o = c.output()?;
    anyhow::ensure!(o.status.success(), "decswarm run failed: {}", String::from_utf8_lossy(&o.stderr));
    let s: decswarm_mission::Summary = serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json"))?)?;
    let mean_watch = if exchange == "all" { (n - 1) as f64 } else { mean_watch(dir)? };
    // The per-tick rows are what a scale run is about only for this table: drop the MCAP.
    let _ = std::fs::remove_file(dir.join("run.mcap"));
    Ok(Measured {
        ticks_per_s: s.ticks_per_s,
        startup_s: s.startup_s,
        ticks: s.ticks,
        cpu: s.cpu_s,
        nbo_cpu_s: s.nbo_cpu_s.unwrap_or(0.0),
        t_c_cpu_ms: s.t_c_cpu_ms.unwrap_or(f64::NAN),
        mean_watch,
        late: s.late_subscriptions,
        min_pass_m: s.min_pairwise_distance_m.unwrap_or(f64::NAN),
    })
}

/// The mean length of a UAV's watch list over a scoped run, from its ticks.csv and its
/// scenario (the world's lists, recomputed from the states to the printed digit).
fn mean_watch(dir: &Path) -> anyhow::Result<f64> {
    let sc =
        Scenario::from_toml_str(&std::fs::read_to_string(dir.join("scenario.toml"))?).map_err(anyhow::Error::msg)?;
    let flight = sc.flight().ok_or_else(|| anyhow::anyhow!("a {} run has no UAVs", sc.kind().name()))?;
    let scope = Scope::of(&flight).ok_or_else(|| anyhow::anyhow!("the run is not scoped"))?;
    let text = std::fs::read_to_string(dir.join("ticks.csv"))?;
    let mut ticks: std::collections::BTreeMap<u64, Vec<Option<UavState>>> = Default::default();
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let (Some(k), Some(id)) =
            (f.first().and_then(|k| k.parse().ok()), f.get(2).and_then(|a| a.strip_prefix("uav-")))
        else {
            continue;
        };
        let id: usize = id.parse()?;
        let num = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(f64::NAN);
        let v = ticks.entry(k).or_insert_with(|| vec![None; flight.uav().count]);
        if id < v.len() {
            v[id] = Some(UavState { z: 0.0, x: num(3), y: num(4), v: num(5), heading: num(6) });
        }
    }
    let (mut sum, mut count) = (0usize, 0usize);
    for (k, states) in &ticks {
        for l in
            scope.lists(*k, states, &|_, _, _| true).iter().zip(states).filter(|(_, s)| s.is_some()).map(|(l, _)| l)
        {
            sum += l.watch.len();
            count += 1;
        }
    }
    Ok(if count == 0 { 0.0 } else { sum as f64 / count as f64 })
}

/// `decswarm echo --uavs N --scope K --per-process P`: its ticks/s.
fn echo(exe: &Path, n: usize, scope: usize, per_process: usize) -> anyhow::Result<f64> {
    // About 20 s of protocol at most: fewer ticks for the larger all-to-all floors, more
    // for the faster floors of several UAVs a process.
    let ticks = (30_000 * per_process / (n * if scope == 0 { n } else { scope + 1 })).clamp(40, 2000);
    let o = Command::new(exe)
        .args(["echo", "--uavs", &n.to_string(), "--scope", &scope.to_string(), "--ticks", &ticks.to_string()])
        .args(["--per-process", &per_process.to_string()])
        .output()?;
    anyhow::ensure!(o.status.success(), "decswarm echo failed: {}", String::from_utf8_lossy(&o.stderr));
    let out = String::from_utf8_lossy(&o.stdout);
    let words: Vec<&str> = out.split_whitespace().collect();
    let t = words
        .iter()
        .position(|w| *w == "ticks/s")
        .and_then(|i| words.get(i.checked_sub(1)?))
        .and_then(|t| t.parse().ok())
        .ok_or_else(|| anyhow::anyhow!("no figure in echo's output: {out}"))?;
    Ok(t)
}

/// The bound on T_c (CPU) at the largest N against the smallest (ours).
const TC_RATIO_TARGET: f64 = 1.3;

/// The ratio of the geometric means of `b` and `a` with its 95 % CI: Student's t on the
/// difference of the mean logarithms (Welch's standard error; the degrees of freedom of the
/// smaller sample, the conservative choice). An interval of (NaN, NaN) when either side has
/// fewer than two runs.
fn ratio_ci(b: &[f64], a: &[f64]) -> (f64, f64, f64) {
    let logs = |v: &[f64]| v.iter().filter(|x| **x > 0.0).map(|x| x.ln()).collect::<Vec<f64>>();
    let (lb, la) = (logs(b), logs(a));
    let ((mb, sb), (ma, sa)) = (decswarm_plot::mean_sd(&lb), decswarm_plot::mean_sd(&la));
    let d = mb - ma;
    if lb.len() < 2 || la.len() < 2 {
        return (d.exp(), f64::NAN, f64::NAN);
    }
    let se = (sb * sb / lb.len() as f64 + sa * sa / la.len() as f64).sqrt();
    let h = super::sweep::stats::t95(lb.len().min(la.len()) - 1) * se;
    (d.exp(), (d - h).exp(), (d + h).exp())
}

/// The 95 % CI of the mean of `v` (Student's t); (NaN, NaN) for fewer than two values.
fn mean_ci(v: &[f64]) -> (f64, f64) {
    if v.len() < 2 {
        return (f64::NAN, f64::NAN);
    }
    let (_, lo, hi) = super::sweep::stats::mean_ci(v).unwrap_or((f64::NAN, f64::NAN, f64::NAN));
    (lo, hi)
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}
fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    match s.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => s[n / 2],
        n => 0.5 * (s[n / 2 - 1] + s[n / 2]),
    }
}
fn min(v: &[f64]) -> f64 {
    v.iter().copied().fold(f64::INFINITY, f64::min)
}
fn max(v: &[f64]) -> f64 {
    v.iter().copied().fold(f64::NEG_INFINITY, f64::max)
}
/// "median [min–max]" of ticks/s.
fn span(v: &[f64]) -> String {
    if v.is_empty() {
        return "–".into();
    }
    let f = |x: f64| if x >= 100.0 { format!("{x:.0}") } else { format!("{x:.1}") };
    format!("{} [{}–{}]", f(median(v)), f(min(v)), f(max(v)))
}

#[cfg(test)]
mod tests {
    use super::{mean_ci, ratio_ci};

    #[test]
    fn the_mean_ci_is_students_t_over_the_runs() {
        // mean 2, sd 1, t(2) = 4.303: 2 ± 4.303 / √3
        let (lo, hi) = mean_ci(&[1.0, 2.0, 3.0]);
        let h = 4.303 / 3f64.sqrt();
        assert!((lo - (2.0 - h)).abs() < 1e-3 && (hi - (2.0 + h)).abs() < 1e-3, "[{lo}, {hi}]");
        assert!(mean_ci(&[5.0]).0.is_nan());
    }

    #[test]
    fn the_ratio_ci_brackets_the_ratio_and_narrows_with_runs() {
        let a = [1.0, 1.1, 0.9, 1.05, 0.95];
        let b: Vec<f64> = a.iter().map(|x| 1.5 * x).collect();
        let (r, lo, hi) = ratio_ci(&b, &a);
        assert!((r - 1.5).abs() < 1e-12, "{r}");
        assert!(lo < 1.5 && 1.5 < hi && hi - lo < 0.5, "[{lo}, {hi}]");
        let (_, lo3, hi3) = ratio_ci(&b[..3], &a[..3]);
        assert!(hi3 - lo3 > hi - lo, "3 runs [{lo3}, {hi3}] against 5 [{lo}, {hi}]");
        let (_, lo1, hi1) = ratio_ci(&b[..1], &a);
        assert!(lo1.is_nan() && hi1.is_nan());
    }
}
