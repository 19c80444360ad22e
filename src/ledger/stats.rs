//! The statistics of the trial ledger: a figure's process capability (Cp, Cpk, Pp, Ppk and a
//! lower confidence bound on Cpk), its individuals and moving-range control chart judged by the
//! Nelson rules, its drift over time (least squares and Mann–Kendall), and the first-pass
//! yield of units per group. Pure: functions of the values given, in the order given (time
//! order where it matters), no I/O, no clock.

use std::collections::BTreeMap;

use crate::bench::stats::{normal_upper_quantile, t_upper_quantile};
use crate::power::stats::interval95;

/// d₂ for a moving range of span 2: the mean range of two independent normal values, in σ
/// (Montgomery, *Introduction to Statistical Quality Control*, appendix table of factors for
/// control charts, n = 2).
pub const D2: f64 = 1.128;

/// D₄ for a moving range of span 2: its upper control limit in MR̄ (same table; D₃ = 0, so the
/// moving range has no lower limit).
pub const D4: f64 = 3.267;

/// A figure's process capability against its specification limits.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Capability {
    pub n: usize,
    pub mean: f64,
    /// Short-term σ, from successive values: MR̄/d₂.
    pub sigma_within: f64,
    /// Long-term σ: the sample standard deviation (n − 1).
    pub sigma_overall: f64,
    pub lsl: Option<f64>,
    pub usl: Option<f64>,
    /// Potential capability with σ_within; both limits needed.
    pub cp: Option<f64>,
    /// Capability with σ_within against the nearer limit present.
    pub cpk: Option<f64>,
    /// Potential performance with σ_overall; both limits needed.
    pub pp: Option<f64>,
    /// Performance with σ_overall against the nearer limit present.
    pub ppk: Option<f64>,
    /// Bissell's approximate one-sided lower 95 % confidence bound on Cpk.
    pub cpk_lower95: Option<f64>,
}

/// The capability of `values` (in time order) against the limits present (Montgomery,
/// *Introduction to Statistical Quality Control*, the chapter on process capability analysis):
///
/// - σ_within = MR̄/d₂, MR̄ the mean of |xᵢ − xᵢ₋₁|, d₂ = 1.128; σ_overall = √(Σ(xᵢ − x̄)²/(n − 1)).
/// - Cp = (USL − LSL)/6σ_within (both limits); Cpk = min((USL − x̄)/3σ_within, (x̄ − LSL)/3σ_within)
///   over the limits present. Pp and Ppk: the same with σ_overall.
/// - cpk_lower95 = Ĉpk − z₀.₉₅·√(1/(9n) + Ĉpk²/(2(n − 1))) (Bissell 1990, "How reliable is
///   your capability index?", *Applied Statistics* 39, the normal approximation).
///
/// None when n < 2, no limit is given, a value or limit is not finite, LSL > USL, or the mean or
/// a σ overflows. An index whose σ is 0 (every value equal, so both σ are) is None rather than
/// infinite, as is one that would not be finite; cpk_lower95 is None when Cpk is.
pub fn capability(values: &[f64], lsl: Option<f64>, usl: Option<f64>) -> Option<Capability> {
    let n = values.len();
    let limits_ok = [lsl, usl].iter().flatten().all(|l| l.is_finite());
    if n < 2 || (lsl.is_none() && usl.is_none()) || !limits_ok || !all_finite(values) {
        return None;
    }
    if let (Some(l), Some(u)) = (lsl, usl) {
        if l > u {
            return None;
        }
    }
    let mean = mean(values);
    let sigma_within = mean_moving_range(values) / D2;
    let sigma_overall = sample_sd(values, mean);
    if !(mean.is_finite() && sigma_within.is_finite() && sigma_overall.is_finite()) {
        return None;
    }
    let potential = |sigma: f64| match (lsl, usl) {
        (Some(l), Some(u)) if sigma > 0.0 => finite((u - l) / (6.0 * sigma)),
        _ => None,
    };
    let performance = |sigma: f64| {
        if sigma <= 0.0 {
            return None;
        }
        let upper = usl.map(|u| (u - mean) / (3.0 * sigma));
        let lower = lsl.map(|l| (mean - l) / (3.0 * sigma));
        finite(upper.into_iter().chain(lower).fold(f64::INFINITY, f64::min))
    };
    let cpk = performance(sigma_within);
    // One-sided 95 %: z₀.₉₅ = 1.645.
    let z = normal_upper_quantile(0.05);
    let nf = n as f64;
    let cpk_lower95 = cpk.and_then(|c| finite(c - z * (1.0 / (9.0 * nf) + c * c / (2.0 * (nf - 1.0))).sqrt()));
    Some(Capability {
        n,
        mean,
        sigma_within,
        sigma_overall,
        lsl,
        usl,
        cp: potential(sigma_within),
        cpk,
        pp: potential(sigma_overall),
        ppk: performance(sigma_overall),
        cpk_lower95,
    })
}

/// A test for special causes on a control chart: the eight of Nelson (1984, "The Shewhart
/// control chart — tests for special causes", *Journal of Quality Technology* 16), four of
/// which are the Western Electric rules (*Statistical Quality Control Handbook*, 1956), and the
/// moving range's own limit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Rule {
    /// Nelson 1 (Western Electric 1): one point beyond 3σ from the centre.
    Beyond3Sigma,
    /// Nelson 2: nine points in a row on one side of the centre. Western Electric 4 says eight;
    /// Nelson's nine is used (false alarms about 2·0.5⁹ = 0.39 % per point, near rule 1's 0.27 %,
    /// where eight give 0.78 %).
    NineOneSide,
    /// Nelson 3: six points in a row steadily increasing or decreasing.
    SixTrending,
    /// Nelson 4: fourteen points in a row alternating up and down.
    FourteenAlternating,
    /// Nelson 5 (Western Electric 2): two of three points in a row beyond 2σ on the same side.
    TwoOfThreeBeyond2Sigma,
    /// Nelson 6 (Western Electric 3): four of five points in a row beyond 1σ on the same side.
    FourOfFiveBeyond1Sigma,
    /// Nelson 7: fifteen points in a row within 1σ of the centre, either side.
    FifteenWithin1Sigma,
    /// Nelson 8: eight points in a row beyond 1σ, either side.
    EightOutside1Sigma,
    /// A moving range above its upper control limit D₄·MR̄.
    MovingRange,
}

impl Rule {
    /// Every rule, Nelson's in his order, then the moving range.
    pub const ALL: [Rule; 9] = [
        Rule::Beyond3Sigma,
        Rule::NineOneSide,
        Rule::SixTrending,
        Rule::FourteenAlternating,
        Rule::TwoOfThreeBeyond2Sigma,
        Rule::FourOfFiveBeyond1Sigma,
        Rule::FifteenWithin1Sigma,
        Rule::EightOutside1Sigma,
        Rule::MovingRange,
    ];

    /// Its stable snake_case name (reports and files use it).
    pub fn name(self) -> &'static str {
        match self {
            Rule::Beyond3Sigma => "beyond_3_sigma",
            Rule::NineOneSide => "nine_one_side",
            Rule::SixTrending => "six_trending",
            Rule::FourteenAlternating => "fourteen_alternating",
            Rule::TwoOfThreeBeyond2Sigma => "two_of_three_beyond_2_sigma",
            Rule::FourOfFiveBeyond1Sigma => "four_of_five_beyond_1_sigma",
            Rule::FifteenWithin1Sigma => "fifteen_within_1_sigma",
            Rule::EightOutside1Sigma => "eight_outside_1_sigma",
            Rule::MovingRange => "moving_range",
        }
    }

    /// One sentence saying what it saw.
    pub fn describe(self) -> &'static str {
        match self {
            Rule::Beyond3Sigma => "One point beyond 3 sigma from the centre line.",
            Rule::NineOneSide => "Nine points in a row on the same side of the centre line.",
            Rule::SixTrending => "Six points in a row steadily increasing or decreasing.",
            Rule::FourteenAlternating => "Fourteen points in a row alternating up and down.",
            Rule::TwoOfThreeBeyond2Sigma => "Two of three points in a row beyond 2 sigma on the same side.",
            Rule::FourOfFiveBeyond1Sigma => "Four of five points in a row beyond 1 sigma on the same side.",
            Rule::FifteenWithin1Sigma => "Fifteen points in a row within 1 sigma of the centre line.",
            Rule::EightOutside1Sigma => "Eight points in a row beyond 1 sigma, on either side.",
            Rule::MovingRange => "A moving range above its upper control limit.",
        }
    }

    /// Its number in Nelson (1984); None for the moving range.
    pub fn nelson(self) -> Option<u8> {
        Rule::ALL[..8].iter().position(|r| *r == self).map(|i| i as u8 + 1)
    }
}

/// One value on an individuals chart.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ControlPoint {
    /// Its position in the values given.
    pub index: usize,
    pub value: f64,
    /// |xᵢ − xᵢ₋₁|; None for the first.
    pub moving_range: Option<f64>,
    /// The rules whose pattern this point completes, in [`Rule::ALL`] order.
    pub violations: Vec<Rule>,
}

/// An individuals and moving-range (I-MR) chart.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ControlChart {
    pub center: f64,
    /// MR̄/d₂ (or the baseline's σ, for fixed limits).
    pub sigma: f64,
    /// center ± 3σ.
    pub ucl: f64,
    pub lcl: f64,
    /// MR̄ (for fixed limits, the d₂·σ the baseline's σ implies).
    pub mr_center: f64,
    /// D₄·MR̄, D₄ = 3.267.
    pub mr_ucl: f64,
    pub points: Vec<ControlPoint>,
}

/// The individuals chart of `values` (in time order) with limits from the values themselves
/// (phase I; Montgomery, *Introduction to Statistical Quality Control*, the control chart for
/// individual measurements): centre x̄, σ = MR̄/d₂ (d₂ = 1.128), limits x̄ ± 3σ, moving range
/// centre MR̄ and upper limit D₄·MR̄ (D₄ = 3.267). Every point is judged by every [`Rule`] (see
/// [`individuals_with`] for how).
///
/// None when n < 2, a value is not finite, or the statistics overflow. All values equal gives
/// σ = 0 and the centre is that value exactly: no rule fires (nothing is off the centre or
/// trending), no division, no NaN.
pub fn individuals(values: &[f64]) -> Option<ControlChart> {
    if values.len() < 2 || !all_finite(values) {
        return None;
    }
    let mr_center = mean_moving_range(values);
    chart(values, mean(values), mr_center / D2, mr_center)
}

/// The individuals chart of `values` against limits fixed from a baseline (phase II): the
/// baseline's `center` and `sigma`, limits center ± 3σ, moving range centre d₂·σ and upper limit
/// D₄·d₂·σ. The rules, with zones in σ from the centre (Nelson 1984; Western Electric 1956):
///
/// - "Beyond kσ" is strictly more than kσ from the centre, "within 1σ" strictly less; a point
///   exactly on the centre line is on neither side and breaks a run of rule 2.
/// - Ties between successive values break the runs of rules 3 and 4.
/// - A violation is attached to the point that completes the pattern, and to each later point
///   that completes it again (the tenth of ten on one side is flagged as the ninth was). Windows
///   at the start are shortened: the first two points beyond 2σ on one side complete rule 5.
///   Rules 5 and 6 are only attached to a point that is itself beyond the zone.
///
/// With σ = 0 no rule on distance (1, 5, 6, 7, 8 and the moving range) can fire; the rules on
/// side and order alone (2, 3, 4) still can. None when `values` is empty, a value, `center` or
/// `sigma` is not finite, or `sigma` < 0.
pub fn individuals_with(values: &[f64], center: f64, sigma: f64) -> Option<ControlChart> {
    if values.is_empty() || !all_finite(values) || !center.is_finite() || !sigma.is_finite() || sigma < 0.0 {
        return None;
    }
    chart(values, center, sigma, D2 * sigma)
}

fn chart(values: &[f64], center: f64, sigma: f64, mr_center: f64) -> Option<ControlChart> {
    let (ucl, lcl, mr_ucl) = (center + 3.0 * sigma, center - 3.0 * sigma, D4 * mr_center);
    if ![center, sigma, ucl, lcl, mr_center, mr_ucl]
        .iter()
        .all(|v| v.is_finite())
    {
        return None;
    }
    Some(ControlChart {
        center,
        sigma,
        ucl,
        lcl,
        mr_center,
        mr_ucl,
        points: judge(values, center, sigma, mr_ucl),
    })
}

/// The rule engine of both charts.
fn judge(values: &[f64], center: f64, sigma: f64, mr_ucl: f64) -> Vec<ControlPoint> {
    // Distances are compared with kσ, never divided by σ: σ = 0 needs no special case beyond
    // switching the distance rules off (every nonzero distance would otherwise be "beyond").
    let zoned = sigma > 0.0;
    let sign = |d: f64| (d > 0.0) as i8 - (d < 0.0) as i8;
    // The side (±1) on which x is more than kσ from the centre, 0 if it is not.
    let beyond = |x: f64, k: f64| {
        let d = x - center;
        (d > k * sigma) as i8 - (d < -k * sigma) as i8
    };
    // Of the last `window` points up to i, how many are beyond kσ on `side`.
    let count_beyond = |i: usize, window: usize, k: f64, side: i8| {
        values[(i + 1).saturating_sub(window)..=i]
            .iter()
            .filter(|&&y| beyond(y, k) == side)
            .count()
    };
    let (mut side_run, mut trend_run, mut alt_run, mut within_run, mut outside_run) = (0usize, 0, 0, 0, 0);
    let (mut last_side, mut last_dir) = (0i8, 0i8);
    let mut points = Vec::with_capacity(values.len());
    for (i, &x) in values.iter().enumerate() {
        let side = sign(x - center);
        side_run = match side {
            0 => 0,
            s if s == last_side => side_run + 1,
            _ => 1,
        };
        last_side = side;
        // Runs of rules 3 and 4 count differences: six points are five rises, fourteen points
        // thirteen alternating differences.
        let dir = if i == 0 { 0 } else { sign(x - values[i - 1]) };
        trend_run = match dir {
            0 => 0,
            d if d == last_dir => trend_run + 1,
            _ => 1,
        };
        alt_run = match dir {
            0 => 0,
            d if d == -last_dir => alt_run + 1,
            _ => 1,
        };
        last_dir = dir;
        let distance = (x - center).abs();
        within_run = if zoned && distance < sigma { within_run + 1 } else { 0 };
        outside_run = if zoned && distance > sigma { outside_run + 1 } else { 0 };
        let moving_range = (i > 0).then(|| (x - values[i - 1]).abs());

        let mut violations = Vec::new();
        if zoned && beyond(x, 3.0) != 0 {
            violations.push(Rule::Beyond3Sigma);
        }
        if side_run >= 9 {
            violations.push(Rule::NineOneSide);
        }
        if trend_run >= 5 {
            violations.push(Rule::SixTrending);
        }
        if alt_run >= 13 {
            violations.push(Rule::FourteenAlternating);
        }
        let b2 = beyond(x, 2.0);
        if zoned && b2 != 0 && count_beyond(i, 3, 2.0, b2) >= 2 {
            violations.push(Rule::TwoOfThreeBeyond2Sigma);
        }
        let b1 = beyond(x, 1.0);
        if zoned && b1 != 0 && count_beyond(i, 5, 1.0, b1) >= 4 {
            violations.push(Rule::FourOfFiveBeyond1Sigma);
        }
        if within_run >= 15 {
            violations.push(Rule::FifteenWithin1Sigma);
        }
        if outside_run >= 8 {
            violations.push(Rule::EightOutside1Sigma);
        }
        if zoned && moving_range.is_some_and(|r| r > mr_ucl) {
            violations.push(Rule::MovingRange);
        }
        points.push(ControlPoint {
            index: i,
            value: x,
            moving_range,
            violations,
        });
    }
    points
}

/// A figure's drift: its least-squares slope and Mann–Kendall statistic against x.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Trend {
    pub n: usize,
    /// Per unit of x.
    pub slope: f64,
    pub slope_se: f64,
    /// slope ± t(α/2, n − 2)·se: the slope's 1 − α interval (99 % at the CLI's default α = 0.01).
    pub slope_ci: (f64, f64),
    /// slope/se (±∞ for a perfect sloped line, 0 for a perfectly flat one).
    pub t: f64,
    pub mann_kendall_s: i64,
    pub mann_kendall_z: f64,
    /// Both tests reject "no trend" at α.
    pub drifting: bool,
}

/// The drift of `y` against `x` (e.g. a figure against the trial's time), two-sided at `alpha`:
///
/// - Ordinary least squares: b = Sxy/Sxx, se(b) = √(SSE/(n − 2)/Sxx), rejecting when |b/se| >
///   t(α/2, n − 2), the interval b ± t(α/2, n − 2)·se (the textbook test on the slope, e.g.
///   Montgomery, Peck & Vining, *Introduction to Linear Regression Analysis*; the quantile is
///   exact for n − 2 ≤ 2, `t_upper_quantile`'s approximation beyond, up to 1 % narrow at n = 5
///   and α = 0.05).
/// - Mann–Kendall: S = Σᵢ<ⱼ sgn(xⱼ − xᵢ)·sgn(yⱼ − yᵢ) (Mann 1945, "Nonparametric tests against
///   trend", *Econometrica* 13; with x in time order, Mann's S; with ties in x, Kendall's),
///   Var(S) with Kendall's tie corrections (Kendall 1975, *Rank Correlation Methods*, 4th ed.):
///   [n(n−1)(2n+5) − Σt(t−1)(2t+5) − Σu(u−1)(2u+5)]/18 +
///   Σt(t−1)(t−2)·Σu(u−1)(u−2)/(9n(n−1)(n−2)) + Σt(t−1)·Σu(u−1)/(2n(n−1)), t and u the sizes
///   of the groups of tied y and of tied x;
///   Z = (S − sgn S)/√Var(S) (continuity correction), rejecting when |Z| > z(α/2).
///
/// `drifting` needs both to reject: least squares alone is swayed by one outlier, Mann–Kendall
/// alone by a change that is monotone but negligible; and requiring both keeps the false-alarm
/// rate at most α. S is counted over all pairs, O(n²).
///
/// A perfect line (SSE exactly 0) has se = 0, the interval (b, b), t = ±∞ (0 if b = 0), and
/// drifts iff b ≠ 0 and Mann–Kendall rejects. None when n < 3, the lengths differ, a value is
/// not finite, all x are equal, `alpha` is not in (0, 1), or the sums overflow.
pub fn trend(x: &[f64], y: &[f64], alpha: f64) -> Option<Trend> {
    let n = x.len();
    if n < 3 || y.len() != n || !all_finite(x) || !all_finite(y) || !(alpha > 0.0 && alpha < 1.0) {
        return None;
    }
    if x.iter().all(|v| *v == x[0]) {
        return None;
    }
    let (mx, my) = (mean(x), mean(y));
    let sxx: f64 = x.iter().map(|a| (a - mx).powi(2)).sum();
    let sxy: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    // x differing by less than √(min positive) squares to Sxx = 0: no slope to fit.
    if !(sxx > 0.0 && sxx.is_finite() && sxy.is_finite()) {
        return None;
    }
    let slope = sxy / sxx;
    // Residuals about the centroid: no intercept to lose digits in.
    let sse: f64 = x.iter().zip(y).map(|(a, b)| (b - my - slope * (a - mx)).powi(2)).sum();
    let nu = (n - 2) as f64;
    let slope_se = (sse / nu / sxx).sqrt();
    let tq = t_upper_quantile(alpha / 2.0, (n - 2) as f64);
    let t = if slope_se > 0.0 {
        slope / slope_se
    } else if slope == 0.0 {
        0.0
    } else {
        f64::INFINITY.copysign(slope)
    };
    let slope_ci = (slope - tq * slope_se, slope + tq * slope_se);
    let (s, var) = mann_kendall(x, y);
    let mann_kendall_z = if s == 0 || var <= 0.0 {
        0.0
    } else {
        (s - s.signum()) as f64 / var.sqrt()
    };
    if ![slope, slope_se, slope_ci.0, slope_ci.1, mann_kendall_z]
        .iter()
        .all(|v| v.is_finite())
    {
        return None;
    }
    let ols_rejects = t.abs() > tq;
    let mk_rejects = mann_kendall_z.abs() > normal_upper_quantile(alpha / 2.0);
    Some(Trend {
        n,
        slope,
        slope_se,
        slope_ci,
        t,
        mann_kendall_s: s,
        mann_kendall_z,
        drifting: ols_rejects && mk_rejects,
    })
}

/// Whether the Mann–Kendall test of `n` untied values can reject at all at `alpha`: its
/// largest |Z|, (n(n−1)/2 − 1)/√(n(n−1)(2n+5)/18) for a strictly monotone series, reaches
/// the two-sided normal quantile. Four values never can at α = 0.01 (Z ≤ 1.70).
pub fn mann_kendall_can_reject(n: usize, alpha: f64) -> bool {
    let n = n as f64;
    let s_max = n * (n - 1.0) / 2.0 - 1.0;
    let sd = (n * (n - 1.0) * (2.0 * n + 5.0) / 18.0).sqrt();
    n >= 3.0 && s_max / sd >= normal_upper_quantile(alpha / 2.0)
}

/// Kendall's S of (x, y) and its variance under no association, with the tie corrections.
fn mann_kendall(x: &[f64], y: &[f64]) -> (i64, f64) {
    let sgn = |d: f64| (d > 0.0) as i64 - (d < 0.0) as i64;
    let mut s = 0i64;
    for i in 0..x.len() {
        for j in i + 1..x.len() {
            s += sgn(x[j] - x[i]) * sgn(y[j] - y[i]);
        }
    }
    // Σ over tie groups of f(group size), from the sorted values.
    let ties = |v: &[f64], f: &dyn Fn(f64) -> f64| {
        let mut v = v.to_vec();
        v.sort_by(f64::total_cmp);
        v.chunk_by(|a, b| a == b).map(|g| f(g.len() as f64)).sum::<f64>()
    };
    let n = x.len() as f64;
    let f18 = |t: f64| t * (t - 1.0) * (2.0 * t + 5.0);
    let f9 = |t: f64| t * (t - 1.0) * (t - 2.0);
    let f2 = |t: f64| t * (t - 1.0);
    let var = (f18(n) - ties(y, &f18) - ties(x, &f18)) / 18.0
        + ties(y, &f9) * ties(x, &f9) / (9.0 * f9(n))
        + ties(y, &f2) * ties(x, &f2) / (2.0 * f2(n));
    (s, var)
}

/// One attempt of a unit at a group of tests (a stage, a test type) in the ledger.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Attempt<'a> {
    pub unit: &'a str,
    pub group: &'a str,
    /// What orders a unit's attempts, e.g. their start time.
    pub order: u64,
    pub pass: bool,
}

/// A group's first-pass yield.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct YieldRow {
    pub group: String,
    /// Units attempted.
    pub units: usize,
    /// Units whose first attempt passed.
    pub first_pass: usize,
    /// first_pass/units.
    pub rate: f64,
    /// Two-sided 95 % Clopper–Pearson interval of the rate.
    pub ci95: (f64, f64),
    pub attempts: usize,
    /// Units with a passing attempt, first or later.
    pub eventually_passed: usize,
}

/// The first-pass yield of each group: units whose first attempt passed / units attempted (the
/// fraction that passes without a retest), with its exact binomial 95 % interval
/// (Clopper & Pearson 1934, *Biometrika* 26, through `interval95`). A
/// unit's first attempt in a group is its lowest `order` there, the earliest in the input among
/// equal ones; a unit attempted in two groups counts in both. Rows in group-name order; no
/// attempts, no rows.
pub fn first_pass_yield(attempts: &[Attempt<'_>]) -> Vec<YieldRow> {
    struct Unit {
        first_order: u64,
        first_pass: bool,
        any_pass: bool,
    }
    let mut groups: BTreeMap<&str, (usize, BTreeMap<&str, Unit>)> = BTreeMap::new();
    for a in attempts {
        let (count, units) = groups.entry(a.group).or_default();
        *count += 1;
        units
            .entry(a.unit)
            .and_modify(|u| {
                // Strictly earlier only: on a tie the one seen first stays first.
                if a.order < u.first_order {
                    u.first_order = a.order;
                    u.first_pass = a.pass;
                }
                u.any_pass |= a.pass;
            })
            .or_insert(Unit {
                first_order: a.order,
                first_pass: a.pass,
                any_pass: a.pass,
            });
    }
    groups
        .into_iter()
        .map(|(group, (attempts, units))| {
            let first_pass = units.values().filter(|u| u.first_pass).count();
            YieldRow {
                group: group.to_string(),
                units: units.len(),
                first_pass,
                rate: first_pass as f64 / units.len() as f64,
                ci95: interval95(first_pass as u64, units.len() as u64),
                attempts,
                eventually_passed: units.values().filter(|u| u.any_pass).count(),
            }
        })
        .collect()
}

fn all_finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// The mean; equal values give that value exactly (their rounded sum/n may not, and a centre a
/// hair off the values would put them all on one side of it).
fn mean(v: &[f64]) -> f64 {
    if v.iter().all(|x| *x == v[0]) {
        return v[0];
    }
    v.iter().sum::<f64>() / v.len() as f64
}

/// MR̄, the mean of |xᵢ − xᵢ₋₁| (n ≥ 2).
fn mean_moving_range(v: &[f64]) -> f64 {
    v.windows(2).map(|w| (w[1] - w[0]).abs()).sum::<f64>() / (v.len() - 1) as f64
}

/// The sample standard deviation about `mean`, n − 1 (n ≥ 2).
fn sample_sd(v: &[f64], mean: f64) -> f64 {
    (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    /// Standard normal values from a fixed 64-bit LCG (Knuth's MMIX constants) through
    /// Box–Muller: deterministic, no dependency.
    fn normals(seed: u64, n: usize) -> Vec<f64> {
        let mut state = seed;
        let mut uniform = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            // Top 53 bits, shifted into (0, 1]: ln never sees 0.
            ((state >> 11) + 1) as f64 / (1u64 << 53) as f64
        };
        (0..n)
            .map(|_| {
                let (u1, u2) = (uniform(), uniform());
                (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
            })
            .collect()
    }

    #[test]
    fn capability_matches_a_hand_computation() {
        // By hand: x̄ = 50/5 = 10.0; moving ranges 0.2, 0.4, 0.3, 0.2, MR̄ = 1.1/4 = 0.275,
        // σw = 0.275/1.128 = 0.243794; Σ(x − x̄)² = 0.04 + 0.04 + 0.01 + 0.01 = 0.10,
        // s = √(0.10/4) = 0.158114. LSL 9.5, USL 11 (the mean nearer the LSL):
        // Cp = 1.5/(6·0.243794) = 1.025455, Cpk = 0.5/(3·0.243794) = 0.683636,
        // Pp = 1.5/(6·0.158114) = 1.581139, Ppk = 0.5/(3·0.158114) = 1.054093;
        // Bissell: 0.683636 − 1.644854·√(1/45 + 0.683636²/8) = 0.683636 − 1.644854·0.283976
        // = 0.216536.
        let v = [10.0, 10.2, 9.8, 10.1, 9.9];
        let c = capability(&v, Some(9.5), Some(11.0)).unwrap();
        assert_eq!(c.n, 5);
        assert!(close(c.mean, 10.0, 1e-12));
        assert!(close(c.sigma_within, 0.243794, 1e-6), "{c:?}");
        assert!(close(c.sigma_overall, 0.158114, 1e-6), "{c:?}");
        assert!(close(c.cp.unwrap(), 1.025455, 1e-5), "{c:?}");
        assert!(close(c.cpk.unwrap(), 0.683636, 1e-5), "{c:?}");
        assert!(close(c.pp.unwrap(), 1.581139, 1e-5), "{c:?}");
        assert!(close(c.ppk.unwrap(), 1.054093, 1e-5), "{c:?}");
        assert!(close(c.cpk_lower95.unwrap(), 0.216536, 1e-5), "{c:?}");

        // One limit: no Cp or Pp; Cpk is Cpu = (11 − 10)/(3·0.243794) = 1.367273.
        let c = capability(&v, None, Some(11.0)).unwrap();
        assert_eq!((c.cp, c.pp, c.lsl), (None, None, None));
        assert!(close(c.cpk.unwrap(), 1.367273, 1e-5), "{c:?}");
        assert!(close(c.ppk.unwrap(), 1.0 / (3.0 * 0.158114), 1e-5), "{c:?}");
        // A mean outside its limit: a negative Cpk, as the formula gives.
        let c = capability(&v, Some(10.5), None).unwrap();
        assert!(c.cpk.unwrap() < 0.0 && c.cpk_lower95.unwrap() < c.cpk.unwrap());
    }

    #[test]
    fn bissells_bound_tightens_with_n() {
        // Same process, more trials: the bound approaches the estimate from below.
        let x = normals(7, 400);
        let lo = |n: usize| {
            let c = capability(&x[..n], Some(-4.0), Some(4.0)).unwrap();
            c.cpk.unwrap() - c.cpk_lower95.unwrap()
        };
        assert!(lo(20) > lo(100) && lo(100) > lo(400) && lo(400) > 0.0);
    }

    #[test]
    fn capability_refuses_what_it_cannot_measure_and_never_goes_infinite() {
        assert_eq!(capability(&[1.0], Some(0.0), Some(2.0)), None);
        assert_eq!(capability(&[1.0, 2.0], None, None), None);
        assert_eq!(capability(&[1.0, f64::NAN, 2.0], Some(0.0), None), None);
        assert_eq!(capability(&[1.0, f64::INFINITY], Some(0.0), None), None);
        assert_eq!(capability(&[1.0, 2.0], Some(f64::NAN), None), None);
        assert_eq!(capability(&[1.0, 2.0], Some(3.0), Some(0.0)), None);
        assert_eq!(capability(&[f64::MAX, -f64::MAX, f64::MAX], Some(0.0), None), None);
        // All equal: both σ exactly 0, every index None, the mean that value exactly.
        let c = capability(&[0.1; 10], Some(0.0), Some(1.0)).unwrap();
        assert_eq!((c.mean, c.sigma_within, c.sigma_overall), (0.1, 0.0, 0.0));
        assert_eq!(
            (c.cp, c.cpk, c.pp, c.ppk, c.cpk_lower95),
            (None, None, None, None, None)
        );
    }

    #[test]
    fn individuals_limits_match_montgomerys_formulas() {
        // By hand: x̄ = 58/5 = 11.6; moving ranges 2, 1, 2, 1, MR̄ = 1.5; σ = 1.5/1.128 =
        // 1.329787; UCL = 11.6 + 3.989362 = 15.589362, LCL = 7.610638; MR UCL = 3.267·1.5 =
        // 4.9005. Montgomery's shortcut x̄ ± 2.66·MR̄ = 11.6 ± 3.99 agrees to its rounding.
        let c = individuals(&[10.0, 12.0, 11.0, 13.0, 12.0]).unwrap();
        assert!(close(c.center, 11.6, 1e-12));
        assert!(close(c.sigma, 1.329787, 1e-6));
        assert!(close(c.ucl, 15.589362, 1e-6) && close(c.lcl, 7.610638, 1e-6), "{c:?}");
        assert!(close(c.ucl, 11.6 + 2.66 * 1.5, 0.005));
        assert!(close(c.mr_center, 1.5, 1e-12) && close(c.mr_ucl, 4.9005, 1e-9));
        assert_eq!(c.points[0].moving_range, None);
        assert_eq!(c.points[3].moving_range, Some(2.0));
        assert!(c
            .points
            .iter()
            .enumerate()
            .all(|(i, p)| p.index == i && p.violations.is_empty()));
        // Fixed limits: the moving range's centre is the d₂σ the baseline's σ implies.
        let c = individuals_with(&[0.0], 5.0, 2.0).unwrap();
        assert!(close(c.mr_center, 2.256, 1e-12) && close(c.mr_ucl, 3.267 * 2.256, 1e-12));
        assert_eq!((c.ucl, c.lcl), (11.0, -1.0));
    }

    /// Every (index, rule) a sequence trips against centre 0, σ 1 (moving-range UCL 3.267·1.128
    /// = 3.685).
    fn tripped(values: &[f64]) -> Vec<(usize, Rule)> {
        individuals_with(values, 0.0, 1.0)
            .unwrap()
            .points
            .iter()
            .flat_map(|p| p.violations.iter().map(move |r| (p.index, *r)))
            .collect()
    }

    #[test]
    fn each_rule_is_tripped_by_its_own_pattern_alone() {
        // 1: one point at 3.5σ; its jumps (3.2, 3.3) stay under the moving range's 3.685.
        assert_eq!(tripped(&[0.5, -0.5, 0.3, 3.5, 0.2]), vec![(3, Rule::Beyond3Sigma)]);
        // 2: nine above after one below, all within 1σ, neither trending nor alternating long.
        let nine = [-0.3, 0.2, 0.5, 0.3, 0.6, 0.4, 0.7, 0.5, 0.3, 0.6];
        assert_eq!(tripped(&nine), vec![(9, Rule::NineOneSide)]);
        assert_eq!(tripped(&nine[..9]), vec![], "eight on one side is not Nelson's nine");
        // 3: six rising (five rises); five do not; six falling too.
        let six = [0.0, -0.5, -0.3, -0.1, 0.1, 0.3, 0.5];
        assert_eq!(tripped(&six), vec![(6, Rule::SixTrending)]);
        assert_eq!(tripped(&six[..6]), vec![]);
        let falling: Vec<f64> = six.iter().rev().copied().collect();
        assert_eq!(tripped(&falling), vec![(5, Rule::SixTrending)]);
        // 4: fourteen alternating; thirteen do not.
        let alt: Vec<f64> = (0..14).map(|i| if i % 2 == 0 { 0.5 } else { -0.5 }).collect();
        assert_eq!(tripped(&alt), vec![(13, Rule::FourteenAlternating)]);
        assert_eq!(tripped(&alt[..13]), vec![]);
        // 5: 2.5σ and 2.4σ with 0.5σ between; the point after (0.2σ) is not flagged.
        assert_eq!(
            tripped(&[0.1, 2.5, 0.5, 2.4, 0.2]),
            vec![(3, Rule::TwoOfThreeBeyond2Sigma)]
        );
        assert_eq!(tripped(&[0.1, 2.5, 0.5, -2.4, 0.2]), vec![], "opposite sides");
        assert_eq!(tripped(&[2.5, 0.5, 0.1, 2.4]), vec![], "not within three");
        // 6: four of five beyond 1σ above, none beyond 2σ.
        assert_eq!(
            tripped(&[1.5, 1.2, 0.3, 1.4, 1.6]),
            vec![(4, Rule::FourOfFiveBeyond1Sigma)]
        );
        assert_eq!(tripped(&[1.5, 1.2, 0.3, -1.4, 1.6]), vec![]);
        // 7: fifteen within 1σ, sides mixed (no run of nine), no long trend or alternation.
        let within = [
            0.3, -0.2, 0.4, 0.1, -0.3, 0.2, 0.5, -0.1, -0.4, 0.3, 0.2, -0.2, 0.1, 0.4, -0.3,
        ];
        assert_eq!(tripped(&within), vec![(14, Rule::FifteenWithin1Sigma)]);
        assert_eq!(tripped(&within[..14]), vec![]);
        // 8: eight beyond 1σ alternating sides (at most three of five on one side, jumps ≤ 3.1).
        let outside = [1.2, -1.4, 1.6, -1.3, 1.5, -1.2, 1.4, -1.6];
        assert_eq!(tripped(&outside), vec![(7, Rule::EightOutside1Sigma)]);
        assert_eq!(tripped(&outside[..7]), vec![]);
        // Moving range: 1.9σ to −1.9σ is a jump of 3.8 > 3.685, both points inside 2σ.
        assert_eq!(tripped(&[0.0, 1.9, -1.9]), vec![(2, Rule::MovingRange)]);
        assert_eq!(tripped(&[0.0, 1.8, -1.8]), vec![], "3.6 is under the limit");
    }

    #[test]
    fn a_pattern_that_continues_is_flagged_at_each_point_that_completes_it_again() {
        let eleven = [0.2, 0.5, 0.3, 0.6, 0.4, 0.7, 0.5, 0.3, 0.6, 0.4, 0.2];
        assert_eq!(
            tripped(&eleven),
            vec![(8, Rule::NineOneSide), (9, Rule::NineOneSide), (10, Rule::NineOneSide)]
        );
        // One point can complete several patterns: 3.5σ as the second point beyond 2σ.
        assert_eq!(
            tripped(&[0.5, 2.5, 3.5]),
            vec![(2, Rule::Beyond3Sigma), (2, Rule::TwoOfThreeBeyond2Sigma)]
        );
        // A point on the centre line breaks a run on one side; a tie breaks a trend.
        let mut broken = vec![0.3; 4];
        broken.push(0.0);
        broken.extend([0.3; 5]);
        assert_eq!(tripped(&broken), vec![]);
        assert_eq!(tripped(&[-0.5, -0.3, -0.1, -0.1, 0.1, 0.3, 0.5]), vec![]);
    }

    #[test]
    fn an_in_control_process_trips_few_rules() {
        // 200 N(0, 1) values. P(|Z| > 3) = 0.0027, so about 0.5 points beyond 3σ are expected;
        // the estimated limits are not exact, hence a margin (≤ 3). Each rule's false-alarm rate
        // per point is well under 1 % (rule 2: 2·0.5⁹ = 0.39 %, rule 3: 2/6! = 0.28 %), so all
        // nine together flag well under 15 of 200.
        let x = normals(2024, 200);
        let c = individuals(&x).unwrap();
        assert!(
            close(c.center, 0.0, 0.25) && close(c.sigma, 1.0, 0.2),
            "{} {}",
            c.center,
            c.sigma
        );
        let count = |r: Rule| c.points.iter().filter(|p| p.violations.contains(&r)).count();
        assert!(count(Rule::Beyond3Sigma) <= 3, "{}", count(Rule::Beyond3Sigma));
        let flagged = c.points.iter().filter(|p| !p.violations.is_empty()).count();
        assert!(flagged < 15, "{flagged}");
        // And a shift of 3σ halfway through is seen.
        let shifted: Vec<f64> = x
            .iter()
            .enumerate()
            .map(|(i, v)| v + if i >= 100 { 3.0 } else { 0.0 })
            .collect();
        let after = individuals_with(&shifted[100..], c.center, c.sigma).unwrap();
        let seen = after.points.iter().filter(|p| !p.violations.is_empty()).count();
        assert!(seen > 50, "{seen}");
    }

    #[test]
    fn charts_refuse_bad_input_and_a_zero_sigma_fires_nothing_on_distance() {
        assert_eq!(individuals(&[]), None);
        assert_eq!(individuals(&[1.0]), None);
        assert_eq!(individuals(&[1.0, f64::NAN]), None);
        assert_eq!(individuals(&[f64::MAX, -f64::MAX]), None);
        assert_eq!(individuals_with(&[], 0.0, 1.0), None);
        assert_eq!(individuals_with(&[1.0], f64::NAN, 1.0), None);
        assert_eq!(individuals_with(&[1.0], 0.0, -1.0), None);
        assert_eq!(individuals_with(&[1.0], 0.0, f64::INFINITY), None);
        // All equal (0.1 is not exact in binary: a rounded mean would put all twenty on one side).
        let c = individuals(&[0.1; 20]).unwrap();
        assert_eq!((c.center, c.sigma, c.ucl, c.lcl, c.mr_ucl), (0.1, 0.0, 0.1, 0.1, 0.0));
        assert!(c.points.iter().all(|p| p.violations.is_empty() && !p.value.is_nan()));
        // Fixed σ = 0: far-off values trip only the rules on side and order.
        let t = individuals_with(&[5.0, -5.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0], 0.0, 0.0).unwrap();
        let rules: Vec<Rule> = t.points.iter().flat_map(|p| p.violations.clone()).collect();
        assert_eq!(rules, vec![Rule::SixTrending, Rule::SixTrending]);
    }

    #[test]
    fn rule_names_are_stable_and_distinct() {
        let names: Vec<&str> = Rule::ALL.iter().map(|r| r.name()).collect();
        assert_eq!(
            names,
            [
                "beyond_3_sigma",
                "nine_one_side",
                "six_trending",
                "fourteen_alternating",
                "two_of_three_beyond_2_sigma",
                "four_of_five_beyond_1_sigma",
                "fifteen_within_1_sigma",
                "eight_outside_1_sigma",
                "moving_range"
            ]
        );
        assert!(Rule::ALL.iter().all(|r| r.describe().ends_with('.')));
        assert_eq!(Rule::Beyond3Sigma.nelson(), Some(1));
        assert_eq!(Rule::EightOutside1Sigma.nelson(), Some(8));
        assert_eq!(Rule::MovingRange.nelson(), None);
    }

    #[test]
    fn trend_matches_a_hand_computed_regression() {
        // By hand: x̄ = 3, ȳ = 4, Sxx = 10, Sxy = 6, b = 0.6; fitted 2.8, 3.4, 4.0, 4.6, 5.2,
        // residuals −0.8, 0.6, 1.0, −0.6, −0.2, SSE = 2.4, s² = 0.8, se = √0.08 = 0.282843,
        // t = 2.121320; tables: t(0.025, 3) = 3.182 (the approximation used is within 1 %).
        // Mann–Kendall: S = 4 + (1 + 0 + 1) + (−1 + 0) + 1 = 6; ties in y: two pairs (4, 4),
        // (5, 5), each 2·1·9 = 18; Var = (5·4·15 − 36)/18 = 14.6667; Z = 5/√14.6667 = 1.305582.
        let x = [1.0, 2.0, 3.0, 4.0, 5.0];
        let y = [2.0, 4.0, 5.0, 4.0, 5.0];
        let t = trend(&x, &y, 0.05).unwrap();
        assert_eq!(t.n, 5);
        assert!(close(t.slope, 0.6, 1e-12) && close(t.slope_se, 0.282843, 1e-6), "{t:?}");
        assert!(close(t.t, 2.121320, 1e-6), "{t:?}");
        let half = t.slope_ci.1 - t.slope;
        assert!(close(t.slope - t.slope_ci.0, half, 1e-12));
        assert!(close(half / 0.282843, 3.182, 0.01 * 3.182), "{half}");
        assert_eq!(t.mann_kendall_s, 6);
        assert!(close(t.mann_kendall_z, 1.305582, 1e-6), "{t:?}");
        assert!(!t.drifting);
    }

    #[test]
    fn kendalls_tie_correction_with_ties_in_x() {
        // x = 1, 1, 2, 2 and y = 1, 2, 3, 4: pairs across x groups are concordant (4), within
        // them sgn(0) = 0: S = 4. Var: n terms 4·3·13 = 156, x ties 2·(2·1·9) = 36, y none:
        // 120/18 = 6.6667 (the product terms vanish without ties in y); Z = 3/√6.6667 = 1.161895.
        let t = trend(&[1.0, 1.0, 2.0, 2.0], &[1.0, 2.0, 3.0, 4.0], 0.05).unwrap();
        assert_eq!(t.mann_kendall_s, 4);
        assert!(close(t.mann_kendall_z, 1.161895, 1e-6), "{t:?}");
        // Ties in both: x = 1, 1, 2, 2, y = 1, 1, 2, 2: S = 4; Var = (156 − 36 − 36)/18 +
        // 0·0/(9·24) + (2+2)(2+2)/(2·12) = 4.6667 + 0.6667 = 5.3333; Z = 3/√5.3333 = 1.299038.
        let t = trend(&[1.0, 1.0, 2.0, 2.0], &[1.0, 1.0, 2.0, 2.0], 0.05).unwrap();
        assert_eq!(t.mann_kendall_s, 4);
        assert!(close(t.mann_kendall_z, 1.299038, 1e-6), "{t:?}");
    }

    #[test]
    fn a_noisy_rise_drifts_and_flat_noise_does_not() {
        // 0.05 per trial over 60 trials with σ = 0.3 noise: 3 in total, t near 17, S far out.
        let x: Vec<f64> = (0..60).map(f64::from).collect();
        let noise = normals(11, 60);
        let rising: Vec<f64> = x.iter().zip(&noise).map(|(x, e)| 0.05 * x + 0.3 * e).collect();
        let t = trend(&x, &rising, 0.05).unwrap();
        assert!(t.drifting && t.t > 5.0 && t.mann_kendall_z > 3.0, "{t:?}");
        assert!(t.slope_ci.0 < 0.05 && 0.05 < t.slope_ci.1, "{t:?}");
        let flat: Vec<f64> = noise.iter().map(|e| 0.3 * e).collect();
        let t = trend(&x, &flat, 0.05).unwrap();
        assert!(!t.drifting, "{t:?}");
        assert!(t.slope_ci.0 < 0.0 && 0.0 < t.slope_ci.1, "{t:?}");
    }

    #[test]
    fn mann_kendall_alone_does_not_make_a_drift() {
        // A slow monotone rise of 0.01 per trial, then one fall to −5: every pair of the first
        // 19 is concordant (C(19, 2) = 171), every pair with the last discordant (19):
        // S = 152, Var = 20·19·45/18 = 950, Z = 151/√950 = 4.899087, far beyond 1.96. The
        // outlier drags the least-squares slope negative and its se up: no drift.
        let x: Vec<f64> = (0..20).map(f64::from).collect();
        let mut y: Vec<f64> = (0..19).map(|i| 0.01 * f64::from(i)).collect();
        y.push(-5.0);
        let t = trend(&x, &y, 0.05).unwrap();
        assert_eq!(t.mann_kendall_s, 152);
        assert!(close(t.mann_kendall_z, 4.899087, 1e-6), "{t:?}");
        assert!(t.slope < 0.0 && t.t.abs() < t_upper_quantile(0.025, 18.0), "{t:?}");
        assert!(!t.drifting);
    }

    #[test]
    fn mann_kendall_needs_enough_values_to_reject() {
        // n = 4: S ≤ 6, var = 4·3·13/18 = 8.667, Z ≤ 5/2.944 = 1.70; n = 6: Z ≤ 14/5.323 = 2.63.
        assert!(!mann_kendall_can_reject(4, 0.01) && mann_kendall_can_reject(4, 0.1));
        assert!(!mann_kendall_can_reject(5, 0.01) && mann_kendall_can_reject(6, 0.01));
    }

    #[test]
    fn few_points_use_the_exact_t_quantiles() {
        // Tables: t(0.025, 1) = 12.706, t(0.025, 2) = 4.303, t(0.005, 1) = 63.657.
        assert!(close(t_upper_quantile(0.025, 1.0), 12.706, 1e-3));
        assert!(close(t_upper_quantile(0.025, 2.0), 4.303, 1e-3));
        assert!(close(t_upper_quantile(0.005, 1.0), 63.657, 1e-3));
        // Three points: x = 0, 1, 2, y = 0, 1, 0: b = 0, SSE = 2/3 (residuals −1/3, 2/3, −1/3),
        // se = √((2/3)/1/2) = 0.57735, the interval ±12.706·0.57735 = ±7.3358.
        let t = trend(&[0.0, 1.0, 2.0], &[0.0, 1.0, 0.0], 0.05).unwrap();
        assert!(
            close(t.slope_se, 0.57735, 1e-5) && close(t.slope_ci.1, 7.3358, 1e-3),
            "{t:?}"
        );
    }

    #[test]
    fn trend_edge_cases() {
        let x = [0.0, 1.0, 2.0, 3.0];
        assert_eq!(trend(&x[..2], &x[..2], 0.05), None);
        assert_eq!(trend(&x, &x[..3], 0.05), None);
        assert_eq!(trend(&x, &[0.0, 1.0, f64::NAN, 3.0], 0.05), None);
        assert_eq!(trend(&[f64::INFINITY, 1.0, 2.0, 3.0], &x, 0.05), None);
        assert_eq!(trend(&[2.0; 4], &x, 0.05), None);
        assert_eq!(trend(&x, &x, 0.0), None);
        assert_eq!(trend(&x, &x, 1.0), None);
        // A perfect line, y = 2x + 1 (exact in binary): se 0, t +∞, drifting as MK says.
        // Ten points: S = 45 (all concordant), Var = 10·9·25/18 = 125, Z = 44/√125 = 3.935.
        let x: Vec<f64> = (0..10).map(f64::from).collect();
        let y: Vec<f64> = x.iter().map(|x| 2.0 * x + 1.0).collect();
        let t = trend(&x, &y, 0.05).unwrap();
        assert_eq!(
            (t.slope, t.slope_se, t.slope_ci, t.t),
            (2.0, 0.0, (2.0, 2.0), f64::INFINITY)
        );
        assert!(close(t.mann_kendall_z, 44.0 / 125f64.sqrt(), 1e-12) && t.drifting);
        // Three points of a perfect line: S = 3, Var = 3·2·11/18 = 3.667, Z = 2/1.915 = 1.044.
        let t = trend(&[0.0, 1.0, 2.0], &[0.0, -1.0, -2.0], 0.05).unwrap();
        assert_eq!((t.slope, t.slope_se, t.t), (-1.0, 0.0, f64::NEG_INFINITY));
        assert!(close(t.mann_kendall_z, -2.0 / (66.0f64 / 18.0).sqrt(), 1e-12) && !t.drifting);
        // Constant y: a flat perfect line, S = 0, Z = 0, t = 0, no NaN.
        let t = trend(&x, &[5.0; 10], 0.05).unwrap();
        assert_eq!(
            (t.slope, t.slope_se, t.t, t.mann_kendall_s, t.mann_kendall_z),
            (0.0, 0.0, 0.0, 0, 0.0)
        );
        assert!(!t.drifting);
    }

    #[test]
    fn first_pass_yield_of_a_small_ledger() {
        let a = |unit, group, order, pass| Attempt {
            unit,
            group,
            order,
            pass,
        };
        let attempts = [
            a("u1", "B", 10, true),
            a("u1", "A", 2, false),
            a("u2", "A", 5, false),
            a("u1", "A", 1, true), // earlier than the one above: u1's first in A, passed
            a("u3", "A", 3, false),
            a("u2", "A", 6, true),
            a("u1", "B", 10, false), // ties the first in B; the earlier in the input stays first
        ];
        let rows = first_pass_yield(&attempts);
        assert_eq!(rows.len(), 2);
        // A: u1 passed first time, u2 on its retest, u3 never: 1 of 3 first pass, 2 eventually.
        // Clopper–Pearson for 1 of 3: lower 1 − 0.975^(1/3) = 0.008404, upper solves
        // (1 − p)³ + 3p(1 − p)² = 0.025, p = 0.905701 (R's binom.test(1, 3)).
        let r = &rows[0];
        assert_eq!(
            (r.group.as_str(), r.units, r.first_pass, r.attempts, r.eventually_passed),
            ("A", 3, 1, 5, 2)
        );
        assert!(close(r.rate, 1.0 / 3.0, 1e-15));
        assert!(close(r.ci95.0, 1.0 - 0.975f64.powf(1.0 / 3.0), 1e-6), "{r:?}");
        assert!(close(r.ci95.1, 0.905701, 1e-5), "{r:?}");
        // B: u1 alone, first attempt passed: 1 of 1, interval (0.025, 1].
        let r = &rows[1];
        assert_eq!(
            (r.group.as_str(), r.units, r.first_pass, r.attempts, r.eventually_passed),
            ("B", 1, 1, 2, 1)
        );
        assert!(
            r.rate == 1.0 && close(r.ci95.0, 0.025, 1e-6) && r.ci95.1 == 1.0,
            "{r:?}"
        );
        assert!(first_pass_yield(&[]).is_empty());
    }
}
