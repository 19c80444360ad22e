//! The bench measuring itself (a shell concern: it reads the clock): how long a frame waited
//! from its kernel timestamp until the core had taken it, how late each 1 ms tick ran, and how
//! old the freshest frame was when a BENCH_STATUS or BENCH_PERMIT went out. Each goes into a
//! fixed-memory log-linear [`Histogram`]; percentiles come out as
//! [`Percentiles`](crate::bench::record::Percentiles) on `/bench/latency` (one message per second for
//! the second before it, and one for the whole session at the end) and in the run summary.
//!
//! Not a core output: replay does not compare `/bench/latency` (it is not among
//! [`crate::replay::COMPARED_TOPICS`]), so recordings stay byte-exact to replay.

use crate::bench::record::{LatencyReport, Percentiles};

/// Linear sub-buckets per power of two: a bucket is at most 1/16 (6.25 %) of its value wide.
const SUB_BITS: u32 = 4;
const SUB: usize = 1 << SUB_BITS;
/// Values up to 2^40 ns (about 18 minutes) get their own bucket; above, the last one.
const TOP_BIT: u32 = 40;
const BUCKETS: usize = SUB + (TOP_BIT - SUB_BITS + 1) as usize * SUB;

/// A histogram of durations (ns) in fixed memory: exact below 16 ns, then 16 linear buckets per
/// power of two (HDR-style), so a percentile is within 6.25 % above the true value; the maximum
/// is kept exactly. About 2.4 kB, whatever the count.
#[derive(Clone)]
pub struct Histogram {
    counts: Box<[u32; BUCKETS]>,
    count: u64,
    max_ns: u64,
}

impl Default for Histogram {
    fn default() -> Self {
        Histogram {
            counts: Box::new([0; BUCKETS]),
            count: 0,
            max_ns: 0,
        }
    }
}

impl std::fmt::Debug for Histogram {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Histogram({} values, max {} ns)", self.count, self.max_ns)
    }
}

fn bucket(v: u64) -> usize {
    if v < SUB as u64 {
        return v as usize;
    }
    let e = 63 - v.leading_zeros(); // ≥ SUB_BITS
    if e > TOP_BIT {
        return BUCKETS - 1;
    }
    let sub = ((v >> (e - SUB_BITS)) as usize) & (SUB - 1);
    SUB + (e - SUB_BITS) as usize * SUB + sub
}

/// The highest value bucket `b` holds.
fn bucket_top(b: usize) -> u64 {
    if b < SUB {
        return b as u64;
    }
    let octave = ((b - SUB) / SUB) as u32;
    let sub = ((b - SUB) % SUB) as u64;
    let shift = octave; // e - SUB_BITS
    ((SUB as u64 + sub) << shift) + (1u64 << shift) - 1
}

impl Histogram {
    pub fn record(&mut self, ns: u64) {
        let b = &mut self.counts[bucket(ns)];
        *b = b.saturating_add(1);
        self.count += 1;
        self.max_ns = self.max_ns.max(ns);
    }

    pub fn count(&self) -> u64 {
        self.count
    }

    /// The value at quantile `q` (0..=1): the top of its bucket, never above the maximum.
    pub fn quantile_ns(&self, q: f64) -> Option<u64> {
        if self.count == 0 {
            return None;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0u64;
        for (b, &n) in self.counts.iter().enumerate() {
            seen += n as u64;
            if seen >= rank {
                // The last bucket is open-ended: its top is the maximum.
                return Some(if b == BUCKETS - 1 {
                    self.max_ns
                } else {
                    bucket_top(b).min(self.max_ns)
                });
            }
        }
        Some(self.max_ns)
    }

    /// p50, p99, p99.9 and the maximum, in µs (absent — NaN — without values).
    pub fn percentiles(&self) -> Percentiles {
        let us = |q: f64| self.quantile_ns(q).map_or(f64::NAN, |ns| ns as f64 / 1e3);
        Percentiles {
            count: self.count,
            p50_us: us(0.5),
            p99_us: us(0.99),
            p999_us: us(0.999),
            max_us: if self.count == 0 {
                f64::NAN
            } else {
                self.max_ns as f64 / 1e3
            },
        }
    }

    pub fn clear(&mut self) {
        self.counts.fill(0);
        self.count = 0;
        self.max_ns = 0;
    }
}

/// The three latencies of the live loop, and the sends that saw a silent bus.
#[derive(Debug, Clone, Default)]
pub struct Latencies {
    pub frame_to_processed: Histogram,
    pub tick_lateness: Histogram,
    pub frame_to_sent: Histogram,
    /// Sends with no frame new since the one before, and the longest silence one saw (ns).
    pub sent_while_silent: u64,
    pub longest_silence_ns: u64,
}

impl Latencies {
    fn clear(&mut self) {
        self.frame_to_processed.clear();
        self.tick_lateness.clear();
        self.frame_to_sent.clear();
        self.sent_while_silent = 0;
        self.longest_silence_ns = 0;
    }

    fn silent(&mut self, silence_ns: u64) {
        self.sent_while_silent += 1;
        self.longest_silence_ns = self.longest_silence_ns.max(silence_ns);
    }

    pub fn report(&self, t_ns: u64, window_ns: u64, whole_session: bool) -> LatencyReport {
        LatencyReport {
            t_ns,
            whole_session,
            window_ns,
            frame_to_processed: self.frame_to_processed.percentiles(),
            tick_lateness: self.tick_lateness.percentiles(),
            frame_to_sent: self.frame_to_sent.percentiles(),
            sent_while_silent: self.sent_while_silent,
            longest_silence_us: self.longest_silence_ns as f64 / 1e3,
        }
    }
}

/// The live loop's meter: each measurement goes into the last second's histograms and the
/// session's.
#[derive(Debug, Clone, Default)]
pub struct Meter {
    window: Latencies,
    total: Latencies,
    window_from_ns: Option<u64>,
    first_ns: Option<u64>,
    /// The newest kernel timestamp of a frame the core has taken.
    newest_frame_ns: Option<u64>,
    /// The newest frame when a BENCH_STATUS, and a BENCH_PERMIT, was last sent: a send of one
    /// that finds no newer frame saw a silent bus, and the age of its freshest frame is that
    /// silence, not a latency.
    measured_frame_ns: [Option<u64>; 2],
}

/// How often the meter reports the window behind it.
pub const REPORT_EVERY_NS: u64 = 1_000_000_000;

impl Meter {
    /// A frame with kernel timestamp `frame_ns` was taken by the core; `now_ns` on the same clock.
    pub fn frame_processed(&mut self, frame_ns: u64, now_ns: u64) {
        let d = now_ns.saturating_sub(frame_ns);
        self.window.frame_to_processed.record(d);
        self.total.frame_to_processed.record(d);
        self.newest_frame_ns = Some(self.newest_frame_ns.map_or(frame_ns, |n| n.max(frame_ns)));
        self.start(now_ns);
    }

    /// A tick ran `late_ns` after it was due.
    pub fn tick_late(&mut self, late_ns: u64, now_ns: u64) {
        self.window.tick_lateness.record(late_ns);
        self.total.tick_lateness.record(late_ns);
        self.start(now_ns);
    }

    /// A BENCH_STATUS (or with `permit`, a BENCH_PERMIT) went out at `sent_ns`: the age of the
    /// freshest frame the core had then, if a frame came since that message's last send; else
    /// the bus was silent meanwhile, and that is counted apart.
    pub fn status_sent(&mut self, permit: bool, sent_ns: u64) {
        let Some(f) = self.newest_frame_ns else { return };
        let d = sent_ns.saturating_sub(f);
        let measured = &mut self.measured_frame_ns[permit as usize];
        if measured.is_some_and(|m| m >= f) {
            self.window.silent(d);
            self.total.silent(d);
            return;
        }
        *measured = Some(f);
        self.window.frame_to_sent.record(d);
        self.total.frame_to_sent.record(d);
    }

    fn start(&mut self, now_ns: u64) {
        self.window_from_ns.get_or_insert(now_ns);
        self.first_ns.get_or_insert(now_ns);
    }

    /// The last second's report, once a second has passed since the previous one (the window
    /// then starts again).
    pub fn due(&mut self, now_ns: u64) -> Option<LatencyReport> {
        let from = self.window_from_ns?;
        if now_ns.saturating_sub(from) < REPORT_EVERY_NS {
            return None;
        }
        let r = self.window.report(now_ns, now_ns - from, false);
        self.window.clear();
        self.window_from_ns = Some(now_ns);
        Some(r)
    }

    /// The whole session's report.
    pub fn total(&self, now_ns: u64) -> LatencyReport {
        let from = self.first_ns.unwrap_or(now_ns);
        self.total.report(now_ns, now_ns.saturating_sub(from), true)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_are_ordered_and_hold_their_values() {
        let mut last = 0;
        for v in [0u64, 1, 15, 16, 17, 31, 32, 33, 1000, 123_456, 1 << 30, 1 << 40] {
            let b = bucket(v);
            assert!(b >= last, "{v}");
            last = b;
            assert!(bucket_top(b) >= v, "{v}: top {}", bucket_top(b));
            if v >= 16 {
                // At most 1/16 wide.
                assert!((bucket_top(b) - v) as f64 <= v as f64 / 16.0, "{v}");
            }
        }
        assert_eq!(bucket(u64::MAX), BUCKETS - 1);
    }

    #[test]
    fn percentiles_are_within_a_bucket_and_the_maximum_is_exact() {
        let mut h = Histogram::default();
        assert!(h.percentiles().p50_us.is_nan());
        for v in 1..=10_000u64 {
            h.record(v * 1_000); // 1 µs .. 10 ms
        }
        let p = h.percentiles();
        assert_eq!(p.count, 10_000);
        let near = |got: f64, want: f64| got >= want && got <= want * 1.0625 + 1e-9;
        assert!(near(p.p50_us, 5_000.0), "{p:?}");
        assert!(near(p.p99_us, 9_900.0), "{p:?}");
        assert!(near(p.p999_us, 9_990.0), "{p:?}");
        assert_eq!(p.max_us, 10_000.0);
        h.record(u64::MAX);
        assert_eq!(h.quantile_ns(1.0), Some(u64::MAX));
    }

    #[test]
    fn the_meter_reports_each_second_and_the_whole_session() {
        let mut m = Meter::default();
        let s = 1_000_000_000u64;
        // The window starts with the first measurement.
        m.tick_late(20_000, 10 * s);
        m.frame_processed(10 * s, 10 * s + 50_000);
        m.status_sent(false, 10 * s + 400_000);
        assert!(m.due(10 * s + s / 2).is_none());
        let r = m.due(11 * s).expect("a second has passed");
        assert!(!r.whole_session && r.window_ns == s);
        assert_eq!(r.frame_to_processed.count, 1);
        assert!((r.frame_to_sent.max_us - 400.0).abs() < 1e-9);
        m.frame_processed(11 * s, 11 * s + 70_000);
        let again = m.due(12 * s).unwrap();
        assert_eq!((again.frame_to_processed.count, again.tick_lateness.count), (1, 0));
        let t = m.total(12 * s);
        assert!(t.whole_session);
        assert_eq!(t.frame_to_processed.count, 2);
        assert!((t.frame_to_processed.max_us - 70.0).abs() < 1e-9);
    }

    #[test]
    fn a_silent_bus_is_counted_apart_not_as_latency() {
        let mut m = Meter::default();
        let ms = 1_000_000u64;
        // Frames every ms, a status every 10 ms: each status sees a fresh frame.
        for t in 0..100u64 {
            m.frame_processed(t * ms, t * ms + 50_000);
            if t % 10 == 9 {
                // A status and a permit in the same tick: both see the fresh frame.
                m.status_sent(false, t * ms + 200_000);
                m.status_sent(true, t * ms + 201_000);
            }
        }
        // Then the launcher stops sending, and the statuses go on for 900 ms.
        for k in 1..=90u64 {
            m.status_sent(false, 99 * ms + k * 10 * ms);
        }
        let t = m.total(1_000 * ms);
        assert_eq!(t.frame_to_sent.count, 20);
        assert!((t.frame_to_sent.max_us - 201.0).abs() < 1e-9, "{t:?}");
        assert_eq!(t.sent_while_silent, 90);
        assert!((t.longest_silence_us - 900_000.0).abs() < 1e-9, "{t:?}");
        // A frame again: measured again.
        m.frame_processed(1_000 * ms, 1_000 * ms + 10_000);
        m.status_sent(false, 1_000 * ms + 300_000);
        assert_eq!(m.total(1_001 * ms).frame_to_sent.count, 21);
    }
}
