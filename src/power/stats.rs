//! The statistics of a Monte-Carlo power run: exact binomial intervals (Clopper–Pearson), the
//! minimum detectable magnitude read off a P_D curve, and ROC curves from recorded statistics.

/// P(X ≤ k) for X ~ Binomial(n, p), summed in log space from the shorter tail (no underflow of
/// `(1−p)^n` for large n).
pub fn binomial_cdf(k: u64, n: u64, p: f64) -> f64 {
    if k >= n || p <= 0.0 {
        return 1.0;
    }
    if p >= 1.0 {
        return 0.0;
    }
    if k as f64 > n as f64 / 2.0 {
        // P(X ≤ k) = 1 − P(Y ≤ n − k − 1), Y ~ Binomial(n, 1 − p).
        return 1.0 - lower_tail(n - k - 1, n, 1.0 - p);
    }
    lower_tail(k, n, p)
}

fn lower_tail(k: u64, n: u64, p: f64) -> f64 {
    let (lp, lq) = (p.ln(), (1.0 - p).ln());
    // log C(n, i) p^i q^(n−i), built term by term.
    let mut log_term = n as f64 * lq;
    let mut logs = Vec::with_capacity(k as usize + 1);
    logs.push(log_term);
    for i in 0..k {
        log_term += ((n - i) as f64).ln() - ((i + 1) as f64).ln() + lp - lq;
        logs.push(log_term);
    }
    let max = logs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    (max + logs.iter().map(|l| (l - max).exp()).sum::<f64>().ln())
        .exp()
        .min(1.0)
}

/// The p at which a decreasing function of p crosses `target`, by bisection on [0, 1].
fn solve_decreasing(f: impl Fn(f64) -> f64, target: f64) -> f64 {
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    for _ in 0..80 {
        let mid = 0.5 * (lo + hi);
        if f(mid) > target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Clopper–Pearson upper bound on p from `k` of `n`, one-sided at level `1 − alpha`: the p at
/// which seeing `k` or fewer has probability `alpha`. For k = 0 it is `1 − alpha^(1/n)`, which the
/// "rule of three" (`3/n` at 95 %) approximates.
pub fn clopper_pearson_upper(k: u64, n: u64, alpha: f64) -> f64 {
    if n == 0 || k >= n {
        return 1.0;
    }
    solve_decreasing(|p| binomial_cdf(k, n, p), alpha)
}

/// Clopper–Pearson lower bound, one-sided at level `1 − alpha`: the p at which seeing `k` or
/// more has probability `alpha`.
pub fn clopper_pearson_lower(k: u64, n: u64, alpha: f64) -> f64 {
    if n == 0 || k == 0 {
        return 0.0;
    }
    // P(X ≥ k) = 1 − P(X ≤ k − 1) grows with p.
    solve_decreasing(|p| binomial_cdf(k - 1, n, p), 1.0 - alpha)
}

/// The two-sided 95 % Clopper–Pearson interval of a proportion `k` of `n`.
pub fn interval95(k: u64, n: u64) -> (f64, f64) {
    (clopper_pearson_lower(k, n, 0.025), clopper_pearson_upper(k, n, 0.025))
}

/// Where a P_D curve first reaches `level`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
#[serde(rename_all = "snake_case", tag = "status")]
pub enum Detectable {
    /// Reached between two grid points: linearly interpolated in the fault's size.
    Interpolated { magnitude: f64 },
    /// Already at the smallest non-zero magnitude of the grid: the true minimum may be smaller.
    AtOrBelow { magnitude: f64 },
    /// Not reached in the grid (the largest magnitude tried).
    NotReached { largest: f64 },
}

impl Detectable {
    /// The magnitude it names, if the level was reached.
    pub fn magnitude(&self) -> Option<f64> {
        match *self {
            Detectable::Interpolated { magnitude } | Detectable::AtOrBelow { magnitude } => Some(magnitude),
            Detectable::NotReached { .. } => None,
        }
    }
}

/// The smallest size at which the P_D reaches `level`, from `(size, magnitude, p_d)` points in
/// increasing size (size: how far from no fault; magnitude: the fault's own parameter, e.g. an
/// efficiency factor that falls as the size grows). The first point at or above `level` after one
/// below it is interpolated from the two; the zero-size point (no fault) is only a lower anchor.
pub fn minimum_detectable(points: &[(f64, f64, f64)], level: f64) -> Detectable {
    let mut prev: Option<(f64, f64, f64)> = None;
    for &(size, magnitude, pd) in points {
        if size > 0.0 && pd >= level {
            return match prev {
                Some((s0, m0, p0)) if p0 < level && s0 > 0.0 => {
                    let w = (level - p0) / (pd - p0);
                    let _ = s0;
                    Detectable::Interpolated {
                        magnitude: m0 + w * (magnitude - m0),
                    }
                }
                _ => Detectable::AtOrBelow { magnitude },
            };
        }
        prev = Some((size, magnitude, pd));
    }
    Detectable::NotReached {
        largest: points.last().map_or(f64::NAN, |p| p.1),
    }
}

/// One point of an ROC: a threshold (as a multiple of the configured one) and what it gives.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct RocPoint {
    pub threshold_ratio: f64,
    pub p_fa: f64,
    pub p_d: f64,
}

/// An ROC from the statistic/threshold ratios of nominal and of faulty firings: a detector
/// flags a firing when its ratio exceeds the threshold ratio, swept over every recorded value
/// (at most `max_points`, spread evenly, plus the configured threshold, ratio 1). P_FA and P_D
/// both fall as the threshold rises, so the curve is monotone by construction.
pub fn roc(nominal: &[f64], faulty: &[f64], max_points: usize) -> Vec<RocPoint> {
    let clean = |v: &[f64]| {
        let mut v: Vec<f64> = v.iter().map(|x| if x.is_finite() { *x } else { 0.0 }).collect();
        v.sort_by(f64::total_cmp);
        v
    };
    let (nom, fau) = (clean(nominal), clean(faulty));
    let mut cuts: Vec<f64> = nom.iter().chain(fau.iter()).copied().collect();
    cuts.push(1.0);
    cuts.sort_by(f64::total_cmp);
    cuts.dedup();
    if cuts.len() > max_points.max(2) {
        let step = (cuts.len() - 1) as f64 / (max_points.max(2) - 1) as f64;
        let mut picked: Vec<f64> = (0..max_points.max(2))
            .map(|i| cuts[((i as f64 * step).round() as usize).min(cuts.len() - 1)])
            .collect();
        picked.push(1.0);
        picked.sort_by(f64::total_cmp);
        picked.dedup();
        cuts = picked;
    }
    // Below every value: everything flags.
    let mut out = vec![RocPoint {
        threshold_ratio: 0.0,
        p_fa: if nom.is_empty() { 0.0 } else { 1.0 },
        p_d: if fau.is_empty() { 0.0 } else { 1.0 },
    }];
    let above = |v: &[f64], c: f64| {
        if v.is_empty() {
            0.0
        } else {
            (v.len() - v.partition_point(|x| *x <= c)) as f64 / v.len() as f64
        }
    };
    out.extend(cuts.into_iter().filter(|c| *c > 0.0).map(|c| RocPoint {
        threshold_ratio: c,
        p_fa: above(&nom, c),
        p_d: above(&fau, c),
    }));
    out
}

/// The area under an ROC (trapezoids over P_FA; 0.5 is chance, 1 perfect).
pub fn auc(points: &[RocPoint]) -> f64 {
    let mut pts: Vec<(f64, f64)> = points.iter().map(|p| (p.p_fa, p.p_d)).collect();
    pts.push((0.0, 0.0));
    pts.push((1.0, 1.0));
    pts.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    pts.windows(2)
        .map(|w| (w[1].0 - w[0].0) * 0.5 * (w[1].1 + w[0].1))
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn clopper_pearson_matches_known_values() {
        // Zero of n: 1 − α^(1/n) exactly; the rule of three approximates it.
        assert!(close(clopper_pearson_upper(0, 10, 0.05), 1.0 - 0.05f64.powf(0.1), 1e-9));
        assert!(close(clopper_pearson_upper(0, 1000, 0.05), 0.002991, 2e-6));
        // Published two-sided 95 % intervals (e.g. R's binom.test).
        let (lo, hi) = interval95(5, 10);
        assert!(close(lo, 0.187086, 1e-5) && close(hi, 0.812914, 1e-5), "{lo} {hi}");
        let (lo, hi) = interval95(1, 10);
        assert!(close(lo, 0.002529, 1e-5) && close(hi, 0.445016, 1e-5), "{lo} {hi}");
        let (lo, hi) = interval95(10, 10);
        assert!(close(lo, 0.691503, 1e-5) && hi == 1.0, "{lo} {hi}");
        let (lo, hi) = interval95(0, 10);
        assert!(lo == 0.0 && close(hi, 0.308497, 1e-5), "{lo} {hi}");
        // Large n, k in the middle: no underflow.
        let (lo, hi) = interval95(5000, 10_000);
        assert!(close(lo, 0.49016, 1e-4) && close(hi, 0.50984, 1e-4), "{lo} {hi}");
    }

    #[test]
    fn binomial_cdf_sums_to_known_values() {
        assert!(close(binomial_cdf(0, 3, 0.5), 0.125, 1e-12));
        assert!(close(binomial_cdf(2, 3, 0.5), 0.875, 1e-12));
        assert!(close(binomial_cdf(1, 4, 0.25), 0.31640625 + 0.421875, 1e-12));
    }

    #[test]
    fn minimum_detectable_interpolates_and_says_when_not_reached() {
        let pts = [(0.0, 0.0, 0.01), (1.0, 10.0, 0.5), (2.0, 20.0, 1.0)];
        assert_eq!(
            minimum_detectable(&pts, 0.95),
            Detectable::Interpolated { magnitude: 19.0 }
        );
        let pts = [(0.0, 1.0, 0.0), (0.05, 0.95, 0.97)];
        assert_eq!(
            minimum_detectable(&pts, 0.95),
            Detectable::AtOrBelow { magnitude: 0.95 }
        );
        let pts = [(0.0, 0.0, 0.0), (1.0, 5.0, 0.3)];
        assert_eq!(minimum_detectable(&pts, 0.95), Detectable::NotReached { largest: 5.0 });
    }

    #[test]
    fn roc_is_monotone_and_separates() {
        let nominal: Vec<f64> = (0..100).map(|i| i as f64 / 100.0).collect();
        let faulty: Vec<f64> = (0..100).map(|i| 0.5 + i as f64 / 100.0).collect();
        let r = roc(&nominal, &faulty, 20);
        assert!(r
            .windows(2)
            .all(|w| w[1].threshold_ratio > w[0].threshold_ratio && w[1].p_fa <= w[0].p_fa && w[1].p_d <= w[0].p_d));
        let at1 = r.iter().find(|p| p.threshold_ratio == 1.0).unwrap();
        assert!(at1.p_fa == 0.0 && close(at1.p_d, 0.49, 1e-12), "{at1:?}");
        let a = auc(&r);
        assert!(a > 0.8 && a <= 1.0, "{a}");
        assert!(close(auc(&roc(&nominal, &nominal, 200)), 0.5, 0.02));
    }
}
