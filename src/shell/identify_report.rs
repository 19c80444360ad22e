//! `identify --report`: identify.html, the fitted and held-out trials' measured v(x) and p(x)
//! against the twin before and after the fit, and the recordings they came from.

use super::plot::{identify_trial_svg, twin_curve};
use super::report::{esc, ReportError};
use crate::config::BenchConfig;
use crate::identify::{Fit, Recording, TrialData};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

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

/// Writes identify.html into `dir` (created): the fit's parameters and trials, and per trial the
/// measured v(x) and p(x) against the twin before and after.
pub fn write_identify_report(
    dir: &Path,
    cfg: &BenchConfig,
    fit: &Fit,
    fit_trials: &[TrialData],
    held_trials: &[TrialData],
    inputs: &[Recording],
) -> Result<PathBuf, ReportError> {
    let io = |path: &Path| {
        let path = path.display().to_string();
        move |source| ReportError::Io { path, source }
    };
    std::fs::create_dir_all(dir).map_err(io(dir))?;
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
    for (t, held) in fit_trials
        .iter()
        .map(|t| (t, false))
        .chain(held_trials.iter().map(|t| (t, true)))
    {
        let before = twin_curve(t, cfg);
        let after = twin_curve(t, &fit.fitted);
        let _ = writeln!(
            h,
            "<section id=\"trial-{}\"><h2>Trial {}{}: {:.0} kPa, {:.2} kg</h2><div>{}</div></section>",
            t.number,
            t.number,
            if held { " (held out)" } else { "" },
            t.inflation_pressure_pa / 1e3,
            t.uav_mass_kg,
            identify_trial_svg(t, &before, &after)?
        );
    }
    h += "</body></html>\n";
    let path = dir.join(REPORT_FILE);
    std::fs::write(&path, h).map_err(io(&path))?;
    Ok(path)
}
