//! The wedge profile `f(x)`: how far the lower slider (and with it the piston) has moved
//! across the rail when the upper slider is at `x` along it.
//!
//! The bench config gives the profile as a table of slopes `f'(x_k)` at knots `x_k` (the
//! geometry a designer controls: the wedge angle as a function of length). The slope is
//! interpolated by a monotone piecewise-cubic Hermite curve (Fritsch–Carlson), so `f'` is C¹ and
//! `f''` is continuous; `f` is the exact integral of that curve, so `f` is C². Outside the table
//! the slope is held constant (the end knots have zero `f''`, so nothing jumps there).

/// Value, slope and curvature of the profile at one point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProfilePoint {
    pub f_m: f64,
    pub slope: f64,
    pub curvature_per_m: f64,
}

/// A validated wedge profile (build it with [`WedgeProfile::new`]).
#[derive(Debug, Clone, PartialEq)]
pub struct WedgeProfile {
    x_m: Vec<f64>,
    slope: Vec<f64>,
    /// d(slope)/dx at each knot (Hermite tangents).
    dslope: Vec<f64>,
    /// f at each knot.
    f_at_knot: Vec<f64>,
}

/// Why a table cannot be a wedge profile.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProfileError {
    #[error("needs at least 2 knots, got {0}")]
    TooFewKnots(usize),
    #[error("x_m has {x} entries but slope has {slope}: they must pair up")]
    LengthMismatch { x: usize, slope: usize },
    #[error("x_m must start at 0 (the upper slider's start), got {0}")]
    NotFromZero(f64),
    #[error("x_m must increase strictly, but knot {index} ({x} m) is not above knot {prev} ({prev_x} m)")]
    NotIncreasing {
        index: usize,
        x: f64,
        prev: usize,
        prev_x: f64,
    },
    #[error("slope at knot {index} is {value}: slopes must be finite and in [0, 10] (f must not decrease)")]
    BadSlope { index: usize, value: f64 },
}

impl WedgeProfile {
    pub fn new(x_m: &[f64], slope: &[f64]) -> Result<Self, ProfileError> {
        if x_m.len() != slope.len() {
            return Err(ProfileError::LengthMismatch {
                x: x_m.len(),
                slope: slope.len(),
            });
        }
        if x_m.len() < 2 {
            return Err(ProfileError::TooFewKnots(x_m.len()));
        }
        if x_m[0] != 0.0 {
            return Err(ProfileError::NotFromZero(x_m[0]));
        }
        for i in 1..x_m.len() {
            if !(x_m[i] > x_m[i - 1]) || !x_m[i].is_finite() {
                return Err(ProfileError::NotIncreasing {
                    index: i,
                    x: x_m[i],
                    prev: i - 1,
                    prev_x: x_m[i - 1],
                });
            }
        }
        for (i, &s) in slope.iter().enumerate() {
            if !(s.is_finite() && (0.0..=10.0).contains(&s)) {
                return Err(ProfileError::BadSlope { index: i, value: s });
            }
        }
        let n = x_m.len();
        // Fritsch–Carlson tangents: harmonic mean of neighbouring secants, zero at extrema and
        // at both ends (so the constant extension outside the table joins with f'' = 0).
        let secant: Vec<f64> = (0..n - 1)
            .map(|i| (slope[i + 1] - slope[i]) / (x_m[i + 1] - x_m[i]))
            .collect();
        let mut dslope = vec![0.0; n];
        for i in 1..n - 1 {
            let (a, b) = (secant[i - 1], secant[i]);
            if a * b > 0.0 {
                let (h0, h1) = (x_m[i] - x_m[i - 1], x_m[i + 1] - x_m[i]);
                let (w1, w2) = (2.0 * h1 + h0, h1 + 2.0 * h0);
                dslope[i] = (w1 + w2) / (w1 / a + w2 / b);
            }
        }
        let mut profile = WedgeProfile {
            x_m: x_m.to_vec(),
            slope: slope.to_vec(),
            dslope,
            f_at_knot: vec![0.0; n],
        };
        for i in 1..n {
            let f_prev = profile.f_at_knot[i - 1];
            profile.f_at_knot[i] = f_prev + profile.segment_integral(i - 1, x_m[i] - x_m[i - 1]);
        }
        Ok(profile)
    }

    pub fn knots_m(&self) -> &[f64] {
        &self.x_m
    }

    pub fn slopes(&self) -> &[f64] {
        &self.slope
    }

    /// ∫ of the slope over `[x_i, x_i + u]` inside segment i (exact for the Hermite cubic).
    #[inline]
    fn segment_integral(&self, i: usize, u: f64) -> f64 {
        let h = self.x_m[i + 1] - self.x_m[i];
        let t = u / h;
        let (t2, t3, t4) = (t * t, t * t * t, t * t * t * t);
        // Integrals of the Hermite basis from 0 to t (times h for the x scale).
        let h00 = t - t3 + t4 / 2.0;
        let h10 = t2 / 2.0 - 2.0 * t3 / 3.0 + t4 / 4.0;
        let h01 = t3 - t4 / 2.0;
        let h11 = -t3 / 3.0 + t4 / 4.0;
        h * (h00 * self.slope[i]
            + h10 * h * self.dslope[i]
            + h01 * self.slope[i + 1]
            + h11 * h * self.dslope[i + 1])
    }

    /// f, f', f'' at `x_m`.
    #[inline]
    pub fn at(&self, x_m: f64) -> ProfilePoint {
        let n = self.x_m.len();
        let last = n - 1;
        if x_m <= 0.0 {
            return ProfilePoint {
                f_m: self.slope[0] * x_m,
                slope: self.slope[0],
                curvature_per_m: 0.0,
            };
        }
        if x_m >= self.x_m[last] {
            let dx = x_m - self.x_m[last];
            return ProfilePoint {
                f_m: self.f_at_knot[last] + self.slope[last] * dx,
                slope: self.slope[last],
                curvature_per_m: 0.0,
            };
        }
        // Segment i with x_i <= x < x_{i+1}.
        let i = self.x_m.partition_point(|&k| k <= x_m) - 1;
        let h = self.x_m[i + 1] - self.x_m[i];
        let u = x_m - self.x_m[i];
        let t = u / h;
        let (t2, t3) = (t * t, t * t * t);
        let (s0, s1, d0, d1) = (
            self.slope[i],
            self.slope[i + 1],
            h * self.dslope[i],
            h * self.dslope[i + 1],
        );
        let slope = (2.0 * t3 - 3.0 * t2 + 1.0) * s0
            + (t3 - 2.0 * t2 + t) * d0
            + (-2.0 * t3 + 3.0 * t2) * s1
            + (t3 - t2) * d1;
        let dslope_dt = (6.0 * t2 - 6.0 * t) * s0
            + (3.0 * t2 - 4.0 * t + 1.0) * d0
            + (-6.0 * t2 + 6.0 * t) * s1
            + (3.0 * t2 - 2.0 * t) * d1;
        ProfilePoint {
            f_m: self.f_at_knot[i] + self.segment_integral(i, u),
            slope,
            curvature_per_m: dslope_dt / h,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> WedgeProfile {
        WedgeProfile::new(&[0.0, 0.5, 1.5, 2.5, 3.5], &[0.05, 0.08, 0.12, 0.06, 0.01]).unwrap()
    }

    #[test]
    fn f_is_the_integral_of_the_slope() {
        let p = sample();
        let n = 40_000;
        let x_end = 4.0;
        let h = x_end / n as f64;
        let mut f = 0.0;
        for i in 0..n {
            // Midpoint rule on the slope.
            f += p.at((i as f64 + 0.5) * h).slope * h;
        }
        assert!(
            (p.at(x_end).f_m - f).abs() < 1e-8,
            "{} vs {f}",
            p.at(x_end).f_m
        );
    }

    #[test]
    fn slope_and_curvature_are_continuous_across_knots() {
        let p = sample();
        for &k in &p.x_m.clone() {
            let eps = 1e-9;
            let (a, b) = (p.at(k - eps), p.at(k + eps));
            assert!((a.slope - b.slope).abs() < 1e-7, "slope jumps at {k}");
            assert!(
                (a.curvature_per_m - b.curvature_per_m).abs() < 1e-5,
                "f'' jumps at {k}: {} {}",
                a.curvature_per_m,
                b.curvature_per_m
            );
            assert!((a.f_m - b.f_m).abs() < 1e-8);
        }
    }

    #[test]
    fn curvature_is_the_derivative_of_the_slope() {
        let p = sample();
        for x in [0.2, 0.9, 1.7, 3.0] {
            let e = 1e-6;
            let numeric = (p.at(x + e).slope - p.at(x - e).slope) / (2.0 * e);
            assert!((numeric - p.at(x).curvature_per_m).abs() < 1e-6);
        }
    }

    #[test]
    fn monotone_data_gives_monotone_slope_between_knots() {
        let p = sample();
        // Between 1.5 and 3.5 the data fall: the interpolant must not overshoot.
        let mut prev = p.at(1.5).slope;
        for i in 1..=200 {
            let s = p.at(1.5 + 2.0 * i as f64 / 200.0).slope;
            assert!(s <= prev + 1e-12);
            prev = s;
        }
    }

    #[test]
    fn rejects_bad_tables() {
        assert!(matches!(
            WedgeProfile::new(&[0.0, 1.0, 1.0], &[0.1, 0.1, 0.1]),
            Err(ProfileError::NotIncreasing { index: 2, .. })
        ));
        assert!(matches!(
            WedgeProfile::new(&[0.0, 1.0], &[0.1, -0.1]),
            Err(ProfileError::BadSlope { index: 1, .. })
        ));
        assert!(matches!(
            WedgeProfile::new(&[0.0], &[0.1]),
            Err(ProfileError::TooFewKnots(1))
        ));
        assert!(matches!(
            WedgeProfile::new(&[0.1, 1.0], &[0.1, 0.1]),
            Err(ProfileError::NotFromZero(_))
        ));
        assert!(matches!(
            WedgeProfile::new(&[0.0, 1.0], &[0.1]),
            Err(ProfileError::LengthMismatch { .. })
        ));
    }
}
