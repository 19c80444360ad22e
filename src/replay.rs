//! Replay: the bench core run again on a session's recorded inputs.
//!
//! The core's inputs are the received frames (with their kernel timestamps), its clock ticks and
//! the UAV mass; a recording holds all three, in the order the core saw them (`/can/raw`,
//! `/bench/clock`, `/bench/uav_mass`, written in push order by one thread). Fed through a new
//! [`Bench`] with the same config, they give the same records, so replay compares what it
//! produces with what was recorded, message by message and byte by byte (serde_json writes the
//! shortest round-trip form of every float, so equal text is equal bits). With another config
//! the same inputs re-judge old trials.
//!
//! A candump log (`candump -l`) has frames only: the clock is then synthesised, one tick per
//! millisecond of frame time, as the live loop would have ticked.

use crate::bench::{Bench, BenchCounts, Record, TrialSummary};
use crate::can::{Frame, TimedFrame};
use crate::config::{self, BenchConfig, ConfigError};
use crate::topics;
use std::borrow::Cow;
use std::collections::BTreeMap;

/// One input of the core.
#[derive(Debug, Clone, PartialEq)]
pub enum Input {
    Frame(TimedFrame),
    Tick(u64),
    /// `count` ticks, one every millisecond from `first_ns`: the synthetic clock's, held as one
    /// input so that a session's memory follows its log's size, not its time span.
    Ticks {
        first_ns: u64,
        count: u64,
    },
    UavMass {
        t_ns: u64,
        kg: f64,
    },
    /// The bus went away (`up: false`) or came back, as the live shell told the core.
    Bus {
        t_ns: u64,
        up: bool,
        detail: String,
    },
}

/// The channels replay compares with the recording.
pub const COMPARED_TOPICS: [&str; 9] = [
    "/twin",
    "/tube",
    "/residuals",
    "/flags",
    "/trials",
    "/status",
    "/estimate/upper",
    "/estimate/lower",
    "/events",
];

#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error("{path}: {message}")]
    Read { path: String, message: String },
    #[error("{path}: the recording has no bench config attached; give --config")]
    NoConfig { path: String },
    #[error("bench config attached to {path}: {source}")]
    Config {
        path: String,
        #[source]
        source: ConfigError,
    },
}

/// A recorded session, ready to replay.
#[derive(Debug, Clone, Default)]
pub struct Session {
    pub source: String,
    /// "mcap", "candump", "asc" or "blf".
    pub format: &'static str,
    pub inputs: Vec<Input>,
    /// The attachments of an MCAP recording.
    pub config_text: Option<String>,
    pub dbc_text: Option<String>,
    pub plan_text: Option<String>,
    pub metadata: BTreeMap<String, String>,
    /// The recorded messages of [`COMPARED_TOPICS`], payloads in order.
    pub recorded: BTreeMap<String, Vec<Vec<u8>>>,
    /// Where reading stopped early, for a file cut short.
    pub truncated: Option<String>,
    /// The recorder's own drop count (then the comparison cannot be exact).
    pub recorder_dropped: u64,
    /// Lines of a candump or ASC log, or objects of a BLF log, that were not frames.
    pub unreadable_lines: usize,
    /// What reading a log found beside its frames (its channels, what its times count from,
    /// objects skipped, times that go back), a line each, for the output.
    pub notes: Vec<String>,
    /// The virtual launcher's own reported stalls (`/launcher/stall`; none for real hardware):
    /// a re-judged campaign excuses a sensor silence inside one, as the live one did.
    pub launcher_stalls: Vec<crate::bench::record::LauncherStall>,
    /// Whether the clock was synthesised (no `/bench/clock` in the source).
    pub synthetic_clock: bool,
    /// Frames whose time went backwards (left out of the replay: the core's clock only runs
    /// forward), and jumps forward longer than the synthetic clock fills (see
    /// [`MAX_TICKED_GAP_NS`]).
    pub clock: ClockAnomalies,
}

/// What a source's timestamps did that a bench's clock cannot.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct ClockAnomalies {
    /// Frames older than the newest before them by more than [`MAX_REORDER_NS`], left out.
    pub backward_frames: usize,
    /// Gaps without frames longer than [`MAX_TICKED_GAP_NS`], jumped over.
    pub forward_jumps: usize,
}

/// The longest stretch without frames that the synthetic clock fills with 1 ms ticks: long
/// enough for the bench to see a sensor go silent and a trial end (3 s after release), no
/// longer. A jump in a log's time (logs appended, a clock set) would otherwise become millions
/// of ticks: memory follows the input's size, not its time span.
pub const MAX_TICKED_GAP_NS: u64 = 5_000_000_000;

/// How far a frame may be older than the newest one before it and still be replayed: senders
/// stamp before they queue, so frames from two of them can arrive a little out of order (the
/// core's sample clocks sort that out). Further back is another time base (logs appended, a
/// clock set back): left out and counted.
pub const MAX_REORDER_NS: u64 = 1_000_000_000;

/// The synthetic clock's period.
const TICK_NS: u64 = 1_000_000;

/// Every input of `inputs` one by one, [`Input::Ticks`] given as its single ticks: what the
/// core is fed.
pub fn each(inputs: &[Input]) -> impl Iterator<Item = Cow<'_, Input>> + '_ {
    inputs.iter().flat_map(|i| {
        let (run, one) = match i {
            Input::Ticks { first_ns, count } => (Some((*first_ns, *count)), None),
            other => (None, Some(Cow::Borrowed(other))),
        };
        let ticks = run
            .into_iter()
            .flat_map(|(first, count)| (0..count).map(move |k| Cow::Owned(Input::Tick(first + k * TICK_NS))));
        one.into_iter().chain(ticks)
    })
}

/// Ticks from `from` to `to` (inclusive) every millisecond, as one input; returns the tick after.
fn push_ticks(out: &mut Vec<Input>, from: u64, to: u64) -> u64 {
    if from > to {
        return from;
    }
    let count = (to - from) / TICK_NS + 1;
    out.push(Input::Ticks { first_ns: from, count });
    from + count * TICK_NS
}

/// Inserts a tick at every millisecond of frame time, before the first frame at or after it,
/// for at most [`MAX_TICKED_GAP_NS`] after a frame; frames from far back in time
/// ([`MAX_REORDER_NS`]) are left out. Both are counted.
pub fn with_synthetic_clock(inputs: Vec<Input>) -> (Vec<Input>, ClockAnomalies) {
    let mut out = Vec::with_capacity(inputs.len() * 2);
    let mut anomalies = ClockAnomalies::default();
    let mut next_tick: Option<u64> = None;
    let mut last_frame: Option<u64> = None;
    for i in inputs {
        if let Input::Frame(f) = &i {
            let t = f.t_ns;
            if last_frame.is_some_and(|l| t + MAX_REORDER_NS < l) {
                anomalies.backward_frames += 1;
                continue;
            }
            if last_frame.is_some_and(|l| t < l) {
                // A reordering: replayed as it came, on the clock already running.
                out.push(i);
                continue;
            }
            let mut k = *next_tick.get_or_insert(t);
            if let Some(l) = last_frame {
                if t - l > MAX_TICKED_GAP_NS {
                    // Tick through the first stretch of the gap, then resume on the new grid.
                    push_ticks(&mut out, k, l + MAX_TICKED_GAP_NS);
                    anomalies.forward_jumps += 1;
                    k = t;
                }
            }
            k = push_ticks(&mut out, k, t);
            next_tick = Some(k);
            last_frame = Some(t);
        }
        out.push(i);
    }
    (out, anomalies)
}

#[cfg(test)]
mod clock_tests {
    use super::*;
    use crate::can::Frame;
    use proptest::prelude::*;

    fn frame(t_ns: u64) -> Input {
        Input::Frame(TimedFrame {
            t_ns,
            frame: Frame::data(0x110, &[0; 8]).unwrap(),
        })
    }

    #[test]
    fn a_jump_in_time_is_jumped_not_ticked_through() {
        let (out, a) = with_synthetic_clock(vec![frame(1_000_000), frame(9_999_999_000_000_000)]);
        assert_eq!(a.forward_jumps, 1);
        assert!(out.len() < 5_100, "{} inputs", out.len());
    }

    #[test]
    fn ticks_between_frames_are_held_as_runs() {
        // 12 h of frames 4.9 s apart: each gap ticked through, one input per gap.
        let gap = 4_900_000_000;
        let n = 12 * 3600 * 1_000_000_000 / gap;
        let (out, a) = with_synthetic_clock((0..n).map(|k| frame(1 + k * gap)).collect());
        assert_eq!(a.forward_jumps, 0);
        assert!(out.len() as u64 <= 2 * n, "{} inputs for {n} frames", out.len());
        let ticks = each(&out).filter(|i| matches!(**i, Input::Tick(_))).count() as u64;
        assert_eq!(ticks, (n - 1) * 4900 + 1);
        // Run out, each tick at its millisecond before the frame it precedes.
        let small = with_synthetic_clock(vec![frame(1), frame(3_500_001)]).0;
        let times: Vec<u64> = each(&small)
            .map(|i| match *i {
                Input::Tick(t) => t,
                Input::Frame(f) => f.t_ns + 10,
                _ => 0,
            })
            .collect();
        assert_eq!(times, [1, 11, 1_000_001, 2_000_001, 3_000_001, 3_500_011]);
    }

    #[test]
    fn frames_going_back_in_time_are_left_out_and_counted() {
        let s = 1_000_000_000;
        let (out, a) = with_synthetic_clock(vec![frame(5 * s), frame(3 * s), frame(6 * s)]);
        assert_eq!(a.backward_frames, 1);
        let frames = out.iter().filter(|i| matches!(i, Input::Frame(_))).count();
        assert_eq!(frames, 2);
        // A small reordering (two senders) is replayed, not dropped.
        let (out, a) = with_synthetic_clock(vec![frame(5 * s + 1_000), frame(5 * s), frame(6 * s)]);
        assert_eq!(a.backward_frames, 0);
        assert_eq!(out.iter().filter(|i| matches!(i, Input::Frame(_))).count(), 3);
    }

    proptest! {
        /// Whatever the timestamps, the clock only runs forward, every kept frame comes after
        /// the ticks up to its time, and the output is bounded by the input's size.
        #[test]
        fn the_synthetic_clock_runs_forward_and_stays_bounded(ts in proptest::collection::vec(0u64..u64::MAX / 4, 1..40)) {
            let n = ts.len();
            let (out, a) = with_synthetic_clock(ts.into_iter().map(frame).collect());
            let (mut last_tick, mut newest) = (0u64, 0u64);
            let mut frames = 0;
            for i in each(&out) {
                match &*i {
                    Input::Tick(t) => {
                        prop_assert!(*t >= last_tick, "the clock went back: {} after {}", t, last_tick);
                        last_tick = *t;
                    }
                    Input::Frame(f) => {
                        frames += 1;
                        prop_assert!(f.t_ns + MAX_REORDER_NS >= newest, "a frame from far back was kept");
                        newest = newest.max(f.t_ns);
                    }
                    Input::UavMass { .. } | Input::Bus { .. } | Input::Ticks { .. } => {}
                }
            }
            prop_assert_eq!(frames + a.backward_frames, n);
            prop_assert!(out.len() <= n * (1 + 5_001 + 1), "{} inputs for {} frames", out.len(), n);
        }
    }
}

/// Replaces the session's recorded UAV mass inputs by `kg` (a re-judgement for another
/// payload); with none recorded, the config's mass is used anyway. Returns how many it replaced.
pub fn set_uav_mass(s: &mut Session, kg: f64) -> usize {
    let mut n = 0;
    for i in &mut s.inputs {
        if let Input::UavMass { kg: m, .. } = i {
            *m = kg;
            n += 1;
        }
    }
    n
}

/// One channel's produced messages: how many, and the first that differs from the recording's
/// message at its index (or that the recording lacks).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Produced {
    pub count: usize,
    pub first_difference: Option<usize>,
}

impl Produced {
    fn push(&mut self, recorded: Option<&Vec<Vec<u8>>>, bytes: &[u8]) {
        if self.first_difference.is_none() {
            match recorded.and_then(|r| r.get(self.count)) {
                Some(x) if x == bytes || same_but_for_nulls(x, bytes) => {}
                _ => self.first_difference = Some(self.count),
            }
        }
        self.count += 1;
    }
}

/// What a replay produced.
#[derive(Debug, Clone, Default)]
pub struct Outcome {
    pub trials: Vec<TrialSummary>,
    pub counts: BenchCounts,
    pub frames: u64,
    /// First and last input time.
    pub span_ns: (u64, u64),
    /// The produced messages of [`COMPARED_TOPICS`], compared with the recorded ones as they
    /// came (not kept: a replay's memory follows its input, not the bench's periodic output).
    pub produced: BTreeMap<String, Produced>,
    /// Encoder frames lost (counter gaps) since the previous trial ended, per trial.
    pub lost_frames_per_trial: Vec<u64>,
    /// The encoder gaps (arrival, frames lost) of the same stretches, per trial.
    pub encoder_gaps_per_trial: Vec<Vec<(u64, u64)>>,
}

/// The config a session replays with: `other` if given, else the one attached to it.
pub fn session_config(s: &Session, other: Option<BenchConfig>) -> Result<BenchConfig, ReplayError> {
    if let Some(c) = other {
        return Ok(c);
    }
    attached_config(s, &[])
}

/// The config attached to a recording, with `overrides`; its `[bus] dbc` is the DBC attached
/// beside it (the file the bench read then, whatever became of it since).
pub fn attached_config(s: &Session, overrides: &[config::Override]) -> Result<BenchConfig, ReplayError> {
    let text = s
        .config_text
        .as_ref()
        .ok_or_else(|| ReplayError::NoConfig { path: s.source.clone() })?;
    let origin = format!("{} (attached bench-config.toml)", s.source);
    let dbc = s.dbc_text.clone();
    let source = s.source.clone();
    let loader = move |path: &str| -> Result<(String, String), String> {
        dbc.clone()
            .map(|t| (format!("{source} (attached {path})"), t))
            .ok_or_else(|| format!("the recording {source} has no DBC attached"))
    };
    config::parse_with(&origin, text, overrides, Some(&loader)).map_err(|source| ReplayError::Config {
        path: s.source.clone(),
        source,
    })
}

/// One of a session's inputs into `bench`, as the live loop gave it; returns the input's time.
pub fn feed(bench: &mut Bench, input: &Input, records: &mut Vec<Record>, send: &mut Vec<Frame>) -> u64 {
    match input {
        Input::Frame(f) => {
            bench.on_frame(f, records, send);
            f.t_ns
        }
        Input::Tick(t) => {
            bench.tick(*t, records, send);
            *t
        }
        Input::Ticks { first_ns, count } => {
            let mut t = *first_ns;
            for k in 0..*count {
                t = first_ns + k * TICK_NS;
                bench.tick(t, records, send);
            }
            t
        }
        Input::UavMass { t_ns, kg } => {
            // The first one is the mass the bench started with; record it like the bench did.
            bench.set_uav_mass(*t_ns, *kg, &mut Vec::new());
            *t_ns
        }
        // An outage as the live core saw it.
        Input::Bus { t_ns, up, detail } => {
            if *up {
                bench.bus_up(*t_ns, detail, records);
            } else {
                bench.bus_down(*t_ns, detail, records);
            }
            *t_ns
        }
    }
}

/// Runs the core on the session's inputs. Pure: no clock, no I/O.
pub fn replay(s: &Session, cfg: BenchConfig) -> Outcome {
    let mut bench = Bench::new(&cfg.launcher, &cfg.solver, &cfg.bench, cfg.bus.clone(), None);
    let mut records: Vec<Record> = Vec::with_capacity(64);
    let mut send: Vec<Frame> = Vec::with_capacity(8);
    let mut out = Outcome::default();
    let mut first = None;
    let mut last = 0;
    let mut lost_at_last_trial = 0;
    let mut gaps_after_ns = 0u64;
    for input in each(&s.inputs) {
        let t = feed(&mut bench, &input, &mut records, &mut send);
        if matches!(*input, Input::Frame(_)) {
            out.frames += 1;
        }
        first.get_or_insert(t);
        last = last.max(t);
        if bench.trials().len() > out.lost_frames_per_trial.len() {
            let lost = bench.counts().lost_frames;
            out.lost_frames_per_trial.push(lost - lost_at_last_trial);
            lost_at_last_trial = lost;
            let gaps: Vec<(u64, u64)> = bench.encoder_gaps().filter(|&(g, _)| g > gaps_after_ns).collect();
            gaps_after_ns = t;
            out.encoder_gaps_per_trial.push(gaps);
        }
        send.clear();
        for r in records.drain(..) {
            let (topic, _, value) = topics::message(&r);
            if COMPARED_TOPICS.contains(&topic) {
                let bytes = serde_json::to_vec(&value).expect("JSON serialises");
                let recorded = s.recorded.get(topic);
                out.produced
                    .entry(topic.to_string())
                    .or_default()
                    .push(recorded, &bytes);
            }
        }
    }
    out.trials = bench.trials().to_vec();
    out.counts = bench.counts();
    out.span_ns = (first.unwrap_or(0), last);
    out
}

/// One channel, recorded against replayed.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Comparison {
    pub topic: String,
    pub recorded: usize,
    pub replayed: usize,
    pub identical: bool,
    /// Index of the first message that differs (or that one side lacks).
    pub first_difference: Option<usize>,
}

/// Compares the replayed channels with the recorded ones.
/// Whether a recorded message equals a produced one once `null` members are dropped: recordings
/// made before unavailable values were left out carry them as `null`.
fn same_but_for_nulls(recorded: &[u8], produced: &[u8]) -> bool {
    if !recorded.windows(4).any(|w| w == b"null") {
        return false;
    }
    let Ok(mut v) = serde_json::from_slice::<serde_json::Value>(recorded) else {
        return false;
    };
    topics::strip_nulls(&mut v);
    serde_json::to_vec(&v).is_ok_and(|r| r == produced)
}

pub fn compare(s: &Session, o: &Outcome) -> Vec<Comparison> {
    let empty = Vec::new();
    COMPARED_TOPICS
        .iter()
        .map(|&topic| {
            let a = s.recorded.get(topic).unwrap_or(&empty);
            let b = o.produced.get(topic).copied().unwrap_or_default();
            let first_difference = b
                .first_difference
                .or((a.len() != b.count).then_some(a.len().min(b.count)));
            Comparison {
                topic: topic.to_string(),
                recorded: a.len(),
                replayed: b.count,
                identical: first_difference.is_none(),
                first_difference,
            }
        })
        .collect()
}
