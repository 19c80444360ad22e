//! `identify --report`: identify.html, the fitted and held-out trials' measured v(x) and p(x)
//! against the twin before and after the fit, and the recordings they came from.

use super::plot::{identify_residual_svg, identify_trial_svg, twin_curve, ResidualPanel};
use super::report::{esc, ReportError};
use crate::bench::detect::DetectorSettings;
use crate::bench::monitor::Quantity;
use crate::config::BenchConfig;
use crate::identify::{Fit, NoiseEstimate, Recording, TrialData, TrialResiduals};
use std::fmt::Write as _;
use std::path::Path;

/// The report's file in its directory.
pub const REPORT_FILE: &str = "identify.html";

/// A file's name (its path where it has none), as tables show a recording.
pub fn file_name(p: &Path) -> String {
    p.file_name()
        .map_or_else(|| p.display().to_string(), |n| n.to_string_lossy().into_owned())
}

/// A relative error in percent with its sign, to three decimals.
pub fn pct(x: f64) -> String {
    format!("{:+.3} %", x * 100.0)
}

/// The noise model and each trial's replayed residuals, for the report.
#[derive(Debug, Clone, Copy, Default)]
pub struct ResidualView<'a> {
    pub noise: Option<&'a NoiseEstimate>,
    pub detect: Option<&'a DetectorSettings>,
    /// Per trial (the fitted, then the held out, as given to the report): its residuals
    /// replayed with the config as given and with the fitted one.
    pub before: &'a [Option<&'a TrialResiduals>],
    pub after: &'a [Option<&'a TrialResiduals>],
}

/// identify.html (written by the caller through the output layer, into a report directory as
/// [`REPORT_FILE`]): the fit's parameters and trials, the noise model, and per trial the
/// measured v(x) and p(x) against the twin before and after, and the residuals along x with
/// the noise model's band.
pub fn identify_report(
    cfg: &BenchConfig,
    fit: &Fit,
    fit_trials: &[TrialData],
    held_trials: &[TrialData],
    inputs: &[Recording],
    residuals: &ResidualView<'_>,
) -> Result<String, ReportError> {
    let mut h = String::new();
    h += "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>identify</title>\n<style>\
          body{font-family:sans-serif;max-width:1000px;margin:2em auto;color:#222}\
          table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:3px 8px;text-align:left}\
          tr.outlier td{background:#fde2e2}.warn{color:#b00020}</style></head><body>\n";
    let _ = writeln!(
        h,
        "<h1>Twin identification</h1><p>Config: <code>{}</code></p>",
        esc(&cfg.origin)
    );
    h += "<table><tr><th>recording</th><th>trials</th><th>SHA-256</th></tr>\n";
    for i in inputs {
        let _ = writeln!(
            h,
            "<tr><td>{}</td><td>{}</td><td><code>{}</code></td></tr>",
            esc(&i.path),
            i.trials,
            i.sha256
        );
    }
    h += "</table>\n<h2>Parameters</h2><table><tr><th>parameter</th><th>config</th><th>fitted</th><th>std. error</th><th>bounds</th></tr>\n";
    for p in &fit.params {
        let _ = writeln!(
            h,
            "<tr><td>{}</td><td>{}</td><td>{:.6}</td><td>{:.6}</td><td>{}{}</td></tr>",
            esc(&p.name),
            p.initial,
            p.value,
            p.standard_error,
            esc(&p.allowed),
            if p.on_bound {
                " <b class=\"warn\">on its bound</b>"
            } else {
                ""
            }
        );
    }
    h += "</table>\n";
    for s in &fit.inseparable {
        let _ = writeln!(h, "<p class=\"warn\">{}</p>", esc(&s.describe()));
    }
    h += "<h2>Trials</h2><table><tr><th>trial</th><th>source</th><th>p [kPa]</th><th>v [m/s]</th><th>twin error before</th><th>after</th><th>v RMS before → after [m/s]</th><th>weight</th></tr>\n";
    for t in fit.trials.iter().chain(&fit.held_out) {
        let _ = writeln!(
            h,
            "<tr class=\"{}\"><td><a href=\"#trial-{}\">{}</a></td><td>{} #{}</td><td>{:.1}</td><td>{:.3}</td><td>{}</td><td>{}</td><td>{:.3} → {:.3}</td><td>{}</td></tr>",
            if t.outlier { "outlier" } else { "" },
            t.trial,
            t.trial,
            esc(&file_name(Path::new(&t.source))),
            t.source_trial,
            t.inflation_pressure_pa / 1e3,
            t.measured_launch_velocity_mps,
            pct(t.launch_velocity_error_before_rel),
            pct(t.launch_velocity_error_after_rel),
            t.velocity_rms_before_mps,
            t.velocity_rms_after_mps,
            if t.held_out {
                "held out".to_string()
            } else if t.outlier {
                format!("{:.4} (outlier)", t.weight)
            } else {
                format!("{:.3}", t.weight)
            }
        );
    }
    h += "</table>\n";
    if let Some(n) = residuals.noise {
        h += &noise_table(n, residuals.detect);
    }
    let none: Vec<(f64, f64)> = Vec::new();
    for (i, (t, held)) in fit_trials
        .iter()
        .map(|t| (t, false))
        .chain(held_trials.iter().map(|t| (t, true)))
        .enumerate()
    {
        let before = twin_curve(t, cfg);
        let after = twin_curve(t, &fit.fitted);
        let (rb, ra) = (
            residuals.before.get(i).copied().flatten(),
            residuals.after.get(i).copied().flatten(),
        );
        let residual_svg = if rb.is_some() || ra.is_some() {
            fn series<'r>(r: Option<&'r TrialResiduals>, none: &'r [(f64, f64)], q: Quantity) -> &'r [(f64, f64)] {
                r.map_or(none, |r| r.channel(q))
            }
            let panel = |title, unit, scale, q: Quantity| ResidualPanel {
                title,
                unit,
                scale,
                before: series(rb, &none, q),
                after: series(ra, &none, q),
                noise: residuals.noise.map(|n| n.model.channel(q)),
            };
            identify_residual_svg(&[
                panel("Velocity residual", "Δv [m/s]", 1.0, Quantity::Velocity),
                panel("Pressure residual", "Δp [kPa]", 1e-3, Quantity::Pressure),
                panel(
                    "Acceleration residual (after settling)",
                    "Δa [m/s²]",
                    1.0,
                    Quantity::Acceleration,
                ),
            ])?
        } else {
            String::new()
        };
        let _ = writeln!(
            h,
            "<section id=\"trial-{}\"><h2>Trial {}{}: {:.0} kPa, {:.2} kg</h2><div>{}</div><div>{}</div></section>",
            t.number,
            t.number,
            if held { " (held out)" } else { "" },
            t.inflation_pressure_pa / 1e3,
            t.uav_mass_kg,
            identify_trial_svg(t, &before, &after)?,
            residual_svg
        );
    }
    h += "</body></html>\n";
    Ok(h)
}

/// The noise model as a table, with the thresholds derived from it.
fn noise_table(n: &NoiseEstimate, detect: Option<&DetectorSettings>) -> String {
    let mut h = String::new();
    let trials: Vec<String> = n.trials.iter().map(usize::to_string).collect();
    let _ = writeln!(
        h,
        "<h2>Noise model</h2><p>Residuals (measured − twin) of trial(s) {} replayed through the bench with the fitted config, \
         on the samples the monitor compares (the powered phase; accelerations after the settle time).</p>",
        trials.join(", ")
    );
    h += "<table><tr><th>channel</th><th>bias ± s.e.</th><th>σ</th><th>ρ₁</th><th>n_eff per firing</th><th>samples</th></tr>\n";
    for q in Quantity::ALL {
        let c = n.model.channel(q);
        let _ = writeln!(
            h,
            "<tr><td>{}</td><td>{} ± {} {u}</td><td>{} {u}</td><td>{:.3}</td><td>{:.1}</td><td>{}</td></tr>",
            channel_name(q),
            sig(c.bias, 3),
            sig(n.bias_standard_error[q as usize], 2),
            sig(c.sigma, 3),
            c.rho1,
            c.n_eff,
            n.samples[q as usize],
            u = q.unit()
        );
    }
    for (name, unit, f, b) in n.figures() {
        let _ = writeln!(
            h,
            "<tr><td>{name}</td><td>{} {unit}</td><td>{} {unit}</td><td colspan=\"3\">{} firing(s); set by the {}: \
             firings' s {}; floor {} (within {}, twin's prediction {})</td></tr>",
            sig(f.bias, 3),
            sig(f.sigma, 3),
            f.firings,
            b.set_by,
            sig(b.sample_sigma, 2),
            sig(b.floor, 2),
            sig(b.within_sigma, 2),
            sig(b.prediction_sigma, 2)
        );
    }
    h += "</table>\n";
    if let Some(d) = detect {
        let _ = writeln!(
            h,
            "<p>Detectors for {:e} false flags per firing: CUSUM k/h {}; end-of-firing tests |z| &gt; {:.3}.</p>",
            d.false_alarm_per_firing,
            d.cusum_summary(),
            d.end_z
        );
    }
    h
}

/// `v` to `digits` significant digits, in plain decimals where that is readable (1e-4 to 1e6),
/// else in exponent form.
pub fn sig(v: f64, digits: usize) -> String {
    if !v.is_finite() {
        return "—".into();
    }
    let a = v.abs();
    if a == 0.0 || (1e-4..1e6).contains(&a) {
        let decimals = if a == 0.0 {
            digits.saturating_sub(1)
        } else {
            (digits as i32 - 1 - a.log10().floor() as i32).max(0) as usize
        };
        format!("{v:.decimals$}")
    } else {
        format!("{v:.prec$e}", prec = digits.saturating_sub(1))
    }
}

/// A channel's name in tables.
pub fn channel_name(q: Quantity) -> &'static str {
    match q {
        Quantity::Velocity => "velocity",
        Quantity::Acceleration => "acceleration",
        Quantity::Pressure => "pressure",
        Quantity::Mechanical => "mechanical",
        Quantity::UavAccel => "UAV acceleration",
    }
}

#[cfg(test)]
mod tests {
    use super::sig;

    #[test]
    fn significant_digits() {
        assert_eq!(sig(0.0236351, 3), "0.0236");
        assert_eq!(sig(-0.00365504, 3), "-0.00366");
        assert_eq!(sig(1826.95, 3), "1827");
        assert_eq!(sig(4.34729, 3), "4.35");
        assert_eq!(sig(3.2e-6, 2), "3.2e-6");
        assert_eq!(sig(f64::NAN, 2), "—");
    }
}
