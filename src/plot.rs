//! SVG plots of launch curves: v(t) and a(t), one panel each, both sliders for the plant.
//! A shell: it writes a file, the core only hands it samples.

use crate::model::{Curves, ModelKind};
use plotters::prelude::*;
use std::path::Path;

#[derive(Debug, thiserror::Error)]
#[error("plot: {0}")]
pub struct PlotError(String);

fn err<E: std::fmt::Display>(e: E) -> PlotError {
    PlotError(e.to_string())
}

/// Draws velocity and acceleration over time for each run.
pub fn launch_svg(path: &Path, runs: &[(ModelKind, &Curves)]) -> Result<(), PlotError> {
    let root = SVGBackend::new(path, (1000, 800)).into_drawing_area();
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
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(err)?;
    }
    root.present().map_err(err)?;
    Ok(())
}
