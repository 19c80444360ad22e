//! When a periodic sensor's sample was taken, from its frames' receive timestamps and rolling
//! counters; and the checks on its frame stream. Used for the encoders and the cylinder
//! pressure, so both sides of the twin run on the same kind of sample times.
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

/// A frame later than this many periods (per counter step) restarts the sample clock at its
/// arrival (a sensor coming back after a dropout); anything sooner is taken as a delivery delay
/// (a backlog sent late), whose samples still belong to their own periods.
const RESYNC_PERIODS: u64 = 20;
/// Consecutive counters this late are still taken as a backlog; later, the grid restarts.
const RESYNC_BACKLOG_NS: u64 = 1_000_000_000;

/// The arrival envelope relaxes, and the applied offset slews, by 1/SLEW_DIVISOR of a period
/// per frame: 50 ppm, more than a sensor crystal drifts, far less than delivery jitter.
const SLEW_DIVISOR: i64 = 20_000;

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
    /// Sample time of the last frame taken, and its arrival time.
    last_t_ns: Option<u64>,
    last_arrival_ns: Option<u64>,
    last_counter: Option<u8>,
    /// The sensor's grid: the last sample's nominal time (counter steps × period).
    grid_ns: u64,
    /// Lower envelope of (arrival − grid), and the offset applied to the grid.
    envelope_ns: i64,
    offset_ns: i64,
    pub lost_frames: u64,
    pub duplicates: u64,
    pub out_of_order: u64,
}

impl SampleClock {
    pub fn new(period_ns: u64) -> Self {
        SampleClock {
            period_ns,
            last_t_ns: None,
            last_arrival_ns: None,
            last_counter: None,
            grid_ns: 0,
            envelope_ns: 0,
            offset_ns: 0,
            lost_frames: 0,
            duplicates: 0,
            out_of_order: 0,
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

    /// True when no frame came for three periods by `now_ns`.
    pub fn stale(&self, now_ns: u64) -> bool {
        // By arrival: a frame delivered late but on its grid was still heard.
        self.last_arrival_ns
            .is_some_and(|t| now_ns.saturating_sub(t) > 3 * self.period_ns)
    }

    /// One frame that arrived at `arrival_ns` with `counter`: its check, and the time its sample
    /// was taken (None when the frame is dropped). `at_rest`: nothing moves, so the sample times
    /// do not matter for the estimates and the clock may jump to the arrivals at once.
    pub fn take(&mut self, arrival_ns: u64, counter: u8, at_rest: bool) -> (FrameCheck, Option<u64>) {
        let check = match (self.last_arrival_ns, self.last_counter) {
            (Some(t), _) if arrival_ns < t => FrameCheck::OutOfOrder,
            (_, Some(c)) if c == counter => FrameCheck::Duplicate,
            (_, Some(c)) => match (counter + 16 - c) % 16 {
                1 => FrameCheck::Ok,
                d => FrameCheck::Gap { lost: d - 1 },
            },
            _ => FrameCheck::Ok,
        };
        let steps = match check {
            FrameCheck::OutOfOrder => {
                self.out_of_order += 1;
                return (check, None);
            }
            FrameCheck::Duplicate => {
                self.duplicates += 1;
                return (check, None);
            }
            FrameCheck::Gap { lost } => {
                self.lost_frames += lost as u64;
                lost as u64 + 1
            }
            FrameCheck::Ok => 1,
        };
        let sample_t = match self.last_t_ns {
            // Consecutive counters that come late are a delivery delay (a backlog), however
            // late; a counter gap after a long silence is a sensor back from a dropout.
            Some(t0)
                if arrival_ns <= self.grid_ns + (RESYNC_PERIODS + 1) * steps * self.period_ns
                    || (steps == 1 && arrival_ns <= self.grid_ns + RESYNC_BACKLOG_NS) =>
            {
                self.grid_ns += steps * self.period_ns;
                let lead = arrival_ns as i64 - self.grid_ns as i64;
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
            // The first frame, or a sensor back after a long silence: a new grid at arrival.
            _ => {
                self.grid_ns = arrival_ns;
                self.envelope_ns = 0;
                self.offset_ns = 0;
                arrival_ns
            }
        };
        self.last_t_ns = Some(sample_t);
        self.last_arrival_ns = Some(arrival_ns);
        self.last_counter = Some(counter);
        (check, Some(sample_t))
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
        assert_eq!(c.take(1_000_000, 14, true).0, FrameCheck::Ok);
        assert_eq!(c.take(2_000_000, 15, true).0, FrameCheck::Ok);
        assert_eq!(c.take(3_000_000, 0, true).0, FrameCheck::Ok, "wrap");
        assert_eq!(c.take(6_000_000, 3, true).0, FrameCheck::Gap { lost: 2 });
        assert_eq!(c.take(6_500_000, 3, true), (FrameCheck::Duplicate, None));
        assert_eq!(c.take(5_000_000, 4, true), (FrameCheck::OutOfOrder, None));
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
            c.take(arrival, counter, false).1.unwrap()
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
        c.take(1_000_000, 1, false);
        // 100 ms of silence, 3 counter steps: a dropout, not a backlog.
        assert_eq!(
            c.take(101_000_000, 4, false),
            (FrameCheck::Gap { lost: 2 }, Some(101_000_000))
        );
    }
}
