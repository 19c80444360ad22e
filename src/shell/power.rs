//! `power` run and reported: the plan's lock-step firings in parallel (rayon, each firing on
//! one thread, reproducible whatever the thread count), then the text summary, `power.json`
//! and `power.html` (P_D curves and ROCs as inline SVG).

use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

use rayon::prelude::*;

use crate::config::BenchConfig;
use crate::power::aggregate::{FamilyReport, Minimum, Rate, Timing};
use crate::power::stats::Detectable;
use crate::power::{aggregate, run_firing_on, velocity_deficit, Outcome, PowerPlan, PowerReport, Scenario};

/// The file `power --report DIR` writes for `accept --power`.
pub const POWER_JSON: &str = "power.json";
pub const POWER_HTML: &str = "power.html";

/// Runs every firing of `plan` against `cfg` and reports them (`detectors`: what judges, said
/// in the report).
pub fn run(cfg: &BenchConfig, plan: &PowerPlan, detectors: &str) -> PowerReport {
    run_on(cfg, cfg, plan, detectors)
}

/// The same with `plant`'s launcher as the virtual launcher's plant (a unit that differs from
/// `cfg`'s twin), each firing perturbing it further as the plan's variation says.
pub fn run_on(cfg: &BenchConfig, plant: &BenchConfig, plan: &PowerPlan, detectors: &str) -> PowerReport {
    let t0 = Instant::now();
    let points = plan.points();
    let jobs = plan.jobs();
    let outcomes: Vec<Outcome> = jobs
        .par_iter()
        .map(|&(p, index)| {
            let pt = points[p];
            let s = Scenario::sample(
                plan.seed,
                index,
                &plan.variation,
                plan.timeline,
                pt.family.map(|f| (f, pt.magnitude)),
            );
            run_firing_on(cfg, plant, &s)
        })
        .collect();
    let elapsed = t0.elapsed().as_secs_f64();
    let deficits: Vec<f64> = points
        .par_iter()
        .map(|pt| {
            pt.family
                .map_or(0.0, |f| velocity_deficit(plant, f, pt.magnitude, &plan.timeline))
        })
        .collect();
    let mut report = aggregate(
        plan,
        &outcomes,
        &deficits,
        &cfg.origin,
        &super::recorder::sha256_hex(cfg.text.as_bytes()),
        detectors,
    );
    report.timing = Timing {
        firings: jobs.len() as u64,
        threads: rayon::current_num_threads(),
        elapsed_s: elapsed,
        firings_per_minute: jobs.len() as f64 / elapsed.max(1e-9) * 60.0,
    };
    report
}

fn pct(x: f64) -> String {
    if x.is_finite() {
        format!("{:.2} %", 100.0 * x)
    } else {
        "-".into()
    }
}

fn rate(r: &Rate) -> String {
    format!(
        "{} of {} ({:.1} per 1 000; 95 % upper bound {:.1} per 1 000)",
        r.count, r.firings, r.per_1000, r.upper95_per_1000
    )
}

/// A minimum detectable magnitude as text.
pub fn minimum_text(f: &FamilyReport, m: &Minimum) -> String {
    let deficit = m
        .velocity_deficit
        .filter(|_| !f.fault.is_sensor())
        .map(|d| format!(" ({} launch-velocity deficit)", pct(d)))
        .unwrap_or_default();
    match m.at {
        Detectable::Interpolated { magnitude } => format!("{} {}{deficit}", num(magnitude), f.unit),
        Detectable::AtOrBelow { magnitude } => {
            format!("≤ {} {}{deficit} (the grid's smallest)", num(magnitude), f.unit)
        }
        Detectable::NotReached { largest } => {
            format!("not reached in the grid (P_D < 0.95 up to {} {})", num(largest), f.unit)
        }
    }
}

fn num(x: f64) -> String {
    if x == 0.0 || (x.abs() >= 0.01 && x.abs() < 1e5) {
        let s = format!("{x:.4}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        format!("{x:.3e}")
    }
}

/// The text summary `power` prints.
pub fn text(r: &PowerReport) -> String {
    let mut s = String::new();
    let v = &r.variation;
    let _ = writeln!(
        s,
        "power of {} (SHA-256 {})",
        r.config,
        &r.config_sha256[..16.min(r.config_sha256.len())]
    );
    let _ = writeln!(s, "judged by: {}", r.detectors);
    let _ = writeln!(
        s,
        "nominal variation: inflation {:.0}–{:.0} Pa, UAV mass {:.2}–{:.2} kg, plant efficiency ×{}–{}, plant friction ×{}–{}, sensor noise {} Pa / {} m / {} m/s², {}–{} launcher stalls of {}–{} ms per firing",
        v.inflation_pa.0, v.inflation_pa.1, v.uav_mass_kg.0, v.uav_mass_kg.1,
        v.plant_efficiency_factor.0, v.plant_efficiency_factor.1,
        v.plant_friction_factor.0, v.plant_friction_factor.1,
        v.pressure_noise_pa, v.encoder_noise_m, v.accel_noise_mps2,
        v.stalls_per_firing.0, v.stalls_per_firing.1, v.stall_ms.0, v.stall_ms.1
    );
    let t = &r.timeline;
    let _ = writeln!(
        s,
        "each firing: {:.0} ms at rest, charged in {:.0} ms, armed {:.0} ms, fired; seed {}, {} nominal firings, {} per fault magnitude",
        t.idle_s * 1e3, t.charge_s * 1e3, t.armed_s * 1e3, r.seed, r.nominal_firings, r.firings_per_point
    );
    let n = &r.nominal;
    let _ = writeln!(
        s,
        "\nnominal: {} firings, {} fired, {} judged",
        n.firings, n.fired, n.judged
    );
    let _ = writeln!(s, "  false flags:             {}", rate(&n.false_flags));
    let _ = writeln!(s, "  false flags, tubes only: {}", rate(&n.tube_false_flags));
    for f in &n.flagged {
        let _ = writeln!(s, "    firing {}: {}", f.index, crate::excerpt::escape(&f.flag));
    }
    let _ = writeln!(s, "  aborts: {}", n.aborts);
    let _ = writeln!(
        s,
        "  sensor-stream flags (stale, stuck, not judged; not deviations): {}",
        rate(&n.sensor_flags)
    );
    let _ = writeln!(
        s,
        "  sensor-stream flags inside the virtual launcher's own stalls (excused): {}",
        rate(&n.excused_sensor_flags)
    );
    let _ = writeln!(
        s,
        "  launch velocity vs twin: {:+.3} % mean, {:.3} % sd",
        100.0 * n.launch_velocity_error_mean,
        100.0 * n.launch_velocity_error_sd
    );
    for f in &r.faults {
        let _ = writeln!(s, "\n{} ({}), cause expected: {:?}", f.fault.name(), f.unit, f.cause);
        let _ = writeln!(
            s,
            "  {:>10} {:>9} {:>6} {:>22} {:>22} {:>7} {:>7} {:>7} {:>7} {:>7}",
            "magnitude",
            "deficit",
            "n",
            "P_D [95 %]",
            "P_D tubes [95 %]",
            "before",
            "launch",
            "end",
            "cause",
            "unjudged"
        );
        for p in &f.points {
            let _ = writeln!(
                s,
                "  {:>10} {:>9} {:>6} {:>22} {:>22} {:>7} {:>7} {:>7} {:>7} {:>7}",
                num(p.magnitude),
                if f.fault.is_sensor() {
                    "sensor".into()
                } else {
                    pct(p.velocity_deficit)
                },
                p.firings,
                format!("{:.3} [{:.3}, {:.3}]", p.p_d, p.p_d_low95, p.p_d_high95),
                format!(
                    "{:.3} [{:.3}, {:.3}]",
                    p.p_d_tubes, p.p_d_tubes_low95, p.p_d_tubes_high95
                ),
                p.before_release,
                p.during_launch,
                p.at_end,
                pct(p.correct_cause_rate),
                p.not_judged,
            );
        }
        let _ = writeln!(
            s,
            "  minimum detectable (P_D ≥ 0.95): {}",
            minimum_text(f, &f.minimum_detectable)
        );
        let _ = writeln!(
            s,
            "                      tubes only: {}",
            minimum_text(f, &f.minimum_detectable_tubes)
        );
        if let Some(best) = f.roc.iter().max_by(|a, b| a.auc.total_cmp(&b.auc)) {
            let _ = writeln!(
                s,
                "  ROC at {} {}: best {} (AUC {:.3}; at its threshold P_D {:.3}, P_FA {:.4})",
                num(best.magnitude),
                f.unit,
                best.detector,
                best.auc,
                best.at_threshold.p_d,
                best.at_threshold.p_fa
            );
        }
    }
    let tm = &r.timing;
    let _ = writeln!(
        s,
        "\n{} firings in {:.1} s on {} threads: {:.0} firings/min",
        tm.firings, tm.elapsed_s, tm.threads, tm.firings_per_minute
    );
    s
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

const COLOURS: [&str; 8] = [
    "#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf",
];

/// A small line plot: `series` of (label, points) on [x0, x1] × [0, 1].
fn svg(title: &str, xlabel: &str, (x0, x1): (f64, f64), series: &[(String, Vec<(f64, f64)>)]) -> String {
    let (w, h, ml, mb, mt, mr) = (640.0, 300.0, 50.0, 40.0, 24.0, 230.0);
    let pw = w - ml - mr;
    let ph = h - mt - mb;
    let span = if x1 > x0 { x1 - x0 } else { 1.0 };
    let px = |x: f64| ml + (x - x0) / span * pw;
    let py = |y: f64| mt + (1.0 - y.clamp(0.0, 1.0)) * ph;
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" font-family=\"sans-serif\" font-size=\"11\">\
<text x=\"{ml}\" y=\"14\" font-weight=\"bold\">{}</text>\
<rect x=\"{ml}\" y=\"{mt}\" width=\"{pw}\" height=\"{ph}\" fill=\"none\" stroke=\"#888\"/>",
        esc(title)
    );
    for i in 0..=4 {
        let y = i as f64 / 4.0;
        let _ = write!(
            s,
            "<line x1=\"{ml}\" x2=\"{}\" y1=\"{py}\" y2=\"{py}\" stroke=\"#eee\"/><text x=\"{}\" y=\"{}\" text-anchor=\"end\">{y:.2}</text>",
            ml + pw,
            ml - 4.0,
            py(y) + 4.0,
            py = py(y)
        );
        let x = x0 + span * i as f64 / 4.0;
        let _ = write!(
            s,
            "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">{}</text>",
            px(x),
            mt + ph + 14.0,
            num(x)
        );
    }
    let _ = write!(
        s,
        "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">{}</text>",
        ml + pw / 2.0,
        h - 6.0,
        esc(xlabel)
    );
    for (i, (label, pts)) in series.iter().enumerate() {
        let c = COLOURS[i % COLOURS.len()];
        let path: Vec<String> = pts
            .iter()
            .filter(|p| p.0.is_finite() && p.1.is_finite())
            .map(|&(x, y)| format!("{:.1},{:.1}", px(x), py(y)))
            .collect();
        let _ = write!(
            s,
            "<polyline fill=\"none\" stroke=\"{c}\" stroke-width=\"1.5\" points=\"{}\"/>",
            path.join(" ")
        );
        for p in &path {
            let (x, y) = p.split_once(',').unwrap_or(("0", "0"));
            let _ = write!(s, "<circle cx=\"{x}\" cy=\"{y}\" r=\"2\" fill=\"{c}\"/>");
        }
        let ly = mt + 12.0 + 14.0 * i as f64;
        let _ = write!(
            s,
            "<line x1=\"{}\" x2=\"{}\" y1=\"{ly}\" y2=\"{ly}\" stroke=\"{c}\" stroke-width=\"2\"/><text x=\"{}\" y=\"{}\">{}</text>",
            ml + pw + 8.0,
            ml + pw + 24.0,
            ml + pw + 28.0,
            ly + 4.0,
            esc(label)
        );
    }
    s.push_str("</svg>");
    s
}

/// The HTML report: the summary, a P_D curve per fault (against the magnitude, with the tubes'
/// beside it) and its ROCs.
pub fn html(r: &PowerReport) -> String {
    let mut s = String::from(
        "<!DOCTYPE html><html><head><meta charset=\"utf-8\"><title>launchbench power</title>\
<style>body{font-family:sans-serif;max-width:1100px;margin:1em auto}pre{background:#f6f6f6;padding:8px;overflow-x:auto}</style></head><body>",
    );
    let _ = write!(
        s,
        "<h1>Detection power of {}</h1><pre>{}</pre>",
        esc(&r.config),
        esc(&text(r))
    );
    for f in &r.faults {
        let _ = write!(s, "<h2>{} ({})</h2>", f.fault.name(), esc(f.unit));
        let sizes: Vec<f64> = f.points.iter().map(|p| p.magnitude).collect();
        let (lo, hi) = sizes
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
        let curve = |pick: &dyn Fn(&crate::power::aggregate::PointReport) -> f64| -> Vec<(f64, f64)> {
            f.points.iter().map(|p| (p.magnitude, pick(p))).collect()
        };
        let series = vec![
            ("P_D".to_string(), curve(&|p| p.p_d)),
            ("P_D 95 % low".to_string(), curve(&|p| p.p_d_low95)),
            ("P_D tubes".to_string(), curve(&|p| p.p_d_tubes)),
        ];
        s.push_str(&svg(
            &format!("P_D against magnitude: {}", f.fault.name()),
            &format!("magnitude ({})", f.unit),
            (lo, hi),
            &series,
        ));
        if !f.roc.is_empty() {
            let series: Vec<(String, Vec<(f64, f64)>)> = f
                .roc
                .iter()
                .map(|c| {
                    (
                        format!("{} (AUC {:.2})", c.detector, c.auc),
                        c.points.iter().map(|p| (p.p_fa, p.p_d)).collect(),
                    )
                })
                .collect();
            s.push_str(&svg(
                &format!("ROC at {} {}", num(f.roc[0].magnitude), f.unit),
                "P_FA (nominal firings flagged)",
                (0.0, 1.0),
                &series,
            ));
        }
    }
    s.push_str("</body></html>\n");
    s
}

/// Writes `power.json` and `power.html` into `dir` (made if missing), both or neither, each
/// whole; `replace`: earlier ones may be replaced (the caller has checked that).
pub fn write_report(dir: &Path, r: &PowerReport, replace: bool) -> Result<(), crate::shell::output::OutputError> {
    let json = serde_json::to_string_pretty(r).expect("a power report serialises");
    let mut out = crate::shell::output::Outputs::new(replace);
    out.write(&dir.join(POWER_JSON), (json + "\n").as_bytes())?;
    out.write(&dir.join(POWER_HTML), html(r).as_bytes())?;
    out.commit().map(drop)
}

/// What an acceptance report's header says without `accept --power`.
pub const POWER_NOT_STATED: &str = "detection power not stated: run `launchbench power --config CONFIG --report DIR` and give `accept --power DIR/power.json`";

/// Why a power file cannot be stated in a report.
#[derive(Debug, thiserror::Error)]
pub enum PowerFileError {
    #[error("{path}: cannot read the power report: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("{path}: not a power report of `launchbench power --report` ({why})")]
    Format { path: String, why: String },
    #[error("{path} was computed for another config (SHA-256 {theirs}, this config's is {ours}): run `power` on this config")]
    OtherConfig { path: String, theirs: String, ours: String },
}

/// The header line stating the power in `path` (a `power.json`), refused unless it was
/// computed for `cfg` (its text's SHA-256).
pub fn power_statement(path: &Path, cfg: &BenchConfig) -> Result<String, PowerFileError> {
    let p = path.display().to_string();
    let text = super::input::read_text(path, &super::input::POWER).map_err(|source| PowerFileError::Io {
        path: p.clone(),
        source,
    })?;
    let format = |why: &str| PowerFileError::Format {
        path: p.clone(),
        why: why.into(),
    };
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| format(&e.to_string()))?;
    let theirs = v["config_sha256"].as_str().ok_or_else(|| format("no config_sha256"))?;
    let ours = super::recorder::sha256_hex(cfg.text.as_bytes());
    if theirs != ours {
        return Err(PowerFileError::OtherConfig {
            path: p,
            theirs: theirs.into(),
            ours,
        });
    }
    let ff = &v["nominal"]["false_flags"];
    let (count, firings, upper) = (
        ff["count"].as_u64().ok_or_else(|| format("no nominal false flags"))?,
        ff["firings"].as_u64().unwrap_or(0),
        ff["upper95_per_1000"].as_f64().unwrap_or(f64::NAN),
    );
    let mut minima = Vec::new();
    for f in v["faults"].as_array().into_iter().flatten() {
        let name = f["fault"].as_str().unwrap_or("?");
        let unit = f["unit"].as_str().unwrap_or("");
        let m = &f["minimum_detectable"];
        let deficit = m["velocity_deficit"]
            .as_f64()
            .filter(|d| *d > 0.0)
            .map(|d| format!(" ({:.2} % of launch velocity)", 100.0 * d))
            .unwrap_or_default();
        let at = match (m["status"].as_str(), m["magnitude"].as_f64()) {
            (Some("interpolated"), Some(x)) => format!("{} {unit}{deficit}", num(x)),
            (Some("at_or_below"), Some(x)) => format!("≤ {} {unit}{deficit}", num(x)),
            _ => format!(
                "not reached up to {} {unit}",
                num(m["largest"].as_f64().unwrap_or(f64::NAN))
            ),
        };
        minima.push(format!("{name} {at}"));
    }
    Ok(format!(
        "detection power ({}, seed {}): false flags {count} of {firings} nominal firings (95 % upper bound {upper:.1} per 1 000); minimum detectable at P_D ≥ 0.95: {}",
        path.display(),
        v["seed"].as_u64().unwrap_or(0),
        if minima.is_empty() { "no fault swept".to_string() } else { minima.join(", ") }
    ))
}
