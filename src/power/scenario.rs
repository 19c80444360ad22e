//! What one firing of a power run varies, drawn from its own seeded stream: the nominal
//! conditions (inflation pressure, UAV mass), the plant that is not the twin, the sensors'
//! noise, the launcher's stalls; and when it charges, arms and fires.

use super::rng::Rng;
use super::FaultFamily;
use crate::config::BenchConfig;
use crate::launcher::{Fault, SensorNoise};

/// The ranges nominal conditions are drawn from, uniformly (stalls: their count uniformly,
/// their length log-uniformly).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Variation {
    /// Commanded inflation pressure (Pa gauge); the bench measures it, as live.
    pub inflation_pa: (f64, f64),
    /// UAV mass (kg), declared to the bench and carried by the launcher alike.
    pub uav_mass_kg: (f64, f64),
    /// The plant's piston efficiency times this (the twin keeps the config's).
    pub plant_efficiency_factor: (f64, f64),
    /// The plant's slider and pulley-block friction coefficients times this.
    pub plant_friction_factor: (f64, f64),
    /// The virtual launcher's sensor noise (standard deviations), every firing.
    pub pressure_noise_pa: f64,
    pub encoder_noise_m: f64,
    pub accel_noise_mps2: f64,
    /// Stretches in which the launcher's loop does not run (a descheduled sender: its frames
    /// come late, in a burst): how many per firing, and how long each (ms).
    pub stalls_per_firing: (u32, u32),
    pub stall_ms: (f64, f64),
}

impl Variation {
    /// Around `cfg`'s values: inflation ±5 %, mass ±10 %, the virtual launcher's own sensor
    /// noise, 0–3 stalls of 2–60 ms. The plant stays the same from firing to firing, as a unit's
    /// does (a piston efficiency 1 % lower on one firing is the fault looked for, not noise):
    /// it differs from the twin by the multi-body dynamics the twin leaves out, and by
    /// `--plant-set` (a unit judged with its identified config).
    pub fn around(cfg: &BenchConfig) -> Self {
        let p = cfg.launcher.cylinder.inflation_pressure_pa;
        let m = cfg.launcher.uav_mass_kg;
        let noise = SensorNoise::default();
        Variation {
            inflation_pa: (0.95 * p, 1.05 * p),
            uav_mass_kg: (0.9 * m, 1.1 * m),
            plant_efficiency_factor: (1.0, 1.0),
            plant_friction_factor: (1.0, 1.0),
            pressure_noise_pa: noise.pressure_pa,
            encoder_noise_m: noise.encoder_m,
            accel_noise_mps2: noise.accel_mps2,
            stalls_per_firing: (0, 3),
            stall_ms: (2.0, 60.0),
        }
    }

    /// No variation at all: the config's conditions, its plant, no noise, no stalls (for the
    /// velocity deficit a fault causes).
    pub fn none(cfg: &BenchConfig) -> Self {
        let p = cfg.launcher.cylinder.inflation_pressure_pa;
        let m = cfg.launcher.uav_mass_kg;
        Variation {
            inflation_pa: (p, p),
            uav_mass_kg: (m, m),
            plant_efficiency_factor: (1.0, 1.0),
            plant_friction_factor: (1.0, 1.0),
            pressure_noise_pa: 0.0,
            encoder_noise_m: 0.0,
            accel_noise_mps2: 0.0,
            stalls_per_firing: (0, 0),
            stall_ms: (2.0, 2.0),
        }
    }
}

impl Default for Variation {
    fn default() -> Self {
        Variation::around(&crate::config::reference())
    }
}

/// A power firing's course, kept short (no records, no long waits) without changing what is
/// judged: at rest long enough for the bias check's first look, a quick charge, armed long
/// enough for the leak check's looks, then the fire command and the launch to its end.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Timeline {
    /// At rest, vented, before the charge command (the bias check needs 32 samples: 32 ms at
    /// the reference's 1 kHz).
    pub idle_s: f64,
    /// From the charge command to the target pressure.
    pub charge_s: f64,
    /// Armed before the fire command: 0.3 s, so that the leak check's look at 256 samples (0.26 s
    /// at 1 kHz) comes before the release; at 0.2 s its last look is at 128 samples and a 1 %/s
    /// leak is caught before the release in only about 58 % of firings (`--armed 0.2`).
    pub armed_s: f64,
    /// The longest the launch may take after the fire command before the firing is given up.
    pub launch_limit_s: f64,
}

impl Default for Timeline {
    fn default() -> Self {
        Timeline {
            idle_s: 0.06,
            charge_s: 0.1,
            armed_s: 0.3,
            launch_limit_s: 1.0,
        }
    }
}

impl Timeline {
    /// When the launcher arms (the charge is complete).
    pub fn armed_s(&self) -> f64 {
        self.idle_s + self.charge_s
    }

    /// When the fire command is sent.
    pub fn fire_s(&self) -> f64 {
        self.idle_s + self.charge_s + self.armed_s
    }
}

/// One firing's draw.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// Its index in the run (with the run's seed, all it is drawn from).
    pub index: u64,
    pub inflation_pa: f64,
    pub uav_mass_kg: f64,
    pub plant_efficiency_factor: f64,
    pub plant_friction_factor: f64,
    /// The virtual launcher's noise seed.
    pub noise_seed: u64,
    pub noise: SensorNoise,
    /// The launcher's stalls, `[from, to)` ns of simulated time.
    pub stalls: Vec<(u64, u64)>,
    pub fault: Option<Fault>,
    pub timeline: Timeline,
}

impl Scenario {
    /// Firing `index` of a run seeded `seed`, with `fault` (a family at a magnitude) or none.
    pub fn sample(
        seed: u64,
        index: u64,
        variation: &Variation,
        timeline: Timeline,
        fault: Option<(FaultFamily, f64)>,
    ) -> Self {
        let mut rng = Rng::for_firing(seed, index);
        let inflation_pa = rng.uniform(variation.inflation_pa);
        let uav_mass_kg = rng.uniform(variation.uav_mass_kg);
        let plant_efficiency_factor = rng.uniform(variation.plant_efficiency_factor);
        let plant_friction_factor = rng.uniform(variation.plant_friction_factor);
        let noise_seed = rng.next_u64() | 1;
        // Stalls anywhere from the start to the end of a typical launch (0.3 s after the fire).
        let span_ns = ((timeline.fire_s() + 0.3) * 1e9) as u64;
        let mut stalls: Vec<(u64, u64)> = (0..rng.int(variation.stalls_per_firing))
            .map(|_| {
                let from = (rng.unit() * span_ns as f64) as u64;
                let len = (rng.log_uniform(variation.stall_ms) * 1e6) as u64;
                (from, from + len)
            })
            .collect();
        stalls.sort_unstable();
        Scenario {
            index,
            inflation_pa,
            uav_mass_kg,
            plant_efficiency_factor,
            plant_friction_factor,
            noise_seed,
            noise: SensorNoise {
                pressure_pa: variation.pressure_noise_pa,
                encoder_m: variation.encoder_noise_m,
                accel_mps2: variation.accel_noise_mps2,
            },
            stalls,
            fault: fault.and_then(|(f, m)| f.fault(m, &timeline)),
            timeline,
        }
    }

    /// The plant this firing's virtual launcher runs: `cfg`'s launcher with its efficiency and
    /// friction perturbed (the twin, the bench's, keeps `cfg`'s).
    pub fn plant(&self, cfg: &BenchConfig) -> BenchConfig {
        let mut plant = cfg.clone();
        let l = &mut plant.launcher;
        l.cylinder.efficiency = (l.cylinder.efficiency * self.plant_efficiency_factor).min(1.0);
        l.friction.slider_rail *= self.plant_friction_factor;
        l.friction.pulley_block *= self.plant_friction_factor;
        plant
    }
}
