//! When a periodic sensor's sample was taken, from its frames' receive timestamps and rolling
//! counters; and the checks on its frame stream. Used for the encoders, the cylinder pressure,
//! the UAV's IMU and the AMBIENT frame, so every comparison runs on the same kind of sample times.
//!
//! **Sample times.** A grid of one nominal period per counter step, plus an offset that follows
//! the *lower envelope* of the kernel receive timestamps (a sample cannot arrive before it was
//! taken, and the least-delayed frames show when it was). The envelope takes an earlier arrival
//! at once and relaxes upwards by 50 ppm of a period per frame; the offset slews towards it by
//! the same (at once while the slider is at rest, faster for large errors), so consecutive
//! sample times differ from the nominal period by nanoseconds, not by the delivery jitter. This
//! matters: a sender or adapter that stalls and then delivers its backlog in a burst stamps
//! those frames within microseconds of each other. For an encoder, 0.1 ms of clock error is
//! 2.7 mm of position at 27 m/s, a hundred times its noise; for the pressure, a backlog dated
//! at its arrival would drive the pressure-fed twin through the stall with the pressure from
//! before it. A crystal off by up to 50 ppm is followed. After a long silence with a counter gap
//! (more than 20 periods per counter step), or more than a second even with consecutive
//! counters, the grid restarts at the arrival time.
//!
//! **Checks.** Rolling-counter gaps (lost frames, counter wrap included), repeated counters
//! (duplicates, dropped), timestamps going back (out-of-order, dropped), and silence for three
//! periods (stale sensor, [`SampleClock::stale`]).
//!
//! **What the counter cannot resolve.** Its 4 bits give the steps modulo 16, and the arrival
//! bounds them (a sample cannot arrive before it was taken). Where both readings fit — a gap
//! with time for 16 more steps before the arrival, a near-16 gap inside a burst — or where the
//! dates are seen to have lost count (samples staying whole periods before their arrivals once
//! the frames come at their own pace, or running ahead of them), the frame's sample time is
//! [`Unresolved`]: the bench then does not judge what rests on that stretch. A counter of
//! other width (a launcher's own DBC) counts modulo its own range the same way.
//!
//! **Without a counter** (a bought sensor often has none) the steps come from the time alone:
//! the periods between the grid and the arrival, less the envelope's offset, rounded, at least
//! one (a sensor sends one frame per period). Delivery jitter below half a period is filtered as
//! above. After a silence of three periods or more (up to 100 ms) the frame
//! is the next sample of a delayed backlog or the first after lost ones: where the sample tells
//! them apart (the estimator's `misfit`, or a date that would make it a jump), it decides;
//! otherwise it is taken as delayed, and a burst after it confirms that, while a frame at its
//! own pace leaves it [`Unresolved::Delay`], ambiguous by the silence. Frames coming faster than
//! the period where the grid is already at their arrival cannot be dated by time alone: the
//! clock restarts at the arrival, [`Unresolved::Burst`], and the frames the silence before was
//! counted as losing are taken back. Each unresolved frame says how far its date may be off
//! ([`SampleClock::ambiguity_ns`]); the bench makes a value uncertainty of it.
//!
//! **Period.** The map's `period_s`, else the DBC's cycle time; with neither, the clock dates
//! frames by arrival until it has seen [`LEARN_INTERVALS`] intervals and takes their median.

/// A frame later than this many periods (per counter step) restarts the sample clock at its
/// arrival (a sensor coming back after a dropout); anything sooner is taken as a delivery delay
/// (a backlog sent late), whose samples still belong to their own periods.
const RESYNC_PERIODS: u64 = 20;
/// Consecutive counters this late are still taken as a backlog; later, the grid restarts.
const RESYNC_BACKLOG_NS: u64 = 1_000_000_000;

/// The arrival envelope relaxes, and the applied offset slews, by 1/SLEW_DIVISOR of a period
/// per frame: 50 ppm, more than a sensor crystal drifts, far less than delivery jitter.
const SLEW_DIVISOR: i64 = 20_000;

/// A counter this close behind the last one (1..=3 steps) whose forward reading would date the
/// frame after its own arrival is a frame from the past, delivered out of order.
const REORDER_DEPTH: u64 = 3;

/// Samples dated this many periods before their arrival while frames come at their own pace
/// (not in a burst) and the lag does not shrink, for [`LAGGING_FRAMES`] frames running, mean
/// the grid lost periods it cannot count (a counter that wrapped, a sensor that stopped
/// counting in a dropout): the clock restarts at the arrivals. Far above any delivery jitter,
/// half the 16 periods of a wrap; 50 frames, because a sender catching up on a backlog while
/// its machine preempts it (the emulated machine's virtual launcher: 3 frames were seen) also
/// lags at nearly its own pace for a while, where a grid that lost count lags for good.
const LAG_RESYNC_PERIODS: u64 = 8;
const LAGGING_FRAMES: u32 = 50;

/// Without a counter, a silence up to this long may be a delayed backlog (the emulated
/// machine's stalls reach 60 ms); longer, the sensor is back from a dropout.
const COUNTERLESS_BACKLOG_NS: u64 = 100_000_000;

/// Without a counter, after a silence: the sample decides which period it is from when the
/// best fit is this many times better than any other.
const DECIDED_RATIO: f64 = 4.0;

/// Intervals a clock without a known period measures before it takes their median as the period.
pub const LEARN_INTERVALS: usize = 9;

/// What happened to one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameCheck {
    Ok,
    /// `lost` frames are missing before this one (counter gap).
    Gap {
        lost: u8,
    },
    Duplicate,
    OutOfOrder,
}

/// Why a frame's sample time is not resolved by its counter ([`SampleClock::unresolved`]): the
/// frame is taken, but the samples around it may be dated whole counter cycles off, and a
/// measurement that depends on this stretch is invalid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unresolved {
    /// A counter gap with time enough before the arrival for 16 more steps: the counter may
    /// have wrapped (a backlog longer than 16 periods with frames lost in it).
    Wrap,
    /// A gap of nearly 16 steps inside a burst: frames lost, or one frame from the past.
    Reorder,
    /// A counter gap after a silence so long that the grid restarted at the arrival.
    Silence,
    /// The clock's dates had drifted whole periods from the arrivals (lagging behind them at
    /// the frames' own pace, or ahead of them) and it restarted at the arrival.
    Resync,
    /// Without a counter: frames came faster than the sensor's period, a delayed backlog whose
    /// samples the timestamps cannot date.
    Burst,
    /// Without a counter: the frame after a silence was taken as the next sample of a delayed
    /// backlog, and no burst followed to confirm it: it may have been the first after lost
    /// ones (said on the frame after it; nothing moved to tell them apart).
    Delay,
}

impl Unresolved {
    pub fn describe(self) -> &'static str {
        match self {
            Unresolved::Wrap => "a gap longer than the rolling counter can count (it may have wrapped)",
            Unresolved::Reorder => {
                "a gap of nearly a whole counter cycle inside a burst (lost frames or a reordered one)"
            }
            Unresolved::Silence => "a silence with frames lost, longer than the counter can date",
            Unresolved::Resync => {
                "the samples' dates had drifted whole periods from their arrivals (uncounted lost periods)"
            }
            Unresolved::Burst => {
                "frames came faster than the sensor's period (a delayed backlog), and there is no counter to date them"
            }
            Unresolved::Delay => {
                "the frame after a silence, taken as delayed, may have been the first after lost ones (no counter, no burst after it, and nothing moved to tell)"
            }
        }
    }
}

impl FrameCheck {
    /// Whether the frame's sample is used (duplicates and out-of-order frames are dropped).
    pub fn taken(self) -> bool {
        matches!(self, FrameCheck::Ok | FrameCheck::Gap { .. })
    }
}

/// One sensor's sample clock and stream checks.
#[derive(Debug, Clone)]
pub struct SampleClock {
    period_ns: u64,
    /// The rolling counter's range (16 for 4 bits); None: no counter, dated by time alone.
    modulus: Option<u64>,
    /// Intervals seen while the period is being learned (`period_ns` 0).
    learning: Vec<u64>,
    /// Frames the last time-detected gap counted as lost (taken back if a burst follows).
    last_gap_lost: u64,
    /// Without a counter: the delivery lateness seen lately (decaying maximum).
    late_ns: i64,
    /// Sample time of the last frame taken, and its arrival time.
    last_t_ns: Option<u64>,
    last_arrival_ns: Option<u64>,
    last_counter: Option<u16>,
    /// The sensor's grid: the last sample's nominal time (counter steps × period).
    grid_ns: u64,
    /// Lower envelope of (arrival − grid), and the offset applied to the grid.
    envelope_ns: i64,
    offset_ns: i64,
    /// Frames running dated far before their arrival at the frames' own pace.
    lagging: u32,
    /// The lag (arrival − sample time) of the last frame, to tell a backlog being caught up
    /// from a grid that lost count.
    last_lag_ns: u64,
    /// Why the last frame taken is not dated by its counter (None: it is).
    unresolved_why: Option<Unresolved>,
    /// How far the last frame's true sample time may be from the one given (0: resolved).
    ambiguity_ns: u64,
    /// The last frame, after a silence, was taken as delayed without the sample deciding
    /// (the next one is dated by its time again)...
    guessed_delay: bool,
    /// ...and the periods it may be off by if it was not (confirmed by a burst next).
    provisional_ns: u64,
    pub lost_frames: u64,
    pub duplicates: u64,
    pub out_of_order: u64,
    /// Frames whose sample time the counter could not resolve.
    pub unresolved: u64,
}

impl SampleClock {
    /// A clock for a sensor with a 4-bit rolling counter (the built-in contract's).
    pub fn new(period_ns: u64) -> Self {
        Self::with_counter(Some(period_ns), Some(16))
    }

    /// A clock of `period_ns` (None: learned from the stream) and a counter counting through
    /// `modulus` values (None: no counter).
    pub fn with_counter(period_ns: Option<u64>, modulus: Option<u32>) -> Self {
        SampleClock {
            period_ns: period_ns.unwrap_or(0),
            modulus: modulus.map(|m| m.max(2) as u64),
            learning: Vec::new(),
            last_gap_lost: 0,
            late_ns: 0,
            last_t_ns: None,
            last_arrival_ns: None,
            last_counter: None,
            grid_ns: 0,
            envelope_ns: 0,
            offset_ns: 0,
            lagging: 0,
            last_lag_ns: 0,
            unresolved_why: None,
            ambiguity_ns: 0,
            guessed_delay: false,
            provisional_ns: 0,
            lost_frames: 0,
            duplicates: 0,
            out_of_order: 0,
            unresolved: 0,
        }
    }

    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// Sample time of the last frame taken.
    pub fn last_t_ns(&self) -> Option<u64> {
        self.last_t_ns
    }

    /// Kernel timestamp of the last frame taken.
    pub fn last_arrival_ns(&self) -> Option<u64> {
        self.last_arrival_ns
    }

    /// Why the last frame taken is not resolved by its counter, if it is not.
    pub fn unresolved(&self) -> Option<Unresolved> {
        self.unresolved_why
    }

    /// How far the last frame's true sample time may be from the one given: 0 when it is
    /// resolved, else the span of dates it could have (whole periods, or a silence).
    pub fn ambiguity_ns(&self) -> u64 {
        self.ambiguity_ns
    }

    /// True when no frame came for three periods by `now_ns` (never while the period is
    /// still being learned).
    pub fn stale(&self, now_ns: u64) -> bool {
        // By arrival: a frame delivered late but on its grid was still heard.
        self.period_ns > 0
            && self
                .last_arrival_ns
                .is_some_and(|t| now_ns.saturating_sub(t) > 3 * self.period_ns)
    }

    /// Whether the sensor has a rolling counter.
    pub fn counted(&self) -> bool {
        self.modulus.is_some()
    }

    /// One frame that arrived at `arrival_ns` with `counter`: its check, and the time its sample
    /// was taken (None when the frame is dropped). `at_rest`: nothing moves, so the sample times
    /// do not matter for the estimates and the clock may jump to the arrivals at once.
    ///
    /// The counter gives the steps modulo 16; the arrival bounds them, since a sample cannot
    /// arrive before it was taken. A gap whose 16-more reading also fits before the arrival, or
    /// a near-16 gap inside a burst, is unresolved ([`SampleClock::unresolved`]); a step that would date the
    /// frame after its arrival is a frame from the past (reordered: dropped) or a counter that
    /// jumped (dated by its arrival on the grid). Consecutive counters after a silence are a
    /// backlog (a stalled sender's), as before; if they were a wrap, the samples after the burst
    /// stay dated whole periods before their arrivals, and the clock restarts there, unresolved.
    pub fn take(&mut self, arrival_ns: u64, counter: Option<u32>, at_rest: bool) -> (FrameCheck, Option<u64>) {
        self.take_fitting(arrival_ns, counter, at_rest, &|_| 0.0)
    }

    /// [`SampleClock::take`], where a frame without a counter whose arrival fits two step
    /// counts about as well (late by about half a period, or on time after a lost frame) is
    /// dated at the one whose sample time `misfit` finds the lower (an estimator: how far the
    /// measured position is from the one predicted then). A moving slider tells them apart by
    /// a whole period of travel.
    pub fn take_fitting(
        &mut self,
        arrival_ns: u64,
        counter: Option<u32>,
        at_rest: bool,
        misfit: &dyn Fn(u64) -> f64,
    ) -> (FrameCheck, Option<u64>) {
        self.take_judged(arrival_ns, counter, at_rest, misfit, &|_| false)
    }

    /// [`SampleClock::take_fitting`], where `jumps` says whether the sample dated at a time
    /// would be a jump from the estimate (no motion could have put it there): after a silence
    /// without a counter, a delayed backlog that would make it one is not taken (a slider
    /// released during the silence has moved further than one period allows).
    pub fn take_judged(
        &mut self,
        arrival_ns: u64,
        counter: Option<u32>,
        at_rest: bool,
        misfit: &dyn Fn(u64) -> f64,
        jumps: &dyn Fn(u64) -> bool,
    ) -> (FrameCheck, Option<u64>) {
        if self.period_ns == 0 {
            return self.learn(arrival_ns);
        }
        let (Some(m), Some(counter)) = (self.modulus, counter) else {
            return self.take_timed(arrival_ns, at_rest, misfit, jumps);
        };
        let p = self.period_ns;
        // Kept in range so the step arithmetic cannot underflow.
        let counter = (counter as u64 % m) as u16;
        let d = match (self.last_arrival_ns, self.last_counter) {
            (Some(t), _) if arrival_ns < t => {
                self.out_of_order += 1;
                return (FrameCheck::OutOfOrder, None);
            }
            (_, Some(c)) if c == counter => {
                self.duplicates += 1;
                return (FrameCheck::Duplicate, None);
            }
            (_, Some(c)) => (counter as u64 + m - c as u64) % m,
            _ => 0,
        };
        self.unresolved_why = None;
        self.ambiguity_ns = 0;
        let (Some(t0), Some(last_arrival)) = (self.last_t_ns, self.last_arrival_ns) else {
            self.restart(arrival_ns, arrival_ns, counter);
            return (FrameCheck::Ok, Some(arrival_ns));
        };
        let lost = (d - 1).min(u8::MAX as u64) as u8;
        let check = if d == 1 {
            FrameCheck::Ok
        } else {
            FrameCheck::Gap { lost }
        };
        // Consecutive counters that come late are a delivery delay (a backlog), however
        // late; a counter gap after a long silence is a sensor back from a dropout.
        let backlog = arrival_ns <= self.grid_ns + (RESYNC_PERIODS + 1) * d * p
            || (d == 1 && arrival_ns <= self.grid_ns + RESYNC_BACKLOG_NS);
        if !backlog {
            self.lost_frames += lost as u64;
            if d >= 2 {
                self.mark(Unresolved::Silence, d.min(m) * p);
            }
            self.restart(arrival_ns, arrival_ns, counter);
            return (check, Some(arrival_ns));
        }
        let arrival = arrival_ns as i64;
        let dated = |s: u64| self.grid_ns as i64 + (s * p) as i64 + self.offset_ns;
        let mut steps = d;
        if dated(d) > arrival + p as i64 / 2 {
            // The counter is ahead of the time: a frame from the past, or a counter that jumped.
            if d >= m - REORDER_DEPTH {
                self.out_of_order += 1;
                return (FrameCheck::OutOfOrder, None);
            }
            let fit = (arrival + p as i64 / 2 - self.grid_ns as i64 - self.offset_ns) / p as i64;
            if fit < 1 {
                // Not even one period after the last sample: the grid is wrong (a backlog taken
                // for a sensor back from a dropout, timestamps that stand still). Dated at the
                // arrival rather than ever further ahead of it.
                self.mark(Unresolved::Resync, arrival_ns.saturating_sub(t0));
                self.lost_frames += lost as u64;
                let sample_t = arrival_ns.max(t0 + 1);
                self.restart(arrival_ns, sample_t, counter);
                return (check, Some(sample_t));
            }
            steps = (fit as u64).min(d);
        }
        if d >= 2 && dated(d + m) <= arrival + p as i64 {
            self.mark(Unresolved::Wrap, m * p);
        } else if d >= m - REORDER_DEPTH && arrival - dated(d) >= 2 * p as i64 {
            self.mark(Unresolved::Reorder, m * p);
        }
        self.lost_frames += lost as u64;
        let sample_t = self.step_grid(steps, arrival, at_rest, t0);
        // Dated whole periods before the arrival at the frames' own pace (not in a burst), or
        // after the arrival: the grid has lost count.
        // A sender catching up on its backlog a few frames per tick (the emulated machine's
        // virtual launcher does) also comes at about its own pace with its samples far behind,
        // but the lag shrinks frame by frame; a grid that lost count lags by the same amount.
        let own_pace = arrival_ns - last_arrival >= p / 2;
        let lag = arrival_ns.saturating_sub(sample_t);
        let catching_up = lag + p / 4 <= self.last_lag_ns;
        self.last_lag_ns = lag;
        let lagging = own_pace && !catching_up && lag > LAG_RESYNC_PERIODS * p;
        self.lagging = if lagging { self.lagging + 1 } else { 0 };
        if self.lagging >= LAGGING_FRAMES || sample_t > arrival_ns + 2 * p {
            self.mark(Unresolved::Resync, sample_t.abs_diff(arrival_ns));
            let sample_t = arrival_ns.max(t0 + 1);
            self.restart(arrival_ns, sample_t, counter);
            return (check, Some(sample_t));
        }
        self.last_t_ns = Some(sample_t);
        self.last_arrival_ns = Some(arrival_ns);
        self.last_counter = Some(counter);
        (check, Some(sample_t))
    }

    /// A frame of a sensor whose period is not known yet: dated by its arrival, its interval
    /// kept; after [`LEARN_INTERVALS`] of them the period is their median.
    fn learn(&mut self, arrival_ns: u64) -> (FrameCheck, Option<u64>) {
        if let Some(t) = self.last_arrival_ns {
            if arrival_ns < t {
                self.out_of_order += 1;
                return (FrameCheck::OutOfOrder, None);
            }
            if arrival_ns > t {
                self.learning.push(arrival_ns - t);
            }
        }
        let sample = self.last_t_ns.map_or(arrival_ns, |t0| arrival_ns.max(t0 + 1));
        self.unresolved_why = None;
        self.ambiguity_ns = 0;
        self.last_t_ns = Some(sample);
        self.last_arrival_ns = Some(arrival_ns);
        if self.learning.len() >= LEARN_INTERVALS {
            self.learning.sort_unstable();
            self.period_ns = self.learning[self.learning.len() / 2].max(1);
            self.learning = Vec::new();
            self.restart(arrival_ns, sample, 0);
        }
        (FrameCheck::Ok, Some(sample))
    }

    /// A frame of a sensor without a counter: its steps from the time since the last sample
    /// (see the module's docs).
    fn take_timed(
        &mut self,
        arrival_ns: u64,
        at_rest: bool,
        misfit: &dyn Fn(u64) -> f64,
        jumps: &dyn Fn(u64) -> bool,
    ) -> (FrameCheck, Option<u64>) {
        let p = self.period_ns as i64;
        if self.last_arrival_ns.is_some_and(|t| arrival_ns < t) {
            self.out_of_order += 1;
            return (FrameCheck::OutOfOrder, None);
        }
        self.unresolved_why = None;
        self.ambiguity_ns = 0;
        let Some(t0) = self.last_t_ns else {
            self.restart(arrival_ns, arrival_ns, 0);
            return (FrameCheck::Ok, Some(arrival_ns));
        };
        let arrival = arrival_ns as i64;
        let since = arrival - self.grid_ns as i64 - self.offset_ns;
        // Rounded towards fewer steps by the delivery lateness seen lately (up to 0.45 of a
        // period): a frame that late is jitter, not a lost frame before it.
        let bias = self.late_ns.min(p * 45 / 100);
        let mut steps = ((since - bias + p / 2) / p).max(1) as u64;
        let at = |k: u64| ((self.grid_ns + k * p as u64) as i64 + self.offset_ns).max(0) as u64;
        let fits = |k: u64| k >= 1 && at(k) <= arrival_ns + p as u64 / 2;
        let in_burst = self.last_arrival_ns.is_some_and(|t| arrival_ns < t + p as u64 / 2);
        let guessed = std::mem::take(&mut self.guessed_delay);
        // The last frame was taken as delayed, not yet confirmed: a burst now confirms it (a
        // stalled sender's backlog); a frame at its own pace leaves it possibly the first
        // after lost ones, dated up to that many periods early.
        let provisional = std::mem::take(&mut self.provisional_ns);
        let ambiguity = if in_burst { 0 } else { provisional };
        let silence = steps >= 3 && !guessed && steps * p as u64 <= COUNTERLESS_BACKLOG_NS;
        // A silence up to COUNTERLESS_BACKLOG_NS keeps the grid's phase (the sender's own),
        // whichever way it is read: a frame after it delivered late is not dated late.
        let on_grid = (in_burst || silence) && fits(1);
        if on_grid {
            // After a silence, or inside a burst: the frame is the next sample of a delayed
            // backlog (a stalled sender's) or the first after lost ones (dated by its time, within
            // two periods). Where the sample tells the two apart (a moving slider: the silence's
            // travel), it decides; otherwise (at rest) it is taken as delayed, dated one period
            // on, until the next frame says whether it was (see `provisional`).
            let near = (steps.saturating_sub(2).max(2)..=steps + 2)
                .filter(|&k| fits(k))
                .min_by(|&a, &b| misfit(at(a)).total_cmp(&misfit(at(b))));
            let delayed = misfit(at(1));
            match near {
                Some(k) if delayed > DECIDED_RATIO * misfit(at(k)) && delayed > 0.0 => steps = k,
                Some(k) if misfit(at(k)) > DECIDED_RATIO * delayed && misfit(at(k)) > 0.0 => steps = 1,
                _ if in_burst => steps = 1,
                // Dated one period on it would be a jump: it was not delayed (the sender lost
                // them), and its time dates it, as any frame after lost ones.
                Some(k) if jumps(at(1)) => steps = if jumps(at(steps)) { k } else { steps },
                _ => {
                    self.provisional_ns = (steps - 1) * p as u64;
                    self.guessed_delay = true;
                    steps = 1;
                }
            }
        } else if !at_rest {
            // A sender late by a period or more reads as a lost frame, and one a period early
            // after it as a burst: time alone cannot tell. While the slider moves, the sample
            // itself decides, within two periods either way (never dated after its arrival).
            let best = (steps.saturating_sub(2)..=steps + 2)
                .filter(|&k| fits(k))
                .min_by(|&a, &b| misfit(at(a)).total_cmp(&misfit(at(b))));
            if let Some(k) = best.filter(|&k| misfit(at(k)) < misfit(at(steps))) {
                steps = k;
            }
        }
        let lost = steps - 1;
        let check = if lost == 0 {
            FrameCheck::Ok
        } else {
            FrameCheck::Gap {
                lost: lost.min(u8::MAX as u64) as u8,
            }
        };
        self.lost_frames += lost;
        if steps > RESYNC_PERIODS && !on_grid {
            // A sensor back after a silence: its first frame is dated by its arrival.
            self.last_gap_lost = lost;
            self.restart(arrival_ns, arrival_ns.max(t0 + 1), 0);
            return (check, self.last_t_ns);
        }
        let sample_t = self.step_grid(steps, arrival, at_rest, t0);
        if ambiguity > 0 {
            self.mark(Unresolved::Delay, ambiguity);
        }
        // Lateness beyond the envelope: a decaying maximum (halved every ~700 frames). A
        // backlog's is the stall's, not the delivery's.
        let late = arrival - sample_t as i64;
        if !in_burst {
            self.late_ns = (self.late_ns - self.late_ns / 1024).max(late.max(0));
        }
        if sample_t > arrival_ns + p as u64 / 2 {
            // Faster than the sensor's period: the silence before was a delay, not a loss.
            let silence = (self.last_gap_lost + lost + 1) * p as u64;
            self.lost_frames = self.lost_frames.saturating_sub(self.last_gap_lost + lost);
            self.last_gap_lost = 0;
            self.mark(Unresolved::Burst, silence);
            let sample_t = arrival_ns.max(t0 + 1);
            self.restart(arrival_ns, sample_t, 0);
            return (FrameCheck::Ok, Some(sample_t));
        }
        if lost > 0 {
            self.last_gap_lost = lost;
        }
        self.last_t_ns = Some(sample_t);
        self.last_arrival_ns = Some(arrival_ns);
        (check, Some(sample_t))
    }

    /// The grid `steps` periods on, the envelope and the offset after a frame that arrived at
    /// `arrival` (see the module's docs), and the sample time it gives (after `t0`, the last).
    fn step_grid(&mut self, steps: u64, arrival: i64, at_rest: bool, t0: u64) -> u64 {
        self.grid_ns += steps * self.period_ns;
        let lead = arrival - self.grid_ns as i64;
        self.envelope_ns = (self.envelope_ns + self.relax_ns()).min(lead);
        let gap = self.envelope_ns - self.offset_ns;
        let slew = if at_rest {
            gap.abs()
        } else {
            self.relax_ns().max(gap.abs() / 256)
        };
        self.offset_ns += gap.clamp(-slew, slew);
        ((self.grid_ns as i64 + self.offset_ns).max(0) as u64).max(t0 + 1)
    }

    /// The last frame is not dated by its counter (or, without one, by its time): `why`, and
    /// how far its true sample time may be from the one given (`ambiguity_ns`).
    fn mark(&mut self, why: Unresolved, ambiguity_ns: u64) {
        self.unresolved += 1;
        self.unresolved_why = Some(why);
        self.ambiguity_ns = ambiguity_ns;
    }

    /// A new grid at `arrival_ns` (the last sample dated `sample_ns`): the first frame, a sensor
    /// back after a long silence, or a clock that lost count.
    fn restart(&mut self, arrival_ns: u64, sample_ns: u64, counter: u16) {
        self.grid_ns = arrival_ns;
        self.envelope_ns = 0;
        self.offset_ns = 0;
        self.lagging = 0;
        self.last_lag_ns = 0;
        self.last_t_ns = Some(sample_ns);
        self.last_arrival_ns = Some(arrival_ns);
        self.last_counter = Some(counter);
    }

    /// 50 ppm of a period: the envelope's relaxation and the offset's slew per frame.
    fn relax_ns(&self) -> i64 {
        self.period_ns as i64 / SLEW_DIVISOR
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counter_gaps_duplicates_out_of_order_and_stale() {
        let mut c = SampleClock::new(1_000_000);
        assert_eq!(c.take(1_000_000, Some(14), true).0, FrameCheck::Ok);
        assert_eq!(c.take(2_000_000, Some(15), true).0, FrameCheck::Ok);
        assert_eq!(c.take(3_000_000, Some(0), true).0, FrameCheck::Ok, "wrap");
        assert_eq!(c.take(6_000_000, Some(3), true).0, FrameCheck::Gap { lost: 2 });
        assert_eq!(c.take(6_500_000, Some(3), true), (FrameCheck::Duplicate, None));
        assert_eq!(c.take(5_000_000, Some(4), true), (FrameCheck::OutOfOrder, None));
        assert_eq!((c.lost_frames, c.duplicates, c.out_of_order), (2, 1, 1));
        assert!(!c.stale(8_000_000));
        assert!(c.stale(9_500_000), "silent for more than 3 periods");
    }

    #[test]
    fn a_backlog_delivered_in_a_burst_keeps_its_sample_times() {
        let mut c = SampleClock::new(1_000_000);
        let mut counter = 0u8;
        let mut next = |c: &mut SampleClock, arrival: u64| {
            counter = (counter + 1) % 16;
            c.take(arrival, Some(counter as u32), false).1.unwrap()
        };
        // On time (100 µs of latency), then a 30 ms stall whose backlog lands within 30 µs.
        let mut last = 0;
        for k in 1..=100u64 {
            last = next(&mut c, k * 1_000_000 + 100_000);
        }
        let burst: Vec<u64> = (0..30u64).map(|j| next(&mut c, 131_000_000 + j * 1_000)).collect();
        for (j, &t) in burst.iter().enumerate() {
            let due = last + (j as u64 + 1) * 1_000_000;
            // Off by no more than the 50 ppm slew per frame, not by the 30 ms of the stall.
            assert!(
                t.abs_diff(due) <= 50 * (j as u64 + 1),
                "sample {j} dated {t}, taken {due}"
            );
        }
    }

    #[test]
    fn a_sensor_back_after_a_dropout_restarts_its_grid() {
        let mut c = SampleClock::new(1_000_000);
        c.take(1_000_000, Some(1), false);
        // 100 ms of silence, 3 counter steps: a dropout, not a backlog.
        assert_eq!(
            c.take(101_000_000, Some(4), false),
            (FrameCheck::Gap { lost: 2 }, Some(101_000_000))
        );
    }

    /// Frames of one sensor, sampled every period, delivered as `deliver` says: its true sample
    /// time and the clock's, and whether the clock said it could not resolve it.
    fn feed(deliver: &[(u64, u64)]) -> Vec<(u64, Option<u64>, bool)> {
        // (true sample index, arrival)
        let mut c = SampleClock::new(1_000_000);
        // Dropped frames (duplicates, out of order) are left out.
        deliver
            .iter()
            .filter_map(|&(k, arrival)| {
                let (_, t) = c.take(arrival, Some((k % 16) as u32), false);
                t.map(|t| (k * 1_000_000, Some(t), c.unresolved().is_some()))
            })
            .collect()
    }

    #[test]
    fn a_backlog_of_17_to_40_periods_with_frames_lost_is_unresolved_not_aliased() {
        for backlog in 17..=40u64 {
            for lost in 1..backlog - 1 {
                // On time until sample 100, then a stall: the backlog arrives at once, but frames
                // 101..101+lost never do (the sender dropped them), then it is on time again.
                let mut d: Vec<(u64, u64)> = (1..=100).map(|k| (k, k * 1_000_000 + 100_000)).collect();
                let burst_at = (100 + backlog) * 1_000_000 + 200_000;
                d.extend((101 + lost..=100 + backlog).map(|k| (k, burst_at + (k - 100) * 1_000)));
                d.extend((101 + backlog..=260).map(|k| (k, k * 1_000_000 + 100_000)));
                let out = feed(&d);
                let unresolved_at = out.iter().position(|o| o.2);
                for (i, &(truth, t, _)) in out.iter().enumerate() {
                    let err = t.unwrap().abs_diff(truth);
                    // Every sample dated more than half a period off comes with the clock saying
                    // so, at most a burst and LAGGING_FRAMES steady frames after it.
                    if err > 500_000 {
                        assert!(
                            unresolved_at.is_some_and(|u| u <= i + LAGGING_FRAMES as usize + backlog as usize),
                            "backlog {backlog}, lost {lost}: sample {i} {err} ns off, unresolved at {unresolved_at:?}"
                        );
                    }
                }
                let d = (lost + 1) % 16;
                if d >= 2 && backlog + 1 >= d + 16 {
                    // Time enough for 16 more steps: said at the gap itself.
                    assert_eq!(unresolved_at, Some(100), "backlog {backlog}, lost {lost}");
                }
            }
        }
    }

    #[test]
    fn a_backlog_caught_up_a_few_frames_per_tick_is_not_a_lost_count() {
        // On time, then a 40 ms stall; the sender catches up two frames a millisecond, its
        // machine preempting it between them (arrivals 0.6 ms apart): late, nearly at its own
        // pace, but catching up, and every sample is dated right.
        let mut d: Vec<(u64, u64)> = (1..=100).map(|k| (k, k * 1_000_000 + 100_000)).collect();
        let mut arrival = 140_100_000;
        for k in 101..=180u64 {
            let due = k * 1_000_000 + 100_000;
            arrival = (arrival + 600_000).max(due);
            d.push((k, arrival));
        }
        let out = feed(&d);
        assert!(
            out.iter().all(|o| !o.2),
            "marked unresolved: {:?}",
            out.iter().position(|o| o.2)
        );
    }

    #[test]
    fn a_frame_from_the_past_is_dropped_not_taken_as_fifteen_lost() {
        let mut c = SampleClock::new(1_000_000);
        for k in 1..=10u64 {
            c.take(k * 1_000_000 + 50_000, Some(k as u32), false);
        }
        // Frame 11 is held back behind 12 (at their own pace).
        assert_eq!(c.take(12_050_000, Some(12), false).0, FrameCheck::Gap { lost: 1 });
        assert_eq!(c.take(12_060_000, Some(11), false), (FrameCheck::OutOfOrder, None));
        assert_eq!(c.take(13_050_000, Some(13), false).1, Some(13_050_000));
        assert!(c.unresolved().is_none());
    }

    #[test]
    fn consecutive_counters_after_a_wrap_are_resynced_after_the_burst() {
        // Exactly 16 frames lost in a stall: the counter cannot see it; the lag afterwards does.
        let mut d: Vec<(u64, u64)> = (1..=50).map(|k| (k, k * 1_000_000 + 100_000)).collect();
        d.extend((67..=80).map(|k| (k, 80_200_000 + k * 1_000)));
        d.extend((81..=200).map(|k| (k, k * 1_000_000 + 100_000)));
        let out = feed(&d);
        let u = out.iter().position(|o| o.2).expect("resynced");
        assert!(u <= 50 + 14 + LAGGING_FRAMES as usize, "resynced at frame {u}");
        let (truth, t, _) = *out.last().unwrap();
        assert!(t.unwrap().abs_diff(truth) < 200_000, "dated right again");
    }

    proptest::proptest! {
        /// In-order, lossless delivery with any latency up to 0.4 ms and stalls up to 100 ms whose
        /// backlog arrives at once: every sample dated within 0.1 ms, nothing unresolved.
        #[test]
        fn lossless_bursts_keep_their_sample_times(
            seed in 1u64..u64::MAX,
            stalls in proptest::collection::vec((20u64..400, 1u64..100), 0..4),
        ) {
            let mut rng = seed;
            let mut jitter = || { rng ^= rng << 13; rng ^= rng >> 7; rng ^= rng << 17; rng % 400_000 };
            let mut last = 0;
            let d: Vec<(u64, u64)> = (1..=500u64).map(|k| {
                let due = k * 1_000_000;
                let stalled_until = stalls.iter().find(|&&(s, len)| (s..s + len).contains(&k)).map(|&(s, len)| (s + len) * 1_000_000);
                let a = stalled_until.unwrap_or(due + jitter()).max(last + 1_000);
                last = a;
                (k, a)
            }).collect();
            for (truth, t, unresolved) in feed(&d) {
                proptest::prop_assert!(!unresolved);
                proptest::prop_assert!(t.unwrap().abs_diff(truth) < 500_000, "{} vs {truth}", t.unwrap());
            }
        }

        /// Any losses inside and outside stalls: a sample dated whole periods off is never far
        /// from the clock saying it could not resolve it.
        #[test]
        fn misdated_samples_are_always_said(
            seed in 1u64..u64::MAX,
            stalls in proptest::collection::vec((20u64..400, 1u64..100), 0..4),
            loss in 0.0f64..0.3,
        ) {
            let mut rng = seed;
            let mut u = move || { rng ^= rng << 13; rng ^= rng >> 7; rng ^= rng << 17; (rng >> 11) as f64 / (1u64 << 53) as f64 };
            let mut last = 0;
            let mut d = Vec::new();
            for k in 1..=500u64 {
                let due = k * 1_000_000;
                let stalled_until = stalls.iter().find(|&&(s, len)| (s..s + len).contains(&k)).map(|&(s, len)| (s + len) * 1_000_000);
                let a = stalled_until.unwrap_or(due + (u() * 400_000.0) as u64).max(last + 1_000);
                last = a;
                if u() < loss {
                    continue;
                }
                d.push((k, a));
            }
            let out = feed(&d);
            let flags: Vec<usize> = out.iter().enumerate().filter(|o| o.1 .2).map(|o| o.0).collect();
            for (i, &(truth, t, _)) in out.iter().enumerate() {
                // Whole periods off (the delivery jitter alone moves a date by up to 0.4 ms).
                if t.unwrap().abs_diff(truth) > 650_000 {
                    proptest::prop_assert!(
                        flags.iter().any(|&f| f <= i + 110 && i <= f + 110),
                        "sample {i} misdated by {} ns, unresolved at {flags:?}", t.unwrap().abs_diff(truth)
                    );
                }
            }
        }
    }

    /// A 2 ms sensor without a counter, frames late by up to 0.8 ms at random.
    fn jittered(c: &mut SampleClock, from: u64, n: u64, seed: &mut u64) -> Vec<u64> {
        (from..from + n)
            .map(|k| {
                *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                let late = (*seed >> 33) % 800_000;
                c.take(k * 2_000_000 + late, None, false).1.unwrap()
            })
            .collect()
    }

    #[test]
    fn without_a_counter_jitter_is_filtered_and_a_lost_frame_is_found_by_time() {
        let mut c = SampleClock::with_counter(Some(2_000_000), None);
        let mut seed = 7;
        let t = jittered(&mut c, 1, 400, &mut seed);
        let steps: Vec<u64> = t.windows(2).map(|w| w[1] - w[0]).collect();
        assert!(
            steps[200..].iter().all(|&d| d.abs_diff(2_000_000) < 20_000),
            "{:?}",
            &steps[200..210]
        );
        assert_eq!((c.lost_frames, c.unresolved), (0, 0));
        // Frame 401 is lost: the next one, on time, is a gap of one.
        assert_eq!(
            c.take(402 * 2_000_000 + 100_000, None, false).0,
            FrameCheck::Gap { lost: 1 }
        );
        assert_eq!(c.lost_frames, 1);
    }

    #[test]
    fn without_a_counter_a_delayed_backlog_is_dated_on_its_grid_its_first_frame_ambiguous() {
        let mut c = SampleClock::with_counter(Some(2_000_000), None);
        for k in 1..=50u64 {
            c.take(k * 2_000_000, None, false);
        }
        // The sender stalls 20 ms, then sends its 10 frames at once: nothing moves to say
        // whether the first is delayed or the first after 9 lost ones; the burst does.
        // (Within the envelope's slew of 100 ns a frame.)
        let near = |t: Option<u64>, due: u64| t.is_some_and(|t| t.abs_diff(due) < 5_000);
        let (check, t) = c.take(120_000_000, None, false);
        assert!(
            check == FrameCheck::Ok && near(t, 102_000_000),
            "taken as delayed: {t:?}"
        );
        // The rest of the burst: the next samples, one period apart.
        for j in 1..10u64 {
            let (check, t) = c.take(120_000_000 + j * 10_000, None, false);
            assert!(
                check == FrameCheck::Ok && near(t, 102_000_000 + j * 2_000_000),
                "{j}: {t:?}"
            );
            assert_eq!((c.unresolved(), c.ambiguity_ns()), (None, 0), "confirmed by the burst");
        }
        assert_eq!(c.lost_frames, 0, "the frames were not lost");
    }

    #[test]
    fn without_a_counter_a_dropout_is_dated_right_from_the_frame_after_its_first() {
        let mut c = SampleClock::with_counter(Some(2_000_000), None);
        for k in 1..=50u64 {
            c.take(k * 2_000_000, None, false);
        }
        // 9 frames lost, then on time again: the first is taken as delayed; the next one, at
        // its own pace, says it may not have been (ambiguous by the 9 periods), shows the
        // loss and is dated by its time.
        c.take(120_000_000, None, false);
        assert_eq!(c.unresolved(), None);
        let (check, t) = c.take(122_000_000, None, false);
        assert_eq!(check, FrameCheck::Gap { lost: 9 });
        assert!(t.is_some_and(|t| t.abs_diff(122_000_000) < 1_000), "{t:?}");
        assert_eq!(c.unresolved(), Some(Unresolved::Delay));
        assert_eq!((c.ambiguity_ns(), c.lost_frames), (18_000_000, 9));
    }

    #[test]
    fn without_a_counter_a_moving_sample_decides_between_delay_and_loss() {
        // A slider at 10 m/s: position 0.01 m per 1 ms period.
        let x = |t: u64| t as f64 * 1e-8;
        for lost in [0u64, 9] {
            let mut c = SampleClock::with_counter(Some(1_000_000), None);
            for k in 1..=50u64 {
                c.take_fitting(k * 1_000_000, None, false, &|_| 0.0);
            }
            // A 10 ms silence: delayed (the next sample is the one after 50), or 9 lost.
            let truth = (51 + lost) * 1_000_000;
            let misfit = |t: u64| (x(t) - x(truth)).abs();
            let (_, t) = c.take_fitting(60_000_000, None, false, &misfit);
            assert!(t.is_some_and(|t| t.abs_diff(truth) < 1_000), "lost {lost}: {t:?}");
            assert_eq!(c.ambiguity_ns(), 0, "decided by the sample");
        }
    }

    #[test]
    fn a_clock_without_a_period_learns_it_from_the_stream() {
        let mut c = SampleClock::with_counter(None, None);
        assert!(!c.stale(u64::MAX / 2), "not stale while learning");
        for k in 1..=(LEARN_INTERVALS as u64 + 1) {
            c.take(k * 5_000_000 + (k % 3) * 10_000, None, true);
        }
        assert!(c.period_ns().abs_diff(5_000_000) <= 20_000, "{}", c.period_ns());
        assert!(c.stale(100 * 5_000_000));
    }
}
