//! The sweep file: its schema, and the checks made before anything runs.

use std::path::{Path, PathBuf};

use decswarm_mission::scenario::Scenario;
use serde::Deserialize;

use super::grid::{self, Job};
use super::input_err;
use crate::cmd::CmdError;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepFile {
    pub name: String,
    pub title: Option<String>,
    /// The base scenario, relative to the sweep file.
    pub base: PathBuf,
    /// Seeds (and so graphs) per point: seed = the base seed + 0, 1, ….
    #[serde(default = "one")]
    pub seeds: u64,
    /// Fixed overrides, as dotted keys: `"fusion.sensors" = 10`.
    #[serde(default)]
    pub set: toml::Table,
    #[serde(default)]
    pub vary: Vec<Vary>,
    #[serde(default)]
    pub plot: Vec<PlotSpec>,
    #[serde(default)]
    pub table: Vec<TableSpec>,
    /// Text for the report, under the sweep's title.
    #[serde(default)]
    pub about: String,
}

fn one() -> u64 {
    1
}

#[derive(Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub struct Vary {
    pub key: String,
    pub values: Vec<toml::Value>,
    /// Display names for the values (needed when they are tables or arrays).
    #[serde(default)]
    pub names: Vec<String>,
    /// The numbers to plot the values at (for example the number of kills of a fault list).
    #[serde(default)]
    pub at: Vec<f64>,
}

/// What a plot draws.
#[derive(Deserialize, Clone, Copy, Debug, Default, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum PlotKind {
    /// A results.csv column against a varied key (the default).
    #[default]
    Xy,
    /// A metrics.csv column over time, one line per point.
    Series,
    /// One figure per point: the paths flown.
    Trajectories,
    /// One figure per point: every pair's distance over time.
    Pairwise,
    /// One figure for the sweep: the first seed's sensor graph of every point, side by
    /// side, drawn on the sensor positions (fusion).
    Graphs,
}

impl PlotKind {
    pub fn name(self) -> &'static str {
        match self {
            PlotKind::Xy => "xy",
            PlotKind::Series => "series",
            PlotKind::Trajectories => "trajectories",
            PlotKind::Pairwise => "pairwise",
            PlotKind::Graphs => "graphs",
        }
    }
}

#[derive(Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub struct PlotSpec {
    pub file: String,
    pub title: String,
    #[serde(default)]
    pub kind: PlotKind,
    pub x: Option<String>,
    pub y: Option<String>,
    pub series: Option<String>,
    #[serde(default)]
    pub x_label: String,
    #[serde(default)]
    pub y_label: String,
    #[serde(default)]
    pub log_y: bool,
    /// Only rows where these varied keys have these values.
    #[serde(default)]
    pub only: toml::Table,
    /// A least-squares polynomial of this degree per series (in `fit_series`, or all).
    pub fit: Option<usize>,
    #[serde(default)]
    pub fit_series: Vec<String>,
    pub hline: Option<f64>,
    #[serde(default)]
    pub hline_label: String,
    #[serde(default)]
    pub thesis: String,
    #[serde(default)]
    pub note: String,
    #[serde(default)]
    pub check: Vec<Check>,
}

/// A claim checked against the runs, seed by seed; `checks.rs` says which test each kind
/// makes, and every report line names it.
#[derive(Deserialize, Clone, Debug, PartialEq)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum Check {
    /// `series` below `than` at every x: paired over the seeds (the ratio on a log axis),
    /// the exact Wilcoxon signed-rank test Holm-corrected over x, and the paired 95 % CI.
    Lower {
        series: String,
        than: String,
        #[serde(default)]
        claim: String,
    },
    /// `series` above `than` at every x, tested as `lower`.
    Higher {
        series: String,
        than: String,
        #[serde(default)]
        claim: String,
    },
    /// `series` below `factor` × `than` at every x ("at most 10 % more": factor 1.1),
    /// tested as `lower` against the scaled series.
    Within {
        series: String,
        than: String,
        factor: f64,
        #[serde(default)]
        claim: String,
    },
    /// Each seed's trend over x rises (the slope, per decade over a log-spaced axis;
    /// Spearman's ρ over ordered categories), tested over the seeds.
    Increasing {
        #[serde(default)]
        series: String,
        #[serde(default)]
        claim: String,
    },
    /// Each seed's trend over x falls, tested as `increasing`.
    Decreasing {
        #[serde(default)]
        series: String,
        #[serde(default)]
        claim: String,
    },
    /// The mean (geometric on a log axis) at `x` within `tol` (relative) of `expect`: its
    /// 95 % CI against the band.
    Near {
        #[serde(default)]
        series: String,
        x: toml::Value,
        expect: f64,
        #[serde(default = "tol")]
        tol: f64,
        #[serde(default)]
        claim: String,
    },
    /// Every run of the series above `expect`: a worst case, over the runs.
    Above {
        #[serde(default)]
        series: String,
        expect: f64,
        #[serde(default)]
        claim: String,
    },
    /// Every run of the series below `expect`: a worst case, over the runs.
    Below {
        #[serde(default)]
        series: String,
        expect: f64,
        #[serde(default)]
        claim: String,
    },
    /// The series is lowest at `x`: against each other x, paired as `lower`.
    Argmin {
        #[serde(default)]
        series: String,
        x: toml::Value,
        #[serde(default)]
        claim: String,
    },
}

fn tol() -> f64 {
    0.2
}

impl Check {
    /// The claim the check tests.
    pub fn claim(&self) -> &str {
        match self {
            Check::Lower { claim, .. }
            | Check::Higher { claim, .. }
            | Check::Within { claim, .. }
            | Check::Increasing { claim, .. }
            | Check::Decreasing { claim, .. }
            | Check::Near { claim, .. }
            | Check::Above { claim, .. }
            | Check::Below { claim, .. }
            | Check::Argmin { claim, .. } => claim,
        }
    }

    /// The test the check makes, in a few words (the report's verdict table).
    pub fn test(&self) -> &'static str {
        match self {
            Check::Lower { .. } | Check::Higher { .. } | Check::Within { .. } => {
                "paired over seeds at each x: t CI and exact Wilcoxon, Holm over x"
            }
            Check::Increasing { .. } | Check::Decreasing { .. } => {
                "each seed's trend (slope, or Spearman's ρ): t CI and exact Wilcoxon over seeds"
            }
            Check::Near { .. } => "the 95 % t CI of the mean against the thesis's band",
            Check::Above { .. } | Check::Below { .. } => "worst case: the worst run, and the runs past the bound",
            Check::Argmin { .. } => "paired against every other x: exact Wilcoxon, Holm",
        }
    }
}

#[derive(Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub struct TableSpec {
    pub title: String,
    pub rows: String,
    pub cols: String,
    pub value: String,
    #[serde(default)]
    pub unit: String,
    #[serde(default)]
    pub thesis: String,
    #[serde(default)]
    pub note: String,
    /// The thesis's numbers: { row = "circle", col = "decentralized", value = 16.7 }.
    #[serde(default)]
    pub expect: Vec<Expect>,
    /// Checks over the table's runs: its rows are the x values, its columns the series.
    #[serde(default)]
    pub check: Vec<Check>,
}

#[derive(Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub struct Expect {
    pub row: String,
    pub col: String,
    pub value: f64,
}

/// A sweep file, read and checked, with every run of its grid.
pub struct Sweep {
    pub file: PathBuf,
    pub spec: SweepFile,
    pub jobs: Vec<Job>,
    pub dir: PathBuf,
    /// Some run flies among obstacles: results.csv has their clearance.
    pub obstacles: bool,
}

fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// Reads a sweep file and its base scenario, checks every point and seed, and lays out
/// the runs under `out/<name>/`.
pub fn load(file: &Path, out: &Path) -> Result<Sweep, CmdError> {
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
        decswarm_mission::scenario::set_key(&mut base, k, v.clone())
            .map_err(|e| input_err(file, format!("`set.{k}`: {e}")))?;
    }
    check_vary(&spec).map_err(|e| input_err(file, e))?;
    check_plots(&spec).map_err(|e| input_err(file, e))?;
    let dir = out.join(&spec.name);
    let jobs = grid::jobs(&spec, &base, &dir).map_err(|e| input_err(file, e))?;
    let mut obstacles = false;
    for j in &jobs {
        let sc = Scenario::from_toml_str(&j.scenario).map_err(|e| input_err(file, format!("at {}: {e}", j.at())))?;
        sc.resolved().setup().map_err(|e| input_err(file, format!("at {}: {e}", j.point)))?;
        obstacles |= sc.flight().is_some_and(|f| !f.world().obstacles.is_empty());
    }
    Ok(Sweep { file: file.to_path_buf(), spec, jobs, dir, obstacles })
}

/// The most runs one sweep file may ask for (points × seeds): the grid is laid out in memory
/// before anything runs.
const MAX_RUNS: u64 = 1_000_000;

fn check_vary(spec: &SweepFile) -> Result<(), String> {
    if spec.seeds > MAX_RUNS {
        return Err(format!("`seeds` is {}; at most {MAX_RUNS}", spec.seeds));
    }
    let runs = spec.vary.iter().fold(spec.seeds.max(1), |n, v| n.saturating_mul(v.values.len() as u64));
    if runs > MAX_RUNS {
        return Err(format!("the grid asks for {runs} runs; at most {MAX_RUNS}"));
    }
    for (i, v) in spec.vary.iter().enumerate() {
        if v.values.is_empty() {
            return Err(format!("`vary[{i}].values` is empty"));
        }
        let all_plain = v.values.iter().all(|x| !matches!(x, toml::Value::Array(_) | toml::Value::Table(_)));
        if !all_plain && v.names.len() != v.values.len() {
            return Err(format!("`vary[{i}].names` must name each of the {} values", v.values.len()));
        }
        if !v.at.is_empty() && v.at.len() != v.values.len() {
            return Err(format!("`vary[{i}].at` must give one number per value"));
        }
    }
    Ok(())
}

fn check_plots(spec: &SweepFile) -> Result<(), String> {
    let keys: Vec<&str> = spec.vary.iter().map(|v| v.key.as_str()).collect();
    for (i, p) in spec.plot.iter().enumerate() {
        for (field, k) in [("x", &p.x), ("series", &p.series)] {
            if let Some(k) = k {
                if !keys.contains(&k.as_str()) {
                    return Err(format!("`plot[{i}].{field}` is \"{k}\", which is not a varied key"));
                }
            }
        }
        if p.fit.is_some_and(|d| d > 10) {
            return Err(format!("`plot[{i}].fit` asks for a polynomial of degree over 10"));
        }
        let missing = match p.kind {
            PlotKind::Xy => p.x.is_none() || p.y.is_none(),
            PlotKind::Series => p.y.is_none(),
            PlotKind::Trajectories | PlotKind::Pairwise | PlotKind::Graphs => false,
        };
        if missing {
            return Err(format!("`plot[{i}]` of kind {} needs x and y", p.kind.name()));
        }
        check_checks(&p.check, &format!("plot[{i}]"))?;
    }
    for (i, t) in spec.table.iter().enumerate() {
        for (field, k) in [("rows", &t.rows), ("cols", &t.cols)] {
            if !keys.contains(&k.as_str()) {
                return Err(format!("`table[{i}].{field}` is \"{k}\", which is not a varied key"));
            }
        }
        check_checks(&t.check, &format!("table[{i}]"))?;
    }
    Ok(())
}

fn check_checks(checks: &[Check], at: &str) -> Result<(), String> {
    for (j, c) in checks.iter().enumerate() {
        if let Check::Within { factor, .. } = c {
            if !(factor.is_finite() && *factor > 0.0) {
                return Err(format!("`{at}.check[{j}].factor` is {factor}; it must be a positive number"));
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_sweep_file_of_the_reproduction_loads() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("launch/sweeps");
        let mut n = 0;
        for e in std::fs::read_dir(&dir).unwrap().flatten() {
            let s = load(&e.path(), Path::new("/nonexistent")).unwrap_or_else(|e| panic!("{e}"));
            assert!(!s.jobs.is_empty());
            n += 1;
        }
        assert!(n >= 13, "{n} sweep files");
    }

    #[test]
    fn a_within_factor_must_be_positive() {
        let text = "name = \"w\"\nbase = \"x.toml\"\n[[vary]]\nkey = \"control\"\nvalues = [\"a\", \"b\"]\n\
                    [[plot]]\nfile = \"f\"\ntitle = \"t\"\nx = \"control\"\ny = \"t_f_s\"\n\
                    check = [{ kind = \"within\", series = \"a\", than = \"b\", factor = -1.0 }]";
        let spec: SweepFile = toml::from_str(text).unwrap();
        assert!(check_plots(&spec).unwrap_err().contains("`plot[0].check[0].factor` is -1"));
    }

    #[test]
    fn a_grid_too_large_to_lay_out_is_refused() {
        let spec: SweepFile = toml::from_str("name = \"big\"\nbase = \"x.toml\"\nseeds = 1000000000").unwrap();
        assert!(check_vary(&spec).unwrap_err().contains("`seeds`"));
        let text = "name = \"big\"\nbase = \"x.toml\"\nseeds = 1000\n[[vary]]\nkey = \"seed\"\nvalues = [1, 2]\n[[vary]]\nkey = \"dt\"\nvalues = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0]";
        let spec: SweepFile = toml::from_str(text).unwrap();
        assert_eq!(check_vary(&spec), Ok(()), "20,000 runs are fine");
    }

    #[test]
    fn a_bad_plot_kind_names_itself() {
        let bad: Result<PlotSpec, _> = toml::from_str("file = \"f\"\ntitle = \"t\"\nkind = \"pie\"");
        assert!(bad.err().unwrap().to_string().contains("pie"));
    }
}
