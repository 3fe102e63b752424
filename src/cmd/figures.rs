//! Figures drawn from one run's output files (`ticks.csv`, `metrics.csv`): shared by
//! `decswarm plot RUN_DIR` and the per-point figures of `decswarm sweep`.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, Result};
use decswarm_mission::scenario::{Agents, Scenario};
use decswarm_plot::{Chart, Series, Style, INK};

/// A CSV file as its header and rows of cells; a cell may be quoted ("a,b", "say ""x""").
pub struct Csv {
    pub header: Vec<String>,
    pub rows: Vec<Vec<String>>,
}

impl Csv {
    pub fn read(path: &Path) -> Result<Csv> {
        let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
        let mut lines = text.lines();
        let header = split_csv(lines.next().unwrap_or_default());
        let rows = lines.filter(|l| !l.is_empty()).map(split_csv).collect();
        Ok(Csv { header, rows })
    }
    pub fn col(&self, name: &str) -> Option<usize> {
        self.header.iter().position(|h| h == name)
    }
    /// The column as numbers, with each row's `key` column; empty cells are skipped.
    pub fn numbers(&self, key: &str, name: &str) -> Vec<(f64, f64)> {
        let (Some(k), Some(c)) = (self.col(key), self.col(name)) else { return vec![] };
        self.rows
            .iter()
            .filter_map(|r| Some((r.get(k)?.parse().ok()?, r.get(c)?.parse().ok()?)))
            .filter(|(_, v): &(f64, f64)| v.is_finite())
            .collect()
    }
}

/// Splits one CSV line; `""` inside quotes is a quote.
fn split_csv(line: &str) -> Vec<String> {
    let mut out = vec![];
    let mut cur = String::new();
    let mut quoted = false;
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match (c, quoted) {
            ('"', true) if chars.peek() == Some(&'"') => {
                cur.push('"');
                chars.next();
            }
            ('"', _) => quoted = !quoted,
            (',', false) => out.push(std::mem::take(&mut cur)),
            _ => cur.push(c),
        }
    }
    out.push(cur);
    out
}

/// UAV paths from ticks.csv: agent → [(t, x, y)], and each agent's goal.
pub struct Paths {
    pub paths: BTreeMap<String, Vec<(f64, f64, f64)>>,
    pub goals: BTreeMap<String, (f64, f64)>,
}

pub fn paths(run: &Path) -> Result<Paths> {
    let csv = Csv::read(&run.join("ticks.csv"))?;
    let (Some(t), Some(a), Some(x), Some(y)) = (csv.col("t"), csv.col("agent"), csv.col("x"), csv.col("y")) else {
        anyhow::bail!("{}: not a formation or tracking run (no x, y columns)", run.join("ticks.csv").display());
    };
    let (gx, gy) = (csv.col("goal_x"), csv.col("goal_y"));
    let mut p = Paths { paths: BTreeMap::new(), goals: BTreeMap::new() };
    for r in &csv.rows {
        let num = |i: usize| r.get(i).and_then(|v| v.parse::<f64>().ok());
        let (Some(tv), Some(xv), Some(yv)) = (num(t), num(x), num(y)) else { continue };
        p.paths.entry(r[a].clone()).or_default().push((tv, xv, yv));
        if let (Some(gx), Some(gy)) = (gx.and_then(num), gy.and_then(num)) {
            p.goals.insert(r[a].clone(), (gx, gy));
        }
    }
    Ok(p)
}

fn agent_order(a: &str) -> (String, usize) {
    let (role, id) = a.rsplit_once('-').unwrap_or((a, "0"));
    (role.to_string(), id.parse().unwrap_or(0))
}

/// A UAV run's tracks: the mission's outlines under them (a formation's shape), every
/// UAV, its goals when it has them, and the targets' tracks drawn last, above the UAVs'.
/// The title names the run's seed.
pub fn trajectories(run: &Path, title: &str, formation: bool) -> Result<Chart> {
    let p = paths(run)?;
    let sc = run_scenario(run)?;
    let mut agents: Vec<&String> = p.paths.keys().collect();
    agents.sort_by_key(|a| (a.starts_with("target"), agent_order(a)));
    let outlines = sc.flight().map(|f| f.mission.outlines()).unwrap_or_default();
    let mut series: Vec<Series> = outlines
        .iter()
        .map(|o| Series { color: Some(INK), ..Series::xy("formation", Style::Dashed, o.iter().map(|q| (q[0], q[1]))) })
        .collect();
    // The obstacles, as closed outlines in ink.
    let obstacles = sc.flight().map(|f| f.world().obstacles()).unwrap_or_default();
    series.extend(obstacles.iter().map(|o| {
        let mut ring = o.outline(72);
        ring.push(ring[0]);
        Series { color: Some(INK), ..Series::xy("obstacle", Style::Line, ring.iter().map(|q| (q[0], q[1]))) }
    }));
    series.extend(agents.iter().enumerate().map(|(i, a)| {
        let style = if a.starts_with("target") { Style::Dashed } else { Style::Line };
        Series { color: Some(i), ..Series::xy(a.as_str(), style, p.paths[*a].iter().map(|&(_, x, y)| (x, y))) }
    }));
    let goals: Vec<(f64, f64)> = p.goals.values().copied().collect();
    if formation && !goals.is_empty() {
        series.push(Series::xy("goals", Style::Markers, goals));
    }
    Ok(Chart {
        title: format!("{title} (seed {})", sc.seed),
        x_label: "x (m)".into(),
        y_label: "y (m)".into(),
        series,
        equal_aspect: true,
        legend: agents.len() <= 12,
        ..Chart::default()
    })
}

/// A fusion run's sensor graph (`graph.json` on the positions of its `scenario.toml`),
/// shifted right by `dx`: its edges as walks along them (so a connected graph is one line),
/// its sensors as markers, all in palette entry `color`.
pub fn graph(run: &Path, label: &str, dx: f64, color: usize) -> Result<Vec<Series>> {
    let (pos, edges) = graph_of(run)?;
    let n = pos.len();
    let mut adj = vec![vec![]; n];
    for &(a, b) in &edges {
        if a < n && b < n {
            adj[a].push(b);
            adj[b].push(a);
        }
    }
    let mut drawn = std::collections::BTreeSet::new();
    let mut seen = vec![false; n];
    let mut series = vec![];
    let at = |i: usize| (pos[i][0] + dx, pos[i][1]);
    for start in 0..n {
        if seen[start] {
            continue;
        }
        // A depth-first walk that goes along every edge and back along the tree edges.
        let mut walk = vec![at(start)];
        let mut stack = vec![(start, 0usize)];
        seen[start] = true;
        while let Some((u, next)) = stack.pop() {
            if let Some(&v) = adj[u].get(next) {
                stack.push((u, next + 1));
                if !drawn.insert((u.min(v), u.max(v))) {
                    continue;
                }
                walk.push(at(v));
                if seen[v] {
                    walk.push(at(u));
                } else {
                    seen[v] = true;
                    stack.push((v, 0));
                }
            } else if let Some(&(parent, _)) = stack.last() {
                walk.push(at(parent));
            }
        }
        let name = if series.is_empty() { label } else { "" };
        series.push(Series { color: Some(color), ..Series::xy(name, Style::Line, walk) });
    }
    let sensors = (0..n).map(at);
    series.push(Series { color: Some(color), ..Series::xy("", Style::Markers, sensors) });
    Ok(series)
}

/// A fusion run's sensor count and edge count.
pub fn graph_size(run: &Path) -> Result<(usize, usize)> {
    let (pos, edges) = graph_of(run)?;
    Ok((pos.len(), edges.len()))
}

/// How far right the next graph goes: this run's field, 2.6 sensor radii wide.
pub fn graph_width(run: &Path) -> Result<f64> {
    match run_scenario(run)?.agents_kind() {
        Agents::Sensors(f) => Ok(2.6 * f.fusion.sensor_radius),
        Agents::Uavs(_) => anyhow::bail!("{}: not a fusion run, so no sensor graph", run.display()),
    }
}

fn run_scenario(run: &Path) -> Result<Scenario> {
    let path = run.join("scenario.toml");
    let text = std::fs::read_to_string(&path).with_context(|| format!("cannot read {}", path.display()))?;
    Scenario::from_toml_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

/// A sensor graph: the positions, and the edges between them.
type Drawn = (Vec<[f64; 2]>, Vec<(usize, usize)>);

/// The sensor positions and the edges of a fusion run.
fn graph_of(run: &Path) -> Result<Drawn> {
    let sc = run_scenario(run)?;
    let path = run.join("graph.json");
    let text = std::fs::read_to_string(&path).with_context(|| format!("cannot read {}", path.display()))?;
    let v: serde_json::Value = serde_json::from_str(&text).with_context(|| format!("{}", path.display()))?;
    let edges = v["edges"]
        .as_array()
        .map(|a| a.iter().filter_map(|e| Some((e.get(0)?.as_u64()? as usize, e.get(1)?.as_u64()? as usize))).collect())
        .unwrap_or_default();
    Ok((sc.sensor_positions(), edges))
}

/// The distance between every pair of UAVs over time, with the collision distance.
pub fn pairwise(run: &Path, title: &str, d_coll: f64) -> Result<Chart> {
    let p = paths(run)?;
    let mut agents: Vec<&String> = p.paths.keys().filter(|a| a.starts_with("uav")).collect();
    agents.sort_by_key(|a| agent_order(a));
    let at: Vec<BTreeMap<u64, (f64, f64)>> = agents
        .iter()
        .map(|a| p.paths[*a].iter().map(|&(t, x, y)| ((t * 1e3).round() as u64, (x, y))).collect())
        .collect();
    let mut series = vec![];
    for i in 0..agents.len() {
        for j in i + 1..agents.len() {
            let pts: Vec<(f64, f64)> = at[i]
                .iter()
                .filter_map(|(t, a)| at[j].get(t).map(|b| (*t as f64 / 1e3, (a.0 - b.0).hypot(a.1 - b.1))))
                .collect();
            series.push(Series::xy("", Style::Line, pts));
        }
    }
    Ok(Chart {
        title: title.into(),
        x_label: "t (s)".into(),
        y_label: "distance between a pair of UAVs (m)".into(),
        series,
        hlines: vec![(d_coll, format!("d_coll = {d_coll} m"))],
        legend: true,
        ..Chart::default()
    })
}

/// One metrics.csv column over sim time.
pub fn metric(run: &Path, col: &str) -> Result<Vec<(f64, f64)>> {
    Ok(Csv::read(&run.join("metrics.csv"))?.numbers("t", col))
}

/// Human names of metrics.csv columns, with units: a mission's figure by its own label.
pub fn metric_label(col: &str) -> &str {
    if let Some(f) = decswarm_mission::figure_of_column(col) {
        return f.label;
    }
    match col {
        "t_c_ms_mean" => "T_c, mean over agents (ms)",
        "t_c_ms_max" => "T_c, slowest agent (ms)",
        "t_c_cpu_ms_mean" => "T_c in CPU time, mean over agents (ms)",
        "t_c_cpu_ms_max" => "T_c in CPU time, slowest agent (ms)",
        "min_pair_m" => "closest pair at the tick (m)",
        "min_pass_m" => "closest pass during the tick (m)",
        "mean_pair_m" => "mean pairwise distance (m)",
        other => other,
    }
}

/// `decswarm plot RUN_DIR`: every figure that fits the run, into RUN_DIR/figures/.
pub fn plot_run(run: &Path) -> Result<Vec<std::path::PathBuf>> {
    let sc_text = std::fs::read_to_string(run.join("scenario.toml"))
        .with_context(|| format!("{}: not a run directory (no scenario.toml)", run.display()))?;
    let sc = Scenario::from_toml_str(&sc_text).map_err(anyhow::Error::msg)?;
    let dir = run.join("figures");
    let mut out = vec![];
    let name = &sc.name;
    let mut charts: Vec<(&str, Chart)> = vec![];
    if let Some(f) = sc.flight() {
        let goals = f.mission.arrival().is_some();
        charts.push(("trajectories", trajectories(run, &format!("{name}: trajectories"), goals)?));
        charts.push(("pairwise", pairwise(run, &format!("{name}: pairwise distances"), f.nbo().d_coll)?));
    }
    for col in sc.kind().plot_columns() {
        let pts = metric(run, col)?;
        let chart = Chart {
            title: format!("{name}: {}", metric_label(col)),
            x_label: "t (s)".into(),
            y_label: metric_label(col).into(),
            log_y: decswarm_mission::figure_of_column(col).is_some_and(|f| f.log_y),
            series: vec![Series::xy(*col, Style::Line, pts)],
            ..Chart::default()
        };
        charts.push((col, chart));
    }
    for (stem, c) in charts {
        let (png, svg) = decswarm_plot::draw(&c, &dir.join(stem))?;
        out.push(png);
        out.push(svg);
    }
    Ok(out)
}
