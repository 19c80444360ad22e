//! A unit's noise: the statistics of each compared channel's residual (measured − reference)
//! on that unit's own nominal firings, as `identify` measures them after the fit. The
//! detectors (`detect`) normalise residuals by them and take their thresholds from them.

use super::monitor::Quantity;

/// One residual channel's statistics on nominal firings, in the channel's SI unit.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ChannelNoise {
    /// Mean residual.
    pub bias: f64,
    /// Standard deviation of the residual about its bias.
    pub sigma: f64,
    /// Lag-one autocorrelation of successive residual samples (at the sensor's rate).
    pub rho1: f64,
    /// Effective number of independent samples in one firing's comparison window
    /// (`n · (1 − ρ₁)/(1 + ρ₁)` for an AR(1) residual of `n` samples).
    pub n_eff: f64,
}

/// A launch figure's scatter about the twin's prediction across nominal firings (measured −
/// twin), in the figure's SI unit.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct FigureNoise {
    pub bias: f64,
    pub sigma: f64,
    /// Firings it was estimated from.
    pub firings: u32,
}

/// A unit's noise model: every compared channel and the end-of-firing figures.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct NoiseModel {
    pub velocity: ChannelNoise,
    pub acceleration: ChannelNoise,
    pub pressure: ChannelNoise,
    pub mechanical: ChannelNoise,
    pub uav_accel: ChannelNoise,
    /// Launch velocity (m/s).
    pub launch_velocity: FigureNoise,
    /// Peak acceleration of the upper slider (m/s²).
    pub peak_acceleration: FigureNoise,
    /// The mean residual along the rail, where the twin's mismatch with the unit repeats from
    /// firing to firing (the channels' bias and σ are then about it); None: a constant bias.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub profile: Option<ResidualProfile>,
}

/// Bins of a [`ResidualProfile`] along the rail.
pub const PROFILE_BINS: usize = 32;

/// Each channel's mean residual on nominal firings in `PROFILE_BINS` equal bins of the upper
/// slider's travel from rest to `end_m`, in the channel's SI unit (beyond `end_m`: the last bin).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ResidualProfile {
    pub end_m: f64,
    /// In [`Quantity`] order.
    pub mean: [[f64; PROFILE_BINS]; 5],
}

impl ResidualProfile {
    /// The bin of travel `x_m`.
    pub fn bin(&self, x_m: f64) -> usize {
        if !(x_m.is_finite() && self.end_m > 0.0) || x_m <= 0.0 {
            return 0;
        }
        ((x_m / self.end_m * PROFILE_BINS as f64) as usize).min(PROFILE_BINS - 1)
    }

    /// Channel `q`'s mean residual at travel `x_m`.
    pub fn at(&self, q: Quantity, x_m: f64) -> f64 {
        let v = self.mean[q as usize][self.bin(x_m)];
        if v.is_finite() {
            v
        } else {
            0.0
        }
    }
}

impl NoiseModel {
    pub fn channel(&self, q: Quantity) -> ChannelNoise {
        match q {
            Quantity::Velocity => self.velocity,
            Quantity::Acceleration => self.acceleration,
            Quantity::Pressure => self.pressure,
            Quantity::Mechanical => self.mechanical,
            Quantity::UavAccel => self.uav_accel,
        }
    }
}
