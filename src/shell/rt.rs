//! Real-time scheduling for a loop thread: `SCHED_FIFO` priority, locked memory (`mlockall`)
//! and CPU affinity, for `run --rt` and the virtual launcher's 1 ms driver; and the live loop's
//! 1 ms clock, a `timerfd` ([`PeriodicTimer`]). The crate's second
//! module with `unsafe` code (each block with its `SAFETY:` comment): libc's scheduler calls
//! have no safe wrapper in the standard library.
//!
//! Everything here acts on the calling thread (or, `mlockall`, on the process) and says why it
//! could not, as an [`RtError`]; nothing panics. Linux only.

use std::io;

/// What could not be set up, and how to allow it.
#[derive(Debug, thiserror::Error)]
pub enum RtError {
    #[error("real-time priority {priority}: SCHED_FIFO priorities here are {min} to {max}")]
    Priority { priority: i32, min: i32, max: i32 },
    #[error(
        "SCHED_FIFO priority {priority} not permitted (run as root, or with CAP_SYS_NICE: \
         setcap cap_sys_nice,cap_ipc_lock+ep; or raise the user's rtprio limit: ulimit -r {priority}, \
         limits.conf; in a container, allow a real-time budget: cpu.rt_runtime_us): {source}"
    )]
    NotPermitted {
        priority: i32,
        #[source]
        source: io::Error,
    },
    #[error("sched_setscheduler(SCHED_FIFO, {priority}): {source}")]
    Scheduler {
        priority: i32,
        #[source]
        source: io::Error,
    },
    #[error(
        "locking memory (mlockall) not permitted: the locked-memory limit is {limit_kib} KiB; \
         run as root, with CAP_IPC_LOCK, or with `ulimit -l unlimited`"
    )]
    MemoryLimit { limit_kib: u64 },
    #[error("mlockall: {source}")]
    Lock {
        #[source]
        source: io::Error,
    },
    #[error("CPU {cpu} is not one this process may run on (allowed: {allowed})")]
    Cpu { cpu: usize, allowed: String },
    #[error("sched_setaffinity(CPU {cpu}): {source}")]
    Affinity {
        cpu: usize,
        #[source]
        source: io::Error,
    },
}

/// The `SCHED_FIFO` priority range of this kernel (1 to 99 on Linux).
pub fn fifo_priority_range() -> (i32, i32) {
    // SAFETY: sched_get_priority_min/max take a policy number and touch no memory.
    let (min, max) = unsafe {
        (
            libc::sched_get_priority_min(libc::SCHED_FIFO),
            libc::sched_get_priority_max(libc::SCHED_FIFO),
        )
    };
    if min < 0 || max < 0 {
        (1, 99)
    } else {
        (min, max)
    }
}

/// Checks that `priority` is in the kernel's `SCHED_FIFO` range.
pub fn check_priority(priority: i32) -> Result<(), RtError> {
    let (min, max) = fifo_priority_range();
    if (min..=max).contains(&priority) {
        Ok(())
    } else {
        Err(RtError::Priority { priority, min, max })
    }
}

/// Puts the calling thread under `SCHED_FIFO` at `priority`. EPERM (no CAP_SYS_NICE, no rtprio
/// limit, no real-time budget in the cgroup) is [`RtError::NotPermitted`].
pub fn set_fifo(priority: i32) -> Result<(), RtError> {
    check_priority(priority)?;
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: pthread_self() is the calling thread, alive for the call; `param` is a valid,
    // initialised sched_param that the call only reads.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    match rc {
        0 => Ok(()),
        libc::EPERM => Err(RtError::NotPermitted {
            priority,
            source: io::Error::from_raw_os_error(rc),
        }),
        _ => Err(RtError::Scheduler {
            priority,
            source: io::Error::from_raw_os_error(rc),
        }),
    }
}

/// Whether the calling thread runs under `SCHED_FIFO`, and at which priority.
pub fn current_fifo_priority() -> Option<i32> {
    let mut policy = 0;
    let mut param = libc::sched_param { sched_priority: 0 };
    // SAFETY: pthread_self() is the calling thread; `policy` and `param` are live and writable.
    let rc = unsafe { libc::pthread_getschedparam(libc::pthread_self(), &mut policy, &mut param) };
    (rc == 0 && policy == libc::SCHED_FIFO).then_some(param.sched_priority)
}

/// Whether `priority` could be set, tried on a throwaway thread (the caller's own scheduling is
/// left alone): for refusing `--rt` before any output is opened.
pub fn probe_fifo(priority: i32) -> Result<(), RtError> {
    check_priority(priority)?;
    std::thread::Builder::new()
        .name("rt-probe".into())
        .spawn(move || set_fifo(priority))
        .map_err(|source| RtError::Scheduler { priority, source })?
        .join()
        .unwrap_or_else(|_| {
            Err(RtError::Scheduler {
                priority,
                source: io::Error::other("the probe thread panicked"),
            })
        })
}

/// The locked-memory limit (RLIMIT_MEMLOCK) in bytes, None when unlimited.
fn memlock_limit() -> Option<u64> {
    let mut r = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: `r` is a live, writable rlimit.
    let rc = unsafe { libc::getrlimit(libc::RLIMIT_MEMLOCK, &mut r) };
    (rc == 0 && r.rlim_cur != libc::RLIM_INFINITY).then_some(r.rlim_cur)
}

/// Whether all of the process's memory may be locked: root (CAP_IPC_LOCK ignores the limit) or
/// an unlimited RLIMIT_MEMLOCK. With a limit, `mlockall(MCL_FUTURE)` would make later
/// allocations fail once it is reached, so it is refused up front instead.
pub fn check_memory_lock() -> Result<(), RtError> {
    // SAFETY: geteuid has no preconditions.
    let root = unsafe { libc::geteuid() } == 0;
    match memlock_limit() {
        Some(limit) if !root => Err(RtError::MemoryLimit {
            limit_kib: limit / 1024,
        }),
        _ => Ok(()),
    }
}

/// Locks the process's memory, now and to come (`mlockall(MCL_CURRENT | MCL_FUTURE)`): no page
/// of the loop is paged out or faulted in from disk mid-firing.
pub fn lock_memory() -> Result<(), RtError> {
    check_memory_lock()?;
    // SAFETY: mlockall takes flags only; it touches no memory of ours.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if rc == 0 {
        Ok(())
    } else {
        let source = io::Error::last_os_error();
        match source.raw_os_error() {
            Some(libc::EPERM) | Some(libc::ENOMEM) => Err(RtError::MemoryLimit {
                limit_kib: memlock_limit().map_or(0, |l| l / 1024),
            }),
            _ => Err(RtError::Lock { source }),
        }
    }
}

/// The CPUs the calling thread may run on.
pub fn allowed_cpus() -> Vec<usize> {
    // SAFETY: cpu_set_t is a plain bit array: all zeros is a valid (empty) set.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    // SAFETY: pid 0 is the calling thread; `set` is live and writable, its size given.
    let rc = unsafe { libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) };
    if rc != 0 {
        return Vec::new();
    }
    (0..libc::CPU_SETSIZE as usize)
        // SAFETY: `cpu` is below CPU_SETSIZE, inside the set.
        .filter(|&cpu| unsafe { libc::CPU_ISSET(cpu, &set) })
        .collect()
}

/// Checks that `cpu` is one the process may run on.
pub fn check_cpu(cpu: usize) -> Result<(), RtError> {
    let allowed = allowed_cpus();
    if allowed.contains(&cpu) {
        Ok(())
    } else {
        Err(RtError::Cpu {
            cpu,
            allowed: cpu_list(&allowed),
        })
    }
}

/// Pins the calling thread to `cpu`.
pub fn pin_to_cpu(cpu: usize) -> Result<(), RtError> {
    check_cpu(cpu)?;
    // SAFETY: cpu_set_t is a plain bit array: all zeros is a valid (empty) set.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    // SAFETY: `cpu` is below CPU_SETSIZE (it is one of the allowed CPUs), inside the set.
    unsafe { libc::CPU_SET(cpu, &mut set) };
    // SAFETY: pid 0 is the calling thread; `set` is a live, initialised cpu_set_t of that size.
    let rc = unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) };
    if rc == 0 {
        Ok(())
    } else {
        Err(RtError::Affinity {
            cpu,
            source: io::Error::last_os_error(),
        })
    }
}

/// A periodic timer on CLOCK_MONOTONIC (the clock of [`std::time::Instant`]) as a file
/// descriptor (`timerfd_create(2)`): the kernel's high-resolution timer wakes the loop through
/// epoll at each due time, where tokio's own timer rounds every deadline up to its 1 ms wheel.
#[derive(Debug)]
pub struct PeriodicTimer {
    fd: std::os::fd::OwnedFd,
    period: std::time::Duration,
}

impl PeriodicTimer {
    /// A non-blocking timer that expires every `period`, the first time one period from now.
    pub fn new(period: std::time::Duration) -> io::Result<Self> {
        use std::os::fd::FromRawFd;
        // SAFETY: timerfd_create takes a clock id and flags and touches no memory of ours.
        let raw = unsafe { libc::timerfd_create(libc::CLOCK_MONOTONIC, libc::TFD_NONBLOCK | libc::TFD_CLOEXEC) };
        if raw < 0 {
            return Err(io::Error::last_os_error());
        }
        // SAFETY: `raw` is a descriptor just opened for us and owned by nothing else.
        let fd = unsafe { std::os::fd::OwnedFd::from_raw_fd(raw) };
        let ts = libc::timespec {
            tv_sec: period.as_secs() as libc::time_t,
            tv_nsec: period.subsec_nanos() as libc::c_long,
        };
        let spec = libc::itimerspec {
            it_interval: ts,
            it_value: ts,
        };
        use std::os::fd::AsRawFd;
        // SAFETY: a valid timerfd; `spec` is initialised and only read; the old value is not asked for.
        let rc = unsafe { libc::timerfd_settime(fd.as_raw_fd(), 0, &spec, std::ptr::null_mut()) };
        if rc != 0 {
            return Err(io::Error::last_os_error());
        }
        Ok(PeriodicTimer { fd, period })
    }

    /// Takes the expirations since the last call (WouldBlock: none yet) and says how long ago the
    /// latest one was due (missed ones are skipped, as tokio's `MissedTickBehavior::Skip`).
    pub fn take(&self) -> io::Result<(u64, std::time::Duration)> {
        use std::os::fd::AsRawFd;
        let mut n = 0u64;
        // SAFETY: a valid timerfd; `n` is 8 writable bytes, the size read(2) is given.
        let got = unsafe { libc::read(self.fd.as_raw_fd(), (&mut n as *mut u64).cast(), 8) };
        if got != 8 {
            return Err(io::Error::last_os_error());
        }
        let mut cur = libc::itimerspec {
            it_interval: libc::timespec { tv_sec: 0, tv_nsec: 0 },
            it_value: libc::timespec { tv_sec: 0, tv_nsec: 0 },
        };
        // SAFETY: a valid timerfd; `cur` is a live, writable itimerspec.
        let rc = unsafe { libc::timerfd_gettime(self.fd.as_raw_fd(), &mut cur) };
        if rc != 0 {
            return Err(io::Error::last_os_error());
        }
        // The next expiration is `it_value` away: the latest was a period before it.
        let next = std::time::Duration::new(cur.it_value.tv_sec as u64, cur.it_value.tv_nsec as u32);
        Ok((n, self.period.saturating_sub(next)))
    }
}

impl std::os::fd::AsRawFd for PeriodicTimer {
    fn as_raw_fd(&self) -> std::os::fd::RawFd {
        self.fd.as_raw_fd()
    }
}

/// "0-3,6": a list of CPUs as the kernel writes them.
pub fn cpu_list(cpus: &[usize]) -> String {
    let mut out: Vec<String> = Vec::new();
    let mut i = 0;
    while i < cpus.len() {
        let mut j = i;
        while j + 1 < cpus.len() && cpus[j + 1] == cpus[j] + 1 {
            j += 1;
        }
        out.push(if i == j {
            cpus[i].to_string()
        } else {
            format!("{}-{}", cpus[i], cpus[j])
        });
        i = j + 1;
    }
    if out.is_empty() {
        "none".into()
    } else {
        out.join(",")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_periodic_timer_expires_each_period_and_says_how_late_it_is_read() {
        let period = std::time::Duration::from_millis(1);
        let t = PeriodicTimer::new(period).unwrap();
        assert_eq!(t.take().unwrap_err().kind(), io::ErrorKind::WouldBlock);
        std::thread::sleep(std::time::Duration::from_micros(5_500));
        let (n, late) = t.take().unwrap();
        assert!((4..=7).contains(&n), "{n} expirations in 5.5 ms");
        assert!(late < period, "{late:?}");
    }

    #[test]
    fn cpu_lists_read_like_the_kernels() {
        assert_eq!(cpu_list(&[0, 1, 2, 3, 6]), "0-3,6");
        assert_eq!(cpu_list(&[1]), "1");
        assert_eq!(cpu_list(&[]), "none");
    }

    #[test]
    fn a_priority_out_of_range_and_a_cpu_not_ours_are_refused_not_panicked() {
        assert!(matches!(check_priority(0), Err(RtError::Priority { .. })));
        assert!(matches!(check_priority(1000), Err(RtError::Priority { .. })));
        assert!(matches!(probe_fifo(-5), Err(RtError::Priority { .. })));
        let e = check_cpu(100_000).unwrap_err();
        assert!(e.to_string().contains("CPU 100000"), "{e}");
        assert!(!allowed_cpus().is_empty());
    }

    #[test]
    fn fifo_is_set_on_a_thread_of_its_own_or_refused_with_a_reason() {
        let r = std::thread::spawn(|| set_fifo(1).map(|()| current_fifo_priority()))
            .join()
            .unwrap();
        match r {
            Ok(p) => assert_eq!(p, Some(1)),
            Err(e) => assert!(matches!(e, RtError::NotPermitted { .. }), "{e}"),
        }
        // The test's own thread is left alone.
        assert_eq!(current_fifo_priority(), None);
    }
}
