//! The idle timeout of the service loops (`serve`'s `transport.idle_timeout_ms`, the
//! gate's `--idle-timeout`): "nothing arrived for so long", proven by a look at the
//! queue that *began* after the timeout had run out and found nothing.
//!
//! Reading the clock after a look that found nothing proves less: a process stopped
//! between the two (SIGSTOP, a debugger, a starved VM) resumes past its timeout with a
//! full queue. A gate that then stopped left ~950 decisions unread and counted nowhere
//! (stop 25's CI); `serve` would have dropped its queued events as SHUTDOWN.

use std::time::{Duration, Instant};

/// Watches one loop's time since it last got something.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Idle {
    timeout: Option<Duration>,
    last: Instant,
}

impl Idle {
    /// A watch from now; `None` never times out.
    pub(crate) fn new(timeout: Option<Duration>) -> Self {
        Idle {
            timeout,
            last: Instant::now(),
        }
    }

    /// Before a look at the queue: has the timeout run out by now? Pass the answer to
    /// [`after_look`](Self::after_look).
    pub(crate) fn before_look(&self) -> bool {
        self.timeout.is_some_and(|t| self.last.elapsed() >= t)
    }

    /// After the look: `got` anything restarts the watch; idle is proven when the
    /// timeout had run out before a look that found nothing.
    pub(crate) fn after_look(&mut self, timed_out_before: bool, got: bool) -> bool {
        if got {
            self.last = Instant::now();
            false
        } else {
            timed_out_before
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: Duration = Duration::from_millis(20);

    #[test]
    fn a_pause_after_an_empty_look_is_not_idle_until_a_later_look_finds_nothing() {
        let mut w = Idle::new(Some(T));
        let before = w.before_look();
        assert!(!before);
        // The look found nothing; then the process is stopped for 3 timeouts.
        assert!(!w.after_look(before, false));
        std::thread::sleep(3 * T);
        // Resumed: the next look finds what queued up meanwhile.
        let before = w.before_look();
        assert!(before, "the timeout has run out");
        assert!(!w.after_look(before, true), "it got something: not idle");
        // Then a look that finds nothing before the timeout: not idle yet …
        let before = w.before_look();
        assert!(!w.after_look(before, false));
        std::thread::sleep(T + T / 2);
        // … and one that begins after it and finds nothing: idle.
        let before = w.before_look();
        assert!(w.after_look(before, false));
    }

    #[test]
    fn no_timeout_is_never_idle() {
        let mut w = Idle::new(None);
        std::thread::sleep(Duration::from_millis(2));
        let before = w.before_look();
        assert!(!before && !w.after_look(before, false));
    }
}
