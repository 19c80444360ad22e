//! Statistics the detectors' thresholds are derived with: the normal and Student t quantiles.
//! Pure functions, no tables.

/// The upper `p` quantile of the standard normal (`P(Z > z) = p`), for `0 < p < 1`: Acklam's
/// rational approximation, relative error below 1.2e-9.
pub fn normal_upper_quantile(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969683028665376e1,
        2.209460984245205e2,
        -2.759285104469687e2,
        1.38357751867269e2,
        -3.066479806614716e1,
        2.506628277459239,
    ];
    const B: [f64; 5] = [
        -5.447609879822406e1,
        1.615858368580409e2,
        -1.556989798598866e2,
        6.680131188771972e1,
        -1.328068155288572e1,
    ];
    const C: [f64; 6] = [
        -7.784894002430293e-3,
        -3.223964580411365e-1,
        -2.400758277161838,
        -2.549732539343734,
        4.374664141464968,
        2.938163982698783,
    ];
    const D: [f64; 4] = [
        7.784695709041462e-3,
        3.224671290700398e-1,
        2.445134137142996,
        3.754408661907416,
    ];
    let q = 1.0 - p.clamp(1e-300, 1.0 - 1e-16);
    // The lower quantile of q, negated for the upper one of p.
    let lower = |q: f64| {
        if q < 0.02425 {
            let r = (-2.0 * q.ln()).sqrt();
            (((((C[0] * r + C[1]) * r + C[2]) * r + C[3]) * r + C[4]) * r + C[5])
                / ((((D[0] * r + D[1]) * r + D[2]) * r + D[3]) * r + 1.0)
        } else if q <= 1.0 - 0.02425 {
            let r = q - 0.5;
            let s = r * r;
            (((((A[0] * s + A[1]) * s + A[2]) * s + A[3]) * s + A[4]) * s + A[5]) * r
                / (((((B[0] * s + B[1]) * s + B[2]) * s + B[3]) * s + B[4]) * s + 1.0)
        } else {
            let r = (-2.0 * (1.0 - q).ln()).sqrt();
            -(((((C[0] * r + C[1]) * r + C[2]) * r + C[3]) * r + C[4]) * r + C[5])
                / ((((D[0] * r + D[1]) * r + D[2]) * r + D[3]) * r + 1.0)
        }
    };
    // For p small, 1 − p loses digits: take the lower tail of p directly.
    if p < 0.5 {
        -lower(p.max(1e-300))
    } else {
        lower(q)
    }
}

/// The upper `p` quantile of Student's t with `nu` degrees of freedom (`nu` ≥ 1, real), exact
/// to about 1e-10 relative: the root of the t distribution's upper tail `t_upper_tail(t) = p`,
/// found by bisection. A series such as Hill's Cornish–Fisher expansion is good for large ν
/// only; with ν = 2 (three fitted firings) it gives 4.17 for the table's 4.30 at p = 0.025, a
/// threshold narrower than its false-alarm rate says, so the tail is computed, not expanded.
pub fn t_upper_quantile(p: f64, nu: f64) -> f64 {
    let nu = nu.max(1.0);
    if !(p > 0.0 && p < 1.0) {
        return if p <= 0.0 { f64::INFINITY } else { f64::NEG_INFINITY };
    }
    if p > 0.5 {
        return -t_upper_quantile(1.0 - p, nu);
    }
    // The tail falls monotonically in t: bracket the root by doubling, then halve the bracket.
    let (mut lo, mut hi) = (0.0_f64, 1.0_f64);
    while t_upper_tail(hi, nu) > p {
        lo = hi;
        hi *= 2.0;
        if hi > 1e300 {
            return f64::INFINITY;
        }
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if t_upper_tail(mid, nu) > p {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo <= 1e-12 * hi {
            break;
        }
    }
    0.5 * (lo + hi)
}

/// P(T > t) for Student's t with `nu` degrees of freedom, t ≥ 0: half the regularised
/// incomplete beta I_x(ν/2, 1/2) at x = ν / (ν + t²) (Abramowitz & Stegun 26.7.1).
pub fn t_upper_tail(t: f64, nu: f64) -> f64 {
    if t <= 0.0 {
        return 1.0 - t_upper_tail(-t, nu);
    }
    0.5 * regularized_beta(nu / (nu + t * t), 0.5 * nu, 0.5)
}

/// I_x(a, b) by its continued fraction (Lentz's method), on the side of x where it converges
/// fast (Press et al., *Numerical Recipes*, 6.4).
fn regularized_beta(x: f64, a: f64, b: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    let ln_front = ln_gamma(a + b) - ln_gamma(a) - ln_gamma(b) + a * x.ln() + b * (1.0 - x).ln();
    if x < (a + 1.0) / (a + b + 2.0) {
        ln_front.exp() * beta_fraction(x, a, b) / a
    } else {
        1.0 - ln_front.exp() * beta_fraction(1.0 - x, b, a) / b
    }
}

fn beta_fraction(x: f64, a: f64, b: f64) -> f64 {
    const TINY: f64 = 1e-300;
    let (qab, qap, qam) = (a + b, a + 1.0, a - 1.0);
    let mut c = 1.0;
    let mut d = 1.0 - qab * x / qap;
    if d.abs() < TINY {
        d = TINY;
    }
    d = 1.0 / d;
    let mut h = d;
    for m in 1..=300 {
        let m = m as f64;
        let m2 = 2.0 * m;
        for aa in [
            m * (b - m) * x / ((qam + m2) * (a + m2)),
            -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2)),
        ] {
            d = 1.0 + aa * d;
            if d.abs() < TINY {
                d = TINY;
            }
            c = 1.0 + aa / c;
            if c.abs() < TINY {
                c = TINY;
            }
            d = 1.0 / d;
            h *= d * c;
        }
        if (d * c - 1.0).abs() < 1e-15 {
            break;
        }
    }
    h
}

/// ln Γ(x), x > 0: Lanczos' approximation (g = 7, nine terms; about 1e-15 relative).
fn ln_gamma(x: f64) -> f64 {
    const G: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection: Γ(x) Γ(1 − x) = π / sin(πx).
        return (std::f64::consts::PI / (std::f64::consts::PI * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let t = x + 7.5;
    let sum = G[1..]
        .iter()
        .enumerate()
        .fold(G[0], |s, (i, g)| s + g / (x + i as f64 + 1.0));
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + sum.ln()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_and_t_quantiles_match_the_tables() {
        let z = |p| normal_upper_quantile(p);
        assert!((z(0.5)).abs() < 1e-9);
        assert!((z(0.025) - 1.959_964).abs() < 1e-5, "{}", z(0.025));
        assert!((z(1e-3) - 3.090_232).abs() < 1e-5, "{}", z(1e-3));
        assert!((z(1e-6) - 4.753_424).abs() < 1e-5, "{}", z(1e-6));
        assert!((z(0.975) + 1.959_964).abs() < 1e-5);
        // t tables: t(0.025, 10) = 2.228, t(5e-4, 30) = 3.646, t(1e-3, 20) = 3.552.
        assert!((t_upper_quantile(0.025, 10.0) - 2.228).abs() < 0.005);
        assert!((t_upper_quantile(5e-4, 30.0) - 3.646).abs() < 0.01);
        assert!((t_upper_quantile(1e-3, 20.0) - 3.552).abs() < 0.01);
        assert!(t_upper_quantile(1e-3, 1e9) - 3.090_232 < 1e-4);
        // Small ν, where a series fails (tables: Abramowitz & Stegun 26.10; ν = 1 and 2 also
        // in closed form, tan(π(½ − p)) and (1 − 2p)/√(2p(1 − p))).
        let close = |got: f64, want: f64, rel: f64| assert!((got / want - 1.0).abs() < rel, "{got} vs {want}");
        close(t_upper_quantile(0.025, 1.0), (std::f64::consts::PI * 0.475).tan(), 1e-9);
        close(
            t_upper_quantile(0.025, 2.0),
            0.95 / (2.0 * 0.025 * 0.975_f64).sqrt(),
            1e-9,
        );
        close(
            t_upper_quantile(5e-4, 2.0),
            0.999 / (2.0 * 5e-4 * 0.9995_f64).sqrt(),
            1e-9,
        );
        close(t_upper_quantile(0.025, 3.0), 3.182_446, 1e-5);
        close(t_upper_quantile(0.005, 5.0), 4.032_143, 1e-5);
        close(t_upper_quantile(0.975, 3.0), -3.182_446, 1e-5);
        close(t_upper_tail(2.228_139, 10.0), 0.025, 1e-5);
    }
}
