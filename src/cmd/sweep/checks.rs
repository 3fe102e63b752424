//! The thesis's claims, checked against the measured means of an xy plot and their 95 %
//! confidence intervals (Student's t over the seeds of each point). A claim agrees or
//! differs only where the intervals separate the two sides; otherwise it is unresolved.

use std::collections::BTreeMap;

use super::grid::plain;
use super::report::{sig, Axis};
use super::spec::Check;

/// One measured point of an xy plot: the x value's index, and the mean, sd and count of
/// the runs there.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cell {
    pub xi: usize,
    pub mean: f64,
    pub sd: f64,
    pub n: usize,
}

/// An xy plot's cells, by series (the empty name when there is one series).
pub type Table = BTreeMap<String, Vec<Cell>>;

/// The two-sided 95 % quantile of Student's t with `df` degrees of freedom (a table to 30,
/// then 1.96 + 2.5/df, within 0.002 of the exact value up to df = 120).
pub fn t95(df: usize) -> f64 {
    const T: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145, 2.131,
        2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
    ];
    match df {
        0 => f64::INFINITY,
        1..=30 => T[df - 1],
        _ => 1.96 + 2.5 / df as f64,
    }
}

/// A 95 % confidence interval.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ci {
    pub lo: f64,
    pub hi: f64,
}

impl Ci {
    /// mean ± t·se, with the degrees of freedom of the smallest sample behind it.
    fn new(mean: f64, se: f64, df: usize) -> Ci {
        let h = t95(df) * se;
        Ci { lo: mean - h, hi: mean + h }
    }
    fn below(self, o: Ci) -> bool {
        self.hi < o.lo
    }
    fn show(self) -> String {
        format!("95 % CI [{}, {}]", sig(self.lo), sig(self.hi))
    }
}

/// The half-width of the 95 % CI of a mean of `n` values with sample sd `sd`.
pub fn half_width(sd: f64, n: usize) -> f64 {
    t95(n.saturating_sub(1)) * sd / (n as f64).sqrt()
}

impl Cell {
    /// The 95 % CI of this point's mean over its runs.
    pub fn ci(&self) -> Ci {
        Ci::new(self.mean, self.sd / (self.n as f64).sqrt(), self.n.saturating_sub(1))
    }
    pub fn half_width(&self) -> f64 {
        half_width(self.sd, self.n)
    }
}

/// A check's outcome: the thesis's claim holds, fails, or the intervals cannot tell.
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
    fn show(self) -> &'static str {
        match self {
            Verdict::Agrees => "**agrees**",
            Verdict::Differs => "**differs**",
            Verdict::Unresolved => "**unresolved**",
        }
    }
}

/// A series' mean over its x values, with the CI of that mean: the cell means' average,
/// whose variance is Σ sd²/n over the cells, divided by the number of cells squared.
fn mean_of(table: &Table, s: &str) -> Option<(f64, Ci)> {
    let v = table.get(s)?;
    if v.is_empty() {
        return None;
    }
    let k = v.len() as f64;
    let m = v.iter().map(|e| e.mean).sum::<f64>() / k;
    let var: f64 = v.iter().map(|e| e.sd * e.sd / e.n as f64).sum::<f64>() / (k * k);
    let df = v.iter().map(|e| e.n.saturating_sub(1)).min().unwrap_or(0);
    Some((m, Ci::new(m, var.sqrt(), df)))
}

/// The least-squares slope of a series' means against x, with its CI from the cells'
/// standard errors (the slope is Σ wₖ·meanₖ with wₖ = (xₖ − x̄)/Sxx).
fn slope(v: &[Cell], ax: &Axis) -> (f64, Ci) {
    let xs: Vec<f64> = v.iter().map(|e| ax.at[e.xi]).collect();
    let n = xs.len() as f64;
    let mx = xs.iter().sum::<f64>() / n;
    let sxx: f64 = xs.iter().map(|x| (x - mx).powi(2)).sum();
    if sxx <= 0.0 {
        return (0.0, Ci { lo: f64::NEG_INFINITY, hi: f64::INFINITY });
    }
    let w: Vec<f64> = xs.iter().map(|x| (x - mx) / sxx).collect();
    let b: f64 = w.iter().zip(v).map(|(w, e)| w * e.mean).sum();
    let var: f64 = w.iter().zip(v).map(|(w, e)| w * w * e.sd * e.sd / e.n as f64).sum();
    let df = v.iter().map(|e| e.n.saturating_sub(1)).min().unwrap_or(0);
    (b, Ci::new(b, var.sqrt(), df))
}

/// The report's line for one check. Each verdict rests on 95 % confidence intervals: where
/// they do not separate the two sides, it is unresolved.
pub fn check(c: &Check, table: &Table, ax: &Axis) -> String {
    let (line, v) = judge(c, table, ax);
    match v {
        Some(v) => format!("{line}: {}", v.show()),
        None => line,
    }
}

/// A check's line (without its verdict) and its verdict; None when there is no data.
pub fn judge(c: &Check, table: &Table, ax: &Axis) -> (String, Option<Verdict>) {
    match c {
        Check::Lower { series, than, claim } => compare(table, series, than, claim, true),
        Check::Higher { series, than, claim } => compare(table, series, than, claim, false),
        Check::Increasing { series, claim } => trend(table, ax, series, claim, true),
        Check::Decreasing { series, claim } => trend(table, ax, series, claim, false),
        Check::Near { series, x, expect, tol, claim } => near(table, ax, series, x, (*expect, *tol), claim),
        Check::Argmin { series, x, claim } => argmin(table, ax, series, x, claim),
        Check::Above { series, expect, claim } => bound(table, series, *expect, claim, true),
        Check::Below { series, expect, claim } => bound(table, series, *expect, claim, false),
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

/// `lower` / `higher`: one series against another.
fn compare(table: &Table, series: &str, than: &str, claim: &str, lower: bool) -> (String, Option<Verdict>) {
    match (mean_of(table, series), mean_of(table, than)) {
        (Some((a, ca)), Some((b, cb))) => {
            let (holds, fails) = if lower { (ca.below(cb), cb.below(ca)) } else { (cb.below(ca), ca.below(cb)) };
            let line = format!(
                "{}{series} {} ({}) vs {than} {} ({}), mean over the x values",
                prefix(claim),
                sig(a),
                ca.show(),
                sig(b),
                cb.show()
            );
            (line, Some(Verdict::of(holds, fails)))
        }
        _ => (format!("{}no data for {series} or {than}", prefix(claim)), None),
    }
}

/// `increasing` / `decreasing`: the sign of a series' slope against x.
fn trend(table: &Table, ax: &Axis, series: &str, claim: &str, increasing: bool) -> (String, Option<Verdict>) {
    let Some(v) = table.get(series) else { return (format!("{}no data for {series}", prefix(claim)), None) };
    let (b, ci) = slope(v, ax);
    let (pos, neg) = (ci.lo > 0.0, ci.hi < 0.0);
    let verdict = if increasing { Verdict::of(pos, neg) } else { Verdict::of(neg, pos) };
    let name = if series.is_empty() { "the measurement" } else { series };
    let line = format!("{}{name} has a least-squares slope of {} per unit of x ({})", prefix(claim), sig(b), ci.show());
    (line, Some(verdict))
}

/// `near`: a series at one x within a relative band of the thesis's value.
fn near(
    table: &Table,
    ax: &Axis,
    series: &str,
    x: &toml::Value,
    (expect, tol): (f64, f64),
    claim: &str,
) -> (String, Option<Verdict>) {
    let xn = plain(x);
    let xi = ax.names.iter().position(|n| *n == xn);
    let got = xi.and_then(|xi| table.get(series)?.iter().find(|e| e.xi == xi).copied());
    let Some(g) = got else { return (format!("{}no data for {series}", prefix(claim)), None) };
    let band = Ci { lo: expect - expect.abs() * tol, hi: expect + expect.abs() * tol };
    let ci = g.ci();
    let inside = ci.lo >= band.lo && ci.hi <= band.hi;
    let outside = ci.below(band) || band.below(ci);
    let line = format!(
        "{}{series} at {xn}: {} ({}) against the thesis's {} (within {:.0} %?)",
        prefix(claim),
        sig(g.mean),
        ci.show(),
        sig(expect),
        tol * 100.0
    );
    (line, Some(Verdict::of(inside, outside)))
}

/// `argmin`: where a series is lowest, against the thesis's x.
fn argmin(table: &Table, ax: &Axis, series: &str, x: &toml::Value, claim: &str) -> (String, Option<Verdict>) {
    let Some(v) = table.get(series) else { return (format!("{}no data for {series}", prefix(claim)), None) };
    let Some(best) = v.iter().min_by(|a, b| a.mean.total_cmp(&b.mean)) else {
        return (format!("{}no data", prefix(claim)), None);
    };
    let want = plain(x);
    let got = &ax.names[best.xi];
    let Some(w) = ax.names.iter().position(|n| *n == want).and_then(|wi| v.iter().find(|e| e.xi == wi)) else {
        return (format!("{}no data for {series} at {want}", prefix(claim)), None);
    };
    // The thesis's x is lowest for sure when its CI is below every other's; it is not
    // when another's CI is below its own.
    let holds = v.iter().filter(|e| e.xi != w.xi).all(|e| w.ci().below(e.ci()));
    let fails = v.iter().any(|e| e.xi != w.xi && e.ci().below(w.ci()));
    let line = format!(
        "{}{series} is lowest at {got} ({}, {}); the thesis says {want} ({}, {})",
        prefix(claim),
        sig(best.mean),
        best.ci().show(),
        sig(w.mean),
        w.ci().show()
    );
    (line, Some(Verdict::of(holds, fails)))
}

/// `above` / `below`: every point of a series against a bound.
fn bound(table: &Table, series: &str, expect: f64, claim: &str, above: bool) -> (String, Option<Verdict>) {
    let Some(v) = table.get(series) else { return (format!("{}no data for {series}", prefix(claim)), None) };
    let at = Ci { lo: expect, hi: expect };
    let worst = if above {
        v.iter().min_by(|a, b| a.mean.total_cmp(&b.mean))
    } else {
        v.iter().max_by(|a, b| a.mean.total_cmp(&b.mean))
    };
    let Some(worst) = worst else { return (format!("{}no data", prefix(claim)), None) };
    let (holds, fails) = if above {
        (v.iter().all(|e| at.below(e.ci())), v.iter().any(|e| e.ci().below(at)))
    } else {
        (v.iter().all(|e| e.ci().below(at)), v.iter().any(|e| at.below(e.ci())))
    };
    let word = if above { "lowest" } else { "highest" };
    let name = if series.is_empty() { "the measurement" } else { series };
    let line = format!(
        "{}{name}'s {word} mean is {} ({}) against {}",
        prefix(claim),
        sig(worst.mean),
        worst.ci().show(),
        sig(expect)
    );
    (line, Some(Verdict::of(holds, fails)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table() -> (Table, Axis) {
        let cell = |xi, mean| Cell { xi, mean, sd: 0.0, n: 3 };
        let t = Table::from([
            ("a".to_string(), vec![cell(0, 1.0), cell(1, 2.0), cell(2, 3.0)]),
            ("b".to_string(), vec![cell(0, 5.0), cell(1, 4.0), cell(2, 6.0)]),
        ]);
        (t, Axis { numeric: true, names: vec!["1".into(), "2".into(), "3".into()], at: vec![1.0, 2.0, 3.0] })
    }

    #[test]
    fn checks_give_their_verdicts() {
        let (t, ax) = table();
        let s = |x: &str| x.to_string();
        let run = |c: Check| check(&c, &t, &ax);
        assert!(run(Check::Lower { series: s("a"), than: s("b"), claim: s("") }).ends_with("**agrees**"));
        assert!(run(Check::Higher { series: s("a"), than: s("b"), claim: s("c") }).starts_with("c: "));
        assert!(run(Check::Increasing { series: s("a"), claim: s("") }).ends_with("**agrees**"));
        assert!(run(Check::Decreasing { series: s("a"), claim: s("") }).ends_with("**differs**"));
        let near = Check::Near { series: s("a"), x: toml::Value::Integer(2), expect: 2.1, tol: 0.1, claim: s("") };
        assert!(run(near).ends_with("**agrees**"));
        assert!(run(Check::Argmin { series: s("b"), x: toml::Value::Integer(2), claim: s("") }).ends_with("**agrees**"));
        assert!(run(Check::Above { series: s("b"), expect: 4.5, claim: s("") }).ends_with("**differs**"));
        assert!(run(Check::Below { series: s("a"), expect: 3.5, claim: s("") }).ends_with("**agrees**"));
        assert!(run(Check::Below { series: s("z"), expect: 3.5, claim: s("") }).contains("no data for z"));
        assert!(run(Check::Lower { series: s("a"), than: s("b"), claim: s("") }).contains("95 % CI ["));
    }

    #[test]
    fn overlapping_intervals_leave_a_claim_unresolved() {
        let ax = Axis { numeric: true, names: vec!["1".into(), "2".into()], at: vec![1.0, 2.0] };
        // Means 10 and 11 with sd 2 over 3 runs: half-widths 4.97, the intervals overlap.
        let wide = |m| vec![Cell { xi: 0, mean: m, sd: 2.0, n: 3 }, Cell { xi: 1, mean: m, sd: 2.0, n: 3 }];
        let t = Table::from([("a".to_string(), wide(10.0)), ("b".to_string(), wide(11.0))]);
        let c = Check::Lower { series: "a".into(), than: "b".into(), claim: String::new() };
        assert_eq!(judge(&c, &t, &ax).1, Some(Verdict::Unresolved));
        // The same means over 30 runs with sd 0.5 separate.
        let tight = |m| vec![Cell { xi: 0, mean: m, sd: 0.5, n: 30 }, Cell { xi: 1, mean: m, sd: 0.5, n: 30 }];
        let t = Table::from([("a".to_string(), tight(10.0)), ("b".to_string(), tight(11.0))]);
        assert_eq!(judge(&c, &t, &ax).1, Some(Verdict::Agrees));
        let c = Check::Higher { series: "a".into(), than: "b".into(), claim: String::new() };
        assert_eq!(judge(&c, &t, &ax).1, Some(Verdict::Differs));
        assert!((t95(2) - 4.303).abs() < 1e-9 && (t95(60) - 2.0).abs() < 0.002 && t95(0).is_infinite());
    }

    #[test]
    fn a_bad_check_kind_is_rejected_by_serde() {
        let bad: Result<Check, _> = toml::from_str("kind = \"sideways\"\nseries = \"a\"");
        assert!(bad.is_err());
        let stray: Result<Check, _> = toml::from_str("kind = \"lower\"\nseries = \"a\"\nthan = \"b\"\nexpect = 1.0");
        assert!(stray.is_err(), "a field the kind does not take");
    }
}
