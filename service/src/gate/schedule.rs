//! The gate's timing and coincidence rules, pure: every call takes the time, so the
//! logic runs the same on the monotonic clock and on a test's clock.
//!
//! For each decision the gate reads, the event reaches the actuator at
//! `arrival = acq_timestamp + delay`. A SORT decision becomes a trigger that fires at
//! `fire = arrival − lead` with a pulse of `pulse` ns. The choice whether to fire is
//! **committed** at `fire − setup` (the actuator's set-up margin): a SORT decision that
//! arrives after its commit time is a lost sort, counted as late with how late it was.
//!
//! Every event, sorted or not, occupies the actuator's window
//! `[arrival − window/2, arrival + window/2]` (what a pulse for it deflects). At commit
//! time the [`Mode`] decides with the decisions read so far:
//! `purity` aborts the trigger when a non-target event (NO_SORT or REJECT) lies in its
//! window, `single` when any other event does, `yield` never aborts. A decision that
//! comes in after a trigger was committed and whose event lies in a fired pulse's window
//! is counted as a [`Counts::coincident_after_commit`]: the gate could not have known.
//!
//! Every decision read ends in exactly one of: fired, late, aborted, not a target, or
//! dropped (the pending queue was full) — [`Counts::balanced`]. Nothing allocates after
//! [`Scheduler::new`]: the queues are preallocated and bounded.

use guvsort_proto::{SortDecision, Verdict};
use std::cmp::Reverse;
use std::collections::{BinaryHeap, VecDeque};

/// What decides whether a target's pulse fires when other events are near it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Abort when a non-target event falls in the target's window (a pure sorted
    /// fraction, fewer targets sorted).
    Purity,
    /// Always fire (every target sorted, neighbours deflected with it).
    Yield,
    /// Abort when any other event falls in the window (one vesicle per pulse).
    Single,
}

impl Mode {
    /// The name used in configs and JSON.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Purity => "purity",
            Mode::Yield => "yield",
            Mode::Single => "single",
        }
    }
}

/// The gate's times, ns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timing {
    /// Acquisition → actuator transit of the vesicle.
    pub delay_ns: u64,
    /// The actuator is fired this long before the vesicle arrives.
    pub lead_ns: u64,
    /// Pulse width.
    pub pulse_ns: u64,
    /// Full width of the window an event occupies (centred on its arrival).
    pub window_ns: u64,
    /// Set-up margin: the fire/abort choice is made this long before the fire time.
    pub setup_ns: u64,
}

impl Timing {
    /// When the event with acquisition time `acq_ns` reaches the actuator.
    pub fn arrival(&self, acq_ns: u64) -> u64 {
        acq_ns.saturating_add(self.delay_ns)
    }
    /// When its pulse fires.
    pub fn fire(&self, acq_ns: u64) -> u64 {
        self.arrival(acq_ns).saturating_sub(self.lead_ns)
    }
    /// When the fire/abort choice is made.
    pub fn commit(&self, acq_ns: u64) -> u64 {
        self.fire(acq_ns).saturating_sub(self.setup_ns)
    }
}

/// A trigger: one SORT decision on its way to a pulse.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trigger {
    /// Echoed from the decision.
    pub measurement_id: u32,
    /// Echoed from the decision.
    pub event_index: u64,
    /// Echoed from the decision.
    pub class: i8,
    /// Echoed from the decision.
    pub posterior: f32,
    /// Echoed from the decision (K in N/m).
    pub ln_k: f64,
    /// Echoed from the decision.
    pub acq_ns: u64,
    /// When the event reaches the actuator.
    pub arrival_ns: u64,
    /// When the pulse is due.
    pub fire_ns: u64,
    /// Pulse width.
    pub pulse_ns: u64,
    /// When the decision was read.
    pub read_ns: u64,
}

/// What became of a decision when it was read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Offered {
    /// NO_SORT or REJECT: occupies its window, nothing to fire.
    NotTarget,
    /// A SORT decision read after its commit time, by this many ns: a lost sort.
    Late {
        /// Read time − commit time.
        by_ns: u64,
    },
    /// Queued to fire.
    Queued,
    /// The pending queue was full: dropped, counted.
    Dropped,
}

/// What became of a trigger at its commit time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Committed {
    /// Armed: fire it at `fire_ns`.
    Armed(Trigger),
    /// Aborted by the coincidence rule; `neighbour` is the event index in its window.
    Aborted {
        /// The trigger that will not fire.
        trigger: Trigger,
        /// The other event in its window.
        neighbour: u64,
    },
}

/// Every decision read, by outcome; they add up ([`Counts::balanced`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct Counts {
    /// Decisions read.
    pub read: u64,
    /// Triggers fired (handed to the outputs at their time).
    pub fired: u64,
    /// SORT decisions read after their commit time.
    pub late: u64,
    /// Triggers aborted by the coincidence rule.
    pub aborted: u64,
    /// NO_SORT and REJECT decisions.
    pub not_target: u64,
    /// SORT decisions dropped because the pending queue was full.
    pub dropped: u64,
    /// Triggers queued or armed, not yet fired or aborted.
    pub pending: u64,
    /// Decisions read after a pulse was committed whose event lies in that pulse's
    /// window (deflected with it; a `purity` gate could not know in time).
    pub coincident_after_commit: u64,
    /// Events forgotten from the window history before their time because it was full
    /// (their coincidences are not checked).
    pub history_overflow: u64,
}

impl Counts {
    /// read = fired + late + aborted + not_target + dropped + pending.
    pub fn balanced(&self) -> bool {
        self.read
            == self.fired + self.late + self.aborted + self.not_target + self.dropped + self.pending
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Pending {
    commit_ns: u64,
    t: Trigger,
}
impl Eq for Pending {}
impl PartialOrd for Pending {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Pending {
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        (self.commit_ns, self.t.measurement_id, self.t.event_index).cmp(&(
            o.commit_ns,
            o.t.measurement_id,
            o.t.event_index,
        ))
    }
}

/// One event in the window history.
#[derive(Debug, Clone, Copy)]
struct Seen {
    arrival_ns: u64,
    measurement_id: u32,
    event_index: u64,
    target: bool,
    /// A pulse for it was committed to fire.
    fired: bool,
}

/// The gate's queues: triggers waiting for their commit time, armed triggers waiting
/// for their fire time, and the recent events' windows.
#[derive(Debug)]
pub struct Scheduler {
    timing: Timing,
    mode: Mode,
    pending: BinaryHeap<Reverse<Pending>>,
    capacity: usize,
    armed: VecDeque<Trigger>,
    history: VecDeque<Seen>,
    history_capacity: usize,
    /// How long after its arrival an event is kept for coincidence checks.
    retain_ns: u64,
    counts: Counts,
}

impl Scheduler {
    /// A scheduler holding up to `capacity` pending triggers and the windows of up to
    /// `history` recent events (both preallocated).
    pub fn new(timing: Timing, mode: Mode, capacity: usize, history: usize) -> Self {
        let capacity = capacity.max(1);
        let history_capacity = history.max(2);
        Scheduler {
            timing,
            mode,
            pending: BinaryHeap::with_capacity(capacity),
            capacity,
            armed: VecDeque::with_capacity(capacity),
            history: VecDeque::with_capacity(history_capacity),
            history_capacity,
            // Long enough for decisions far later than any sane decision latency.
            retain_ns: timing
                .delay_ns
                .max(timing.window_ns)
                .saturating_add(100_000_000),
            counts: Counts::default(),
        }
    }

    /// The times in use.
    pub fn timing(&self) -> &Timing {
        &self.timing
    }
    /// The coincidence rule in use.
    pub fn mode(&self) -> Mode {
        self.mode
    }
    /// The counts so far.
    pub fn counts(&self) -> Counts {
        Counts {
            pending: (self.pending.len() + self.armed.len()) as u64,
            ..self.counts
        }
    }

    /// Takes a decision read at `now_ns`.
    pub fn offer(&mut self, d: &SortDecision, now_ns: u64) -> Offered {
        self.counts.read += 1;
        let arrival = self.timing.arrival(d.acq_timestamp_ns);
        let target = d.verdict == Verdict::Sort.code();
        self.forget_before(now_ns);
        let half = self.timing.window_ns / 2;
        // Deflected by a pulse already committed?
        if self
            .history
            .iter()
            .any(|s| s.fired && s.arrival_ns.abs_diff(arrival) <= half)
        {
            self.counts.coincident_after_commit += 1;
        }
        if self.history.len() == self.history_capacity {
            self.history.pop_front();
            self.counts.history_overflow += 1;
        }
        self.history.push_back(Seen {
            arrival_ns: arrival,
            measurement_id: d.measurement_id,
            event_index: d.event_index,
            target,
            fired: false,
        });
        if !target {
            self.counts.not_target += 1;
            return Offered::NotTarget;
        }
        let commit_ns = self.timing.commit(d.acq_timestamp_ns);
        if now_ns > commit_ns {
            self.counts.late += 1;
            return Offered::Late {
                by_ns: now_ns - commit_ns,
            };
        }
        if self.pending.len() + self.armed.len() >= self.capacity {
            self.counts.dropped += 1;
            return Offered::Dropped;
        }
        self.pending.push(Reverse(Pending {
            commit_ns,
            t: Trigger {
                measurement_id: d.measurement_id,
                event_index: d.event_index,
                class: d.class,
                posterior: d.posterior,
                ln_k: d.ln_k,
                acq_ns: d.acq_timestamp_ns,
                arrival_ns: arrival,
                fire_ns: self.timing.fire(d.acq_timestamp_ns),
                pulse_ns: self.timing.pulse_ns,
                read_ns: now_ns,
            },
        }));
        Offered::Queued
    }

    /// The next time something is due: a commit or a fire.
    pub fn next_due(&self) -> Option<u64> {
        let c = self.pending.peek().map(|p| p.0.commit_ns);
        let f = self.armed.front().map(|t| t.fire_ns);
        match (c, f) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    /// The next commit due at `now_ns`, decided by the mode, or `None`.
    pub fn commit_due(&mut self, now_ns: u64) -> Option<Committed> {
        if self.pending.peek()?.0.commit_ns > now_ns {
            return None;
        }
        let Reverse(p) = self.pending.pop()?;
        let t = p.t;
        let half = self.timing.window_ns / 2;
        let me = |s: &Seen| s.measurement_id == t.measurement_id && s.event_index == t.event_index;
        let blocker = match self.mode {
            Mode::Yield => None,
            Mode::Purity => self
                .history
                .iter()
                .find(|s| !s.target && !me(s) && s.arrival_ns.abs_diff(t.arrival_ns) <= half),
            Mode::Single => self
                .history
                .iter()
                .find(|s| !me(s) && s.arrival_ns.abs_diff(t.arrival_ns) <= half),
        };
        if let Some(b) = blocker {
            self.counts.aborted += 1;
            return Some(Committed::Aborted {
                trigger: t,
                neighbour: b.event_index,
            });
        }
        if let Some(s) = self.history.iter_mut().rev().find(|s| me(s)) {
            s.fired = true;
        }
        // Commit times share one set-up margin, so fire times come in commit order.
        self.armed.push_back(t);
        Some(Committed::Armed(t))
    }

    /// The next armed trigger whose fire time is at or before `now_ns`, counted as
    /// fired, or `None`.
    pub fn fire_due(&mut self, now_ns: u64) -> Option<Trigger> {
        if self.armed.front()?.fire_ns > now_ns {
            return None;
        }
        let t = self.armed.pop_front()?;
        self.counts.fired += 1;
        Some(t)
    }

    /// Nothing queued or armed.
    pub fn idle(&self) -> bool {
        self.pending.is_empty() && self.armed.is_empty()
    }

    fn forget_before(&mut self, now_ns: u64) {
        let horizon = now_ns.saturating_sub(self.retain_ns);
        while self.history.front().is_some_and(|s| s.arrival_ns < horizon) {
            self.history.pop_front();
        }
    }
}
