//! The shells: everything that touches a socket, a file, a thread or a clock.

pub mod demo;
pub mod export;
pub mod files;
pub mod identify_report;
pub mod input;
pub mod inspect;
pub mod latency;
pub mod ledger;
pub mod live;
pub mod liveview;
pub mod logs;
pub mod mcap_in;
pub mod memory;
pub mod output;
pub mod plot;
pub mod power;
pub mod reader;
pub mod recorder;
pub mod replayed;
pub mod report;
// The other module with unsafe code: SCHED_FIFO, mlockall, CPU affinity, timerfd through libc.
#[allow(unsafe_code)]
pub mod rt;
pub mod session;
pub mod sim;
// One of the two modules with unsafe code: recvmsg with control messages, write, getsockopt.
#[allow(unsafe_code)]
pub mod socketcan;
pub mod transport;

/// Now on the clock the kernel stamps received frames with (`SO_TIMESTAMPNS`: Unix time, ns).
pub fn unix_time_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}
