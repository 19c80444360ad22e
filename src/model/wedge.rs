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
    /// Per segment: slope(u) = c0 + c1 u + c2 u² + c3 u³ with u = x − x_i, and f at x_i.
    segments: Vec<Segment>,
    /// 1 / knot spacing when the knots are evenly spaced (O(1) lookup), else 0.
    inv_spacing: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Segment {
    x0: f64,
    f0: f64,
    c: [f64; 4],
}

impl Segment {
    #[inline]
    fn at(&self, x: f64) -> ProfilePoint {
        let u = x - self.x0;
        let [c0, c1, c2, c3] = self.c;
        ProfilePoint {
            f_m: self.f0 + u * (c0 + u * (c1 / 2.0 + u * (c2 / 3.0 + u * c3 / 4.0))),
            slope: c0 + u * (c1 + u * (c2 + u * c3)),
            curvature_per_m: c1 + u * (2.0 * c2 + u * 3.0 * c3),
        }
    }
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
            if x_m[i].partial_cmp(&x_m[i - 1]) != Some(std::cmp::Ordering::Greater) || !x_m[i].is_finite() {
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
        // Fritsch–Carlson tangents: weighted harmonic mean of neighbouring secants, zero at
        // extrema and at both ends (so the constant extension outside the table joins with f'' = 0).
        let h: Vec<f64> = (0..n - 1).map(|i| x_m[i + 1] - x_m[i]).collect();
        let secant: Vec<f64> = (0..n - 1).map(|i| (slope[i + 1] - slope[i]) / h[i]).collect();
        let mut tangent = vec![0.0; n];
        for i in 1..n - 1 {
            let (a, b) = (secant[i - 1], secant[i]);
            if a * b > 0.0 {
                let (w1, w2) = (2.0 * h[i] + h[i - 1], h[i] + 2.0 * h[i - 1]);
                tangent[i] = (w1 + w2) / (w1 / a + w2 / b);
            }
        }
        let mut segments = Vec::with_capacity(n);
        let mut f0 = 0.0;
        for i in 0..n - 1 {
            let (m0, m1, d) = (tangent[i], tangent[i + 1], secant[i]);
            let c = [
                slope[i],
                m0,
                (3.0 * d - 2.0 * m0 - m1) / h[i],
                (m0 + m1 - 2.0 * d) / (h[i] * h[i]),
            ];
            let seg = Segment { x0: x_m[i], f0, c };
            f0 = seg.at(x_m[i + 1]).f_m;
            segments.push(seg);
        }
        // Past the last knot: constant slope.
        segments.push(Segment {
            x0: x_m[n - 1],
            f0,
            c: [slope[n - 1], 0.0, 0.0, 0.0],
        });
        let spacing = x_m[n - 1] / (n - 1) as f64;
        let uniform = h.iter().all(|&hi| (hi - spacing).abs() <= 1e-12 * spacing);
        Ok(WedgeProfile {
            x_m: x_m.to_vec(),
            slope: slope.to_vec(),
            segments,
            inv_spacing: if uniform { 1.0 / spacing } else { 0.0 },
        })
    }

    pub fn knots_m(&self) -> &[f64] {
        &self.x_m
    }

    pub fn slopes(&self) -> &[f64] {
        &self.slope
    }

    /// f, f', f'' at `x_m`.
    #[inline]
    pub fn at(&self, x_m: f64) -> ProfilePoint {
        if x_m <= 0.0 {
            let s = self.slope[0];
            return ProfilePoint {
                f_m: s * x_m,
                slope: s,
                curvature_per_m: 0.0,
            };
        }
        let last = self.segments.len() - 1;
        let i = if self.inv_spacing > 0.0 {
            ((x_m * self.inv_spacing) as usize).min(last)
        } else {
            self.x_m.partition_point(|&k| k <= x_m) - 1
        };
        self.segments[i].at(x_m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> WedgeProfile {
        WedgeProfile::new(&[0.0, 0.5, 1.5, 2.5, 3.5], &[0.05, 0.08, 0.12, 0.06, 0.01]).unwrap()
    }

    /// Evenly spaced knots take the O(1) lookup.
    fn uniform() -> WedgeProfile {
        let p = WedgeProfile::new(&[0.0, 0.75, 1.5, 2.25, 3.0], &[0.05, 0.09, 0.12, 0.06, 0.01]).unwrap();
        assert!(p.inv_spacing > 0.0);
        p
    }

    #[test]
    fn f_is_the_integral_of_the_slope() {
        for p in [sample(), uniform()] {
            f_integral(&p);
        }
    }

    fn f_integral(p: &WedgeProfile) {
        let n = 40_000;
        let x_end = 4.0;
        let h = x_end / n as f64;
        let mut f = 0.0;
        for i in 0..n {
            // Midpoint rule on the slope.
            f += p.at((i as f64 + 0.5) * h).slope * h;
        }
        assert!((p.at(x_end).f_m - f).abs() < 1e-8, "{} vs {f}", p.at(x_end).f_m);
    }

    #[test]
    fn slope_and_curvature_are_continuous_across_knots() {
        for p in [sample(), uniform()] {
            continuity(&p);
        }
    }

    fn continuity(p: &WedgeProfile) {
        for &k in &p.x_m.clone() {
            let k: f64 = k;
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
