//! How good a sort is: purity and yield of the sorted (deflected) fraction against a
//! scene's ground truth, and the gate run on a simulated clock with Poisson arrivals,
//! for the purity/yield-against-rate curves of `demo` and the bench.
//!
//! A fired pulse deflects every event whose arrival lies in its window
//! (`arrival ± window/2`): the target, and any neighbour. So the **sorted fraction**
//! is the set of events in the window of some fired pulse;
//! `purity = true targets in it / its size`, `yield = true targets in it / all true
//! targets`. Events the gate never saw a decision for (the sorter dropped them) are
//! not placed in time and count as not sorted.

use super::clock::Simulated;
use super::config::GateSection;
use super::WaitSetting;
use super::{run, EventOutcome, GateStats, Outcome, Outputs, RunOptions, Scheduler, Waiting};
use guvsort_core::rng::Rng;
use guvsort_proto::SortDecision;
use guvsort_transport::{Subscriber, TransportError};
use std::time::Duration;

/// Purity and yield of one sort.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct SortQuality {
    /// Pulses fired.
    pub pulses: u64,
    /// Events in the sorted fraction.
    pub sorted: u64,
    /// True targets in it.
    pub sorted_targets: u64,
    /// True targets in the measurement.
    pub true_targets: u64,
    /// sorted_targets / sorted (`None` with nothing sorted).
    pub purity: Option<f64>,
    /// sorted_targets / true_targets (`None` without true targets).
    pub yield_: Option<f64>,
}

/// The quality of the sort the `outcomes` describe; `is_target(measurement, index)`
/// is the truth of one event, `true_targets` their number in the whole measurement.
pub fn sort_quality(
    outcomes: &[EventOutcome],
    window_ns: u64,
    is_target: &dyn Fn(u32, u64) -> bool,
    true_targets: u64,
) -> SortQuality {
    let mut fired: Vec<u64> = outcomes
        .iter()
        .filter(|e| e.outcome == Outcome::Fired)
        .map(|e| e.arrival_ns)
        .collect();
    fired.sort_unstable();
    let half = window_ns / 2;
    let in_a_window = |a: u64| {
        let i = fired.partition_point(|&f| f < a.saturating_sub(half));
        fired.get(i).is_some_and(|&f| f <= a.saturating_add(half))
    };
    let (mut sorted, mut sorted_targets) = (0_u64, 0_u64);
    for e in outcomes {
        if in_a_window(e.arrival_ns) {
            sorted += 1;
            if is_target(e.measurement_id, e.event_index) {
                sorted_targets += 1;
            }
        }
    }
    SortQuality {
        pulses: fired.len() as u64,
        sorted,
        sorted_targets,
        true_targets,
        purity: (sorted > 0).then(|| sorted_targets as f64 / sorted as f64),
        yield_: (true_targets > 0).then(|| sorted_targets as f64 / true_targets as f64),
    }
}

/// Decisions read at set times of a [`Simulated`] clock: the gate loop's feed in
/// tests and simulations. Each decision becomes readable at its time; a waiting gate
/// is woken by it (the clock's wake-up is set to the next one).
pub struct Scripted<'c> {
    items: Vec<(u64, SortDecision)>,
    next: usize,
    clock: &'c Simulated,
}

impl<'c> Scripted<'c> {
    /// `items` as (read time, decision), in any order.
    pub fn new(mut items: Vec<(u64, SortDecision)>, clock: &'c Simulated) -> Self {
        items.sort_by_key(|(t, _)| *t);
        let s = Scripted {
            items,
            next: 0,
            clock,
        };
        s.arm();
        s
    }
    fn arm(&self) {
        self.clock
            .set_wake(self.items.get(self.next).map_or(u64::MAX, |(t, _)| *t));
    }
}

impl Subscriber<SortDecision> for Scripted<'_> {
    fn poll(&mut self, f: &mut dyn FnMut(&SortDecision)) -> Result<usize, TransportError> {
        let now = self.clock.peek();
        let mut n = 0;
        while let Some((t, d)) = self.items.get(self.next) {
            if *t > now {
                break;
            }
            // The decision is read at its own time, not later: advance to it.
            self.clock.advance_to(*t);
            f(d);
            self.next += 1;
            n += 1;
        }
        self.arm();
        Ok(n)
    }
    fn wait(
        &mut self,
        timeout: Duration,
        f: &mut dyn FnMut(&SortDecision),
    ) -> Result<usize, TransportError> {
        let now = self.clock.peek();
        let until = match self.items.get(self.next) {
            Some((t, _)) => (*t).min(now.saturating_add(timeout.as_nanos() as u64)),
            None => now.saturating_add(timeout.as_nanos() as u64),
        };
        self.clock.advance_to(until);
        self.poll(f)
    }
}

/// Event arrivals for [`simulate_gate`].
#[derive(Debug, Clone, Copy)]
pub struct Arrivals {
    /// Poisson rate, events/s.
    pub rate_hz: f64,
    /// Acquisition → decision read at the gate, ns (the sort path's latency).
    pub latency_ns: u64,
    /// Seed of the inter-arrival times.
    pub seed: u64,
}

/// Runs the gate of `gate` on `decisions` (in acquisition order) as if their events
/// had come at Poisson times of `arrivals` (their `acq_timestamp_ns` are replaced),
/// on a simulated clock: deterministic, and as fast as the scheduler.
///
/// # Errors
/// `gate`'s timing is invalid (named key).
pub fn simulate_gate(
    decisions: &[SortDecision],
    arrivals: &Arrivals,
    gate: &GateSection,
) -> Result<GateStats, guvsort_core::sorter::config::ConfigError> {
    let timing = gate.timing()?;
    let mut rng = Rng::new(arrivals.seed);
    let mut t = 1_000_000_000_u64;
    let items = decisions
        .iter()
        .map(|d| {
            let gap = -rng.uniform().max(f64::MIN_POSITIVE).ln() / arrivals.rate_hz;
            t += (gap * 1e9) as u64;
            let mut d = *d;
            d.acq_timestamp_ns = t;
            (t + arrivals.latency_ns, d)
        })
        .collect();
    let clock = Simulated::new(0, 1);
    let mut feed = Scripted::new(items, &clock);
    let mut sched = Scheduler::new(timing, gate.mode, gate.queue, gate.history);
    let st = run(
        &mut feed,
        &mut sched,
        &clock,
        Waiting {
            setting: WaitSetting::Sleep,
            spin_ns: 0,
            poll_ns: u64::MAX / 4,
        },
        Outputs::new(),
        &RunOptions {
            count: Some(decisions.len() as u64),
            idle_timeout: None,
            keep_outcomes: true,
        },
        &|| false,
    )
    .expect("a scripted feed does not fail");
    Ok(st)
}
