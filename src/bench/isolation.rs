//! Isolation by signature: which fault's residual pattern fits what a trial saw.
//!
//! Each fault moves the residuals (measured − twin) along the rail in its own way. Its
//! **signature** is that pattern per unit of the fault's parameter, from the twin itself:
//!
//! - **efficiency** (per fraction of the piston's efficiency lost): the twin run with the
//!   efficiency 1 % lower, minus the nominal twin, divided by 0.01. The pressure at a position
//!   does not change; the pressure-fed twin, given the real pressure and the nominal efficiency,
//!   is as far off as the adiabatic one (mechanical residual = velocity residual);
//! - **friction** (per newton along the rail): the twin with friction modelled and its rail
//!   friction raised by 50 N's worth, minus the same twin without the raise;
//! - **pressure bias** (per pascal read high): the twin given a higher inflation pressure (it
//!   predicts more than the plant gives), the measured pressure offset by the bias less the
//!   twin's higher pressure, and the pressure-fed twin driven by an offset pressure;
//! - **leak** (per fraction of the charge lost per second during the launch): the pressure at a
//!   position short by `(p + p_a)·t`, and the motion short by what that pressure deficit costs;
//!   the pressure-fed twin follows the real pressure (mechanical residual 0);
//! - **cable slip** (per m/s slipped): the piston has travelled further than the wedge says, by
//!   `s·t`: the pressure short by `|dp/dd|·t` (adiabatic), the motion short by what that costs,
//!   the mechanical residual 0;
//! - **encoder** faults have no smooth signature: the encoder's own flags (stuck, an estimate
//!   beyond the physics) and the UAV accelerometer's disagreement name them.
//!
//! What a pressure deficit `q(x)` costs the motion comes from the inflation perturbation: the
//! twin's kinetic-energy gain per pascal of pressure, `d(v·Δv)/Δp`, over each step of the rail,
//! weighted by `q` and summed (`Δv_q(x) = Σ w_j q_j / v(x)`), and the acceleration's change per
//! pascal `Δa/Δp` times `q` (the gas force is linear in the pressure).
//!
//! **Fit.** For each fault, the least-squares amplitude `θ = Σ w r s / Σ w s²` of its
//! signature `s` in the trial's residual sequences `r` (velocity, acceleration, pressure,
//! mechanical), each channel weighted by `1/(σ² f)` of the noise model (`f = (1+ρ)/(1−ρ)`, the
//! variance inflation of an autocorrelated residual), and the χ² it explains, `(Σ w r s)²/Σ w s²`
//! (the generalised likelihood ratio of that fault's direction). A fault whose best amplitude
//! has the wrong sign (a friction that would speed the launch) explains nothing. The score is
//! the fraction of the residuals' χ² it explains (0 to 1); a pre-release flag adds 1 to the
//! fault it names (a leak seen armed, a bias seen at rest), an encoder's own flags give it 1.5.

use super::detect::{Cause, RankedCause};
use super::noise::{ChannelNoise, NoiseModel};
use super::twin::Prediction;
use crate::model::{Launcher, Solver};

/// The residual channels the signatures are fitted on.
const CHANNELS: usize = 4;
const V: usize = 0;
const A: usize = 1;
const P: usize = 2;
const M: usize = 3;

/// Points of the signature tables along the rail.
const GRID: usize = 200;

/// The causes with a smooth signature, in table order.
const FITTED: [Cause; 5] = [
    Cause::Efficiency,
    Cause::Friction,
    Cause::PressureBias,
    Cause::Leak,
    Cause::CableSlip,
];

/// One compared motion sample: where (m from rest) and its residuals (NaN where not compared).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionSample {
    pub x_m: f64,
    pub velocity: f64,
    pub acceleration: f64,
    pub mechanical: f64,
}

/// One compared pressure sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PressureSample {
    pub x_m: f64,
    pub pressure: f64,
}

/// Each fitted fault's residual per unit of its parameter, on a grid along the rail.
#[derive(Debug, Clone)]
pub struct Signatures {
    x: Vec<f64>,
    /// `[cause][channel][grid point]`.
    table: Vec<[Vec<f64>; CHANNELS]>,
}

/// What the trial's other checks said, for the causes without a smooth signature.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Evidence {
    pub leak_armed: bool,
    pub bias_at_rest: bool,
    /// The encoder's own flags (stuck, beyond the physics).
    pub encoder_flagged: bool,
    /// The UAV accelerometer disagreed with the encoders (a tube or a drift flag).
    pub uav_accel_flagged: bool,
}

/// The twin's velocity, acceleration and pressure on `x` (NaN past its end).
fn sample(p: &Prediction, x: &[f64]) -> [Vec<f64>; 3] {
    let mut out = [
        Vec::with_capacity(x.len()),
        Vec::with_capacity(x.len()),
        Vec::with_capacity(x.len()),
    ];
    for &xi in x {
        let at = p.at(xi);
        out[0].push(at.map_or(f64::NAN, |a| a.v_mps));
        out[1].push(at.map_or(f64::NAN, |a| a.a_mps2));
        out[2].push(at.map_or(f64::NAN, |a| a.pressure_pa));
    }
    out
}

/// The velocity change along `x` of an acceleration change `da` on a motion of velocity `v`:
/// `v Δv = ∫ Δa dx` (v dv/dx = a, linearised), trapezoids from rest at x = 0.
fn integrate_along(x: &[f64], da: &[f64], v: &[f64]) -> Vec<f64> {
    let (mut e, mut xk, mut ak) = (0.0, 0.0, da.first().copied().unwrap_or(0.0));
    x.iter()
        .zip(da)
        .zip(v)
        .map(|((&xi, &ai), &vi)| {
            e += 0.5 * (ai + ak) * (xi - xk);
            (xk, ak) = (xi, ai);
            e / vi.max(1e-3)
        })
        .collect()
}

/// `(a − b)/per`; 0 where either is not known (past a twin's end).
fn diff(a: &[f64], b: &[f64], per: f64) -> Vec<f64> {
    a.iter()
        .zip(b)
        .map(|(a, b)| {
            let d = (a - b) / per;
            if d.is_finite() {
                d
            } else {
                0.0
            }
        })
        .collect()
}

impl Signatures {
    /// The signatures around `launcher` (the twin's parameters at this release) and its
    /// `nominal` prediction. None where a perturbed twin cannot be run.
    pub fn new(launcher: &Launcher, solver: &Solver, nominal: &Prediction) -> Option<Self> {
        let end = nominal.end_m();
        if end.is_nan() || end <= 0.0 {
            return None;
        }
        // Short of the end: a perturbed twin may release the UAV a little earlier.
        let x: Vec<f64> = (1..=GRID).map(|i| 0.98 * end * i as f64 / GRID as f64).collect();
        let [v0, a0, p0] = sample(nominal, &x);
        let run = |l: &Launcher| Prediction::new(l, solver).ok().map(|p| sample(&p, &x));
        if v0.iter().chain(&a0).chain(&p0).any(|v| !v.is_finite()) {
            return None;
        }

        const D_EFF: f64 = 0.01;
        let mut l = launcher.clone();
        l.cylinder.efficiency *= 1.0 - D_EFF;
        let [ve, ae, pe] = run(&l)?;
        let eff_v = diff(&ve, &v0, D_EFF);
        // The rigid twin's pressure at a position does not move with the efficiency; the unit's
        // does: its drive cable, stretched by the piston's force T = μ p S by T/k, lets the
        // piston run ahead of the wedge. A force lower by θ brings the piston back by θ μ p S/k,
        // and the gas is that much less expanded: the pressure higher by |dp/dd| θ μ p S/k.
        let c = &launcher.cylinder;
        let pa = c.atmospheric_pressure_pa;
        let (gamma, p_abs0) = (c.adiabatic_exponent, c.inflation_pressure_pa + pa);
        // Adiabatic: p_abs (V + S d)^γ constant, so |dp/dd| = γ p_abs S/(V + S d), with
        // V + S d = V (p_abs0/p_abs)^(1/γ).
        let dp_dd = |p_gauge: f64| {
            let p_abs = (p_gauge + pa).max(1.0);
            let vol = c.volume_m3 * (p_abs0 / p_abs).powf(1.0 / gamma);
            gamma * p_abs * c.piston_area_m2 / vol.max(1e-12)
        };
        let k_drive = launcher.cable.drive_stiffness_n_per_m;
        let eff_p: Vec<f64> = diff(&pe, &p0, D_EFF)
            .iter()
            .zip(&p0)
            .map(|(d, &p)| {
                let stretch = if k_drive > 0.0 && k_drive.is_finite() {
                    c.efficiency * p.max(0.0) * c.piston_area_m2 / k_drive
                } else {
                    0.0
                };
                d + dp_dd(p) * stretch
            })
            .collect();
        let efficiency = [eff_v.clone(), diff(&ae, &a0, D_EFF), eff_p, eff_v];

        // Extra friction on the upper slider, per newton: the twin's equation linearised, the
        // acceleration short by 1/(η_link m_eff), m_eff = m₂(1+s²) + m₁/η_link at the wedge's
        // slope s (bench/twin.rs's right-hand side); the velocity by its integral along x.
        let eta_link = if launcher.twin_friction {
            launcher.link_efficiency()
        } else {
            1.0
        };
        let m1 = launcher.uav_mass_kg + launcher.upper_slider_mass_kg;
        let m2 = launcher.lower_slider_mass_kg;
        let fr_a: Vec<f64> = x
            .iter()
            .map(|&xi| {
                let s = launcher.wedge.at(xi).slope;
                -1.0 / (eta_link * (m2 * (1.0 + s * s) + m1 / eta_link))
            })
            .collect();
        let fr_v = integrate_along(&x, &fr_a, &v0);
        let friction = [fr_v.clone(), fr_a, vec![0.0; GRID], fr_v];

        const D_PA: f64 = 1_000.0;
        let mut l = launcher.clone();
        l.cylinder.inflation_pressure_pa += D_PA;
        let [vi, ai, pi] = run(&l)?;
        let (dv, da, dp) = (diff(&vi, &v0, D_PA), diff(&ai, &a0, D_PA), diff(&pi, &p0, D_PA));
        // Per pascal of gauge pressure at each point, the acceleration's change (the gas force
        // is linear in the pressure); the velocity's follows along x.
        let a_per_pa: Vec<f64> = da.iter().zip(&dp).map(|(a, p)| a / p.max(1e-6)).collect();
        let motion_for = |q: &[f64]| {
            let a: Vec<f64> = a_per_pa.iter().zip(q).map(|(a, q)| a * q).collect();
            (integrate_along(&x, &a, &v0), a)
        };
        let ones = vec![1.0; GRID];
        let (v_const, _) = motion_for(&ones);
        let bias = [
            dv.iter().map(|d| -d).collect(),
            da.iter().map(|d| -d).collect(),
            dp.iter().map(|d| 1.0 - d).collect(),
            v_const.iter().map(|d| -d).collect(),
        ];

        // Time since release at each point, along the nominal velocity.
        let mut t = Vec::with_capacity(GRID);
        let (mut tk, mut xk, mut vk) = (0.0, 0.0, 0.0);
        for i in 0..GRID {
            let vi = v0[i].max(1e-3);
            tk += (x[i] - xk) * 2.0 / (vi + vk).max(1e-3);
            t.push(tk);
            (xk, vk) = (x[i], vi);
        }
        let q_leak: Vec<f64> = (0..GRID).map(|i| -(p0[i] + pa) * t[i]).collect();
        let (lv, la) = motion_for(&q_leak);
        let leak = [lv, la, q_leak, vec![0.0; GRID]];

        let q_slip: Vec<f64> = (0..GRID).map(|i| -dp_dd(p0[i]) * t[i]).collect();
        let (sv, sa) = motion_for(&q_slip);
        let slip = [sv, sa, q_slip, vec![0.0; GRID]];

        let table = vec![efficiency, friction, bias, leak, slip];
        let finite = table
            .iter()
            .all(|ch| ch.iter().all(|s| s.iter().all(|v| v.is_finite())));
        finite.then_some(Signatures { x, table })
    }

    /// Cause `c`'s signature on channel `ch` at `x_m` (interpolated; 0 outside the grid).
    fn at(&self, c: usize, ch: usize, x_m: f64) -> f64 {
        let s = &self.table[c][ch];
        let (x0, dx) = (self.x[0], self.x[0]);
        if !(x_m.is_finite() && x_m >= 0.0) {
            return 0.0;
        }
        if x_m <= x0 {
            return s[0] * x_m / x0;
        }
        let f = (x_m - x0) / dx;
        let i = f.floor() as usize;
        if i + 1 >= s.len() {
            return 0.0;
        }
        let w = f - i as f64;
        let r = s[i] + w * (s[i + 1] - s[i]);
        if r.is_finite() {
            r
        } else {
            0.0
        }
    }
}

/// A channel's weight in the fit: `1/(σ² f)`; 0 without a usable σ.
fn weight(n: ChannelNoise) -> f64 {
    let rho = if n.rho1.is_finite() {
        n.rho1.clamp(0.0, 0.999)
    } else {
        0.999
    };
    let f = (1.0 + rho) / (1.0 - rho);
    if n.sigma > 0.0 && n.sigma.is_finite() {
        1.0 / (n.sigma * n.sigma * f)
    } else {
        0.0
    }
}

/// The weighted least-squares fit of every signature to a trial's residual sequences:
/// per fault `Σ w r s` and `Σ w s²`, and the residuals' `Σ w r²` (bias removed).
struct Fit {
    num: [f64; FITTED.len()],
    den: [f64; FITTED.len()],
    total: f64,
}

fn fit(sig: Option<&Signatures>, noise: &NoiseModel, motion: &[MotionSample], pressure: &[PressureSample]) -> Fit {
    let w = [
        weight(noise.velocity),
        weight(noise.acceleration),
        weight(noise.pressure),
        weight(noise.mechanical),
    ];
    let bias = [
        noise.velocity.bias,
        noise.acceleration.bias,
        noise.pressure.bias,
        noise.mechanical.bias,
    ];
    let mut f = Fit {
        num: [0.0; FITTED.len()],
        den: [0.0; FITTED.len()],
        total: 0.0,
    };
    let mut add = |ch: usize, x: f64, r: f64| {
        if !r.is_finite() || w[ch] == 0.0 {
            return;
        }
        let r = r - bias[ch];
        f.total += w[ch] * r * r;
        if let Some(s) = sig {
            for c in 0..FITTED.len() {
                let sv = s.at(c, ch, x);
                f.num[c] += w[ch] * r * sv;
                f.den[c] += w[ch] * sv * sv;
            }
        }
    };
    for m in motion {
        add(V, m.x_m, m.velocity);
        add(A, m.x_m, m.acceleration);
        add(M, m.x_m, m.mechanical);
    }
    for p in pressure {
        add(P, p.x_m, p.pressure);
    }
    f
}

/// Each fault's signature test: its fitted amplitude over the amplitude's standard error,
/// `z = Σ w r s / √(Σ w s²)` (positive in the fault's direction). With the weights `1/(σ² f)`
/// (σ and ρ of the noise model), a residual of that noise gives `Var(Σ w r s) ≈ Σ w² s² σ² f =
/// Σ w s²`: z is standard normal without the fault, the generalised likelihood ratio of a change
/// along the fault's direction (a matched filter over the whole launch). NaN where the trial
/// gave it nothing to fit.
pub fn signature_z(
    sig: &Signatures,
    noise: &NoiseModel,
    motion: &[MotionSample],
    pressure: &[PressureSample],
) -> Vec<(Cause, f64)> {
    let f = fit(Some(sig), noise, motion, pressure);
    FITTED
        .iter()
        .enumerate()
        .map(|(c, &cause)| {
            let z = if f.den[c] > 0.0 {
                f.num[c] / f.den[c].sqrt()
            } else {
                f64::NAN
            };
            (cause, z)
        })
        .collect()
}

/// The causes ranked by how well their signatures fit the trial's residual sequences, best first.
pub fn rank(
    sig: Option<&Signatures>,
    noise: &NoiseModel,
    motion: &[MotionSample],
    pressure: &[PressureSample],
    ev: Evidence,
) -> Vec<RankedCause> {
    let Fit { num, den, total } = fit(sig, noise, motion, pressure);
    let mut out: Vec<RankedCause> = FITTED
        .iter()
        .enumerate()
        .map(|(c, &cause)| {
            let theta = if den[c] > 0.0 { num[c] / den[c] } else { 0.0 };
            // Every fault but a bias has a sign: the parameter grows with the fault.
            let explained = if cause != Cause::PressureBias && theta <= 0.0 {
                0.0
            } else if den[c] > 0.0 && total > 0.0 {
                (num[c] * num[c] / den[c] / total).min(1.0)
            } else {
                0.0
            };
            let prior = match cause {
                Cause::Leak if ev.leak_armed => 1.0,
                Cause::PressureBias if ev.bias_at_rest => 1.0,
                _ => 0.0,
            };
            RankedCause {
                cause,
                score: explained + prior,
            }
        })
        .collect();
    out.push(RankedCause {
        cause: Cause::EncoderFault,
        score: if ev.encoder_flagged {
            1.5
        } else if ev.uav_accel_flagged {
            0.9
        } else {
            0.0
        },
    });
    // Best first; ties keep the table's order.
    out.sort_by(|a, b| b.score.total_cmp(&a.score));
    out
}

impl Cause {
    /// What the cause is, in words, for a flag.
    pub fn describe(self) -> &'static str {
        match self {
            Cause::Leak => "air side: a leak (the pressure falls short of the twin's, more as time goes on)",
            Cause::Efficiency => "piston efficiency low: the pressure is the twin's, the motion short in proportion to the gas force",
            Cause::Friction => "mechanical: extra friction (a constant force deficit, the motion short more and more along the rail)",
            Cause::CableSlip => "drive cable slipping: the pressure below the twin's at the position, the motion as that pressure gives",
            Cause::PressureBias => "pressure sensor bias: the pressure offset from the twin's, the twins given a biased pressure",
            Cause::EncoderFault => "encoder or IMU fault: an estimate the physics does not allow, a stuck count, or the UAV accelerometer disagrees",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config;

    /// Each fault's signature has its shape: efficiency's acceleration deficit follows the gas
    /// force (large early, small late), friction's is constant; neither moves the pressure at a
    /// position; a leak's pressure deficit grows along the launch and the pressure-fed twin
    /// follows it; a bias reads the pressure high.
    #[test]
    fn signatures_have_the_faults_shapes() {
        let c = config::reference();
        let nominal = Prediction::new(&c.launcher, &c.solver).unwrap();
        let s = Signatures::new(&c.launcher, &c.solver, &nominal).expect("signatures");
        let end = nominal.end_m();
        let at = |cause: Cause, ch, f: f64| s.at(FITTED.iter().position(|&k| k == cause).unwrap(), ch, f * end);
        let (e1, e9) = (at(Cause::Efficiency, A, 0.1), at(Cause::Efficiency, A, 0.9));
        assert!(e1 < 0.0 && e9 < 0.0 && e1 < 3.0 * e9, "efficiency a: {e1} {e9}");
        let (f1, f9) = (at(Cause::Friction, A, 0.1), at(Cause::Friction, A, 0.9));
        assert!(f1 < 0.0 && (f1 / f9 - 1.0).abs() < 0.2, "friction a: {f1} {f9}");
        // 31 N cost about 0.5 % of the 27 m/s near the end, as the plant shows.
        let fv = 31.0 * at(Cause::Friction, V, 0.97);
        assert!((-0.2..-0.08).contains(&fv), "friction v: {fv}");
        for cause in [Cause::Efficiency, Cause::Friction] {
            let p = at(cause, P, 0.5);
            assert!(p.abs() * 1e-4 < 1.0, "{cause:?} p: {p} Pa per unit");
        }
        let (l1, l9) = (at(Cause::Leak, P, 0.1), at(Cause::Leak, P, 0.9));
        assert!(
            l9 < l1 && l1 < 0.0 && at(Cause::Leak, M, 0.5) == 0.0,
            "leak p: {l1} {l9}"
        );
        assert!(at(Cause::PressureBias, P, 0.5) > 0.0 && at(Cause::PressureBias, V, 0.5) < 0.0);
    }

    /// Without a fault, white residuals of the noise model's σ give z about N(0, 1) (ρ = 0:
    /// the weights' inflation is 1); with the efficiency signature added at amplitude θ, the
    /// efficiency test reads θ over its standard error, `θ·√(Σ w s²)`.
    #[test]
    fn signature_tests_are_standard_normal_without_the_fault_and_find_it_with() {
        let c = config::reference();
        let nominal = Prediction::new(&c.launcher, &c.solver).unwrap();
        let sig = Signatures::new(&c.launcher, &c.solver, &nominal).unwrap();
        let ch = |sigma| ChannelNoise {
            bias: 0.0,
            sigma,
            rho1: 0.0,
            n_eff: 200.0,
        };
        let fig = crate::bench::noise::FigureNoise {
            bias: 0.0,
            sigma: 0.01,
            firings: 5,
        };
        let noise = NoiseModel {
            velocity: ch(0.02),
            acceleration: ch(4.0),
            pressure: ch(700.0),
            mechanical: ch(0.02),
            uav_accel: ch(4.0),
            launch_velocity: fig,
            peak_acceleration: fig,
            profile: None,
        };
        let end = nominal.end_m();
        let xs: Vec<f64> = (1..=250).map(|i| 0.97 * end * f64::from(i) / 250.0).collect();
        let mut rng = 0x2545_f491_4f6c_dd1du64;
        let mut gauss = move || {
            let mut u = || {
                rng ^= rng << 13;
                rng ^= rng >> 7;
                rng ^= rng << 17;
                ((rng >> 11) as f64 + 0.5) / (1u64 << 53) as f64
            };
            let (a, b) = (u(), u());
            (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
        };
        let eff = FITTED.iter().position(|&k| k == Cause::Efficiency).unwrap();
        let mut trial = |theta: f64| {
            let motion: Vec<MotionSample> = xs
                .iter()
                .map(|&x| MotionSample {
                    x_m: x,
                    velocity: theta * sig.at(eff, V, x) + 0.02 * gauss(),
                    acceleration: theta * sig.at(eff, A, x) + 4.0 * gauss(),
                    mechanical: theta * sig.at(eff, M, x) + 0.02 * gauss(),
                })
                .collect();
            let pressure: Vec<PressureSample> = xs
                .iter()
                .map(|&x| PressureSample {
                    x_m: x,
                    pressure: theta * sig.at(eff, P, x) + 700.0 * gauss(),
                })
                .collect();
            signature_z(&sig, &noise, &motion, &pressure)
        };
        let zs: Vec<f64> = (0..400).map(|_| trial(0.0)[eff].1).collect();
        let mean = zs.iter().sum::<f64>() / zs.len() as f64;
        let sd = (zs.iter().map(|z| (z - mean).powi(2)).sum::<f64>() / (zs.len() - 1) as f64).sqrt();
        assert!(
            mean.abs() < 0.2 && (sd - 1.0).abs() < 0.12,
            "z without the fault: mean {mean}, sd {sd}"
        );
        // 0.3 % of efficiency lost: several standard errors, in the fault's direction.
        let z = trial(0.003)[eff].1;
        assert!(z > 4.0, "z with 0.3 % efficiency lost: {z}");
    }
}
