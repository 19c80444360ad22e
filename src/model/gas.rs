//! Gas force of the pneumatic cylinder (the paper's Eq. 1).
//!
//! The launch lasts about 0.2 s, far too short for heat exchange with the cylinder wall, so the
//! expansion is adiabatic: `p V^γ = const` with γ = 1.4 for air. With `P1` the gauge inflation
//! pressure, `Pa` the atmospheric pressure, `V1` the cylinder volume, `S` the piston area and `Δ`
//! the piston displacement,
//!
//! ```text
//! p_abs(Δ) = (P1 + Pa) (V1 / (V1 + S Δ))^γ
//! F(Δ)     = μ (p_abs(Δ) − Pa) S            (atmosphere acts on the rod side)
//! W(Δ)     = ∫0^Δ F = μ [ (P1+Pa) V1 / (γ−1) (1 − (V1/(V1+SΔ))^(γ−1)) − Pa S Δ ]
//! ```
//!
//! `μ` is the piston efficiency (seal friction and leakage lumped into one factor).

/// The charged cylinder: everything Eq. 1 needs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GasCylinder {
    /// Inflation pressure, gauge (above atmosphere).
    pub inflation_pressure_pa: f64,
    pub atmospheric_pressure_pa: f64,
    pub volume_m3: f64,
    pub piston_area_m2: f64,
    /// Piston efficiency μ in (0, 1].
    pub efficiency: f64,
    /// Adiabatic exponent γ (1.4 for air).
    pub adiabatic_exponent: f64,
}

impl GasCylinder {
    /// Absolute pressure ratio `p_abs(Δ) / (P1 + Pa)`, i.e. `(V1/(V1+SΔ))^γ`.
    #[inline]
    fn expansion(&self, piston_displacement_m: f64) -> f64 {
        let v1 = self.volume_m3;
        (v1 / (v1 + self.piston_area_m2 * piston_displacement_m)).powf(self.adiabatic_exponent)
    }

    /// Gauge pressure in the cylinder after the piston moved by `Δ`.
    #[inline]
    pub fn gauge_pressure_pa(&self, piston_displacement_m: f64) -> f64 {
        let p0 = self.inflation_pressure_pa + self.atmospheric_pressure_pa;
        p0 * self.expansion(piston_displacement_m) - self.atmospheric_pressure_pa
    }

    /// Effective piston force `μ (p_abs − Pa) S`, Eq. 1.
    #[inline]
    pub fn force_n(&self, piston_displacement_m: f64) -> f64 {
        self.efficiency * self.gauge_pressure_pa(piston_displacement_m) * self.piston_area_m2
    }

    /// Work done by the effective force from 0 to `Δ` (closed form of ∫F dΔ).
    pub fn work_j(&self, piston_displacement_m: f64) -> f64 {
        let g = self.adiabatic_exponent;
        let v1 = self.volume_m3;
        let s = self.piston_area_m2;
        let p0 = self.inflation_pressure_pa + self.atmospheric_pressure_pa;
        let d = piston_displacement_m;
        let ratio = v1 / (v1 + s * d);
        self.efficiency * (p0 * v1 / (g - 1.0) * (1.0 - ratio.powf(g - 1.0)) - self.atmospheric_pressure_pa * s * d)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper() -> GasCylinder {
        GasCylinder {
            inflation_pressure_pa: 0.531e6,
            atmospheric_pressure_pa: 101_325.0,
            volume_m3: 0.063,
            piston_area_m2: 6.7e-2,
            efficiency: 0.9,
            adiabatic_exponent: 1.4,
        }
    }

    #[test]
    fn force_at_rest_is_gauge_pressure_times_area() {
        let c = paper();
        assert!((c.force_n(0.0) - 0.9 * 0.531e6 * 6.7e-2).abs() < 1e-6);
    }

    #[test]
    fn force_falls_as_the_gas_expands() {
        let c = paper();
        assert!(c.force_n(0.2) < c.force_n(0.1));
        // Doubling the volume: p_abs = p0 / 2^1.4.
        let d = c.volume_m3 / c.piston_area_m2;
        let expect = (0.531e6 + 101_325.0) / 2f64.powf(1.4) - 101_325.0;
        assert!((c.gauge_pressure_pa(d) - expect).abs() < 1e-6);
    }

    #[test]
    fn work_is_the_integral_of_force() {
        let c = paper();
        let d = 0.37;
        let n = 20_000;
        let h = d / n as f64;
        // Simpson's rule.
        let mut sum = c.force_n(0.0) + c.force_n(d);
        for i in 1..n {
            let w = if i % 2 == 1 { 4.0 } else { 2.0 };
            sum += w * c.force_n(i as f64 * h);
        }
        let simpson = sum * h / 3.0;
        assert!((c.work_j(d) - simpson).abs() / simpson < 1e-10);
    }
}
