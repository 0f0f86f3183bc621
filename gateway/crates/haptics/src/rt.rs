//! The few system calls a real-time loop needs: the monotonic clock, sleeping until an absolute
//! deadline, the SCHED_FIFO class, timer slack and CPU affinity. Linux only; each call is small,
//! checked and documented.
#![allow(unsafe_code)]

/// The scheduling class the servo thread ended up with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SchedClass {
    /// SCHED_FIFO at this priority.
    Fifo(i32),
    /// The default time-sharing class (SCHED_FIFO was not permitted).
    Other,
}

impl std::fmt::Display for SchedClass {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SchedClass::Fifo(p) => write!(f, "SCHED_FIFO priority {p}"),
            SchedClass::Other => write!(f, "SCHED_OTHER"),
        }
    }
}

/// `CLOCK_MONOTONIC` in nanoseconds.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until `CLOCK_MONOTONIC` reaches `deadline_ns` (absolute: a late wake-up does not delay
/// the next deadline). Returns at once if the deadline has passed.
pub fn sleep_until(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid timespec; the remainder pointer may be null with TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR {
            return;
        }
    }
}

/// Asks for SCHED_FIFO at `priority` for the calling thread and the smallest timer slack; falls
/// back to the default class quietly when not permitted (the caller logs which it got).
pub fn try_realtime(priority: i32) -> SchedClass {
    // SAFETY: PR_SET_TIMERSLACK takes an unsigned long; 1 ns is the smallest slack allowed.
    unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong, 0, 0, 0) };
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: pid 0 is the calling thread; `param` is a valid sched_param.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc == 0 {
        SchedClass::Fifo(priority)
    } else {
        SchedClass::Other
    }
}

/// Pins the calling thread to one CPU; false if that CPU does not exist or it is not permitted.
pub fn pin_to_cpu(cpu: usize) -> bool {
    // SAFETY: a zeroed cpu_set_t is the empty set; CPU_SET writes within it for cpu < CPU_SETSIZE.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if cpu >= libc::CPU_SETSIZE as usize {
            return false;
        }
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sleeping_until_a_deadline_does_not_return_early() {
        let start = monotonic_ns();
        let deadline = start + 2_000_000;
        sleep_until(deadline);
        assert!(monotonic_ns() >= deadline);
        // A past deadline returns at once.
        let t = monotonic_ns();
        sleep_until(start);
        assert!(monotonic_ns() - t < 1_000_000);
    }
}
