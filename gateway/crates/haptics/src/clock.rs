//! The servo loop's time: one monotonic nanosecond count (`t_ns`) everywhere, and a fake clock
//! that tests advance by hand.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

/// A monotonic clock in nanoseconds. Reading it allocates nothing and takes no lock.
pub trait Clock: Send + Sync {
    /// Nanoseconds since an arbitrary fixed origin.
    fn now_ns(&self) -> u64;
}

/// The system's monotonic clock (`CLOCK_MONOTONIC`, the clock the loop's deadlines sleep on).
#[derive(Debug, Clone, Copy, Default)]
pub struct MonotonicClock;

impl Clock for MonotonicClock {
    fn now_ns(&self) -> u64 {
        crate::rt::monotonic_ns()
    }
}

/// A clock that moves only when told: for tests of anything time-dependent.
#[derive(Debug, Clone, Default)]
pub struct FakeClock(Arc<AtomicU64>);

impl FakeClock {
    /// A clock at `t_ns`.
    pub fn at(t_ns: u64) -> Self {
        Self(Arc::new(AtomicU64::new(t_ns)))
    }

    /// Moves the clock forward by `dt_ns`.
    pub fn advance(&self, dt_ns: u64) {
        self.0.fetch_add(dt_ns, Ordering::SeqCst);
    }

    /// Sets the clock to `t_ns`.
    pub fn set(&self, t_ns: u64) {
        self.0.store(t_ns, Ordering::SeqCst);
    }
}

impl Clock for FakeClock {
    fn now_ns(&self) -> u64 {
        self.0.load(Ordering::SeqCst)
    }
}
