//! The thesis's claims, checked against the runs of an xy plot, seed by seed. Every series
//! of a sweep runs on the same seeds at every x, so comparisons are paired:
//!
//! - `lower` / `higher`: at each x, the per-seed differences (of logs, for a quantity on a
//!   log axis: the ratio), their mean with its 95 % t interval, and the exact Wilcoxon
//!   signed-rank test, Holm-corrected over the x values. A claim holds at an x when both
//!   put it on the claimed side at 5 %; it agrees when it holds at every x, differs when
//!   the opposite holds at some x, and is unresolved otherwise.
//! - `within`: `lower` against the other series scaled by a factor ("at most 10 % more").
//! - `increasing` / `decreasing`: each seed's trend over x (the least-squares slope, per
//!   decade of x when the axis spans two decades or more; Spearman's ρ over an ordered
//!   categorical axis), and the same two tests over the seeds.
//! - `argmin`: the thesis's x against every other x, paired as `lower`, Holm-corrected.
//! - `near`: the mean (the geometric mean on a log axis) at one x, its 95 % t interval
//!   against the thesis's band.
//! - `above` / `below`: a worst case over every run: the lowest (highest) run, and how many
//!   runs of how many cross the bound. One crossing run is enough to differ.
//!
//! The statistics are `stats.rs`'s.

use std::collections::{BTreeMap, BTreeSet};

use super::grid::plain;
use super::report::{sig, Axis};
use super::spec::Check;
use super::stats::{holm, mean_ci, slope, spearman, wilcoxon};

/// One run's value at one point, with its seed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Run {
    pub seed: u64,
    pub value: f64,
}

/// One measured point of an xy plot: the x value's index, and its runs.
#[derive(Clone, Debug, PartialEq)]
pub struct Cell {
    pub xi: usize,
    pub runs: Vec<Run>,
}

/// An xy plot's cells, by series (the empty name when there is one series).
pub type Table = BTreeMap<String, Vec<Cell>>;

/// The significance level of every test.
const ALPHA: f64 = 0.05;

/// How values are compared: as they are, or as logs (geometric means and ratios) for a
/// quantity that spans decades and is plotted on a log axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scale {
    Linear,
    Log,
}

impl Scale {
    /// The plot's scale for a check: the log scale when the plot is on a log axis and every
    /// value of the table is positive.
    pub fn of(log_y: bool, table: &Table) -> Scale {
        let positive = table.values().flatten().flat_map(|c| &c.runs).all(|r| r.value > 0.0);
        if log_y && positive {
            Scale::Log
        } else {
            Scale::Linear
        }
    }
    fn to(self, v: f64) -> f64 {
        match self {
            Scale::Linear => v,
            Scale::Log => v.ln(),
        }
    }
    fn back(self, v: f64) -> f64 {
        match self {
            Scale::Linear => v,
            Scale::Log => v.exp(),
        }
    }
    /// What a paired difference on this scale is called.
    fn difference(self) -> &'static str {
        match self {
            Scale::Linear => "difference",
            Scale::Log => "ratio",
        }
    }
}

impl Cell {
    pub fn n(&self) -> usize {
        self.runs.len()
    }
    /// The centre and the 95 % t interval of this point on `scale`, back on the values'
    /// scale: the mean, or the geometric mean (whose interval has no negative end).
    pub fn interval(&self, scale: Scale) -> Option<(f64, f64, f64)> {
        let v: Vec<f64> = self.runs.iter().map(|r| scale.to(r.value)).collect();
        let (m, lo, hi) = mean_ci(&v)?;
        Some((scale.back(m), scale.back(lo), scale.back(hi)))
    }
}

/// A check's outcome: the thesis's claim holds, fails, or the tests cannot tell.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    Agrees,
    Differs,
    Unresolved,
}

impl Verdict {
    fn of(holds: bool, fails: bool) -> Verdict {
        match (holds, fails) {
            (true, _) => Verdict::Agrees,
            (false, true) => Verdict::Differs,
            (false, false) => Verdict::Unresolved,
        }
    }
    pub fn show(self) -> &'static str {
        match self {
            Verdict::Agrees => "**agrees**",
            Verdict::Differs => "**differs**",
            Verdict::Unresolved => "**unresolved**",
        }
    }
}

/// Which side of zero a test puts a difference (or a trend) on, at 5 %.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Side {
    Below,
    Above,
    Neither,
}

/// Paired differences over the seeds two cells share, on a scale: their mean with its
/// 95 % t interval, and the exact Wilcoxon p.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Paired {
    n: usize,
    mean: f64,
    lo: f64,
    hi: f64,
    p: f64,
}

fn paired(a: &Cell, b: &Cell, scale: Scale) -> Option<Paired> {
    paired_by(a, b, 1.0, scale)
}

/// `paired` against `b` scaled by `factor`.
fn paired_by(a: &Cell, b: &Cell, factor: f64, scale: Scale) -> Option<Paired> {
    let by: BTreeMap<u64, f64> = b.runs.iter().map(|r| (r.seed, r.value * factor)).collect();
    let d: Vec<f64> = a.runs.iter().filter_map(|r| by.get(&r.seed).map(|&v| scale.to(r.value) - scale.to(v))).collect();
    over(&d)
}

/// The mean of `d` with its 95 % t interval and the exact Wilcoxon p (1 when every value
/// is 0).
fn over(d: &[f64]) -> Option<Paired> {
    let (mean, lo, hi) = mean_ci(d)?;
    Some(Paired { n: d.len(), mean, lo, hi, p: wilcoxon(d).unwrap_or(1.0) })
}

impl Paired {
    /// The side, at the Holm-adjusted p `p`: both the interval and the test must put it there.
    fn side(&self, p: f64) -> Side {
        match (p < ALPHA, self.hi < 0.0, self.lo > 0.0) {
            (true, true, _) => Side::Below,
            (true, _, true) => Side::Above,
            _ => Side::Neither,
        }
    }
    /// The mean and interval back on the values' scale, and the p.
    fn show(&self, scale: Scale, p: f64) -> String {
        let (m, lo, hi) = (scale.back(self.mean), scale.back(self.lo), scale.back(self.hi));
        format!("{} [{}, {}], p {}", sig(m), sig(lo), sig(hi), sig(p))
    }
}

/// The report's line for one check, with its verdict; and the verdict (None without data).
pub fn check(c: &Check, table: &Table, ax: &Axis, scale: Scale) -> (String, Option<Verdict>) {
    let (line, v) = judge(c, table, ax, scale);
    match v {
        Some(v) => (format!("{line}: {}", v.show()), Some(v)),
        None => (line, None),
    }
}

/// A check's line (without its verdict) and its verdict; None when there is no data.
pub fn judge(c: &Check, table: &Table, ax: &Axis, scale: Scale) -> (String, Option<Verdict>) {
    match c {
        Check::Lower { series, than, claim } => compare(table, ax, (series, than, 1.0), claim, true, scale),
        Check::Higher { series, than, claim } => compare(table, ax, (series, than, 1.0), claim, false, scale),
        Check::Within { series, than, factor, claim } => {
            compare(table, ax, (series, than, *factor), claim, true, scale)
        }
        Check::Increasing { series, claim } => trend(table, ax, series, claim, true, scale),
        Check::Decreasing { series, claim } => trend(table, ax, series, claim, false, scale),
        Check::Near { series, x, expect, tol, claim } => near(table, ax, series, x, (*expect, *tol), claim, scale),
        Check::Argmin { series, x, claim } => argmin(table, ax, series, x, claim, scale),
        Check::Above { series, expect, claim } => bound(table, ax, series, *expect, claim, true),
        Check::Below { series, expect, claim } => bound(table, ax, series, *expect, claim, false),
    }
}

/// "claim: " before a line, when the check states its claim.
fn prefix(claim: &str) -> String {
    if claim.is_empty() {
        String::new()
    } else {
        format!("{claim}: ")
    }
}

fn no_data(claim: &str, what: &str) -> (String, Option<Verdict>) {
    (format!("{}no data for {what}", prefix(claim)), None)
}

/// `lower` / `higher` / `within`: one series against another (scaled by `factor`), paired
/// at each x.
fn compare(
    table: &Table,
    ax: &Axis,
    (series, than, factor): (&str, &str, f64),
    claim: &str,
    lower: bool,
    scale: Scale,
) -> (String, Option<Verdict>) {
    let (Some(a), Some(b)) = (table.get(series), table.get(than)) else {
        return no_data(claim, &format!("{series} or {than}"));
    };
    let pairs: Vec<(usize, Paired)> = a
        .iter()
        .filter_map(|ca| {
            let cb = b.iter().find(|c| c.xi == ca.xi)?;
            Some((ca.xi, paired_by(ca, cb, factor, scale)?))
        })
        .collect();
    if pairs.is_empty() {
        return no_data(claim, &format!("{series} and {than} on the same seeds"));
    }
    let adj = holm(&pairs.iter().map(|(_, p)| p.p).collect::<Vec<_>>());
    let sides: Vec<Side> = pairs.iter().zip(&adj).map(|((_, p), &q)| p.side(q)).collect();
    let (want, other) = if lower { (Side::Below, Side::Above) } else { (Side::Above, Side::Below) };
    let cells: Vec<String> =
        pairs.iter().zip(&adj).map(|((xi, p), &q)| format!("{} {}", ax.names[*xi], p.show(scale, q))).collect();
    let n = pairs.iter().map(|(_, p)| p.n).min().unwrap_or(0);
    let count = |s: Side| sides.iter().filter(|x| **x == s).count();
    let against = if factor == 1.0 { than.to_string() } else { format!("{} × {than}", sig(factor)) };
    let line = format!(
        "{}{series} against {against}, paired at each x over {n}+ seeds (the {}, its 95 % CI, the exact \
         Wilcoxon signed-rank p Holm-corrected over {} x values): {}; {} at {} of {}, {} at {}",
        prefix(claim),
        scale.difference(),
        pairs.len(),
        cells.join("; "),
        if lower { "lower" } else { "higher" },
        count(want),
        pairs.len(),
        if lower { "higher" } else { "lower" },
        count(other)
    );
    (line, Some(Verdict::of(count(want) == pairs.len(), count(other) > 0)))
}

/// A seed's trend statistic of y against x.
type Stat = fn(&[f64], &[f64]) -> Option<f64>;

/// Each seed's values over x, by x index.
fn by_seed(cells: &[Cell]) -> BTreeMap<u64, Vec<(usize, f64)>> {
    let mut out: BTreeMap<u64, Vec<(usize, f64)>> = BTreeMap::new();
    for c in cells {
        for r in &c.runs {
            out.entry(r.seed).or_default().push((c.xi, r.value));
        }
    }
    out
}

/// `increasing` / `decreasing`: each seed's trend over x, tested over the seeds.
fn trend(
    table: &Table,
    ax: &Axis,
    series: &str,
    claim: &str,
    increasing: bool,
    scale: Scale,
) -> (String, Option<Verdict>) {
    let Some(v) = table.get(series) else { return no_data(claim, series) };
    let decades = ax.numeric && ax.at.iter().all(|x| *x > 0.0) && {
        let (lo, hi) = ax.at.iter().fold((f64::INFINITY, 0.0f64), |(l, h), x| (l.min(*x), h.max(*x)));
        hi / lo >= 100.0
    };
    let stat: Stat = if ax.numeric { slope } else { spearman };
    let what = match (ax.numeric, decades) {
        (false, _) => "Spearman's ρ over the ordered x values".to_string(),
        (true, true) => format!("least-squares slope of {} per decade of x", y_name(scale)),
        (true, false) => format!("least-squares slope of {} per unit of x", y_name(scale)),
    };
    let stats: Vec<f64> = by_seed(v)
        .values()
        .filter_map(|pts| {
            let x: Vec<f64> = pts
                .iter()
                .map(|&(xi, _)| match (ax.numeric, decades) {
                    (false, _) => xi as f64,
                    (true, true) => ax.at[xi].log10(),
                    (true, false) => ax.at[xi],
                })
                .collect();
            let y: Vec<f64> = pts.iter().map(|&(_, y)| scale.to(y)).collect();
            stat(&x, &y)
        })
        .collect();
    let Some(t) = over(&stats) else { return no_data(claim, &format!("{series} over two x values")) };
    let side = t.side(t.p);
    let verdict = if increasing {
        Verdict::of(side == Side::Above, side == Side::Below)
    } else {
        Verdict::of(side == Side::Below, side == Side::Above)
    };
    let name = if series.is_empty() { "the measurement" } else { series };
    let line = format!(
        "{}{name}: each seed's {what}, over {} seeds: mean {} (95 % CI [{}, {}]), exact Wilcoxon signed-rank p {}",
        prefix(claim),
        t.n,
        sig(t.mean),
        sig(t.lo),
        sig(t.hi),
        sig(t.p)
    );
    (line, Some(verdict))
}

fn y_name(scale: Scale) -> &'static str {
    match scale {
        Scale::Linear => "the value",
        Scale::Log => "ln(value)",
    }
}

/// `near`: a series at one x within a relative band of the thesis's value.
fn near(
    table: &Table,
    ax: &Axis,
    series: &str,
    x: &toml::Value,
    (expect, tol): (f64, f64),
    claim: &str,
    scale: Scale,
) -> (String, Option<Verdict>) {
    let xn = plain(x);
    let xi = ax.names.iter().position(|n| *n == xn);
    let got = xi.and_then(|xi| table.get(series)?.iter().find(|e| e.xi == xi));
    let Some((m, lo, hi)) = got.and_then(|g| g.interval(scale)) else { return no_data(claim, series) };
    let (b_lo, b_hi) = (expect - expect.abs() * tol, expect + expect.abs() * tol);
    let inside = lo >= b_lo && hi <= b_hi;
    let outside = hi < b_lo || lo > b_hi;
    let centre = match scale {
        Scale::Linear => "mean",
        Scale::Log => "geometric mean",
    };
    let line = format!(
        "{}{series} at {xn}: {centre} {} (95 % CI [{}, {}]) against the thesis's {} (within {:.0} %?)",
        prefix(claim),
        sig(m),
        sig(lo),
        sig(hi),
        sig(expect),
        tol * 100.0
    );
    (line, Some(Verdict::of(inside, outside)))
}

/// `argmin`: the thesis's x against every other x of the series, paired over the seeds.
fn argmin(
    table: &Table,
    ax: &Axis,
    series: &str,
    x: &toml::Value,
    claim: &str,
    scale: Scale,
) -> (String, Option<Verdict>) {
    let Some(v) = table.get(series) else { return no_data(claim, series) };
    let want = plain(x);
    let Some(w) = ax.names.iter().position(|n| *n == want).and_then(|wi| v.iter().find(|e| e.xi == wi)) else {
        return no_data(claim, &format!("{series} at {want}"));
    };
    let centre = |c: &Cell| c.interval(scale).map_or(f64::INFINITY, |i| i.0);
    let Some(best) = v.iter().min_by(|a, b| centre(a).total_cmp(&centre(b))) else { return no_data(claim, series) };
    let others: Vec<(usize, Paired)> =
        v.iter().filter(|e| e.xi != w.xi).filter_map(|e| Some((e.xi, paired(w, e, scale)?))).collect();
    let adj = holm(&others.iter().map(|(_, p)| p.p).collect::<Vec<_>>());
    let sides: Vec<Side> = others.iter().zip(&adj).map(|((_, p), &q)| p.side(q)).collect();
    let below = sides.iter().filter(|s| **s == Side::Below).count();
    let beaten: Vec<&str> = others
        .iter()
        .zip(&sides)
        .filter(|(_, s)| **s == Side::Above)
        .map(|((xi, _), _)| ax.names[*xi].as_str())
        .collect();
    let line = format!(
        "{}{series} is lowest at {} ({}); the thesis says {want} ({}): against each other x, paired over the \
         seeds (exact Wilcoxon signed-rank, Holm-corrected over {}), it is lower than {below} and higher than {}{}",
        prefix(claim),
        ax.names[best.xi],
        sig(centre(best)),
        sig(centre(w)),
        others.len(),
        beaten.len(),
        if beaten.is_empty() { String::new() } else { format!(" ({})", beaten.join(", ")) }
    );
    (line, Some(Verdict::of(!others.is_empty() && below == others.len(), !beaten.is_empty())))
}

/// `above` / `below`: a worst case over every run of a series against a bound.
fn bound(table: &Table, ax: &Axis, series: &str, expect: f64, claim: &str, above: bool) -> (String, Option<Verdict>) {
    let Some(v) = table.get(series) else { return no_data(claim, series) };
    let runs: Vec<(usize, Run)> = v.iter().flat_map(|c| c.runs.iter().map(move |r| (c.xi, *r))).collect();
    let key = |r: &(usize, Run)| if above { r.1.value } else { -r.1.value };
    let Some(&(xi, worst)) = runs.iter().min_by(|a, b| key(a).total_cmp(&key(b))) else {
        return no_data(claim, series);
    };
    let crossing = runs.iter().filter(|(_, r)| if above { r.value < expect } else { r.value > expect }).count();
    let seeds: BTreeSet<u64> = runs.iter().map(|(_, r)| r.seed).collect();
    let (word, side) = if above { ("lowest", "below") } else { ("highest", "above") };
    let name = if series.is_empty() { "the measurement" } else { series };
    let line = format!(
        "{}{name}'s {word} run (the worst case over {} runs, {} seeds) is {} at {} (seed {}); {crossing} of {} runs \
         {side} {}",
        prefix(claim),
        runs.len(),
        seeds.len(),
        sig(worst.value),
        ax.names[xi],
        worst.seed,
        runs.len(),
        sig(expect)
    );
    (line, Some(if crossing == 0 { Verdict::Agrees } else { Verdict::Differs }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn axis(n: usize) -> Axis {
        Axis { numeric: true, names: (1..=n).map(|i| i.to_string()).collect(), at: (1..=n).map(|i| i as f64).collect() }
    }

    /// A series: cells[x][seed] is its value at x for seed `seed`.
    fn series(cells: &[Vec<f64>]) -> Vec<Cell> {
        let cell = |(xi, v): (usize, &Vec<f64>)| Cell {
            xi,
            runs: v.iter().enumerate().map(|(seed, &value)| Run { seed: seed as u64, value }).collect(),
        };
        cells.iter().enumerate().map(cell).collect()
    }

    fn verdict(c: &Check, t: &Table, ax: &Axis, scale: Scale) -> Option<Verdict> {
        judge(c, t, ax, scale).1
    }

    fn lower(a: &str, b: &str) -> Check {
        Check::Lower { series: a.into(), than: b.into(), claim: String::new() }
    }

    /// Each seed's level differs a lot (graphs, noise), and `a` sits 1 below `b` on every
    /// seed. Unpaired, the two means' intervals overlap; paired, every seed agrees.
    #[test]
    fn a_paired_difference_that_pooled_intervals_miss_is_found() {
        let level: Vec<f64> = (0..10).map(|s| 100.0 * s as f64).collect();
        let b: Vec<f64> = level.iter().map(|l| l + 50.0).collect();
        let a: Vec<f64> = b.iter().enumerate().map(|(s, v)| v - 1.0 - 0.01 * s as f64).collect();
        let t = Table::from([
            ("a".to_string(), series(std::slice::from_ref(&a))),
            ("b".to_string(), series(std::slice::from_ref(&b))),
        ]);
        let (_, lo_b, _) = mean_ci(&b).unwrap();
        let (_, _, hi_a) = mean_ci(&a).unwrap();
        assert!(hi_a > lo_b, "the unpaired intervals overlap");
        assert_eq!(verdict(&lower("a", "b"), &t, &axis(1), Scale::Linear), Some(Verdict::Agrees));
        assert_eq!(verdict(&lower("b", "a"), &t, &axis(1), Scale::Linear), Some(Verdict::Differs));
    }

    /// Lower at one x and higher at the other: an average over x would hide it.
    #[test]
    fn a_reversal_at_one_x_differs() {
        let b = vec![vec![10.0; 10], vec![10.0; 10]];
        let a = vec![(0..10).map(|s| 5.0 + 0.1 * s as f64).collect(), (0..10).map(|s| 20.0 + 0.1 * s as f64).collect()];
        let t = Table::from([("a".to_string(), series(&a)), ("b".to_string(), series(&b))]);
        let (line, v) = judge(&lower("a", "b"), &t, &axis(2), Scale::Linear);
        assert_eq!(v, Some(Verdict::Differs), "{line}");
        assert!(line.contains("lower at 1 of 2, higher at 1"), "{line}");
    }

    /// Squared errors spread over decades: the mean ± t·se runs below 0, the interval of
    /// the geometric mean cannot; and the ratio separates what the differences do not.
    #[test]
    fn a_heavy_tailed_quantity_has_no_negative_bound() {
        let heavy = vec![1e-3, 2e-3, 5e-3, 1e-2, 3e-2, 0.1, 1.0, 10.0, 1e3, 1e6];
        let c = series(std::slice::from_ref(&heavy)).remove(0);
        let (_, lo, _) = c.interval(Scale::Linear).unwrap();
        assert!(lo < 0.0, "the linear interval of a positive quantity goes negative: {lo}");
        let (gm, lo, hi) = c.interval(Scale::Log).unwrap();
        assert!(lo > 0.0 && lo < gm && gm < hi, "{lo} {gm} {hi}");
        // b is a hundred times a on every seed.
        let b: Vec<f64> = heavy.iter().map(|v| v * 100.0).collect();
        let t = Table::from([("a".to_string(), series(&[heavy])), ("b".to_string(), series(&[b]))]);
        assert_eq!(Scale::of(true, &t), Scale::Log);
        let (line, v) = judge(&lower("a", "b"), &t, &axis(1), Scale::Log);
        assert_eq!(v, Some(Verdict::Agrees), "{line}");
        assert!(
            line.contains("the ratio") && line.contains("1 0.0100 [") && line.contains("lower at 1 of 1"),
            "{line}"
        );
        let mut with_zero = t.clone();
        with_zero.get_mut("a").unwrap()[0].runs[0].value = 0.0;
        assert_eq!(Scale::of(true, &with_zero), Scale::Linear, "a zero cannot go on the log scale");
    }

    /// Nine of ten seeds lower: p = 0.027 at each of three x, which Holm's correction
    /// raises to 0.082. Alone, the same x agrees.
    #[test]
    fn holms_correction_is_applied_over_the_x_values() {
        let d: Vec<f64> = (1..=10).map(|i| if i == 6 { 6.0 } else { -(i as f64) }).collect();
        assert!((wilcoxon(&d).unwrap() - 0.02734375).abs() < 1e-12);
        let b = vec![vec![100.0; 10]; 3];
        let a: Vec<Vec<f64>> = (0..3).map(|_| d.iter().map(|x| 100.0 + x).collect()).collect();
        let t = Table::from([("a".to_string(), series(&a)), ("b".to_string(), series(&b))]);
        let (line, v) = judge(&lower("a", "b"), &t, &axis(3), Scale::Linear);
        assert_eq!(v, Some(Verdict::Unresolved), "{line}");
        assert!(line.contains("p 0.082"), "{line}");
        let t1 = Table::from([("a".to_string(), series(&a[..1])), ("b".to_string(), series(&b[..1]))]);
        assert_eq!(verdict(&lower("a", "b"), &t1, &axis(1), Scale::Linear), Some(Verdict::Agrees));
    }

    /// Every run but one keeps 10 m, and the means all do: the one run is the worst case.
    #[test]
    fn a_worst_case_fails_on_one_bad_run() {
        let mut cells = vec![vec![14.0; 10], vec![15.0; 10]];
        cells[1][7] = 9.5;
        let t = Table::from([(String::new(), series(&cells))]);
        let above = Check::Above { series: String::new(), expect: 10.0, claim: String::new() };
        let (line, v) = judge(&above, &t, &axis(2), Scale::Linear);
        assert_eq!(v, Some(Verdict::Differs), "{line}");
        assert!(line.contains("9.50 at 2 (seed 7); 1 of 20 runs below 10.0"), "{line}");
        cells[1][7] = 10.5;
        let t = Table::from([(String::new(), series(&cells))]);
        assert_eq!(verdict(&above, &t, &axis(2), Scale::Linear), Some(Verdict::Agrees));
    }

    /// Trends are each seed's: a slope per decade on an axis over decades, Spearman's ρ
    /// over ordered categories.
    #[test]
    fn trends_are_tested_over_the_seeds() {
        let rising: Vec<Vec<f64>> = (0..4).map(|x| (0..10).map(|s| x as f64 + 0.05 * s as f64).collect()).collect();
        let t = Table::from([(String::new(), series(&rising))]);
        let inc = Check::Increasing { series: String::new(), claim: String::new() };
        let dec = Check::Decreasing { series: String::new(), claim: String::new() };
        let decades = Axis {
            numeric: true,
            names: vec!["1".into(), "10".into(), "100".into(), "1000".into()],
            at: vec![1.0, 10.0, 100.0, 1000.0],
        };
        let (line, v) = judge(&inc, &t, &decades, Scale::Linear);
        assert_eq!(v, Some(Verdict::Agrees), "{line}");
        assert!(line.contains("per decade of x") && line.contains("mean 1.00 "), "{line}");
        assert_eq!(verdict(&dec, &t, &decades, Scale::Linear), Some(Verdict::Differs));
        let ordered = Axis {
            numeric: false,
            names: vec!["nearest".into(), "60".into(), "120".into(), "inf".into()],
            at: vec![0.0, 1.0, 2.0, 3.0],
        };
        let (line, v) = judge(&inc, &t, &ordered, Scale::Linear);
        assert_eq!(v, Some(Verdict::Agrees), "{line}");
        assert!(line.contains("Spearman"), "{line}");
    }

    #[test]
    fn argmin_and_near_use_the_runs() {
        // Lowest at x = 2 on every seed.
        let v: Vec<Vec<f64>> = [3.0, 1.0, 2.0].iter().map(|m| (0..10).map(|s| m + 0.01 * s as f64).collect()).collect();
        let t = Table::from([(String::new(), series(&v))]);
        let at = |x: i64| Check::Argmin { series: String::new(), x: toml::Value::Integer(x), claim: String::new() };
        assert_eq!(verdict(&at(2), &t, &axis(3), Scale::Linear), Some(Verdict::Agrees));
        let (line, verdict3) = judge(&at(3), &t, &axis(3), Scale::Linear);
        assert_eq!(verdict3, Some(Verdict::Differs), "{line}");
        assert!(line.contains("lowest at 2") && line.contains("higher than 1 (2)"), "{line}");
        let near = Check::Near {
            series: String::new(),
            x: toml::Value::Integer(2),
            expect: 1.0,
            tol: 0.2,
            claim: String::new(),
        };
        assert_eq!(verdict(&near, &t, &axis(3), Scale::Linear), Some(Verdict::Agrees));
        assert!(check(&lower("", "z"), &t, &axis(3), Scale::Linear).0.contains("no data for  or z"));
    }

    #[test]
    fn within_tests_against_the_scaled_series() {
        // a is 5 % above b on every seed: within 1.1 × b, and not within 1.01 × b.
        let b: Vec<Vec<f64>> = vec![(1..=10).map(|s| 10.0 + s as f64).collect()];
        let a: Vec<Vec<f64>> = vec![b[0].iter().map(|v| v * 1.05).collect()];
        let t: Table = [("a".to_string(), series(&a)), ("b".to_string(), series(&b))].into();
        let within = |factor| Check::Within { series: "a".into(), than: "b".into(), factor, claim: String::new() };
        assert_eq!(verdict(&within(1.1), &t, &axis(1), Scale::Log), Some(Verdict::Agrees));
        assert_eq!(verdict(&within(1.01), &t, &axis(1), Scale::Log), Some(Verdict::Differs));
        assert!(check(&within(1.1), &t, &axis(1), Scale::Log).0.contains("against 1.10 × b"));
    }

    #[test]
    fn a_bad_check_kind_is_rejected_by_serde() {
        let bad: Result<Check, _> = toml::from_str("kind = \"sideways\"\nseries = \"a\"");
        assert!(bad.is_err());
        let stray: Result<Check, _> = toml::from_str("kind = \"lower\"\nseries = \"a\"\nthan = \"b\"\nexpect = 1.0");
        assert!(stray.is_err(), "a field the kind does not take");
    }
}
