//! The sort gate: reads every decision, times each SORT decision's pulse to the
//! vesicle's arrival at the actuator, applies the coincidence rule, and fires the
//! pulses to its outputs — `guvsort gate`, the harness's gate and the bench's.
//!
//! * [`schedule`]: the timing and coincidence rules, pure (every call takes the time).
//! * [`transit`]: the vesicle's speed in the channel and the transit delay.
//! * [`clock`]: CLOCK_MONOTONIC with absolute-deadline sleep, or a test's clock.
//! * [`output`]: printed line, serial port, zenoh key, each behind a bounded queue.
//! * [`config`]: `[gate]`, `[gate.serial]`, `[gate.triggers]`, `[realtime]`.
//! * [`quality`]: purity and yield of the sorted fraction against a scene's truth,
//!   and the gate run on simulated Poisson arrivals.
//!
//! [`run`] is the loop: read what has arrived (each decision is offered to the
//! scheduler at its read time), commit and fire what is due, wait (sleep to the next
//! deadline minus `spin`, then spin; or spin always). Every decision read is counted
//! once as fired, late, aborted, not a target or dropped ([`schedule::Counts`]).

pub mod clock;
pub mod config;
pub mod output;
pub mod quality;
pub mod schedule;
pub mod transit;

pub use clock::{Clock, Monotonic, Simulated, WaitSetting};
pub use config::{GateConfig, GateSection};
pub use output::{OutputStats, Outputs, Pulse};
pub use schedule::{Committed, Counts, Mode, Offered, Scheduler, Timing, Trigger};

use guvsort_proto::{SortDecision, Verdict, MAX_REASONS};
use guvsort_transport::{Subscriber, TransportError};
use hdrhistogram::Histogram;
use std::time::{Duration, Instant};

/// A histogram of signed values (ns), kept as two: the negative ones by magnitude and
/// the others.
#[derive(Debug, Clone)]
pub struct SignedHistogram {
    neg: Histogram<u64>,
    pos: Histogram<u64>,
    min: Option<i64>,
}

impl Default for SignedHistogram {
    fn default() -> Self {
        let h = || Histogram::new_with_bounds(1, 3_600_000_000_000, 3).expect("valid bounds");
        SignedHistogram {
            neg: h(),
            pos: h(),
            min: None,
        }
    }
}

impl SignedHistogram {
    /// Records `v` (magnitudes are clamped to an hour).
    pub fn record(&mut self, v: i64) {
        self.min = Some(self.min.map_or(v, |m| m.min(v)));
        let m = v.unsigned_abs().clamp(1, 3_600_000_000_000);
        let _ = if v < 0 {
            self.neg.record(m)
        } else {
            self.pos.record(m)
        };
    }
    /// How many values.
    pub fn len(&self) -> u64 {
        self.neg.len() + self.pos.len()
    }
    /// No values.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// The smallest value.
    pub fn min(&self) -> Option<i64> {
        self.min
    }
    /// The share of values below `x` (to the histogram's 0.1 % resolution).
    pub fn share_below(&self, x: i64) -> f64 {
        let n = self.len();
        if n == 0 {
            return 0.0;
        }
        let below = if x <= 0 {
            // Negative values v < x ⇔ |v| > |x|.
            let m = x.unsigned_abs();
            self.neg.count_between(m.saturating_add(1), u64::MAX)
        } else {
            self.neg.len() + self.pos.count_between(0, (x as u64).saturating_sub(1))
        };
        below as f64 / n as f64
    }

    /// The value at quantile `q` (0–1) of the signed distribution.
    pub fn quantile(&self, q: f64) -> Option<i64> {
        let n = self.len();
        if n == 0 {
            return None;
        }
        let rank = (q.clamp(0.0, 1.0) * n as f64).ceil().max(1.0) as u64;
        let nn = self.neg.len();
        Some(if rank <= nn {
            // The rank-th smallest signed value is the (nn − rank + 1)-th largest
            // negative magnitude.
            let qq = (nn - rank + 1) as f64 / nn as f64;
            -(self.neg.value_at_quantile(qq) as i64)
        } else {
            let qq = (rank - nn) as f64 / self.pos.len() as f64;
            self.pos.value_at_quantile(qq) as i64
        })
    }
}

/// What became of one event at the gate, for purity and yield against a truth.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// NO_SORT or REJECT.
    NotTarget,
    /// SORT, read after its commit time.
    Late,
    /// SORT, aborted by the coincidence rule.
    Aborted,
    /// SORT, the pending queue was full.
    Dropped,
    /// SORT, pulse fired.
    Fired,
}

/// One event's outcome and arrival at the actuator.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EventOutcome {
    /// Echoed from the decision.
    pub measurement_id: u32,
    /// Echoed from the decision.
    pub event_index: u64,
    /// When it reached the actuator.
    pub arrival_ns: u64,
    /// What the gate did.
    pub outcome: Outcome,
}

/// What a gate saw and did.
#[derive(Debug)]
pub struct GateStats {
    /// Decisions read.
    pub decisions: u64,
    /// Decisions by reason code.
    pub by_reason: [u64; MAX_REASONS],
    /// Decisions by verdict (no-sort, sort, reject).
    pub by_verdict: [u64; 3],
    /// Outcomes: fired, late, aborted, not a target, dropped (they add up).
    pub counts: Counts,
    /// Decision age at read (gate clock − acquisition timestamp), µs.
    pub age_us: Histogram<u64>,
    /// Fire time − read time of every SORT decision, ns (negative: read after it was
    /// due).
    pub margin_ns: SignedHistogram,
    /// How late the LATE decisions were (read − commit time), ns.
    pub late_by_ns: Histogram<u64>,
    /// Fired − target time of every pulse, ns.
    pub jitter_ns: Histogram<u64>,
    /// Each output's counts (after [`run`] returns).
    pub outputs: Vec<OutputStats>,
    /// Per-event outcomes, if asked for ([`RunOptions::keep_outcomes`]).
    pub outcomes: Vec<EventOutcome>,
    /// From the first read to the end.
    pub elapsed: Duration,
}

impl GateStats {
    /// Empty stats.
    pub fn new() -> Self {
        let h = || Histogram::new_with_bounds(1, 3_600_000_000_000, 3).expect("valid bounds");
        GateStats {
            decisions: 0,
            by_reason: [0; MAX_REASONS],
            by_verdict: [0; 3],
            counts: Counts::default(),
            age_us: Histogram::new_with_bounds(1, 60_000_000, 3).expect("valid bounds"),
            margin_ns: SignedHistogram::default(),
            late_by_ns: h(),
            jitter_ns: h(),
            outputs: Vec::new(),
            outcomes: Vec::new(),
            elapsed: Duration::ZERO,
        }
    }
    /// Pulses fired (the old name: triggers).
    pub fn triggers(&self) -> u64 {
        self.counts.fired
    }
}

impl Default for GateStats {
    fn default() -> Self {
        GateStats::new()
    }
}

/// When [`run`] stops, and what it keeps.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Stop after this many decisions (then fire what is pending).
    pub count: Option<u64>,
    /// Stop after this long without a decision (after the first one), on the wall
    /// clock.
    pub idle_timeout: Option<Duration>,
    /// Keep every event's outcome in [`GateStats::outcomes`] (for purity and yield).
    pub keep_outcomes: bool,
}

/// How the loop waits.
#[derive(Debug, Clone, Copy)]
pub struct Waiting {
    /// Sleep or spin.
    pub setting: WaitSetting,
    /// Spin this long before each deadline (sleep setting).
    pub spin_ns: u64,
    /// Look for decisions at least this often while something is pending (sleep
    /// setting).
    pub poll_ns: u64,
}

impl Waiting {
    /// From `[gate]`.
    pub fn of(g: &GateSection) -> Self {
        Waiting {
            setting: g.wait,
            spin_ns: (g.spin_us * 1e3) as u64,
            poll_ns: (g.poll_us * 1e3).max(1.0) as u64,
        }
    }
}

/// Runs the gate until `opts` or `stop` say so, then fires what is still pending and
/// finishes the outputs.
///
/// # Errors
/// The transport failed.
pub fn run<C: Clock>(
    feed: &mut dyn Subscriber<SortDecision>,
    sched: &mut Scheduler,
    clock: &C,
    waiting: Waiting,
    outputs: Outputs,
    opts: &RunOptions,
    stop: &dyn Fn() -> bool,
) -> Result<GateStats, TransportError> {
    let mut st = GateStats::new();
    if opts.keep_outcomes {
        st.outcomes.reserve(opts.count.unwrap_or(0) as usize);
    }
    let mut start: Option<Instant> = None;
    let mut idle = crate::idle::Idle::new(opts.idle_timeout);
    let mut done = false;
    let result = loop {
        // 1. What has arrived.
        let timed_out = idle.before_look();
        let got = match feed.poll(&mut |d| take(d, clock.now_ns(), sched, &mut st, opts)) {
            Ok(n) => n,
            Err(e) => break Err(e),
        };
        if got > 0 {
            start.get_or_insert_with(Instant::now);
        }
        // 2. What is due.
        loop {
            let now = clock.now_ns();
            if let Some(c) = sched.commit_due(now) {
                if let Committed::Aborted { trigger, .. } = c {
                    if opts.keep_outcomes {
                        mark(&mut st.outcomes, &trigger, Outcome::Aborted);
                    }
                }
                continue;
            }
            if let Some(t) = sched.fire_due(now) {
                let fired = clock.now_ns();
                let _ = st.jitter_ns.record(fired.saturating_sub(t.fire_ns).max(1));
                outputs.send(&Pulse {
                    trigger: t,
                    fired_ns: fired,
                });
                continue;
            }
            break;
        }
        // 3. Stop?
        let idle_now = idle.after_look(timed_out, got > 0) && st.decisions > 0;
        if !done {
            let counted = opts.count.is_some_and(|n| st.decisions >= n);
            done = counted || idle_now || stop();
        }
        if done && sched.idle() {
            break Ok(());
        }
        // 4. Wait.
        let now = clock.now_ns();
        match (waiting.setting, sched.next_due()) {
            (WaitSetting::Spin, _) => std::hint::spin_loop(),
            (WaitSetting::Sleep, Some(t)) if t <= now + waiting.spin_ns => {
                while clock.now_ns() < t {
                    std::hint::spin_loop();
                }
            }
            (WaitSetting::Sleep, Some(t)) => {
                clock.sleep_until((t - waiting.spin_ns).min(now + waiting.poll_ns));
            }
            // Nothing to time: look again after poll_ns (a simulated clock wakes at
            // the next decision).
            (WaitSetting::Sleep, None) => clock.sleep_until(now.saturating_add(waiting.poll_ns)),
        }
    };
    st.elapsed = start.map_or(Duration::ZERO, |s| s.elapsed());
    st.counts = sched.counts();
    st.outputs = outputs.finish();
    result.map(|()| st)
}

/// A gate could not start or run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum GateError {
    /// The configuration (the key is named).
    #[error(transparent)]
    Config(#[from] guvsort_core::sorter::config::ConfigError),
    /// The decisions' transport.
    #[error(transparent)]
    Transport(#[from] TransportError),
}

/// Runs the gate of `cfg` on the monotonic clock: the scheduler from `[gate]`, the
/// given outputs, until `opts` or `stop` say so.
///
/// # Errors
/// [`GateError`]: the timing is invalid, or the transport failed.
pub fn run_monotonic(
    feed: &mut dyn Subscriber<SortDecision>,
    cfg: &GateSection,
    outputs: Outputs,
    opts: &RunOptions,
    stop: &dyn Fn() -> bool,
) -> Result<GateStats, GateError> {
    let mut sched = Scheduler::new(cfg.timing()?, cfg.mode, cfg.queue, cfg.history);
    Ok(run(
        feed,
        &mut sched,
        &Monotonic,
        Waiting::of(cfg),
        outputs,
        opts,
        stop,
    )?)
}

/// One decision read at `now`: counted, offered to the scheduler.
fn take(d: &SortDecision, now: u64, sched: &mut Scheduler, st: &mut GateStats, opts: &RunOptions) {
    st.decisions += 1;
    st.by_reason[(d.reason as usize).min(MAX_REASONS - 1)] += 1;
    st.by_verdict[(d.verdict as usize).min(2)] += 1;
    let _ = st
        .age_us
        .record((now.saturating_sub(d.acq_timestamp_ns) / 1000).max(1));
    let outcome = match sched.offer(d, now) {
        Offered::NotTarget => Outcome::NotTarget,
        Offered::Late { by_ns } => {
            let _ = st.late_by_ns.record(by_ns.max(1));
            Outcome::Late
        }
        Offered::Queued => Outcome::Fired,
        Offered::Dropped => Outcome::Dropped,
    };
    if d.verdict == Verdict::Sort.code() {
        let fire = sched.timing().fire(d.acq_timestamp_ns);
        st.margin_ns.record(fire as i64 - now as i64);
    }
    if opts.keep_outcomes {
        st.outcomes.push(EventOutcome {
            measurement_id: d.measurement_id,
            event_index: d.event_index,
            arrival_ns: sched.timing().arrival(d.acq_timestamp_ns),
            outcome,
        });
    }
}

fn mark(outcomes: &mut [EventOutcome], t: &Trigger, o: Outcome) {
    if let Some(e) = outcomes
        .iter_mut()
        .rev()
        .find(|e| e.event_index == t.event_index && e.measurement_id == t.measurement_id)
    {
        e.outcome = o;
    }
}

#[cfg(test)]
mod tests;
