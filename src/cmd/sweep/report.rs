//! The figures (PNG and SVG) and the report's section for one sweep, from results.csv and
//! the runs' own files.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use decswarm_mission::scenario::Scenario;
use decswarm_plot::{mean_sd, Chart, Point, Series, Style};

use super::checks::{self, Cell, Run, Scale, Table, Verdict};
use super::grid::{plain, value_name, Job};
use super::results::{self, num, Row};
use super::spec::{PlotKind, PlotSpec, Sweep, TableSpec, Vary};
use crate::cmd::figures;

/// The x position of a varied value: its number, its `at`, or its index (categorical).
pub struct Axis {
    pub numeric: bool,
    pub names: Vec<String>,
    pub at: Vec<f64>,
}

pub fn axis(v: &Vary) -> Axis {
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

/// One check's outcome, for the report's verdict table.
pub struct Claimed {
    /// The sweep's title, whose section has the check's line.
    pub study: String,
    pub claim: String,
    pub test: &'static str,
    pub verdict: Option<Verdict>,
}

/// Where figures go, and where the report that links them is.
struct Out<'a> {
    fig_dir: &'a Path,
    report_dir: &'a Path,
}

/// The report's section for one sweep, and the outcome of its checks.
pub fn section(s: &Sweep, fig_dir: &Path, report_path: &Path) -> anyhow::Result<(String, Vec<Claimed>)> {
    let rows = results::read(s).map_err(|e| anyhow::anyhow!("{e}"))?;
    let out = Out { fig_dir, report_dir: report_path.parent().unwrap_or(Path::new(".")) };
    let mut md = String::new();
    let mut claims = vec![];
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
    for p in &s.spec.plot {
        let keep = |r: &&Row| p.only.iter().all(|(k, v)| r.get(k).is_some_and(|x| *x == plain(v)));
        let rows: Vec<&Row> = rows.iter().filter(keep).collect();
        writeln!(md, "### {}\n", p.title)?;
        match p.kind {
            PlotKind::Xy => claims.extend(xy(&mut md, s, p, &rows, &out)?),
            PlotKind::Series => series(&mut md, s, p, &out)?,
            PlotKind::Trajectories | PlotKind::Pairwise => per_point(&mut md, s, p, &out)?,
            PlotKind::Graphs => graphs(&mut md, s, p, &out)?,
        }
        if !p.note.is_empty() {
            writeln!(md, "**Why.** {}\n", p.note.trim())?;
        }
    }
    for t in &s.spec.table {
        claims.extend(table(&mut md, s, t, &rows)?);
    }
    for c in &mut claims {
        c.study.clone_from(&title);
    }
    Ok((md, claims))
}

/// The report's checks, written out and kept for the verdict table.
fn write_checks(
    md: &mut String,
    list: &[super::spec::Check],
    table: &Table,
    ax: &Axis,
    scale: Scale,
) -> anyhow::Result<Vec<Claimed>> {
    let mut out = vec![];
    for c in list {
        let (line, verdict) = checks::check(c, table, ax, scale);
        writeln!(md, "- {line}")?;
        out.push(Claimed { study: String::new(), claim: c.claim().to_string(), test: c.test(), verdict });
    }
    if !list.is_empty() {
        writeln!(md)?;
    }
    Ok(out)
}

/// The verdict table: every check of every sweep, one line each, with its test and a link
/// to the section that has its numbers.
pub fn verdicts(claims: &[Claimed]) -> String {
    let count = |v: Verdict| claims.iter().filter(|c| c.verdict == Some(v)).count();
    let mut md = String::new();
    let _ = writeln!(
        md,
        "\n## Verdicts\n\nEvery check of every study, one line each: {} agree, {} differ, {} unresolved{}. A \
         claim named after a figure or the conclusions is the thesis's; \"(ours)\" marks decswarm's own. Each \
         study's section has the numbers behind its lines, and why a result differs.\n",
        count(Verdict::Agrees),
        count(Verdict::Differs),
        count(Verdict::Unresolved),
        match claims.iter().filter(|c| c.verdict.is_none()).count() {
            0 => String::new(),
            n => format!(", {n} without data"),
        }
    );
    let _ = writeln!(md, "| claim | verdict | test | study |\n|---|---|---|---|");
    for c in claims {
        let v = c.verdict.map_or("no data", Verdict::show);
        let claim = if c.claim.is_empty() { "(unnamed)" } else { c.claim.as_str() };
        let _ = writeln!(md, "| {claim} | {v} | {} | [{}](#{}) |", c.test, c.study, anchor(&c.study));
    }
    md
}

/// A heading's anchor as GitHub makes it: lower case, spaces to hyphens, other punctuation
/// dropped.
fn anchor(heading: &str) -> String {
    heading
        .chars()
        .filter_map(|c| match c {
            ' ' => Some('-'),
            '-' | '_' => Some(c),
            c if c.is_alphanumeric() => Some(c),
            _ => None,
        })
        .flat_map(char::to_lowercase)
        .collect()
}

fn vary_of<'a>(s: &'a Sweep, k: &str) -> Option<&'a Vary> {
    s.spec.vary.iter().find(|v| v.key == k)
}

/// A results.csv column against a varied key: one line per series value, mean ± sd over
/// seeds, optional polynomial fits; the measured table; the checks.
fn xy(md: &mut String, s: &Sweep, p: &PlotSpec, rows: &[&Row], out: &Out) -> anyhow::Result<Vec<Claimed>> {
    let xk = p.x.as_deref().unwrap_or_default();
    let yk = p.y.as_deref().unwrap_or_default();
    let ax = axis(vary_of(s, xk).ok_or_else(|| anyhow::anyhow!("plot `{}`: x is not a varied key", p.title))?);
    let series_vals: Vec<String> = match p.series.as_deref().and_then(|k| vary_of(s, k)) {
        Some(v) => (0..v.values.len()).map(|i| value_name(v, i)).collect(),
        None => vec![String::new()],
    };
    let mut table = Table::new();
    let mut raw: BTreeMap<&str, Vec<(f64, f64)>> = BTreeMap::new();
    for sv in &series_vals {
        for (xi, xn) in ax.names.iter().enumerate() {
            let runs: Vec<Run> = rows
                .iter()
                .filter(|r| r.get(xk) == Some(xn))
                .filter(|r| p.series.as_ref().is_none_or(|k| r.get(k) == Some(sv)))
                .filter_map(|r| run_of(r, yk))
                .collect();
            raw.entry(sv).or_default().extend(runs.iter().map(|r| (ax.at[xi], r.value)));
            if !runs.is_empty() {
                table.entry(sv.clone()).or_default().push(Cell { xi, runs });
            }
        }
    }
    // One scale for the figure, the table and the checks.
    let scale = Scale::of(p.log_y, &table);
    let mut chart_series = vec![];
    let mut fits = vec![];
    for sv in &series_vals {
        let label = if sv.is_empty() { yk.to_string() } else { sv.clone() };
        // The 95 % CI of the mean, or of the geometric mean on the log scale.
        let pts = table
            .get(sv)
            .into_iter()
            .flatten()
            .filter_map(|c| {
                let (m, lo, hi) = c.interval(scale)?;
                Some(Point { x: ax.at[c.xi], y: m, err: (c.n() > 1).then_some((lo, hi)) })
            })
            .collect();
        if let Some(f) = fit(p, sv, &label, raw.get(sv.as_str()).map_or(&[][..], |v| v), &ax) {
            fits.push(f);
        }
        chart_series.push(Series::new(label, Style::LineMarkers, pts));
    }
    chart_series.extend(fits);
    let chart = Chart {
        title: p.title.clone(),
        x_label: p.x_label.clone(),
        y_label: format!(
            "{} (bars: 95 % CI of the {}mean over seeds)",
            p.y_label,
            if scale == Scale::Log { "geometric " } else { "" }
        ),
        series: chart_series,
        log_y: p.log_y,
        hlines: p.hline.map(|h| vec![(h, p.hline_label.clone())]).unwrap_or_default(),
        x_labels: (!ax.numeric).then(|| ax.names.clone()),
        legend: true,
        ..Chart::default()
    };
    figure(md, p, &chart, out)?;
    measured(md, xk, yk, &series_vals, &table, &ax, scale)?;
    write_checks(md, &p.check, &table, &ax, scale)
}

/// A results.csv row as a check's run: its seed and its `y`, if it has both.
fn run_of(r: &Row, y: &str) -> Option<Run> {
    Some(Run { seed: r.get("seed")?.parse().ok()?, value: num(r, y)? })
}

/// The plot's least-squares polynomial of one series, when it asks for one.
fn fit(p: &PlotSpec, sv: &str, label: &str, raw: &[(f64, f64)], ax: &Axis) -> Option<Series> {
    let deg = p.fit?;
    if !p.fit_series.is_empty() && !p.fit_series.iter().any(|f| f == sv) {
        return None;
    }
    let f = decswarm_plot::polyfit(raw, deg)?;
    let lo = ax.at.iter().cloned().fold(f64::INFINITY, f64::min);
    let hi = ax.at.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let xs: Vec<f64> = (0..=60).map(|i| lo + (hi - lo) * i as f64 / 60.0).collect();
    Some(Series::xy(format!("{label}: degree-{deg} fit"), Style::Dashed, xs.iter().map(|&x| (x, f(x)))))
}

/// The measured table of an xy plot: x down, series across; on a log axis the geometric
/// mean and its interval.
fn measured(
    md: &mut String,
    xk: &str,
    yk: &str,
    cols: &[String],
    table: &Table,
    ax: &Axis,
    scale: Scale,
) -> std::fmt::Result {
    let what = match scale {
        Scale::Linear => "mean ± the half-width of its 95 % CI over seeds",
        Scale::Log => "geometric mean [its 95 % CI] over seeds",
    };
    writeln!(md, "**decswarm** ({yk}, {what}, n runs):\n")?;
    let head: Vec<String> = cols.iter().map(|c| if c.is_empty() { yk.to_string() } else { c.to_string() }).collect();
    writeln!(md, "| {xk} | {} |", head.join(" | "))?;
    writeln!(md, "|---|{}", "---|".repeat(cols.len()))?;
    for (xi, xn) in ax.names.iter().enumerate() {
        let cells: Vec<String> = cols
            .iter()
            .map(|c| {
                table
                    .get(c)
                    .and_then(|v| v.iter().find(|e| e.xi == xi))
                    .and_then(|e| {
                        let (m, lo, hi) = e.interval(scale)?;
                        Some(match scale {
                            Scale::Linear => format!("{} ± {} ({})", sig(m), sig(hi - m), e.n()),
                            Scale::Log => format!("{} [{}, {}] ({})", sig(m), sig(lo), sig(hi), e.n()),
                        })
                    })
                    .unwrap_or_else(|| "–".into())
            })
            .collect();
        writeln!(md, "| {xn} | {} |", cells.join(" | "))?;
    }
    writeln!(md)
}

/// A metrics.csv column over time, one line per point (seeds averaged tick by tick).
fn series(md: &mut String, s: &Sweep, p: &PlotSpec, out: &Out) -> anyhow::Result<()> {
    let yk = p.y.as_deref().unwrap_or_default();
    let mut series = vec![];
    let mut lines = vec![];
    for job in s.jobs.iter().filter(|j| j.rep == 0 && job_matches(s, j, &p.only)) {
        let mut by_t: BTreeMap<i64, Vec<f64>> = BTreeMap::new();
        for j in s.jobs.iter().filter(|j| j.point == job.point) {
            for (t, v) in figures::metric(&j.dir, yk).unwrap_or_default() {
                by_t.entry((t * 1e3).round() as i64).or_default().push(v);
            }
        }
        let pts: Vec<Point> =
            by_t.iter().map(|(t, v)| Point { x: *t as f64 / 1e3, y: mean_sd(v).0, err: None }).collect();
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
    figure(md, p, &chart, out)?;
    writeln!(md, "**decswarm** ({yk} over all ticks, mean ± sd; seeds averaged per tick in the figure):\n")?;
    writeln!(md, "| point | {yk} |\n|---|---|")?;
    for l in lines {
        writeln!(md, "{l}")?;
    }
    writeln!(md)?;
    Ok(())
}

/// One figure per point, from the first seed's run: trajectories or pairwise distances.
fn per_point(md: &mut String, s: &Sweep, p: &PlotSpec, out: &Out) -> anyhow::Result<()> {
    let mut imgs = vec![];
    for job in s.jobs.iter().filter(|j| j.rep == 0 && job_matches(s, j, &p.only)) {
        let label = point_label(s, job);
        let slug: String =
            job.values.join("-").chars().map(|c| if c.is_ascii_alphanumeric() { c } else { '-' }).collect();
        let title = format!("{}: {label}", p.title);
        let sc = Scenario::from_toml_str(&job.scenario).map_err(anyhow::Error::msg)?;
        let f = sc
            .flight()
            .ok_or_else(|| anyhow::anyhow!("{}: a {} run has no UAVs", job.dir.display(), sc.kind().name()))?;
        let chart = match p.kind {
            PlotKind::Trajectories => figures::trajectories(&job.dir, &title, f.mission.arrival().is_some())?,
            PlotKind::Pairwise => figures::pairwise(&job.dir, &title, p.hline.unwrap_or(f.nbo().d_coll))?,
            PlotKind::Xy | PlotKind::Series | PlotKind::Graphs => {
                unreachable!("one figure per point only for trajectories and pairwise")
            }
        };
        let (png, _) = decswarm_plot::draw(&chart, &out.fig_dir.join(format!("{}-{slug}", p.file)))?;
        imgs.push(format!("![{title}]({})", rel(out.report_dir, &png)));
    }
    writeln!(md, "{}\n", imgs.join("\n"))?;
    if !p.thesis.is_empty() {
        writeln!(md, "**Thesis.** {}\n", p.thesis.trim())?;
    }
    Ok(())
}

/// The first seed's sensor graph of every point in one figure, side by side, with a table
/// of each graph's size.
fn graphs(md: &mut String, s: &Sweep, p: &PlotSpec, out: &Out) -> anyhow::Result<()> {
    let mut series = vec![];
    let mut lines = vec![];
    let mut offset = 0.0;
    for (g, job) in s.jobs.iter().filter(|j| j.rep == 0 && job_matches(s, j, &p.only)).enumerate() {
        let label = point_label(s, job);
        let g_series = figures::graph(&job.dir, &label, offset, g)?;
        let (n, edges) = figures::graph_size(&job.dir)?;
        let mean_degree = 2.0 * edges as f64 / n.max(1) as f64;
        lines.push(format!("| {label} | {n} | {edges} | {} |", sig(mean_degree)));
        offset += figures::graph_width(&job.dir)?;
        series.extend(g_series);
    }
    let chart = Chart {
        title: p.title.clone(),
        x_label: if p.x_label.is_empty() { "x (m), graphs side by side".into() } else { p.x_label.clone() },
        y_label: if p.y_label.is_empty() { "y (m)".into() } else { p.y_label.clone() },
        series,
        equal_aspect: true,
        legend: true,
        ..Chart::default()
    };
    figure(md, p, &chart, out)?;
    writeln!(md, "**decswarm** (the graphs drawn, first seed):\n")?;
    writeln!(md, "| point | sensors | edges | mean degree |\n|---|---|---|---|")?;
    for l in lines {
        writeln!(md, "{l}")?;
    }
    writeln!(md)?;
    Ok(())
}

/// A `[[table]]`: rows and columns two varied keys, decswarm's means next to the thesis's;
/// its checks take the rows as x and the columns as series.
fn table(md: &mut String, s: &Sweep, t: &TableSpec, rows: &[Row]) -> anyhow::Result<Vec<Claimed>> {
    let (Some(rv), Some(cv)) = (vary_of(s, &t.rows), vary_of(s, &t.cols)) else {
        anyhow::bail!("table `{}`: rows and cols must be varied keys", t.title);
    };
    writeln!(md, "### {}\n", t.title)?;
    if !t.thesis.is_empty() {
        writeln!(md, "**Thesis.** {}\n", t.thesis.trim())?;
    }
    let cols: Vec<String> = (0..cv.values.len()).map(|i| value_name(cv, i)).collect();
    let head: Vec<String> = cols.iter().map(|c| format!("{c} (decswarm) | {c} (thesis)")).collect();
    writeln!(md, "| {} | {} |", t.rows, head.join(" | "))?;
    writeln!(md, "|---|{}", "---|---|".repeat(cols.len()))?;
    for ri in 0..rv.values.len() {
        let rn = value_name(rv, ri);
        let cells: Vec<String> = cols.iter().map(|c| table_cell(t, rows, &rn, c)).collect();
        writeln!(md, "| {rn} | {} |", cells.join(" | "))?;
    }
    writeln!(md)?;
    let ax = axis(rv);
    let mut runs = Table::new();
    for c in &cols {
        for (xi, xn) in ax.names.iter().enumerate() {
            let here: Vec<Run> = rows
                .iter()
                .filter(|r| r.get(&t.rows) == Some(xn) && r.get(&t.cols) == Some(c))
                .filter_map(|r| run_of(r, &t.value))
                .collect();
            if !here.is_empty() {
                runs.entry(c.clone()).or_default().push(Cell { xi, runs: here });
            }
        }
    }
    let claims = write_checks(md, &t.check, &runs, &ax, Scale::Linear)?;
    if !t.note.is_empty() {
        writeln!(md, "**Why.** {}\n", t.note.trim())?;
    }
    Ok(claims)
}

fn table_cell(t: &TableSpec, rows: &[Row], rn: &str, c: &str) -> String {
    let here: Vec<&Row> = rows
        .iter()
        .filter(|r| r.get(&t.rows).is_some_and(|x| x == rn) && r.get(&t.cols).is_some_and(|x| x == c))
        .collect();
    let ys: Vec<f64> = here.iter().filter_map(|r| num(r, &t.value)).collect();
    let n_all = here.len();
    let m = if ys.is_empty() {
        format!("none of {n_all}")
    } else {
        let (m, lo, _) = super::stats::mean_ci(&ys).unwrap_or((f64::NAN, f64::NAN, f64::NAN));
        let h = m - lo;
        let missing =
            if ys.len() < n_all { format!(", {} of {n_all} had none", n_all - ys.len()) } else { String::new() };
        format!("{} ± {} {} (95 % CI){missing}", sig(m), sig(h), t.unit)
    };
    let e = t.expect.iter().find(|e| e.row == rn && e.col == c).map(|e| format!("{} {}", sig(e.value), t.unit));
    format!("{m} | {}", e.unwrap_or_else(|| "–".into()))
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

/// Draws a plot's chart, and puts it and the thesis's claim into the report.
fn figure(md: &mut String, p: &PlotSpec, chart: &Chart, out: &Out) -> anyhow::Result<()> {
    let (png, _) = decswarm_plot::draw(chart, &out.fig_dir.join(&p.file))?;
    writeln!(md, "![{}]({})\n", p.title, rel(out.report_dir, &png))?;
    if !p.thesis.is_empty() {
        writeln!(md, "**Thesis.** {}\n", p.thesis.trim())?;
    }
    Ok(())
}

/// 3 significant digits.
pub fn sig(v: f64) -> String {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn anchors_are_githubs() {
        assert_eq!(
            anchor("Fusion: error against M, M ∈ {1, …, 9} (thesis ch. 4)"),
            "fusion-error-against-m-m--1--9-thesis-ch-4"
        );
        assert_eq!(
            anchor("T_c against the number of UAVs (thesis ch. 1–2)"),
            "t_c-against-the-number-of-uavs-thesis-ch-12"
        );
    }

    #[test]
    fn the_verdict_table_counts_and_links_every_check() {
        let c = |claim: &str, verdict| Claimed {
            study: "Formation control".into(),
            claim: claim.into(),
            test: "t",
            verdict,
        };
        let md = verdicts(&[
            c("Fig. 2.2: no pair closer than 10 m", Some(Verdict::Differs)),
            c("(ours) a", Some(Verdict::Agrees)),
            c("(ours) b", None),
        ]);
        assert!(md.contains("1 agree, 1 differ, 0 unresolved, 1 without data"), "{md}");
        assert!(md.contains(
            "| Fig. 2.2: no pair closer than 10 m | **differs** | t | [Formation control](#formation-control) |"
        ));
        assert!(md.contains("| (ours) b | no data |"));
    }
}
