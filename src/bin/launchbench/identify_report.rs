//! `launchbench identify --report`: identify.html, the fitted and held-out trials' measured
//! v(x) and p(x) against the twin before and after the fit (the shell: plots and a file).

use crate::identify::{file_name, inseparable_text, pct, Input};
use anyhow::{Context, Result};
use launchbench::config::BenchConfig;
use launchbench::identify::{Fit, TrialData};
use launchbench::shell::report::esc;
use plotters::prelude::*;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// (x, v) and (x, p) of a trial's twin at the measured positions.
type Curve = (Vec<(f64, f64)>, Vec<(f64, f64)>);

fn twin_curve(t: &TrialData, cfg: &BenchConfig) -> Curve {
    let Ok(pred) = t.predict(cfg) else {
        return (Vec::new(), Vec::new());
    };
    let at = |x: f64| pred.at(x).or_else(|| pred.at(pred.end_m()));
    (
        t.velocity
            .iter()
            .filter_map(|&(x, _)| at(x).map(|p| (x, p.v_mps)))
            .collect(),
        t.pressure
            .iter()
            .filter_map(|&(x, _)| at(x).map(|p| (x, p.pressure_pa * 1e-3)))
            .collect(),
    )
}

fn plot_trial(t: &TrialData, before: &Curve, after: &Curve) -> Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 520)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow::anyhow!("plot: {e}"))?;
        let areas = root.split_evenly((2, 1));
        let measured_p: Vec<(f64, f64)> = t.pressure.iter().map(|&(x, p)| (x, p * 1e-3)).collect();
        // The legend where the curve is not: v rises, p falls.
        let panels = [
            (
                "Velocity v(x)",
                "v [m/s]",
                &t.velocity,
                &before.0,
                &after.0,
                SeriesLabelPosition::LowerRight,
            ),
            (
                "Cylinder pressure p(x)",
                "p [kPa]",
                &measured_p,
                &before.1,
                &after.1,
                SeriesLabelPosition::UpperRight,
            ),
        ];
        for (area, (title, unit, measured, b, af, legend)) in areas.iter().zip(panels) {
            let all = measured.iter().chain(b.iter()).chain(af.iter());
            let (x1, lo, hi) = all.fold((1e-3_f64, f64::INFINITY, f64::NEG_INFINITY), |(x, l, h), &(px, py)| {
                (x.max(px), l.min(py), h.max(py))
            });
            let mut chart = ChartBuilder::on(area)
                .caption(title, ("sans-serif", 18))
                .margin(8)
                .x_label_area_size(32)
                .y_label_area_size(60)
                .build_cartesian_2d(0.0..x1, launchbench::shell::plot::padded_axis(lo, hi))
                .map_err(|e| anyhow::anyhow!("plot: {e}"))?;
            chart
                .configure_mesh()
                .x_desc("x since release [m]")
                .y_desc(unit)
                .draw()
                .map_err(|e| anyhow::anyhow!("plot: {e}"))?;
            let series = [
                (b, RGBColor(150, 150, 150), "twin, config as given"),
                (af, BLUE, "twin, fitted"),
                (measured, RED, "measured"),
            ];
            for (pts, colour, label) in series {
                chart
                    .draw_series(LineSeries::new(pts.iter().copied(), colour.stroke_width(2)))
                    .map_err(|e| anyhow::anyhow!("plot: {e}"))?
                    .label(label)
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2)));
            }
            chart
                .configure_series_labels()
                .position(legend)
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .draw()
                .map_err(|e| anyhow::anyhow!("plot: {e}"))?;
        }
        root.present().map_err(|e| anyhow::anyhow!("plot: {e}"))?;
    }
    Ok(svg)
}

pub(super) fn write_report(
    dir: &Path,
    cfg: &BenchConfig,
    fit: &Fit,
    fit_trials: &[TrialData],
    held_trials: &[TrialData],
    inputs: &[Input],
) -> Result<PathBuf> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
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
            esc(&i.path.display().to_string()),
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
        let _ = writeln!(h, "<p class=\"warn\">{}</p>", esc(&inseparable_text(s)));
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
            plot_trial(t, &before, &after)?
        );
    }
    h += "</body></html>\n";
    let path = dir.join("identify.html");
    std::fs::write(&path, h).with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}
