//! The gate's clock: CLOCK_MONOTONIC (the clock the acquisition stamps events with) and
//! how the gate waits for a deadline, behind a trait so that tests run the whole gate
//! loop on a simulated clock.

use guvsort_core::wire::monotonic_ns;

/// How the gate waits for a fire time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum WaitSetting {
    /// Sleep to an absolute deadline (`clock_nanosleep(TIMER_ABSTIME)`) that ends
    /// `spin_us` before the fire time, then spin: a core is busy only for those last
    /// microseconds.
    Sleep,
    /// Spin on the clock all the time: the least jitter, one core always busy.
    Spin,
}

impl WaitSetting {
    /// The name used in configs and JSON.
    pub fn name(self) -> &'static str {
        match self {
            WaitSetting::Sleep => "sleep",
            WaitSetting::Spin => "spin",
        }
    }
}

/// A clock the gate reads and sleeps on, in ns on the acquisition's time base.
pub trait Clock {
    /// Now.
    fn now_ns(&self) -> u64;
    /// Sleeps until `deadline_ns` (or returns at once if it has passed). May return
    /// early (a signal); the caller looks at the clock again.
    fn sleep_until(&self, deadline_ns: u64);
}

/// CLOCK_MONOTONIC, which `SortDecision::acq_timestamp_ns` is on when the acquisition
/// runs on the same host (or keeps its clock synchronised, e.g. PTP, and stamps in
/// the same time base).
#[derive(Debug, Clone, Copy, Default)]
pub struct Monotonic;

impl Clock for Monotonic {
    fn now_ns(&self) -> u64 {
        monotonic_ns()
    }

    fn sleep_until(&self, deadline_ns: u64) {
        let ts = libc::timespec {
            tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
            tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
        };
        // SAFETY: the timespec is ours and valid; a null remainder is allowed with
        // TIMER_ABSTIME. An EINTR return is fine: the caller looks at the clock again.
        unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            );
        }
    }
}

/// A test's clock: time moves only when the gate reads it (`step_ns` per read), sleeps
/// (to the deadline, or to the wake-up time if that comes first: a decision arriving
/// wakes the gate), or the test advances it.
#[derive(Debug)]
pub struct Simulated {
    now: std::cell::Cell<u64>,
    wake: std::cell::Cell<u64>,
    /// Added to the clock at every read: how long the gate's own work "takes" (≥ 1,
    /// so that a spin on the clock ends).
    pub step_ns: u64,
}

impl Simulated {
    /// A clock at `start_ns` that advances `step_ns` (at least 1) per read.
    pub fn new(start_ns: u64, step_ns: u64) -> Self {
        Simulated {
            now: std::cell::Cell::new(start_ns),
            wake: std::cell::Cell::new(u64::MAX),
            step_ns: step_ns.max(1),
        }
    }
    /// The time, without advancing it.
    pub fn peek(&self) -> u64 {
        self.now.get()
    }
    /// A sleep ends at `t_ns` at the latest (`u64::MAX`: no wake-up).
    pub fn set_wake(&self, t_ns: u64) {
        self.wake.set(t_ns);
    }
    /// Moves the clock to `t_ns` if that is later.
    pub fn advance_to(&self, t_ns: u64) {
        if t_ns > self.now.get() {
            self.now.set(t_ns);
        }
    }
}

impl Clock for Simulated {
    fn now_ns(&self) -> u64 {
        let t = self.now.get() + self.step_ns;
        self.now.set(t);
        t
    }
    fn sleep_until(&self, deadline_ns: u64) {
        self.advance_to(deadline_ns.min(self.wake.get()));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_sleep_reaches_an_absolute_deadline() {
        let c = Monotonic;
        let t0 = c.now_ns();
        let deadline = t0 + 2_000_000;
        c.sleep_until(deadline);
        // Never early (an EINTR would be the only way, and no signal is sent here).
        assert!(c.now_ns() >= deadline);
        // A deadline in the past returns at once (no hang): bounded by the test timeout.
        c.sleep_until(t0);
    }

    #[test]
    fn simulated_clock_moves_only_forward() {
        let c = Simulated::new(100, 1);
        assert_eq!(c.now_ns(), 101);
        c.sleep_until(50);
        assert_eq!(c.now_ns(), 102);
        c.sleep_until(1000);
        assert_eq!(c.now_ns(), 1001);
        // A wake-up before the deadline ends the sleep there.
        c.set_wake(1500);
        c.sleep_until(2000);
        assert_eq!(c.peek(), 1500);
    }
}
