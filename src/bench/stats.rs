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

/// The upper `p` quantile of Student's t with `nu` degrees of freedom: the Cornish–Fisher
/// expansion around the normal's (Hill 1970, three terms; within 0.2 % for ν ≥ 10 and
/// p ≥ 1e-7, and above the true value for smaller ν, which only makes a threshold wider).
pub fn t_upper_quantile(p: f64, nu: f64) -> f64 {
    let z = normal_upper_quantile(p);
    let (z2, nu) = (z * z, nu.max(1.0));
    let g1 = (z2 + 1.0) * z / 4.0;
    let g2 = ((5.0 * z2 + 16.0) * z2 + 3.0) * z / 96.0;
    let g3 = (((3.0 * z2 + 19.0) * z2 + 17.0) * z2 - 15.0) * z / 384.0;
    z + g1 / nu + g2 / (nu * nu) + g3 / (nu * nu * nu)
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
    }
}
