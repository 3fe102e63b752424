//! The statistics the sweep checks rest on, after scipy's definitions: Student's t
//! quantile (statrs), the mean with its t interval, the exact Wilcoxon signed-rank test
//! (`scipy.stats.wilcoxon(d, method="exact")`), Holm's step-down correction (Holm 1979,
//! as `statsmodels`' `multipletests(p, method="holm")` defines it), average ranks
//! (`scipy.stats.rankdata`) and Spearman's ρ (`scipy.stats.spearmanr`). The tests hold
//! them to values scipy printed.

use statrs::distribution::{ContinuousCDF, StudentsT};

/// The two-sided 95 % quantile of Student's t with `df` degrees of freedom; infinite
/// without any.
pub fn t95(df: usize) -> f64 {
    if df == 0 {
        return f64::INFINITY;
    }
    StudentsT::new(0.0, 1.0, df as f64).map_or(f64::INFINITY, |t| t.inverse_cdf(0.975))
}

/// A sample's mean and the 95 % t interval of it; None when empty. One value has an
/// infinite interval.
pub fn mean_ci(v: &[f64]) -> Option<(f64, f64, f64)> {
    if v.is_empty() {
        return None;
    }
    let (mean, sd) = decswarm_plot::mean_sd(v);
    let h = t95(v.len() - 1) * sd / (v.len() as f64).sqrt();
    Some((mean, mean - h, mean + h))
}

/// The exact two-sided p of Wilcoxon's signed-rank test that `d` is centred on 0. Zeros
/// are dropped (scipy's `zero_method="wilcox"`); T⁺ is the sum of the ranks of |d| over
/// the positive d, and p = min(1, 2·min(P(T⁺ ≤ t), P(T⁺ ≥ t))) when each sign is a fair
/// coin. Tied |d| share their average rank and the distribution is counted over those
/// ranks (the exact conditional test; scipy's "exact" assumes no ties). None without a
/// non-zero difference.
pub fn wilcoxon(d: &[f64]) -> Option<f64> {
    let nz: Vec<f64> = d.iter().copied().filter(|x| *x != 0.0 && x.is_finite()).collect();
    if nz.is_empty() {
        return None;
    }
    let abs: Vec<f64> = nz.iter().map(|x| x.abs()).collect();
    // Doubled average ranks are whole numbers.
    let r2: Vec<usize> = ranks(&abs).iter().map(|r| (2.0 * r).round() as usize).collect();
    let t2: usize = r2.iter().zip(&nz).filter(|(_, x)| **x > 0.0).map(|(r, _)| r).sum();
    let total: usize = r2.iter().sum();
    // P(T⁺ = s) over the 2ⁿ sign patterns, built one rank at a time.
    let mut p = vec![0.0f64; total + 1];
    p[0] = 1.0;
    let mut top = 0;
    for &r in &r2 {
        top += r;
        for s in (0..=top).rev() {
            let with = if s >= r { p[s - r] } else { 0.0 };
            p[s] = 0.5 * (p[s] + with);
        }
    }
    let below: f64 = p[..=t2].iter().sum();
    let above: f64 = p[t2..].iter().sum();
    Some((2.0 * below.min(above)).min(1.0))
}

/// Holm's step-down adjustment of `p`, in their order: the i-th smallest is multiplied by
/// (m − i + 1), kept monotone, and capped at 1.
pub fn holm(p: &[f64]) -> Vec<f64> {
    let m = p.len();
    let mut order: Vec<usize> = (0..m).collect();
    order.sort_by(|&a, &b| p[a].total_cmp(&p[b]));
    let mut out = vec![0.0; m];
    let mut running: f64 = 0.0;
    for (i, &k) in order.iter().enumerate() {
        running = running.max(((m - i) as f64 * p[k]).min(1.0));
        out[k] = running;
    }
    out
}

/// 1-based ranks, ties at their average (scipy's `rankdata`).
pub fn ranks(v: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..v.len()).collect();
    order.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
    let mut out = vec![0.0; v.len()];
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && v[order[j + 1]] == v[order[i]] {
            j += 1;
        }
        let avg = (i + j) as f64 / 2.0 + 1.0;
        for &k in &order[i..=j] {
            out[k] = avg;
        }
        i = j + 1;
    }
    out
}

/// Spearman's ρ: Pearson's correlation of the average ranks. None with fewer than two
/// values or a constant side.
pub fn spearman(x: &[f64], y: &[f64]) -> Option<f64> {
    if x.len() != y.len() || x.len() < 2 {
        return None;
    }
    pearson(&ranks(x), &ranks(y))
}

fn pearson(x: &[f64], y: &[f64]) -> Option<f64> {
    let n = x.len() as f64;
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let sxy: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    let sxx: f64 = x.iter().map(|a| (a - mx).powi(2)).sum();
    let syy: f64 = y.iter().map(|b| (b - my).powi(2)).sum();
    (sxx > 0.0 && syy > 0.0).then(|| sxy / (sxx * syy).sqrt())
}

/// The least-squares slope of y against x; None without two distinct x.
pub fn slope(x: &[f64], y: &[f64]) -> Option<f64> {
    let n = x.len() as f64;
    if x.len() != y.len() || x.len() < 2 {
        return None;
    }
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let sxx: f64 = x.iter().map(|a| (a - mx).powi(2)).sum();
    (sxx > 0.0).then(|| x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum::<f64>() / sxx)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Values from scipy 1.17.1 (`scipy.stats.t.ppf(0.975, df)`, `wilcoxon(d,
    /// method="exact").pvalue`, `spearmanr(x, y).statistic`).
    #[test]
    fn the_statistics_match_scipy() {
        for (df, want) in [(1, 12.706204736174694), (2, 4.302652729749462), (4, 2.7764451051977934)] {
            assert!((t95(df) - want).abs() < 1e-9, "t95({df})");
        }
        for (df, want) in [(9, 2.262157162798205), (29, 2.045229642132703), (120, 1.9799304050824402)] {
            assert!((t95(df) - want).abs() < 1e-9, "t95({df})");
        }
        assert!(t95(0).is_infinite());
        let close = |a: Option<f64>, b: f64| (a.unwrap() - b).abs() < 1e-12;
        assert!(close(wilcoxon(&[1.2, -0.3, 2.1, 0.8, 1.7, 0.4, 1.1, -0.2, 0.9, 1.5]), 0.009765625));
        assert!(close(wilcoxon(&[1.0, 2.0, 3.0, 4.0, 5.0]), 0.0625), "five seeds cannot reach 5 %");
        assert!(close(wilcoxon(&[0.5, -1.5, 2.5, 3.5, -4.5, 5.5, 6.5]), 0.296875));
        assert!(close(wilcoxon(&[-3.0, -1.0, -2.5, -4.0, -0.5, -6.0, -2.0, -7.0, -1.5, -3.5]), 0.001953125));
        assert_eq!(wilcoxon(&[0.0, 0.0]), None);
        assert!((spearman(&[1.0, 2.0, 3.0, 4.0, 5.0], &[2.0, 1.0, 4.0, 3.0, 5.0]).unwrap() - 0.8).abs() < 1e-12);
        let tied = spearman(&[1.0, 2.0, 2.0, 3.0], &[1.0, 3.0, 2.0, 4.0]).unwrap();
        assert!((tied - 0.9486832980505139).abs() < 1e-12);
        assert_eq!(ranks(&[3.0, 1.0, 3.0, 2.0]), vec![3.5, 1.0, 3.5, 2.0]);
    }

    #[test]
    fn holm_steps_down_and_stays_monotone() {
        // By the definition: sorted 0.005·4, 0.01·3, 0.03·2, 0.04·1 = 0.02, 0.03, 0.06, 0.04,
        // the last raised to 0.06 to stay monotone.
        let adj = holm(&[0.01, 0.04, 0.03, 0.005]);
        for (a, b) in adj.iter().zip([0.03, 0.06, 0.06, 0.02]) {
            assert!((a - b).abs() < 1e-12, "{adj:?}");
        }
        assert_eq!(holm(&[0.5, 0.9]), vec![1.0, 1.0], "capped at 1");
    }

    #[test]
    fn a_mean_has_its_t_interval() {
        let (m, lo, hi) = mean_ci(&[1.0, 2.0, 3.0]).unwrap();
        assert_eq!(m, 2.0);
        assert!((hi - m - 4.302652729749462 / 3f64.sqrt()).abs() < 1e-9 && (m - lo - (hi - m)).abs() < 1e-12);
        assert_eq!(slope(&[1.0, 2.0, 3.0], &[2.0, 4.0, 6.0]), Some(2.0));
        assert_eq!(slope(&[1.0, 1.0], &[2.0, 4.0]), None);
    }
}
