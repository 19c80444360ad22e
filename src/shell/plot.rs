//! SVG plots: launch curves (v(t) and a(t), one panel each, both sliders for the plant),
//! sweeps, a campaign trial's measured and twin curves for its report, and identification's
//! fits. A shell: it writes files and SVG text, the core only hands it samples.

use crate::bench::monitor::{MonitorSettings, Quantity};
use crate::config::BenchConfig;
use crate::identify::TrialData;
use crate::model::{Curves, ModelKind};
use crate::shell::report::TrialCurves;
use plotters::prelude::*;

#[derive(Debug, thiserror::Error)]
#[error("plot: {0}")]
pub struct PlotError(String);

impl From<PlotError> for crate::shell::report::ReportError {
    fn from(e: PlotError) -> Self {
        crate::shell::report::ReportError::Plot(e.0)
    }
}

/// The series' legend at `position`, in the one style every plot here uses.
fn draw_legend<'a, DB, CT>(chart: &mut ChartContext<'a, DB, CT>, position: SeriesLabelPosition) -> Result<(), PlotError>
where
    DB: DrawingBackend + 'a,
    CT: CoordTranslate,
{
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(err)
}

fn err<E: std::fmt::Display>(e: E) -> PlotError {
    PlotError(e.to_string())
}

/// Draws velocity and acceleration over time for each run, as an SVG document (written by
/// the caller through the output layer, whole or not at all).
pub fn launch_svg(runs: &[(ModelKind, &Curves)]) -> Result<String, PlotError> {
    let mut text = String::new();
    draw_launch(&mut text, runs)?;
    Ok(text)
}

fn draw_launch(text: &mut String, runs: &[(ModelKind, &Curves)]) -> Result<(), PlotError> {
    let root = SVGBackend::with_string(text, (1000, 800)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let panels = root.split_evenly((2, 1));
    let t_max = runs
        .iter()
        .flat_map(|(_, c)| c.samples.last())
        .map(|s| s.t_s)
        .fold(0.0, f64::max)
        .max(1e-3);
    type Pick = fn(&crate::model::Sample) -> f64;
    let quantities: [(&str, &str, Pick, Pick); 2] = [
        (
            "Velocity along the rail",
            "v [m/s]",
            |s| s.upper_v_mps,
            |s| s.lower_v_mps,
        ),
        (
            "Acceleration along the rail",
            "a [m/s²]",
            |s| s.upper_a_mps2,
            |s| s.lower_a_mps2,
        ),
    ];
    let colours = [(ModelKind::Twin, BLUE), (ModelKind::Plant, RED)];
    for (panel, (title, ylabel, upper, lower)) in panels.iter().zip(quantities) {
        let (mut lo, mut hi) = (0.0f64, 1.0f64);
        for (kind, c) in runs {
            for s in &c.samples {
                lo = lo.min(upper(s));
                hi = hi.max(upper(s));
                if *kind == ModelKind::Plant {
                    lo = lo.min(lower(s));
                    hi = hi.max(lower(s));
                }
            }
        }
        let pad = 0.05 * (hi - lo);
        let mut chart = ChartBuilder::on(panel)
            .caption(title, ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..t_max * 1.02, (lo - pad)..(hi + pad))
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("t [s]")
            .y_desc(ylabel)
            .draw()
            .map_err(err)?;
        for (kind, c) in runs {
            let colour = colours
                .iter()
                .find(|(k, _)| k == kind)
                .map(|(_, c)| *c)
                .unwrap_or(BLACK);
            let name = match kind {
                ModelKind::Twin => "twin (both sliders)",
                ModelKind::Plant => "plant, upper slider (UAV)",
            };
            chart
                .draw_series(LineSeries::new(
                    c.samples.iter().map(|s| (s.t_s, upper(s))),
                    colour.stroke_width(2),
                ))
                .map_err(err)?
                .label(name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2)));
            if *kind == ModelKind::Plant {
                let lc = RGBColor(230, 140, 0);
                chart
                    .draw_series(LineSeries::new(
                        c.samples.iter().map(|s| (s.t_s, lower(s))),
                        lc.stroke_width(2),
                    ))
                    .map_err(err)?
                    .label("plant, lower slider")
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], lc.stroke_width(2)));
            }
        }
        draw_legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
    }
    root.present().map_err(err)?;
    Ok(())
}

/// Draws a sweep: one axis as maximum overload and launch velocity over the variable, one axis
/// with curves as a(t) per value (the paper's Fig. 10), two axes as a heat map of the maximum
/// overload (Fig. 9) with a colour scale.
pub fn sweep_svg(sw: &crate::design::study::Sweep) -> Result<String, PlotError> {
    let mut text = String::new();
    draw_sweep(&mut text, sw)?;
    Ok(text)
}

fn draw_sweep(text: &mut String, sw: &crate::design::study::Sweep) -> Result<(), PlotError> {
    let root = SVGBackend::with_string(text, (1000, 800)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    match sw.axes.len() {
        1 if sw.points.iter().any(|p| p.curves.is_some()) => sweep_curves(&root, sw)?,
        1 => sweep_line(&root, sw)?,
        2 => sweep_heat_map(&root, sw)?,
        n => return Err(PlotError(format!("cannot draw a sweep of {n} variables"))),
    }
    root.present().map_err(err)?;
    Ok(())
}

/// One campaign trial as an SVG document: v(t), a(t) and p(t), measured and twin, the
/// monitor's tolerance tube around the twin, the flags marked.
pub fn trial_svg(c: &TrialCurves, monitor: &MonitorSettings) -> Result<String, PlotError> {
    type Pick = fn(&(f64, f64, f64, f64)) -> f64;
    /// Title, unit, tube, twin value, measured (t, value), scale to the unit.
    type Panel<'a> = (&'a str, &'a str, Quantity, Pick, Vec<(f64, f64)>, f64);
    let panels: [Panel; 3] = [
        (
            "Velocity",
            "v [m/s]",
            Quantity::Velocity,
            |t| t.1,
            c.measured.iter().map(|m| (m.0, m.1)).collect(),
            1.0,
        ),
        (
            "Acceleration",
            "a [m/s²]",
            Quantity::Acceleration,
            |t| t.2,
            c.measured.iter().map(|m| (m.0, m.2)).collect(),
            1.0,
        ),
        (
            "Cylinder pressure",
            "p [kPa]",
            Quantity::Pressure,
            |t| t.3,
            c.pressure.to_vec(),
            1e-3,
        ),
    ];
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 780)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let areas = root.split_evenly((3, 1));
        let (t0, t1) = c
            .measured
            .iter()
            .map(|m| m.0)
            .chain(c.pressure.iter().map(|p| p.0))
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), t| (l.min(t), h.max(t)));
        let (t0, t1) = if t0.is_finite() {
            (t0, t1.max(t0 + 1e-3))
        } else {
            (0.0, 1.0)
        };
        for (area, (title, unit, q, pick, measured, scale)) in areas.iter().zip(panels) {
            let tube = monitor.tube(q);
            let twin: Vec<(f64, f64, f64)> = c
                .twin
                .iter()
                .map(|t| (t.0, pick(t), tube.width(pick(t))))
                .filter(|p| p.1.is_finite())
                .collect();
            // The scale follows the twin and its tube (the measurement beyond it, e.g. the
            // slider braking at the buffers, is drawn clipped at the edge).
            let band_values = twin.iter().flat_map(|p| [p.1 - p.2, p.1 + p.2]);
            let all_values = measured.iter().map(|p| p.1);
            let pick_range = |it: &mut dyn Iterator<Item = f64>| {
                it.filter(|v| v.is_finite())
                    .map(|v| v * scale)
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| (l.min(v), h.max(v)))
            };
            let (lo, hi) = if twin.is_empty() {
                pick_range(&mut all_values.into_iter())
            } else {
                let (l, h) = pick_range(&mut band_values.into_iter());
                let span = (h - l).max(1e-6);
                (l - 0.3 * span, h + 0.3 * span)
            };
            let y = padded_axis(lo, hi);
            let (y0, y1) = (y.start, y.end);
            let mut chart = ChartBuilder::on(area)
                .caption(title, ("sans-serif", 18))
                .margin(8)
                .x_label_area_size(32)
                .y_label_area_size(60)
                .build_cartesian_2d(t0..t1, y)
                .map_err(err)?;
            chart
                .configure_mesh()
                .x_desc("t since release [s]")
                .y_desc(unit)
                .draw()
                .map_err(err)?;
            if !twin.is_empty() {
                let band: Vec<(f64, f64)> = twin
                    .iter()
                    .map(|p| (p.0, (p.1 + p.2) * scale))
                    .chain(twin.iter().rev().map(|p| (p.0, (p.1 - p.2) * scale)))
                    .collect();
                chart
                    .draw_series([Polygon::new(band, RGBColor(120, 160, 230).mix(0.25).filled())])
                    .map_err(err)?
                    .label("tolerance tube (warn)")
                    .legend(|(x, y)| {
                        Rectangle::new([(x, y - 5), (x + 20, y + 5)], RGBColor(120, 160, 230).mix(0.4).filled())
                    });
                chart
                    .draw_series(LineSeries::new(
                        twin.iter().map(|p| (p.0, p.1 * scale)),
                        BLUE.stroke_width(2),
                    ))
                    .map_err(err)?
                    .label("twin")
                    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE.stroke_width(2)));
            }
            chart
                .draw_series(LineSeries::new(
                    measured
                        .iter()
                        .filter(|p| p.1.is_finite())
                        .map(|p| (p.0, (p.1 * scale).clamp(y0, y1))),
                    RED.stroke_width(1),
                ))
                .map_err(err)?
                .label("measured")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED.stroke_width(2)));
            for (t, kind) in &c.flags {
                chart
                    .draw_series([PathElement::new(
                        vec![(*t, y0), (*t, y1)],
                        RGBColor(200, 0, 120).stroke_width(2),
                    )])
                    .map_err(err)?;
                chart
                    .draw_series([Text::new(
                        kind.clone(),
                        (*t, hi),
                        ("sans-serif", 13).into_font().color(&RGBColor(200, 0, 120)),
                    )])
                    .map_err(err)?;
            }
            draw_legend(&mut chart, SeriesLabelPosition::LowerRight)?;
        }
        root.present().map_err(err)?;
    }
    Ok(svg)
}

type Area<'a> = DrawingArea<SVGBackend<'a>, plotters::coord::Shift>;

fn palette(i: usize, n: usize) -> RGBColor {
    let h = if n > 1 { i as f64 / (n - 1) as f64 } else { 0.0 };
    viridis(h)
}

/// An approximation of the viridis colour map (perceptually even, readable in grey).
fn viridis(t: f64) -> RGBColor {
    const STOPS: [(f64, f64, f64); 5] = [
        (68.0, 1.0, 84.0),
        (59.0, 82.0, 139.0),
        (33.0, 145.0, 140.0),
        (94.0, 201.0, 98.0),
        (253.0, 231.0, 37.0),
    ];
    let t = t.clamp(0.0, 1.0) * (STOPS.len() - 1) as f64;
    let i = (t.floor() as usize).min(STOPS.len() - 2);
    let f = t - i as f64;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    let mix = |x: f64, y: f64| (x + (y - x) * f).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// Axis numbers without trailing noise: 250000, 0.045, 12.5.
fn tick(v: &f64) -> String {
    let v = *v;
    if v.abs() >= 1e4 {
        format!("{v:.0}")
    } else {
        let s = format!("{v:.4}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

/// A y axis for values spanning [lo, hi] (infinite when there were none): at least a tiny span,
/// 5 % margin either side; (0, 1) without values. The campaign and identify reports share it.
pub fn padded_axis(lo: f64, hi: f64) -> std::ops::Range<f64> {
    let (lo, hi) = if lo.is_finite() {
        (lo, hi.max(lo + 1e-6))
    } else {
        (0.0, 1.0)
    };
    let pad = 0.05 * (hi - lo);
    (lo - pad)..(hi + pad)
}

fn range_of(vals: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = vals.fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| (l.min(v), h.max(v)));
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = if hi > lo {
        0.05 * (hi - lo)
    } else {
        0.5 * lo.abs().max(1.0)
    };
    (lo - pad, hi + pad)
}

fn sweep_line(root: &Area<'_>, sw: &crate::design::study::Sweep) -> Result<(), PlotError> {
    let axis = &sw.axes[0];
    let panels = root.split_evenly((2, 1));
    type Pick = fn(&crate::model::LaunchMetrics) -> f64;
    let quantities: [(&str, &str, Pick); 2] = [
        ("Maximum overload", "overload [g]", |m| m.max_overload_g),
        ("Launch velocity", "v [m/s]", |m| m.launch_velocity_mps),
    ];
    let (x_lo, x_hi) = range_of([axis.from, axis.to].into_iter());
    for (panel, (title, ylabel, pick)) in panels.iter().zip(quantities) {
        let pts: Vec<(f64, f64)> = sw
            .points
            .iter()
            .filter_map(|p| p.outcome.as_ref().ok().map(|m| (p.values[0], pick(m))))
            .collect();
        let (lo, hi) = range_of(pts.iter().map(|p| p.1));
        let mut chart = ChartBuilder::on(panel)
            .caption(format!("{title} over {}", axis.variable.label()), ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(x_lo..x_hi, lo..hi)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc(axis.variable.label())
            .y_desc(ylabel)
            .x_label_formatter(&tick)
            .draw()
            .map_err(err)?;
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), BLUE.stroke_width(2)))
            .map_err(err)?;
        chart
            .draw_series(pts.iter().map(|&p| Circle::new(p, 3, BLUE.filled())))
            .map_err(err)?;
    }
    Ok(())
}

fn sweep_curves(root: &Area<'_>, sw: &crate::design::study::Sweep) -> Result<(), PlotError> {
    let axis = &sw.axes[0];
    let runs: Vec<(f64, &Curves)> = sw
        .points
        .iter()
        .filter_map(|p| p.curves.as_ref().map(|c| (p.values[0], c)))
        .collect();
    let t_max = runs
        .iter()
        .filter_map(|(_, c)| c.samples.last().map(|s| s.t_s))
        .fold(1e-3, f64::max);
    let (lo, hi) = range_of(runs.iter().flat_map(|(_, c)| c.samples.iter().map(|s| s.upper_a_mps2)));
    let mut chart = ChartBuilder::on(root)
        .caption(
            format!(
                "UAV acceleration for different {} ({} model)",
                axis.variable.name(),
                sw.kind.name()
            ),
            ("sans-serif", 24),
        )
        .margin(16)
        .x_label_area_size(45)
        .y_label_area_size(65)
        .build_cartesian_2d(0.0..t_max * 1.02, lo..hi)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("t [s]")
        .y_desc("a [m/s²]")
        .draw()
        .map_err(err)?;
    for (i, (value, c)) in runs.iter().enumerate() {
        let colour = palette(i, runs.len());
        chart
            .draw_series(LineSeries::new(
                c.samples.iter().map(|s| (s.t_s, s.upper_a_mps2)),
                colour.stroke_width(2),
            ))
            .map_err(err)?
            .label(format!("{} = {value:.4}", axis.variable.name()))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2)));
    }
    draw_legend(&mut chart, SeriesLabelPosition::LowerLeft)?;
    Ok(())
}

fn sweep_heat_map(root: &Area<'_>, sw: &crate::design::study::Sweep) -> Result<(), PlotError> {
    let (ax, ay) = (&sw.axes[0], &sw.axes[1]);
    let (xs, ys) = (ax.values(), ay.values());
    // Cell edges halfway between the grid values.
    let edges = |v: &[f64]| -> Vec<f64> {
        if v.len() == 1 {
            let h = 0.5 * v[0].abs().max(1e-9) * 0.1;
            return vec![v[0] - h, v[0] + h];
        }
        let mut e = vec![v[0] - 0.5 * (v[1] - v[0])];
        e.extend(v.windows(2).map(|w| 0.5 * (w[0] + w[1])));
        e.push(v[v.len() - 1] + 0.5 * (v[v.len() - 1] - v[v.len() - 2]));
        e
    };
    let (ex, ey) = (edges(&xs), edges(&ys));
    let vals: Vec<Option<f64>> = sw
        .points
        .iter()
        .map(|p| p.outcome.as_ref().ok().map(|m| m.max_overload_g))
        .collect();
    let (lo, hi) = vals
        .iter()
        .flatten()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| (l.min(v), h.max(v)));
    let (lo, hi) = if lo.is_finite() {
        (lo, hi.max(lo + 1e-9))
    } else {
        (0.0, 1.0)
    };
    let (main, bar) = root.split_horizontally(860);
    let (x0, x1) = (ex[0].min(ex[ex.len() - 1]), ex[0].max(ex[ex.len() - 1]));
    let (y0, y1) = (ey[0].min(ey[ey.len() - 1]), ey[0].max(ey[ey.len() - 1]));
    let mut chart = ChartBuilder::on(&main)
        .caption(
            format!(
                "Maximum overload [g] over {} and {} ({} model)",
                ax.variable.name(),
                ay.variable.name(),
                sw.kind.name()
            ),
            ("sans-serif", 22),
        )
        .margin(16)
        .x_label_area_size(45)
        .y_label_area_size(75)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(ax.variable.label())
        .y_desc(ay.variable.label())
        .x_label_formatter(&tick)
        .y_label_formatter(&tick)
        .label_style(("sans-serif", 15))
        .draw()
        .map_err(err)?;
    let label_cells = xs.len() * ys.len() <= 400;
    for (i, _) in xs.iter().enumerate() {
        for (j, _) in ys.iter().enumerate() {
            let rect = [(ex[i], ey[j]), (ex[i + 1], ey[j + 1])];
            match vals[i * ys.len() + j] {
                Some(v) => {
                    let c = viridis((v - lo) / (hi - lo));
                    chart.draw_series([Rectangle::new(rect, c.filled())]).map_err(err)?;
                    if label_cells && xs.len() <= 12 && ys.len() <= 12 {
                        let ink = if (v - lo) / (hi - lo) > 0.6 { BLACK } else { WHITE };
                        chart
                            .draw_series([Text::new(
                                format!("{v:.1}"),
                                ((ex[i] + ex[i + 1]) / 2.0, (ey[j] + ey[j + 1]) / 2.0),
                                ("sans-serif", 13).into_font().color(&ink),
                            )])
                            .map_err(err)?;
                    }
                }
                // No launch: hatched grey.
                None => {
                    chart
                        .draw_series([Rectangle::new(rect, RGBColor(200, 200, 200).filled())])
                        .map_err(err)?;
                }
            }
        }
    }
    // The colour scale.
    let mut scale = ChartBuilder::on(&bar)
        .margin_top(60)
        .margin_bottom(60)
        .margin_right(10)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..1.0, lo..hi)
        .map_err(err)?;
    scale
        .configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_desc("overload [g]")
        .y_label_formatter(&tick)
        .label_style(("sans-serif", 15))
        .draw()
        .map_err(err)?;
    let n = 100;
    for k in 0..n {
        let (a, b) = (
            lo + (hi - lo) * k as f64 / n as f64,
            lo + (hi - lo) * (k + 1) as f64 / n as f64,
        );
        scale
            .draw_series([Rectangle::new(
                [(0.0, a), (1.0, b)],
                viridis(k as f64 / (n - 1) as f64).filled(),
            )])
            .map_err(err)?;
    }
    Ok(())
}

/// (x, v) and (x, p) of a trial's twin at the measured positions.
pub type Curve = (Vec<(f64, f64)>, Vec<(f64, f64)>);

pub fn twin_curve(t: &TrialData, cfg: &BenchConfig) -> Curve {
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

/// One trial of `identify --report`: measured v(x) and p(x) against the twin before and after the
/// fit.
pub fn identify_trial_svg(t: &TrialData, before: &Curve, after: &Curve) -> Result<String, PlotError> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 520)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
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
                .build_cartesian_2d(0.0..x1, padded_axis(lo, hi))
                .map_err(err)?;
            chart
                .configure_mesh()
                .x_desc("x since release [m]")
                .y_desc(unit)
                .draw()
                .map_err(err)?;
            let series = [
                (b, RGBColor(150, 150, 150), "twin, config as given"),
                (af, BLUE, "twin, fitted"),
                (measured, RED, "measured"),
            ];
            for (pts, colour, label) in series {
                chart
                    .draw_series(LineSeries::new(pts.iter().copied(), colour.stroke_width(2)))
                    .map_err(err)?
                    .label(label)
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2)));
            }
            draw_legend(&mut chart, legend)?;
        }
        root.present().map_err(err)?;
    }
    Ok(svg)
}

/// One panel of [`identify_residual_svg`]: title, unit label, the unit's scale (× the SI
/// value), the residual before and after the fit (position, SI), and the noise model's
/// channel (its bias ± σ band), if any.
pub struct ResidualPanel<'a> {
    pub title: &'a str,
    pub unit: &'a str,
    pub scale: f64,
    pub before: &'a [(f64, f64)],
    pub after: &'a [(f64, f64)],
    pub noise: Option<crate::bench::noise::ChannelNoise>,
}

/// A trial's residuals (measured − twin) along x, with the config as given (left) and the
/// fitted one (right, each on its own scale: the fitted residuals are a hundredth of the
/// others), with the noise model's bias ± σ band: where v(x) and p(x) lie on each other, the
/// residuals still show how far apart they are and whether what is left is noise.
pub fn identify_residual_svg(panels: &[ResidualPanel<'_>]) -> Result<String, PlotError> {
    let mut svg = String::new();
    {
        let height = 240 * panels.len().max(1) as u32;
        let root = SVGBackend::with_string(&mut svg, (1000, height)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let areas = root.split_evenly((panels.len().max(1), 2));
        for (pair, p) in areas.chunks(2).zip(panels) {
            let band = p.noise.filter(|n| n.sigma > 0.0).map(|n| {
                (
                    (n.bias - n.sigma) * p.scale,
                    n.bias * p.scale,
                    (n.bias + n.sigma) * p.scale,
                )
            });
            let sides = [
                (p.before, RGBColor(150, 150, 150), "config as given"),
                (p.after, BLUE, "fitted"),
            ];
            for (area, (pts, colour, label)) in pair.iter().zip(sides) {
                let pts: Vec<(f64, f64)> = pts.iter().map(|&(x, r)| (x, r * p.scale)).collect();
                let (x1, mut lo, mut hi) = pts
                    .iter()
                    .fold((1e-3_f64, f64::INFINITY, f64::NEG_INFINITY), |(x, l, h), &(px, py)| {
                        (x.max(px), l.min(py), h.max(py))
                    });
                if let Some((l, _, h)) = band {
                    (lo, hi) = (lo.min(l), hi.max(h));
                }
                if !lo.is_finite() {
                    (lo, hi) = (-1.0, 1.0);
                }
                let mut chart = ChartBuilder::on(area)
                    .caption(format!("{}, {label}", p.title), ("sans-serif", 15))
                    .margin(8)
                    .x_label_area_size(32)
                    .y_label_area_size(60)
                    .build_cartesian_2d(0.0..x1, padded_axis(lo, hi))
                    .map_err(err)?;
                chart
                    .configure_mesh()
                    .x_desc("x since release [m]")
                    .y_desc(p.unit)
                    .draw()
                    .map_err(err)?;
                if let Some((l, m, h)) = band {
                    let fill = RGBColor(120, 170, 230).mix(0.3);
                    chart
                        .draw_series(std::iter::once(Rectangle::new([(0.0, l), (x1, h)], fill.filled())))
                        .map_err(err)?
                        .label("noise model: bias ± σ")
                        .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], fill.filled()));
                    chart
                        .draw_series(LineSeries::new(
                            [(0.0, m), (x1, m)],
                            RGBColor(120, 170, 230).stroke_width(1),
                        ))
                        .map_err(err)?;
                }
                chart
                    .draw_series(LineSeries::new([(0.0, 0.0), (x1, 0.0)], BLACK.mix(0.4).stroke_width(1)))
                    .map_err(err)?;
                chart
                    .draw_series(LineSeries::new(pts.iter().copied(), colour.stroke_width(1)))
                    .map_err(err)?
                    .label("measured − twin")
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2)));
                draw_legend(&mut chart, SeriesLabelPosition::UpperRight)?;
            }
        }
        root.present().map_err(err)?;
    }
    Ok(svg)
}
