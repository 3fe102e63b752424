//! The thesis's claims, checked against the measured means of an xy plot.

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

fn verdict(ok: bool) -> &'static str {
    if ok {
        "**agrees**"
    } else {
        "**differs**"
    }
}

fn mean_of(table: &Table, s: &str) -> Option<f64> {
    let v = table.get(s)?;
    (!v.is_empty()).then(|| v.iter().map(|e| e.mean).sum::<f64>() / v.len() as f64)
}

/// The least-squares slope of a series' means against x.
fn slope(v: &[Cell], ax: &Axis) -> f64 {
    let xy: Vec<(f64, f64)> = v.iter().map(|e| (ax.at[e.xi], e.mean)).collect();
    let n = xy.len() as f64;
    let (mx, my) = (xy.iter().map(|p| p.0).sum::<f64>() / n, xy.iter().map(|p| p.1).sum::<f64>() / n);
    let sxy: f64 = xy.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = xy.iter().map(|p| (p.0 - mx).powi(2)).sum();
    if sxx > 0.0 {
        sxy / sxx
    } else {
        0.0
    }
}

/// The report's line for one check.
pub fn check(c: &Check, table: &Table, ax: &Axis) -> String {
    let prefix = |claim: &str| if claim.is_empty() { String::new() } else { format!("{claim}: ") };
    match c {
        Check::Lower { series, than, claim } | Check::Higher { series, than, claim } => {
            let lower = matches!(c, Check::Lower { .. });
            match (mean_of(table, series), mean_of(table, than)) {
                (Some(a), Some(b)) => {
                    let ok = if lower { a < b } else { a > b };
                    let (a, b, v) = (sig(a), sig(b), verdict(ok));
                    format!("{}{series} {a} vs {than} {b} (mean over the x values): {v}", prefix(claim))
                }
                _ => format!("{}no data for {series} or {than}", prefix(claim)),
            }
        }
        Check::Increasing { series, claim } | Check::Decreasing { series, claim } => {
            let Some(v) = table.get(series) else { return format!("{}no data for {series}", prefix(claim)) };
            let s = slope(v, ax);
            let ok = if matches!(c, Check::Increasing { .. }) { s > 0.0 } else { s < 0.0 };
            let name = if series.is_empty() { "the measurement".to_string() } else { series.clone() };
            format!("{}{name} has a least-squares slope of {} per unit of x: {}", prefix(claim), sig(s), verdict(ok))
        }
        Check::Near { series, x, expect, tol, claim } => {
            let xn = plain(x);
            let xi = ax.names.iter().position(|n| *n == xn);
            let got = xi.and_then(|xi| table.get(series)?.iter().find(|e| e.xi == xi).map(|e| e.mean));
            let Some(g) = got else { return format!("{}no data for {series}", prefix(claim)) };
            let ok = ((g - expect) / expect).abs() <= *tol;
            format!(
                "{}{series} at {xn}: {} against the thesis's {} (within {:.0} %?): {}",
                prefix(claim),
                sig(g),
                sig(*expect),
                tol * 100.0,
                verdict(ok)
            )
        }
        Check::Argmin { series, x, claim } => {
            let Some(v) = table.get(series) else { return format!("{}no data for {series}", prefix(claim)) };
            let Some(best) = v.iter().min_by(|a, b| a.mean.total_cmp(&b.mean)) else {
                return format!("{}no data", prefix(claim));
            };
            let (want, got) = (plain(x), &ax.names[best.xi]);
            let v = verdict(*got == want);
            format!("{}{series} is lowest at {got} ({}), the thesis says {want}: {v}", prefix(claim), sig(best.mean))
        }
        Check::Above { series, expect, claim } | Check::Below { series, expect, claim } => {
            let Some(v) = table.get(series) else { return format!("{}no data for {series}", prefix(claim)) };
            let above = matches!(c, Check::Above { .. });
            let means = v.iter().map(|x| x.mean);
            let worst =
                if above { means.fold(f64::INFINITY, f64::min) } else { means.fold(f64::NEG_INFINITY, f64::max) };
            let ok = if above { worst > *expect } else { worst < *expect };
            let word = if above { "lowest" } else { "highest" };
            format!(
                "{}{series}'s {word} mean is {} against {}: {}",
                prefix(claim),
                sig(worst),
                sig(*expect),
                verdict(ok)
            )
        }
    }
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
    }

    #[test]
    fn a_bad_check_kind_is_rejected_by_serde() {
        let bad: Result<Check, _> = toml::from_str("kind = \"sideways\"\nseries = \"a\"");
        assert!(bad.is_err());
        let stray: Result<Check, _> = toml::from_str("kind = \"lower\"\nseries = \"a\"\nthan = \"b\"\nexpect = 1.0");
        assert!(stray.is_err(), "a field the kind does not take");
    }
}
