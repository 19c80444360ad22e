//! Campaign reports (a shell): JSON for machines, a self-contained HTML page for people, JUnit
//! XML for CI systems. All three carry the same traceability: software version and git commit,
//! SHA-256 of config, plan, DBC and recording, interface and kernel, drop counters.
//!
//! The HTML page has no external fetches: inline CSS and inline SVG plots of measured vs twin
//! v(t), a(t) and p(t) per trial, with the monitor's tolerance tubes and the flags marked.

use crate::bench::monitor::MonitorSettings;
use crate::campaign::{twin_agreement, Campaign, Criteria, Plan, TrialResult, TwinAgreement};
use crate::config::BenchConfig;
use crate::replay::{Outcome, Session};
use crate::shell::live::RunSummary;
use crate::shell::output::Outputs;
use crate::shell::recorder::sha256_hex;
use crate::shell::sim::Stall;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("{path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("{path}: {message}")]
    Recording { path: String, message: String },
    #[error("plot: {0}")]
    Plot(String),
    #[error(transparent)]
    Output(#[from] crate::shell::output::OutputError),
}

/// Where the evidence came from.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Traceability {
    pub software: String,
    pub git_commit: String,
    pub config: String,
    pub config_sha256: String,
    pub plan: String,
    pub plan_sha256: String,
    pub dbc_sha256: String,
    pub recording: String,
    pub recording_sha256: String,
    pub interface: String,
    pub kernel: String,
    pub frames_received: u64,
    pub frames_dropped: u64,
    /// Dropped by the CAN interface itself, below any socket, over the campaign (sysfs).
    pub interface_dropped: u64,
    pub recorder_dropped: u64,
    /// Unix seconds.
    pub generated_at: u64,
    /// "accept" or "replay".
    pub source: String,
    /// The detection power of the config it judged with (`accept --power`), or how to state it.
    pub power: String,
    /// The unit under test (its serial; empty when not named), the station and the operator.
    pub unit: String,
    pub station: String,
    pub operator: String,
}

impl Traceability {
    /// Names the unit, station and operator.
    pub fn identify(&mut self, id: &crate::ledger::Identity) {
        self.unit = id.serial().unwrap_or_default().to_string();
        self.station = id.station.clone();
        self.operator = id.operator.clone().unwrap_or_default();
    }
}

impl Traceability {
    /// Every field as (name, text), in the order of the JSON.
    pub fn pairs(&self) -> Vec<(String, String)> {
        match serde_json::to_value(self).expect("traceability serialises") {
            serde_json::Value::Object(m) => m
                .into_iter()
                .map(|(k, v)| (k, v.as_str().map(str::to_string).unwrap_or_else(|| v.to_string())))
                .collect(),
            _ => Vec::new(),
        }
    }
}

/// The git commit this binary was built from (build.rs), or "unknown".
pub const GIT_COMMIT: &str = match option_env!("LAUNCHBENCH_GIT_COMMIT") {
    Some(c) => c,
    None => "unknown",
};

/// The running kernel (Linux), or "unknown".
pub fn kernel() -> String {
    std::fs::read_to_string("/proc/sys/kernel/osrelease")
        .map(|s| format!("Linux {}", s.trim()))
        .unwrap_or_else(|_| "unknown".into())
}

/// One trial's curves, times relative to release.
#[derive(Debug, Clone, Default)]
pub struct TrialCurves {
    /// (t, v, a) of the upper slider estimate.
    pub measured: Vec<(f64, f64, f64)>,
    /// (t, v, a, p) of the twin at the measured positions.
    pub twin: Vec<(f64, f64, f64, f64)>,
    /// (t, p) of the pressure sensor.
    pub pressure: Vec<(f64, f64)>,
    /// (t, kind) of the trial's flags.
    pub flags: Vec<(f64, String)>,
}

/// Reads the curves of the given trials (by release time) from a recording.
/// `buf` is the file's content (the caller has it for the recording's hash already).
pub fn curves_from_recording(
    path: &Path,
    buf: &[u8],
    releases: &[(u32, u64, f64)],
) -> Result<Vec<TrialCurves>, ReportError> {
    let bad = |message: String| ReportError::Recording {
        path: path.display().to_string(),
        message,
    };
    let stream = mcap::MessageStream::new_with_options(buf, mcap::read::Options::IgnoreEndMagic.into())
        .map_err(|e| bad(format!("MCAP: {e}")))?;
    let mut out = vec![TrialCurves::default(); releases.len()];
    // Each trial's window: 30 ms before release to 20 ms after the UAV left (the slider's
    // braking at the buffers would swamp the plots' scale).
    let window = |t: u64| {
        releases
            .iter()
            .position(|&(_, r, launch_s)| t + 30_000_000 >= r && t <= r + ((launch_s.max(0.05) + 0.02) * 1e9) as u64)
    };
    for m in stream.map_while(Result::ok) {
        let topic = m.channel.topic.as_str();
        if !matches!(topic, "/estimate/upper" | "/twin" | "/can/CYL_PRESSURE" | "/flags") {
            continue;
        }
        let Some(k) = window(m.log_time) else { continue };
        let t = (m.log_time as f64 - releases[k].1 as f64) * 1e-9;
        let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap_or_default();
        let num = |key: &str| v[key].as_f64().unwrap_or(f64::NAN);
        let c = &mut out[k];
        match topic {
            "/estimate/upper" => c.measured.push((t, num("v_mps"), num("a_mps2"))),
            "/twin" => c.twin.push((t, num("v_mps"), num("a_mps2"), num("pressure_pa"))),
            "/can/CYL_PRESSURE" => c.pressure.push((t, num("PressureGauge"))),
            _ => {
                if v["trial"].as_u64() == Some(releases[k].0 as u64) {
                    c.flags.push((t, v["kind"].as_str().unwrap_or("?").to_string()));
                }
            }
        }
    }
    Ok(out)
}

/// The report as JSON.
#[derive(serde::Serialize)]
struct ReportJson<'a> {
    campaign: &'a str,
    pass: bool,
    trials_planned: usize,
    trials_judged: usize,
    trials_passed: usize,
    criteria_failed: usize,
    stopped: &'a Option<String>,
    twin_agreement: TwinAgreement,
    criteria: &'a Criteria,
    trials: &'a [TrialResult],
    traceability: &'a Traceability,
    virtual_launcher_stalls: &'a [Stall],
}

/// The traceability of evidence: this software, the inputs' and the recording's hashes, where
/// it ran and what was dropped on the way. `source`: "accept" or "replay".
pub fn traceability(
    cfg: &BenchConfig,
    plan: &Plan,
    recording: &Path,
    rec_bytes: &[u8],
    iface: &str,
    s: &RunSummary,
    source: &str,
) -> Traceability {
    Traceability {
        software: format!("launchbench {}", env!("CARGO_PKG_VERSION")),
        git_commit: GIT_COMMIT.to_string(),
        config: cfg.origin.clone(),
        config_sha256: sha256_hex(cfg.text.as_bytes()),
        plan: plan.origin.clone(),
        plan_sha256: sha256_hex(plan.text.as_bytes()),
        dbc_sha256: sha256_hex(cfg.bus.dbc_text.as_bytes()),
        recording: recording.display().to_string(),
        recording_sha256: sha256_hex(rec_bytes),
        interface: iface.to_string(),
        kernel: kernel(),
        frames_received: s.frames_received,
        frames_dropped: s.frames_dropped,
        interface_dropped: s.interface_dropped,
        recorder_dropped: s.recorder_dropped,
        generated_at: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0),
        source: source.to_string(),
        power: crate::shell::power::POWER_NOT_STATED.to_string(),
        unit: String::new(),
        station: String::new(),
        operator: String::new(),
    }
}

/// Judged trials and their curves from the recording: the report (without stalls).
pub fn build_report(
    cfg: &BenchConfig,
    plan: Plan,
    results: Vec<TrialResult>,
    trace: Traceability,
    recording: &Path,
    rec_bytes: &[u8],
    stopped: Option<String>,
) -> Result<CampaignReport, ReportError> {
    let releases: Vec<(u32, u64, f64)> = results
        .iter()
        .filter_map(|r| r.summary.as_ref())
        .map(|t| (t.trial, t.release_t_ns, t.launch_time_s))
        .collect();
    let mut curves = curves_from_recording(recording, rec_bytes, &releases)?.into_iter();
    let curves = results
        .iter()
        .map(|r| {
            if r.summary.is_some() {
                curves.next().unwrap_or_default()
            } else {
                Default::default()
            }
        })
        .collect();
    Ok(CampaignReport {
        plan,
        results,
        trace,
        monitor: cfg.bench.monitor.clone(),
        curves,
        stopped,
        launcher_stalls: Vec::new(),
    })
}

fn read(path: &Path) -> Result<Vec<u8>, ReportError> {
    crate::shell::input::read_bytes(path, &crate::shell::input::RECORDING).map_err(|source| ReportError::Io {
        path: path.display().to_string(),
        source,
    })
}

impl CampaignReport {
    /// The report of a campaign that ran live on `iface` and was recorded (finished) at
    /// `recording`; `stalls`: the virtual launcher's, where it ran against one. A campaign
    /// neither done nor stopped by its operator was interrupted.
    pub fn of_campaign(
        cfg: &BenchConfig,
        campaign: Campaign,
        summary: &RunSummary,
        recording: &Path,
        iface: &str,
        stalls: Vec<Stall>,
    ) -> Result<Self, ReportError> {
        let stopped = campaign
            .stopped()
            .map(str::to_string)
            .or_else(|| (!campaign.done()).then(|| "interrupted (Ctrl-C) before the plan was finished".to_string()));
        let rec_bytes = read(recording)?;
        let trace = traceability(cfg, &campaign.plan, recording, &rec_bytes, iface, summary, "accept");
        let mut report = build_report(
            cfg,
            campaign.plan,
            campaign.results,
            trace,
            recording,
            &rec_bytes,
            stopped,
        )?;
        report.launcher_stalls = stalls;
        Ok(report)
    }

    /// The report of a recording replayed with `cfg`, its trials judged against `plan` in
    /// order ([`crate::shell::replayed::judge`]); the interface and the virtual launcher's
    /// stalls are the recording's, so the report agrees with the live one.
    pub fn of_replay(
        cfg: &BenchConfig,
        plan: Plan,
        session: &Session,
        outcome: &Outcome,
        summary: &RunSummary,
        recording: &Path,
    ) -> Result<Self, ReportError> {
        let (results, stopped) = crate::shell::replayed::judge(&plan, outcome, &session.launcher_stalls);
        let rec_bytes = read(recording)?;
        let mut trace = traceability(cfg, &plan, recording, &rec_bytes, "replay", summary, "replay");
        trace.interface = session.metadata.get("interface").cloned().unwrap_or_default();
        trace.identify(&crate::ledger::Identity::from_metadata(&session.metadata));
        let mut report = build_report(cfg, plan, results, trace, recording, &rec_bytes, stopped)?;
        report.launcher_stalls = session.launcher_stalls.clone();
        Ok(report)
    }
}

/// A whole campaign's report.
#[derive(Debug, Clone)]
pub struct CampaignReport {
    pub plan: Plan,
    pub results: Vec<TrialResult>,
    pub trace: Traceability,
    pub monitor: MonitorSettings,
    pub curves: Vec<TrialCurves>,
    /// Why the campaign stopped early, if it did.
    pub stopped: Option<String>,
    /// Against the virtual launcher: where this machine did not run it (its sensors were silent
    /// then; bus clock, like the flags). Empty for real hardware and replays.
    pub launcher_stalls: Vec<crate::shell::sim::Stall>,
}

impl CampaignReport {
    pub fn pass(&self) -> bool {
        // Frames the interface dropped cannot be put on any one trial, but the evidence is
        // incomplete: the campaign does not pass.
        self.stopped.is_none()
            && self.trace.interface_dropped == 0
            && self.results.len() == self.plan.trials.len()
            && self.results.iter().all(|r| r.pass)
    }

    pub fn agreement(&self) -> TwinAgreement {
        twin_agreement(&self.results)
    }

    fn failures(&self) -> usize {
        self.results
            .iter()
            .map(|r| r.criteria.iter().filter(|c| !c.pass).count())
            .sum()
    }

    /// report.json (and `accept --json`): keys sorted at every level, as they have always been.
    pub fn to_json(&self) -> serde_json::Value {
        let r = ReportJson {
            campaign: &self.plan.name,
            pass: self.pass(),
            trials_planned: self.plan.trials.len(),
            trials_judged: self.results.len(),
            trials_passed: self.results.iter().filter(|r| r.pass).count(),
            criteria_failed: self.failures(),
            stopped: &self.stopped,
            twin_agreement: self.agreement(),
            criteria: &self.plan.criteria,
            trials: &self.results,
            traceability: &self.trace,
            virtual_launcher_stalls: &self.launcher_stalls,
        };
        serde_json::to_value(r).expect("a report serialises")
    }

    /// Writes report.json, report.html and junit.xml into `dir` (made if missing), all three
    /// or none, each whole; `replace`: earlier ones may be replaced. Returns their paths.
    pub fn write(&self, dir: &Path, replace: bool) -> Result<Vec<PathBuf>, ReportError> {
        let files = [
            (
                "report.json",
                serde_json::to_string_pretty(&self.to_json()).expect("JSON"),
            ),
            ("report.html", self.html()?),
            ("junit.xml", self.junit()),
        ];
        let mut out = Outputs::new(replace);
        for (name, text) in files {
            out.write(&dir.join(name), text.as_bytes())?;
        }
        Ok(out.commit()?)
    }

    /// JUnit XML: one test suite, one test case per trial × criterion.
    pub fn junit(&self) -> String {
        // One more case for the campaign as a whole: what the interface dropped below the socket.
        let interface_failed = self.trace.interface_dropped > 0;
        let cases: usize = self.results.iter().map(|r| r.criteria.len()).sum::<usize>()
            + self.plan.trials.len().saturating_sub(self.results.len())
            + 1;
        let failures =
            self.failures() + self.plan.trials.len().saturating_sub(self.results.len()) + interface_failed as usize;
        let mut x = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
        let _ = writeln!(
            x,
            "<testsuites name=\"launchbench accept\" tests=\"{cases}\" failures=\"{failures}\" errors=\"0\">"
        );
        let _ = writeln!(
            x,
            "  <testsuite name=\"{}\" tests=\"{cases}\" failures=\"{failures}\" errors=\"0\" skipped=\"0\" timestamp=\"{}\">",
            esc(&self.plan.name),
            self.trace.generated_at
        );
        x += "    <properties>\n";
        for (k, v) in self.trace.pairs() {
            let _ = writeln!(x, "      <property name=\"{}\" value=\"{}\"/>", esc(&k), esc(&v));
        }
        x += "    </properties>\n";
        for r in &self.results {
            let class = format!("trial-{:02} ({})", r.planned.index, r.planned.label);
            for c in &r.criteria {
                let what = format!("{} {} (limit {}) {}", fmt_num(c.measured), c.unit, c.limit, c.detail);
                criterion_case(&mut x, &class, c.name, what.trim(), c.pass);
            }
        }
        for t in self.plan.trials.iter().skip(self.results.len()) {
            let _ = writeln!(
                x,
                "    <testcase classname=\"trial-{:02} ({})\" name=\"fired\" time=\"0\">\n      <failure type=\"not run\" message=\"{}\"/>\n    </testcase>",
                t.index,
                esc(&t.label),
                esc(self.stopped.as_deref().unwrap_or("the campaign ended before this trial"))
            );
        }
        let what = format!(
            "{} frames dropped by the interface {} below the socket (limit 0)",
            self.trace.interface_dropped, self.trace.interface
        );
        criterion_case(&mut x, "campaign", "interface_dropped", &what, !interface_failed);
        x += "  </testsuite>\n</testsuites>\n";
        x
    }

    /// The self-contained HTML page.
    pub fn html(&self) -> Result<String, ReportError> {
        let mut h = String::new();
        let verdict = if self.pass() { "PASS" } else { "FAIL" };
        let _ = write!(
            h,
            "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{} — {verdict}</title>\n<style>{CSS}</style></head><body>\n",
            esc(&self.plan.name)
        );
        let _ = writeln!(h, "<h1>{}</h1>", esc(&self.plan.name));
        let a = self.agreement();
        let _ = writeln!(
            h,
            "<p class=\"verdict {}\">Campaign {verdict}: {} of {} trials passed{}.</p>",
            verdict.to_lowercase(),
            self.results.iter().filter(|r| r.pass).count(),
            self.plan.trials.len(),
            self.stopped
                .as_ref()
                .map(|s| format!(" — {}", esc(s)))
                .unwrap_or_default()
        );
        let _ = writeln!(h, "<p class=\"power\">{}</p>", esc(&self.trace.power));
        let _ = writeln!(
            h,
            "<p>Twin vs measured launch velocity over {} trials: mean error {:.3} %, maximum {:.3} % (the paper's Fig. 8: 0.578 %, 1.981 %).</p>",
            a.trials,
            a.mean_abs_error_rel * 100.0,
            a.max_abs_error_rel * 100.0
        );
        h += "<h2>Summary</h2>\n<table><tr><th>trial</th><th>set</th><th>verdict</th><th>v [m/s]</th><th>twin v [m/s]</th><th>max overload [g]</th><th>launch time [s]</th><th>failed criteria</th></tr>\n";
        for r in &self.results {
            let s = r.summary.as_ref();
            let f = |x: Option<f64>| x.map(fmt_num).unwrap_or_else(|| "—".into());
            // A measured figure, or why it is absent.
            // A measured figure to its uncertainty, or why it is absent.
            let m = |x: fn(&crate::bench::TrialSummary) -> (f64, f64)| match s {
                Some(t) => {
                    let (v, u) = x(t);
                    t.show(v, u, "")
                }
                None => "—".into(),
            };
            let failed: Vec<&str> = r.criteria.iter().filter(|c| !c.pass).map(|c| c.name).collect();
            let _ = writeln!(
                h,
                "<tr class=\"{}\"><td><a href=\"#trial-{}\">{}</a></td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                if r.pass { "pass" } else { "fail" },
                r.planned.index,
                r.planned.index,
                esc(&r.planned.label),
                if r.pass { "pass" } else { "FAIL" },
                esc(&m(|t| (t.launch_velocity_mps, t.launch_velocity_u_mps))),
                f(s.map(|t| t.twin_launch_velocity_mps)),
                esc(&m(|t| (t.max_overload_g, t.max_overload_u_g))),
                esc(&m(|t| (t.launch_time_s, t.launch_time_u_s))),
                esc(&failed.join(", "))
            );
        }
        h += "</table>\n";
        for (i, r) in self.results.iter().enumerate() {
            let _ = writeln!(
                h,
                "<section id=\"trial-{}\"><h2>Trial {}: {} — {}</h2>",
                r.planned.index,
                r.planned.index,
                esc(&r.planned.label),
                if r.pass { "pass" } else { "FAIL" }
            );
            h += "<table><tr><th>criterion</th><th>measured</th><th>limit</th><th>result</th><th>detail</th></tr>\n";
            for c in &r.criteria {
                let _ = writeln!(
                    h,
                    "<tr class=\"{}\"><td>{}</td><td>{} {}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                    if c.pass { "pass" } else { "fail" },
                    esc(c.name),
                    fmt_num(c.measured),
                    esc(c.unit),
                    esc(&c.limit),
                    if c.pass { "pass" } else { "FAIL" },
                    esc(&c.detail)
                );
            }
            h += "</table>\n";
            for e in &r.excused {
                let _ = writeln!(
                    h,
                    "<p class=\"excused\"><b>Not counted</b> (the virtual launcher's own stall): {}</p>",
                    esc(&e.why)
                );
            }
            if let Some(t) = &r.summary {
                if let Some(why) = t.not_judged() {
                    let _ = writeln!(h, "<p class=\"flag\"><b>Not judged</b>: {}</p>", esc(why));
                }
                for f in &t.flags {
                    let _ = writeln!(
                        h,
                        "<p class=\"flag\">{:?} <b>{}</b> at {:.1} ms: {} — likely cause: {}</p>",
                        f.severity,
                        esc(f.kind.as_str()),
                        f.since_release_s * 1e3,
                        esc(&f.detail),
                        esc(&f.cause)
                    );
                }
            }
            if let Some(c) = self.curves.get(i).filter(|c| !c.measured.is_empty()) {
                let svg = crate::shell::plot::trial_svg(c, &self.monitor)?;
                let _ = writeln!(h, "<div class=\"plot\">{svg}</div>");
            }
            h += "</section>\n";
        }
        h += "<h2>Traceability</h2>\n<table>\n";
        for (k, v) in self.trace.pairs() {
            let _ = writeln!(h, "<tr><th>{}</th><td><code>{}</code></td></tr>", esc(&k), esc(&v));
        }
        h += "</table>\n</body></html>\n";
        Ok(h)
    }
}

fn fmt_num(v: f64) -> String {
    if (v == v.trunc() && v.abs() < 1e9) || v.abs() >= 1000.0 {
        format!("{v:.0}")
    } else {
        format!("{v:.4}")
    }
}

/// One JUnit test case for a criterion: what was measured, and a failure when it did not pass.
fn criterion_case(x: &mut String, class: &str, name: &str, what: &str, pass: bool) {
    let _ = write!(
        x,
        "    <testcase classname=\"{}\" name=\"{}\" time=\"0\"",
        esc(class),
        esc(name)
    );
    let what = esc(what);
    let _ = if pass {
        writeln!(x, "><system-out>{what}</system-out></testcase>")
    } else {
        writeln!(
            x,
            ">\n      <failure type=\"criterion\" message=\"{what}\">{what}</failure>\n    </testcase>"
        )
    };
}

/// Escapes text for XML and HTML.
pub fn esc(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for ch in s.chars() {
        match ch {
            '&' => o += "&amp;",
            '<' => o += "&lt;",
            '>' => o += "&gt;",
            '"' => o += "&quot;",
            '\'' => o += "&apos;",
            c if (c as u32) < 0x20 && !matches!(c, '\n' | '\t' | '\r') => {}
            c => o.push(c),
        }
    }
    o
}

const CSS: &str = "body{font-family:sans-serif;max-width:1000px;margin:2em auto;color:#222}\
table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:3px 8px;text-align:left}\
tr.fail td{background:#fde2e2}tr.pass td{background:#e8f6e8}.verdict{font-size:1.3em;font-weight:bold}\
.verdict.pass{color:#176917}.verdict.fail{color:#b00020}.flag{color:#8a005a}.excused{color:#555}code{font-size:0.9em}";
