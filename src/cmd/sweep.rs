//! `decswarm sweep FILE… [--out DIR] [--jobs N]`: one scenario over a grid of settings, as
//! real `decswarm run` processes, with figures and a report.
//!
//! A sweep file names a base scenario, fixed overrides (`[set]`), the keys to vary with their
//! values (`[[vary]]`, a full grid), and how many seeds (graphs) per point. Every point and
//! seed is validated before anything runs. Runs go `--jobs` at a time, each under its own run
//! id; each finished run appends a row to `<out>/<name>/results.csv`, so an interrupted
//! sweep resumes where it stopped. Then `[[plot]]` and `[[table]]` entries become figures
//! (PNG and SVG, mean ± one standard deviation over seeds) and `report.md`, where each
//! figure stands next to the thesis's claim, decswarm's numbers and whether they agree.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use decswarm_core::scenario::Scenario;
use decswarm_plot::{mean_sd, Chart, Point, Series, Style};
use serde::Deserialize;

use super::figures::{self, Csv};
use super::CmdError;

#[derive(clap::Args)]
pub struct Args {
    /// Sweep files, or directories of them (every *.toml inside, in name order).
    #[arg(required = true)]
    files: Vec<PathBuf>,
    /// Output directory: <out>/<sweep>/results.csv and runs/, <out>/figures/, <out>/report.md.
    #[arg(long, default_value = "results/sweeps")]
    out: PathBuf,
    /// Where the figures go (default <out>/figures).
    #[arg(long)]
    figures: Option<PathBuf>,
    /// Where the report goes (default <out>/report.md).
    #[arg(long)]
    report: Option<PathBuf>,
    /// Runs at a time.
    #[arg(long, default_value_t = 2)]
    jobs: usize,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SweepFile {
    name: String,
    title: Option<String>,
    /// The base scenario, relative to the sweep file.
    base: PathBuf,
    /// Seeds (and so graphs) per point: seed = the base seed + 0, 1, ….
    #[serde(default = "one")]
    seeds: u64,
    /// Fixed overrides, as dotted keys: `"fusion.sensors" = 10`.
    #[serde(default)]
    set: toml::Table,
    #[serde(default)]
    vary: Vec<Vary>,
    #[serde(default)]
    plot: Vec<PlotSpec>,
    #[serde(default)]
    table: Vec<TableSpec>,
    /// Text for the report, under the sweep's title.
    #[serde(default)]
    about: String,
}

fn one() -> u64 {
    1
}

#[derive(Deserialize, Clone)]
#[serde(deny_unknown_fields)]
struct Vary {
    key: String,
    values: Vec<toml::Value>,
    /// Display names for the values (needed when they are tables or arrays).
    #[serde(default)]
    names: Vec<String>,
    /// The numbers to plot the values at (for example the number of kills of a fault list).
    #[serde(default)]
    at: Vec<f64>,
}

#[derive(Deserialize, Clone)]
#[serde(deny_unknown_fields)]
struct PlotSpec {
    file: String,
    title: String,
    /// xy (a results.csv column against a varied key), series (a metrics.csv column over
    /// time, one line per point), trajectories or pairwise (one figure per point).
    #[serde(default = "xy")]
    kind: String,
    x: Option<String>,
    y: Option<String>,
    series: Option<String>,
    #[serde(default)]
    x_label: String,
    #[serde(default)]
    y_label: String,
    #[serde(default)]
    log_y: bool,
    /// Only rows where these varied keys have these values.
    #[serde(default)]
    only: toml::Table,
    /// A least-squares polynomial of this degree per series (in `fit_series`, or all).
    fit: Option<usize>,
    #[serde(default)]
    fit_series: Vec<String>,
    hline: Option<f64>,
    #[serde(default)]
    hline_label: String,
    #[serde(default)]
    thesis: String,
    #[serde(default)]
    note: String,
    #[serde(default)]
    check: Vec<Check>,
}

fn xy() -> String {
    "xy".into()
}

/// A claim checked against the measured means.
#[derive(Deserialize, Clone)]
#[serde(deny_unknown_fields)]
struct Check {
    /// lower | higher (series vs than, mean over x), increasing | decreasing (the series'
    /// least-squares slope), near (the value at x within tol, relative, of expect),
    /// above | below (every mean of the series beyond expect), argmin (the x where the
    /// series is lowest is x).
    kind: String,
    series: Option<String>,
    than: Option<String>,
    x: Option<toml::Value>,
    expect: Option<f64>,
    #[serde(default = "tol")]
    tol: f64,
    #[serde(default)]
    claim: String,
}

fn tol() -> f64 {
    0.2
}

#[derive(Deserialize, Clone)]
#[serde(deny_unknown_fields)]
struct TableSpec {
    title: String,
    rows: String,
    cols: String,
    value: String,
    #[serde(default)]
    unit: String,
    #[serde(default)]
    thesis: String,
    #[serde(default)]
    note: String,
    /// The thesis's numbers: { row = "circle", col = "decentralized", value = 16.7 }.
    #[serde(default)]
    expect: Vec<Expect>,
}

#[derive(Deserialize, Clone)]
#[serde(deny_unknown_fields)]
struct Expect {
    row: String,
    col: String,
    value: f64,
}

/// Summary keys copied into results.csv.
const FIGURES: [&str; 15] = [
    "ticks",
    "end_reason",
    "t_c_ms",
    "t_c_p99_ms",
    "t_f_s",
    "min_pairwise_distance_m",
    "mean_pairwise_distance_m",
    "tracking_error_m",
    "fusion_error",
    "fusion_pos_rmse_m",
    "nees",
    "deaths",
    "deadline_misses",
    "decode_errors",
    "wall_s",
];

/// One run of the grid.
#[derive(Clone)]
struct Job {
    point: String,
    values: Vec<String>,
    rep: u64,
    seed: u64,
    run_id: String,
    scenario: String,
    dir: PathBuf,
}

struct Sweep {
    file: PathBuf,
    spec: SweepFile,
    jobs: Vec<Job>,
    dir: PathBuf,
}

static INTERRUPTED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    INTERRUPTED.store(true, Ordering::SeqCst);
}

pub fn run(args: Args) -> Result<(), CmdError> {
    let mut files = vec![];
    for f in &args.files {
        if f.is_dir() {
            let mut v: Vec<PathBuf> = std::fs::read_dir(f)
                .map_err(|e| CmdError::input(format!("{}: {e}", f.display())))?
                .flatten()
                .map(|e| e.path())
                .filter(|p| p.extension().is_some_and(|e| e == "toml"))
                .collect();
            v.sort();
            files.extend(v);
        } else {
            files.push(f.clone());
        }
    }
    if files.is_empty() {
        return Err(CmdError::input("no sweep files given"));
    }
    // Everything is read and checked before the first run starts.
    let sweeps: Vec<Sweep> = files.iter().map(|f| load(f, &args.out)).collect::<Result<_, _>>()?;
    let mut names = BTreeSet::new();
    for s in &sweeps {
        if !names.insert(s.spec.name.clone()) {
            return Err(CmdError::input(format!("{}: sweep name `{}` is used twice", s.file.display(), s.spec.name)));
        }
    }
    // SAFETY: the handler only stores to an atomic.
    unsafe {
        libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
    }
    let mut todo = vec![];
    for s in &sweeps {
        std::fs::create_dir_all(&s.dir)?;
        let done = done_runs(s)?;
        todo.extend(s.jobs.iter().filter(|j| !done.contains(&(j.point.clone(), j.rep))).map(|j| (s, j.clone())));
    }
    let total: usize = sweeps.iter().map(|s| s.jobs.len()).sum();
    let skipped = total - todo.len();
    if skipped > 0 {
        eprintln!("{skipped} of {total} runs are already in results.csv; running the other {}", todo.len());
    }
    let failed = execute(&todo, args.jobs.max(1));
    eprintln!();
    if INTERRUPTED.load(Ordering::SeqCst) {
        return Err(CmdError {
            message: format!(
                "interrupted; finished runs are in results.csv under {}, rerun to resume",
                args.out.display()
            ),
            code: 1,
        });
    }
    let fig_dir = args.figures.clone().unwrap_or_else(|| args.out.join("figures"));
    let report_path = args.report.clone().unwrap_or_else(|| args.out.join("report.md"));
    let mut report = String::from("# decswarm against the thesis\n\nGenerated by `decswarm sweep`; every number is measured from the runs in `results.csv`.\n");
    for s in &sweeps {
        let section = figures_and_report(s, &fig_dir, &report_path)
            .map_err(|e| CmdError { message: format!("{}: {e:#}", s.file.display()), code: 1 })?;
        report.push_str(&section);
    }
    if let Some(d) = report_path.parent() {
        std::fs::create_dir_all(d)?;
    }
    std::fs::write(&report_path, report)?;
    println!("report {}", report_path.display());
    println!("figures {}", fig_dir.display());
    if !failed.is_empty() {
        return Err(CmdError {
            message: format!("{} runs failed (rerun to retry them): {}", failed.len(), failed.join(", ")),
            code: 1,
        });
    }
    Ok(())
}

fn input_err(file: &Path, msg: impl std::fmt::Display) -> CmdError {
    CmdError::input(format!("{}: {msg}", file.display()))
}

fn load(file: &Path, out: &Path) -> Result<Sweep, CmdError> {
    let text = std::fs::read_to_string(file).map_err(|e| input_err(file, format!("cannot read: {e}")))?;
    let spec: SweepFile = toml::from_str(&text).map_err(|e| input_err(file, one_line(&e.to_string())))?;
    if spec.name.is_empty() || !spec.name.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_') {
        return Err(input_err(file, format!("`name` is \"{}\"; use letters, digits, - and _", spec.name)));
    }
    let base_path = file.parent().unwrap_or(Path::new(".")).join(&spec.base);
    let base_text = std::fs::read_to_string(&base_path)
        .map_err(|e| input_err(file, format!("`base` {}: {e}", base_path.display())))?;
    let mut base: toml::Table =
        toml::from_str(&base_text).map_err(|e| input_err(&base_path, one_line(&e.to_string())))?;
    for (k, v) in &spec.set {
        set_key(&mut base, k, v.clone()).map_err(|e| input_err(file, format!("`set.{k}`: {e}")))?;
    }
    for (i, v) in spec.vary.iter().enumerate() {
        if v.values.is_empty() {
            return Err(input_err(file, format!("`vary[{i}].values` is empty")));
        }
        let all_plain = v.values.iter().all(|x| !matches!(x, toml::Value::Array(_) | toml::Value::Table(_)));
        if !all_plain && v.names.len() != v.values.len() {
            return Err(input_err(file, format!("`vary[{i}].names` must name each of the {} values", v.values.len())));
        }
        if !v.at.is_empty() && v.at.len() != v.values.len() {
            return Err(input_err(file, format!("`vary[{i}].at` must give one number per value")));
        }
    }
    for (i, p) in spec.plot.iter().enumerate() {
        let keys: Vec<&str> = spec.vary.iter().map(|v| v.key.as_str()).collect();
        for (field, k) in [("x", &p.x), ("series", &p.series)] {
            if let Some(k) = k {
                if !keys.contains(&k.as_str()) {
                    return Err(input_err(file, format!("`plot[{i}].{field}` is \"{k}\", which is not a varied key")));
                }
            }
        }
        if !["xy", "series", "trajectories", "pairwise"].contains(&p.kind.as_str()) {
            return Err(input_err(
                file,
                format!("`plot[{i}].kind` is \"{}\"; expected xy, series, trajectories or pairwise", p.kind),
            ));
        }
        if (p.kind == "xy" && (p.x.is_none() || p.y.is_none())) || (p.kind == "series" && p.y.is_none()) {
            return Err(input_err(file, format!("`plot[{i}]` of kind {} needs x and y", p.kind)));
        }
    }
    let base_seed = base.get("seed").and_then(|v| v.as_integer()).unwrap_or(1) as u64;
    let dir = out.join(&spec.name);
    let mut jobs = vec![];
    let grid = grid(&spec.vary);
    for combo in grid {
        let mut table = base.clone();
        let mut labels = vec![];
        for (v, &i) in spec.vary.iter().zip(&combo) {
            set_key(&mut table, &v.key, v.values[i].clone())
                .map_err(|e| input_err(file, format!("`{}`: {e}", v.key)))?;
            labels.push(value_name(v, i));
        }
        let point: String =
            spec.vary.iter().zip(&labels).map(|(v, l)| format!("{}={l}", v.key)).collect::<Vec<_>>().join(" ");
        for rep in 0..spec.seeds.max(1) {
            let mut t = table.clone();
            let seed = base_seed + rep;
            t.insert("seed".into(), toml::Value::Integer(seed as i64));
            t.insert("name".into(), toml::Value::String(spec.name.clone()));
            let scenario = toml::to_string(&t).map_err(|e| input_err(file, e))?;
            let sc = Scenario::from_toml_str(&scenario).map_err(|e| {
                input_err(file, format!("at {}: {e}", if point.is_empty() { "the base" } else { &point }))
            })?;
            sc.resolved().setup().map_err(|e| input_err(file, format!("at {point}: {e}")))?;
            let run_id = format!("{}-{:08x}-r{rep}", spec.name, fnv(&point) as u32);
            jobs.push(Job {
                point: point.clone(),
                values: labels.clone(),
                rep,
                seed,
                dir: dir.join("runs").join(&run_id),
                run_id,
                scenario: scenario.clone(),
            });
        }
    }
    Ok(Sweep { file: file.to_path_buf(), spec, jobs, dir })
}

fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

fn fnv(s: &str) -> u64 {
    s.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ b as u64).wrapping_mul(0x0100_0000_01b3))
}

/// Every combination of value indices, the first key varying slowest.
fn grid(vary: &[Vary]) -> Vec<Vec<usize>> {
    let mut out = vec![vec![]];
    for v in vary {
        out = out.into_iter().flat_map(|c| (0..v.values.len()).map(move |i| [c.clone(), vec![i]].concat())).collect();
    }
    out
}

fn value_name(v: &Vary, i: usize) -> String {
    if let Some(n) = v.names.get(i) {
        return n.clone();
    }
    match &v.values[i] {
        toml::Value::String(s) => s.clone(),
        toml::Value::Integer(n) => n.to_string(),
        toml::Value::Float(f) => format!("{f}"),
        toml::Value::Boolean(b) => b.to_string(),
        other => other.to_string(),
    }
}

/// Sets a dotted key (`fusion.graph.pe`) in a TOML table, creating tables on the way.
fn set_key(t: &mut toml::Table, key: &str, v: toml::Value) -> Result<(), String> {
    let parts: Vec<&str> = key.split('.').collect();
    let mut cur = t;
    for p in &parts[..parts.len() - 1] {
        let e = cur.entry(p.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        cur = e.as_table_mut().ok_or_else(|| format!("`{p}` is not a table"))?;
    }
    let last = parts[parts.len() - 1];
    // A table value is merged into an existing table (a formation shape with its size),
    // anything else replaces.
    match (cur.get_mut(last), v) {
        (Some(toml::Value::Table(old)), toml::Value::Table(new)) => {
            for (k, x) in new {
                old.insert(k, x);
            }
        }
        (_, v) => {
            cur.insert(last.to_string(), v);
        }
    }
    Ok(())
}

/// A point's values with the last part of each key: "targets=1, control=decentralized".
fn point_label(s: &Sweep, job: &Job) -> String {
    let parts: Vec<String> = s
        .spec
        .vary
        .iter()
        .zip(&job.values)
        .map(|(v, x)| format!("{}={x}", v.key.rsplit('.').next().unwrap_or(&v.key)))
        .collect();
    parts.join(", ")
}

/// Whether a job's varied values match a plot's `only` filter.
fn job_matches(s: &Sweep, job: &Job, only: &toml::Table) -> bool {
    only.iter().all(|(k, v)| {
        let i = s.spec.vary.iter().position(|x| &x.key == k);
        i.is_some_and(|i| job.values[i] == plain(v))
    })
}

fn plain(v: &toml::Value) -> String {
    match v {
        toml::Value::String(x) => x.clone(),
        other => other.to_string(),
    }
}

fn header(s: &Sweep) -> Vec<String> {
    let mut h = vec!["point".to_string(), "rep".into(), "run_id".into(), "seed".into()];
    h.extend(s.spec.vary.iter().map(|v| v.key.clone()));
    h.extend(FIGURES.iter().map(|f| f.to_string()));
    h
}

fn csv_cell(s: &str) -> String {
    if s.contains(',') || s.contains('"') {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

fn read_results(s: &Sweep) -> Result<Vec<BTreeMap<String, String>>, CmdError> {
    let path = s.dir.join("results.csv");
    if !path.exists() {
        return Ok(vec![]);
    }
    let csv = Csv::read(&path).map_err(|e| input_err(&path, e))?;
    if csv.header.is_empty() || csv.header == [""] {
        return Ok(vec![]);
    }
    if csv.header != header(s) {
        return Err(input_err(
            &path,
            format!(
                "was written by a different version of {} (its columns differ); move it away or use another --out",
                s.file.display()
            ),
        ));
    }
    Ok(csv.rows.into_iter().map(|r| csv.header.iter().cloned().zip(r).collect()).collect())
}

fn done_runs(s: &Sweep) -> Result<BTreeSet<(String, u64)>, CmdError> {
    Ok(read_results(s)?
        .into_iter()
        .filter_map(|r| Some((r.get("point")?.clone(), r.get("rep")?.parse().ok()?)))
        .collect())
}

/// Runs the jobs, `n` at a time; returns the run ids that failed.
fn execute(todo: &[(&Sweep, Job)], n: usize) -> Vec<String> {
    let exe = std::env::current_exe().unwrap_or_else(|_| PathBuf::from("decswarm"));
    let next = Arc::new(Mutex::new(0usize));
    let done = Arc::new(Mutex::new((0usize, Vec::<String>::new())));
    let started = Instant::now();
    let total = todo.len();
    progress(0, total, started);
    std::thread::scope(|scope| {
        for _ in 0..n.min(total.max(1)) {
            let (next, done, exe) = (next.clone(), done.clone(), exe.clone());
            scope.spawn(move || loop {
                if INTERRUPTED.load(Ordering::SeqCst) {
                    return;
                }
                let i = {
                    let mut g = next.lock().unwrap();
                    let i = *g;
                    *g += 1;
                    i
                };
                let Some((s, job)) = todo.get(i) else { return };
                let ok = run_one(&exe, s, job);
                let mut g = done.lock().unwrap();
                g.0 += 1;
                if !ok && !INTERRUPTED.load(Ordering::SeqCst) {
                    g.1.push(job.run_id.clone());
                }
                progress(g.0, total, started);
            });
        }
    });
    let g = done.lock().unwrap();
    g.1.clone()
}

fn progress(done: usize, total: usize, started: Instant) {
    let width = 30;
    let filled = (done * width).checked_div(total).unwrap_or(width);
    let el = started.elapsed().as_secs_f64();
    let eta = if done == 0 { "?".to_string() } else { clock(el / done as f64 * (total - done) as f64) };
    let bar: String = "#".repeat(filled) + &"-".repeat(width - filled);
    let mut e = std::io::stderr().lock();
    let _ = write!(e, "\r[{bar}] {done}/{total} runs · {} elapsed · ETA {eta}   ", clock(el));
    let _ = e.flush();
}

fn clock(s: f64) -> String {
    let s = s.round() as u64;
    format!("{}:{:02}", s / 60, s % 60)
}

static RESULTS_LOCK: Mutex<()> = Mutex::new(());

/// One `decswarm run`; appends its row to results.csv when it finished (not interrupted).
/// Returns false when there is no row to write (it did not start, crashed before its
/// summary, or was interrupted): those are retried by the next run of the sweep.
fn run_one(exe: &Path, s: &Sweep, job: &Job) -> bool {
    let _ = std::fs::remove_dir_all(&job.dir);
    if std::fs::create_dir_all(&job.dir).is_err() {
        return false;
    }
    let sc_path = job.dir.with_extension("toml");
    if std::fs::write(&sc_path, &job.scenario).is_err() {
        return false;
    }
    let log = std::fs::File::create(job.dir.with_extension("log")).ok();
    // How the run exited does not matter here: a summary that is not interrupted is a
    // finished run, and its `end_reason` column says how it ended.
    let _ = Command::new(exe)
        .arg("run")
        .arg(&sc_path)
        .arg("--out")
        .arg(&job.dir)
        .args(["--run-id", &job.run_id])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(log.map(Stdio::from).unwrap_or_else(Stdio::null))
        .status();
    let Ok(text) = std::fs::read_to_string(job.dir.join("summary.json")) else { return false };
    let Ok(sum) = serde_json::from_str::<serde_json::Value>(&text) else { return false };
    if sum["interrupted"].as_bool().unwrap_or(true) || INTERRUPTED.load(Ordering::SeqCst) {
        return false;
    }
    let mut row = vec![job.point.clone(), job.rep.to_string(), job.run_id.clone(), job.seed.to_string()];
    row.extend(job.values.iter().cloned());
    for f in FIGURES {
        row.push(match &sum[f] {
            serde_json::Value::Null => String::new(),
            serde_json::Value::String(v) => v.clone(),
            serde_json::Value::Array(a) => a.len().to_string(),
            v => v.to_string(),
        });
    }
    let _g = RESULTS_LOCK.lock().unwrap();
    let path = s.dir.join("results.csv");
    let fresh = !path.exists();
    let Ok(mut f) = std::fs::OpenOptions::new().create(true).append(true).open(&path) else { return false };
    let mut line = String::new();
    if fresh {
        line += &header(s).join(",");
        line.push('\n');
    }
    line += &row.iter().map(|c| csv_cell(c)).collect::<Vec<_>>().join(",");
    line.push('\n');
    f.write_all(line.as_bytes()).is_ok()
}

/// The x position of a varied value: its number, its `at`, or its index (categorical).
struct Axis {
    numeric: bool,
    names: Vec<String>,
    at: Vec<f64>,
}

fn axis(v: &Vary) -> Axis {
    let names: Vec<String> = (0..v.values.len()).map(|i| value_name(v, i)).collect();
    if !v.at.is_empty() {
        return Axis { numeric: true, names, at: v.at.clone() };
    }
    let nums: Option<Vec<f64>> = v
        .values
        .iter()
        .map(|x| match x {
            toml::Value::Integer(n) => Some(*n as f64),
            toml::Value::Float(f) => Some(*f),
            _ => None,
        })
        .collect();
    match nums {
        Some(at) => Axis { numeric: true, names, at },
        None => Axis { numeric: false, at: (0..names.len()).map(|i| i as f64).collect(), names },
    }
}

fn num(r: &BTreeMap<String, String>, k: &str) -> Option<f64> {
    r.get(k).and_then(|v| v.parse::<f64>().ok()).filter(|v| v.is_finite())
}

fn rel(from: &Path, to: &Path) -> String {
    // Both paths are relative to the working directory, or both absolute.
    let abs = |p: &Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    let (f, t) = (abs(from), abs(to));
    let fc: Vec<_> = f.components().collect();
    let tc: Vec<_> = t.components().collect();
    let common = fc.iter().zip(&tc).take_while(|(a, b)| a == b).count();
    let mut p = PathBuf::new();
    for _ in common..fc.len() {
        p.push("..");
    }
    for c in &tc[common..] {
        p.push(c);
    }
    p.display().to_string()
}

fn figures_and_report(s: &Sweep, fig_dir: &Path, report_path: &Path) -> anyhow::Result<String> {
    let rows = read_results(s).map_err(|e| anyhow::anyhow!("{e}"))?;
    let report_dir = report_path.parent().unwrap_or(Path::new("."));
    let mut md = String::new();
    let title = s.spec.title.clone().unwrap_or_else(|| s.spec.name.clone());
    let wall: f64 = rows.iter().filter_map(|r| num(r, "wall_s")).sum();
    writeln!(
        md,
        "\n## {title}\n\n`{}`: {} runs ({} points × {} seeds), {:.0} s of run time.\n",
        s.file.display(),
        rows.len(),
        s.jobs.len() as u64 / s.spec.seeds.max(1),
        s.spec.seeds,
        wall
    )?;
    if !s.spec.about.is_empty() {
        writeln!(md, "{}\n", s.spec.about.trim())?;
    }
    let vary_of = |k: &str| s.spec.vary.iter().find(|v| v.key == k);
    for p in &s.spec.plot {
        let keep = |r: &BTreeMap<String, String>| p.only.iter().all(|(k, v)| r.get(k).is_some_and(|x| *x == plain(v)));
        let rows: Vec<&BTreeMap<String, String>> = rows.iter().filter(|r| keep(r)).collect();
        writeln!(md, "### {}\n", p.title)?;
        match p.kind.as_str() {
            "xy" => {
                let xk = p.x.as_deref().unwrap_or_default();
                let yk = p.y.as_deref().unwrap_or_default();
                let ax = axis(vary_of(xk).expect("checked"));
                let series_vals: Vec<String> = match p.series.as_deref().and_then(vary_of) {
                    Some(v) => (0..v.values.len()).map(|i| value_name(v, i)).collect(),
                    None => vec![String::new()],
                };
                let mut table: BTreeMap<String, Vec<(usize, f64, f64, usize)>> = BTreeMap::new();
                let mut chart_series = vec![];
                let mut fits = vec![];
                for sv in &series_vals {
                    let mut pts = vec![];
                    let mut raw = vec![];
                    for (xi, xn) in ax.names.iter().enumerate() {
                        let ys: Vec<f64> = rows
                            .iter()
                            .filter(|r| r.get(xk) == Some(xn))
                            .filter(|r| p.series.as_ref().is_none_or(|k| r.get(k) == Some(sv)))
                            .filter_map(|r| num(r, yk))
                            .collect();
                        raw.extend(ys.iter().map(|&y| (ax.at[xi], y)));
                        if ys.is_empty() {
                            continue;
                        }
                        let (m, sd) = mean_sd(&ys);
                        pts.push(Point { x: ax.at[xi], y: m, sd });
                        table.entry(sv.clone()).or_default().push((xi, m, sd, ys.len()));
                    }
                    let label = if sv.is_empty() { yk.to_string() } else { sv.clone() };
                    if let Some(deg) = p.fit {
                        if p.fit_series.is_empty() || p.fit_series.contains(sv) {
                            if let Some(f) = decswarm_plot::polyfit(&raw, deg) {
                                let (lo, hi) = (
                                    ax.at.iter().cloned().fold(f64::INFINITY, f64::min),
                                    ax.at.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
                                );
                                let xs: Vec<f64> = (0..=60).map(|i| lo + (hi - lo) * i as f64 / 60.0).collect();
                                fits.push(Series::xy(
                                    format!("{label}: degree-{deg} fit"),
                                    Style::Dashed,
                                    xs.iter().map(|&x| (x, f(x))),
                                ));
                            }
                        }
                    }
                    chart_series.push(Series::new(label, Style::LineMarkers, pts));
                }
                chart_series.extend(fits);
                let chart = Chart {
                    title: p.title.clone(),
                    x_label: p.x_label.clone(),
                    y_label: p.y_label.clone(),
                    series: chart_series,
                    log_y: p.log_y,
                    hlines: p.hline.map(|h| vec![(h, p.hline_label.clone())]).unwrap_or_default(),
                    x_labels: (!ax.numeric).then(|| ax.names.clone()),
                    legend: true,
                    ..Chart::default()
                };
                figure(&mut md, p, &chart, fig_dir, report_dir)?;
                // The measured table: x down, series across.
                writeln!(md, "**decswarm** ({yk}, mean ± sd over seeds, n runs):\n")?;
                let cols: Vec<&String> = series_vals.iter().collect();
                let head: Vec<String> =
                    cols.iter().map(|c| if c.is_empty() { yk.to_string() } else { c.to_string() }).collect();
                writeln!(md, "| {xk} | {} |", head.join(" | "))?;
                writeln!(md, "|---|{}", "---|".repeat(cols.len()))?;
                for (xi, xn) in ax.names.iter().enumerate() {
                    let cells: Vec<String> = cols
                        .iter()
                        .map(|c| {
                            table
                                .get(*c)
                                .and_then(|v| v.iter().find(|e| e.0 == xi))
                                .map(|e| format!("{} ± {} ({})", sig(e.1), sig(e.2), e.3))
                                .unwrap_or_else(|| "–".into())
                        })
                        .collect();
                    writeln!(md, "| {xn} | {} |", cells.join(" | "))?;
                }
                writeln!(md)?;
                for c in &p.check {
                    writeln!(md, "- {}", check(c, &table, &ax))?;
                }
                if !p.check.is_empty() {
                    writeln!(md)?;
                }
            }
            "series" => {
                let yk = p.y.as_deref().unwrap_or_default();
                let mut series = vec![];
                let mut lines = vec![];
                for job in s.jobs.iter().filter(|j| j.rep == 0) {
                    if !job_matches(s, job, &p.only) {
                        continue;
                    }
                    // mean over seeds, tick by tick
                    let mut by_t: BTreeMap<i64, Vec<f64>> = BTreeMap::new();
                    for j in s.jobs.iter().filter(|j| j.point == job.point) {
                        for (t, v) in figures::metric(&j.dir, yk).unwrap_or_default() {
                            by_t.entry((t * 1e3).round() as i64).or_default().push(v);
                        }
                    }
                    let pts: Vec<Point> = by_t
                        .iter()
                        .map(|(t, v)| {
                            let (m, _) = mean_sd(v);
                            Point { x: *t as f64 / 1e3, y: m, sd: 0.0 }
                        })
                        .collect();
                    let all: Vec<f64> = by_t.values().flatten().copied().collect();
                    let (m, sd) = mean_sd(&all);
                    let label = point_label(s, job);
                    lines.push(format!("| {label} | {} ± {} |", sig(m), sig(sd)));
                    series.push(Series::new(label, Style::Line, pts));
                }
                let chart = Chart {
                    title: p.title.clone(),
                    x_label: if p.x_label.is_empty() { "t (s)".into() } else { p.x_label.clone() },
                    y_label: if p.y_label.is_empty() { figures::metric_label(yk).into() } else { p.y_label.clone() },
                    series,
                    log_y: p.log_y,
                    hlines: p.hline.map(|h| vec![(h, p.hline_label.clone())]).unwrap_or_default(),
                    legend: true,
                    ..Chart::default()
                };
                figure(&mut md, p, &chart, fig_dir, report_dir)?;
                writeln!(
                    md,
                    "**decswarm** ({yk} over all ticks, mean ± sd; seeds averaged per tick in the figure):\n"
                )?;
                writeln!(md, "| point | {yk} |\n|---|---|")?;
                for l in lines {
                    writeln!(md, "{l}")?;
                }
                writeln!(md)?;
            }
            kind => {
                // one figure per point, from the first seed's run
                let mut imgs = vec![];
                for job in s.jobs.iter().filter(|j| j.rep == 0 && job_matches(s, j, &p.only)) {
                    let label = point_label(s, job);
                    let slug: String =
                        job.values.join("-").chars().map(|c| if c.is_ascii_alphanumeric() { c } else { '-' }).collect();
                    let title = format!("{}: {label}", p.title);
                    let sc = Scenario::from_toml_str(&job.scenario).map_err(anyhow::Error::msg)?;
                    let chart = if kind == "trajectories" {
                        figures::trajectories(
                            &job.dir,
                            &title,
                            sc.mission == decswarm_core::scenario::Mission::Formation,
                        )?
                    } else {
                        figures::pairwise(&job.dir, &title, p.hline.unwrap_or(sc.nbo.d_coll))?
                    };
                    let (png, _) = decswarm_plot::draw(&chart, &fig_dir.join(format!("{}-{slug}", p.file)))?;
                    imgs.push(format!("![{title}]({})", rel(report_dir, &png)));
                }
                writeln!(md, "{}\n", imgs.join("\n"))?;
                if !p.thesis.is_empty() {
                    writeln!(md, "**Thesis.** {}\n", p.thesis.trim())?;
                }
            }
        }
        if !p.note.is_empty() {
            writeln!(md, "**Why.** {}\n", p.note.trim())?;
        }
    }
    for t in &s.spec.table {
        let (Some(rv), Some(cv)) = (vary_of(&t.rows), vary_of(&t.cols)) else {
            anyhow::bail!("table `{}`: rows and cols must be varied keys", t.title);
        };
        writeln!(md, "### {}\n", t.title)?;
        if !t.thesis.is_empty() {
            writeln!(md, "**Thesis.** {}\n", t.thesis.trim())?;
        }
        let cols: Vec<String> = (0..cv.values.len()).map(|i| value_name(cv, i)).collect();
        writeln!(
            md,
            "| {} | {} |",
            t.rows,
            cols.iter().map(|c| format!("{c} (decswarm) | {c} (thesis)")).collect::<Vec<_>>().join(" | ")
        )?;
        writeln!(md, "|---|{}", "---|---|".repeat(cols.len()))?;
        for ri in 0..rv.values.len() {
            let rn = value_name(rv, ri);
            let mut cells = vec![];
            for c in &cols {
                let ys: Vec<f64> = rows
                    .iter()
                    .filter(|r| r.get(&t.rows) == Some(&rn) && r.get(&t.cols) == Some(c))
                    .filter_map(|r| num(r, &t.value))
                    .collect();
                let n_all = rows.iter().filter(|r| r.get(&t.rows) == Some(&rn) && r.get(&t.cols) == Some(c)).count();
                let m = if ys.is_empty() {
                    format!("none of {n_all}")
                } else {
                    let (m, sd) = mean_sd(&ys);
                    let missing = if ys.len() < n_all {
                        format!(", {} of {n_all} had none", n_all - ys.len())
                    } else {
                        String::new()
                    };
                    format!("{} ± {} {}{missing}", sig(m), sig(sd), t.unit)
                };
                let e = t
                    .expect
                    .iter()
                    .find(|e| e.row == rn && &e.col == c)
                    .map(|e| format!("{} {}", sig(e.value), t.unit));
                cells.push(format!("{m} | {}", e.unwrap_or_else(|| "–".into())));
            }
            writeln!(md, "| {rn} | {} |", cells.join(" | "))?;
        }
        writeln!(md)?;
        if !t.note.is_empty() {
            writeln!(md, "**Why.** {}\n", t.note.trim())?;
        }
    }
    Ok(md)
}

/// Draws a plot's chart, and puts it and the thesis's claim into the report.
fn figure(md: &mut String, p: &PlotSpec, chart: &Chart, fig_dir: &Path, report_dir: &Path) -> anyhow::Result<()> {
    let (png, _) = decswarm_plot::draw(chart, &fig_dir.join(&p.file))?;
    writeln!(md, "![{}]({})\n", p.title, rel(report_dir, &png))?;
    if !p.thesis.is_empty() {
        writeln!(md, "**Thesis.** {}\n", p.thesis.trim())?;
    }
    Ok(())
}

/// 3 significant digits.
fn sig(v: f64) -> String {
    if !v.is_finite() {
        return "–".into();
    }
    if v == 0.0 {
        return "0".into();
    }
    let a = v.abs();
    if !(1e-3..1e6).contains(&a) {
        return format!("{v:.2e}");
    }
    let d = (2 - a.log10().floor() as i32).max(0) as usize;
    format!("{v:.d$}")
}

fn check(c: &Check, table: &BTreeMap<String, Vec<(usize, f64, f64, usize)>>, ax: &Axis) -> String {
    let mean_of = |s: &str| -> Option<f64> {
        let v = table.get(s)?;
        (!v.is_empty()).then(|| v.iter().map(|e| e.1).sum::<f64>() / v.len() as f64)
    };
    let series = c.series.clone().unwrap_or_default();
    let claim = if c.claim.is_empty() { String::new() } else { format!("{}: ", c.claim) };
    let verdict = |ok: bool| if ok { "**agrees**" } else { "**differs**" };
    match c.kind.as_str() {
        "lower" | "higher" => {
            let than = c.than.clone().unwrap_or_default();
            match (mean_of(&series), mean_of(&than)) {
                (Some(a), Some(b)) => {
                    let ok = if c.kind == "lower" { a < b } else { a > b };
                    format!("{claim}{series} {} vs {than} {} (mean over the x values): {}", sig(a), sig(b), verdict(ok))
                }
                _ => format!("{claim}no data for {series} or {than}"),
            }
        }
        "increasing" | "decreasing" => {
            let Some(v) = table.get(&series) else { return format!("{claim}no data for {series}") };
            let xy: Vec<(f64, f64)> = v.iter().map(|e| (ax.at[e.0], e.1)).collect();
            let n = xy.len() as f64;
            let (mx, my) = (xy.iter().map(|p| p.0).sum::<f64>() / n, xy.iter().map(|p| p.1).sum::<f64>() / n);
            let sxy: f64 = xy.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
            let sxx: f64 = xy.iter().map(|p| (p.0 - mx).powi(2)).sum();
            let slope = if sxx > 0.0 { sxy / sxx } else { 0.0 };
            let ok = if c.kind == "increasing" { slope > 0.0 } else { slope < 0.0 };
            let name = if series.is_empty() { "the measurement".to_string() } else { series.clone() };
            format!("{claim}{name} has a least-squares slope of {} per unit of x: {}", sig(slope), verdict(ok))
        }
        "near" => {
            let xn = c.x.as_ref().map(|x| match x {
                toml::Value::String(s) => s.clone(),
                o => o.to_string(),
            });
            let xi = xn.as_ref().and_then(|x| ax.names.iter().position(|n| n == x));
            let got = xi.and_then(|xi| table.get(&series)?.iter().find(|e| e.0 == xi).map(|e| e.1));
            match (got, c.expect) {
                (Some(g), Some(e)) => {
                    let ok = ((g - e) / e).abs() <= c.tol;
                    format!(
                        "{claim}{series} at {}: {} against the thesis's {} (within {:.0} %?): {}",
                        xn.unwrap_or_default(),
                        sig(g),
                        sig(e),
                        c.tol * 100.0,
                        verdict(ok)
                    )
                }
                _ => format!("{claim}no data for {series}"),
            }
        }
        "argmin" => {
            let Some(v) = table.get(&series) else { return format!("{claim}no data for {series}") };
            let Some(best) = v.iter().min_by(|a, b| a.1.total_cmp(&b.1)) else { return format!("{claim}no data") };
            let want = c.x.as_ref().map(plain).unwrap_or_default();
            let got = &ax.names[best.0];
            format!(
                "{claim}{series} is lowest at {got} ({}), the thesis says {want}: {}",
                sig(best.1),
                verdict(*got == want)
            )
        }
        "above" | "below" => {
            let (Some(v), Some(e)) = (table.get(&series), c.expect) else {
                return format!("{claim}no data for {series}");
            };
            let worst = if c.kind == "above" {
                v.iter().map(|x| x.1).fold(f64::INFINITY, f64::min)
            } else {
                v.iter().map(|x| x.1).fold(f64::NEG_INFINITY, f64::max)
            };
            let ok = if c.kind == "above" { worst > e } else { worst < e };
            let word = if c.kind == "above" { "lowest" } else { "highest" };
            format!("{claim}{series}'s {word} mean is {} against {}: {}", sig(worst), sig(e), verdict(ok))
        }
        k => format!("{claim}unknown check `{k}`"),
    }
}
