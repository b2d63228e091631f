//! The gate on a simulated clock: ordering, late decisions, each coincidence mode,
//! pulse times, a full queue — deterministic — and the purity/yield closed forms on
//! Poisson arrivals.

use super::output::PulseSink;
use super::quality::{simulate_gate, sort_quality, Arrivals, Scripted};
use super::*;
use guvsort_proto::ReasonCode;
use std::sync::{Arc, Mutex};

const MS: u64 = 1_000_000;
const US: u64 = 1_000;

fn decision(i: u64, sort: bool, acq_ns: u64) -> SortDecision {
    let e = guvsort_proto::ContourEvent::new(1, i, acq_ns, i);
    let (v, r) = if sort {
        (Verdict::Sort, ReasonCode::SORT)
    } else {
        (Verdict::NoSort, ReasonCode::NOT_TARGET)
    };
    let mut d = SortDecision::new(&e, v, r);
    d.class = if sort { 2 } else { 1 };
    d.posterior = 0.99;
    d.ln_k = 0.9;
    d
}

fn timing() -> Timing {
    Timing {
        delay_ns: 2 * MS,
        lead_ns: 100 * US,
        pulse_ns: 80 * US,
        window_ns: 100 * US,
        setup_ns: 50 * US,
    }
}

struct Capture(Arc<Mutex<Vec<Pulse>>>);
impl PulseSink for Capture {
    fn write(&mut self, p: &Pulse) -> std::io::Result<()> {
        self.0.lock().unwrap().push(*p);
        Ok(())
    }
}

/// Runs the gate loop on `items` (read time, decision) and returns its stats and the
/// pulses the output got.
fn gate_run(items: Vec<(u64, SortDecision)>, mode: Mode, queue: usize) -> (GateStats, Vec<Pulse>) {
    let n = items.len() as u64;
    let clock = Simulated::new(0, 1);
    let mut feed = Scripted::new(items, &clock);
    let mut sched = Scheduler::new(timing(), mode, queue, 1024);
    let got = Arc::new(Mutex::new(Vec::new()));
    let mut outputs = Outputs::new();
    outputs.add("capture", Box::new(Capture(Arc::clone(&got))), 1 << 16);
    let st = run(
        &mut feed,
        &mut sched,
        &clock,
        Waiting {
            setting: WaitSetting::Sleep,
            spin_ns: 10 * US,
            poll_ns: 100 * US,
        },
        outputs,
        &RunOptions {
            count: Some(n),
            idle_timeout: None,
            keep_outcomes: true,
        },
        &|| false,
    )
    .unwrap();
    let pulses = got.lock().unwrap().clone();
    (st, pulses)
}

fn assert_balanced(st: &GateStats) {
    let c = st.counts;
    assert!(c.balanced(), "{c:?}");
    assert_eq!(
        c.pending, 0,
        "everything pending was fired at the end: {c:?}"
    );
    assert_eq!(c.read, st.decisions);
    assert_eq!(
        st.outputs[0].written, c.fired,
        "every fired pulse reached the output"
    );
    assert_eq!(st.outputs[0].dropped, 0);
}

#[test]
fn pulses_fire_in_arrival_order_at_arrival_minus_lead_whatever_the_read_order() {
    // Acquired at 1.0, 1.3, 1.6 ms; decisions read in the order 3, 1, 2, all in time.
    let t = timing();
    let items = vec![
        (1200 * US, decision(3, true, 1600 * US)),
        (1400 * US, decision(1, true, 1000 * US)),
        (1500 * US, decision(2, true, 1300 * US)),
    ];
    let (st, pulses) = gate_run(items, Mode::Purity, 16);
    assert_balanced(&st);
    assert_eq!(st.counts.fired, 3);
    let order: Vec<u64> = pulses.iter().map(|p| p.trigger.event_index).collect();
    assert_eq!(order, [1, 2, 3]);
    for p in &pulses {
        let acq = p.trigger.acq_ns;
        assert_eq!(p.trigger.fire_ns, acq + t.delay_ns - t.lead_ns);
        assert_eq!(p.trigger.arrival_ns, acq + t.delay_ns);
        assert_eq!(p.trigger.pulse_ns, t.pulse_ns, "the configured pulse width");
        // Fired at its time, never before; on the simulated clock within the spin's
        // few clock reads.
        assert!(p.fired_ns >= p.trigger.fire_ns);
        assert!(p.fired_ns - p.trigger.fire_ns < 100, "{p:?}");
    }
    // Margins: fire − read, e.g. event 1: (1000 + 2000 − 100) − 1400 µs = 1500 µs.
    assert_eq!(st.margin_ns.len(), 3);
    let min = st.margin_ns.min().unwrap();
    assert!((min - 1_500_000).abs() < 10, "{min}");
}

#[test]
fn a_decision_after_its_commit_time_is_late_counted_with_how_late() {
    let t = timing();
    // Commit of an event acquired at 0 + 1 ms: 1 + 2 − 0.1 − 0.05 = 2.85 ms.
    let commit = MS + t.delay_ns - t.lead_ns - t.setup_ns;
    let items = vec![
        (commit - 10 * US, decision(1, true, MS)),     // in time
        (commit + 10 * US, decision(2, true, MS + 1)), // 10 µs late
        (5 * MS, decision(3, true, MS + 2)),           // after its fire time too
        (5 * MS, decision(4, false, MS + 3)),          // a non-target is never late
    ];
    let (st, pulses) = gate_run(items, Mode::Yield, 16);
    assert_balanced(&st);
    assert_eq!(
        (st.counts.fired, st.counts.late, st.counts.not_target),
        (1, 2, 1)
    );
    assert_eq!(pulses.len(), 1);
    assert_eq!(pulses[0].trigger.event_index, 1);
    assert_eq!(st.late_by_ns.len(), 2);
    let min_late = st.late_by_ns.min();
    assert!((9_990..=10_010).contains(&min_late), "{min_late}");
    // The one read after its fire time has a negative margin.
    assert!(st.margin_ns.min().unwrap() < 0);
    let outcome = |i| {
        st.outcomes
            .iter()
            .find(|e| e.event_index == i)
            .unwrap()
            .outcome
    };
    assert_eq!(outcome(2), Outcome::Late);
    assert_eq!(outcome(4), Outcome::NotTarget);
}

/// A target at 1 ms, a non-target `gap` later, a second target 5 ms later alone.
fn neighbours(gap_ns: u64, second_is_target: bool) -> Vec<(u64, SortDecision)> {
    vec![
        (1100 * US, decision(1, true, MS)),
        (1150 * US, decision(2, second_is_target, MS + gap_ns)),
        (6100 * US, decision(3, true, 6 * MS)),
    ]
}

#[test]
fn purity_aborts_for_a_non_target_in_the_window_only() {
    let half = timing().window_ns / 2;
    let (st, pulses) = gate_run(neighbours(half, false), Mode::Purity, 16);
    assert_balanced(&st);
    assert_eq!((st.counts.fired, st.counts.aborted), (1, 1));
    assert_eq!(pulses[0].trigger.event_index, 3);
    // Just outside the window: fired.
    let (st, _) = gate_run(neighbours(half + 1, false), Mode::Purity, 16);
    assert_eq!((st.counts.fired, st.counts.aborted), (2, 0));
    // A target neighbour does not abort in purity mode; both fire.
    let (st, _) = gate_run(neighbours(10 * US, true), Mode::Purity, 16);
    assert_eq!((st.counts.fired, st.counts.aborted), (3, 0));
    let o = st.outcomes.iter().map(|e| e.outcome).collect::<Vec<_>>();
    assert!(o.iter().all(|x| *x == Outcome::Fired));
}

#[test]
fn yield_fires_anyway_and_single_aborts_for_any_neighbour() {
    let (st, _) = gate_run(neighbours(10 * US, false), Mode::Yield, 16);
    assert_balanced(&st);
    assert_eq!((st.counts.fired, st.counts.aborted), (2, 0));
    let (st, _) = gate_run(neighbours(10 * US, true), Mode::Single, 16);
    assert_balanced(&st);
    // Both targets of the pair abort each other; the lone one fires.
    assert_eq!((st.counts.fired, st.counts.aborted), (1, 2));
    let (st, _) = gate_run(neighbours(10 * US, false), Mode::Single, 16);
    assert_eq!((st.counts.fired, st.counts.aborted), (1, 1));
}

#[test]
fn a_neighbour_decided_after_the_commit_is_counted_as_coincident() {
    let t = timing();
    let commit = MS + t.delay_ns - t.lead_ns - t.setup_ns;
    let items = vec![
        (1100 * US, decision(1, true, MS)),
        // In the window, but read after the target's commit: the gate could not know.
        (commit + US, decision(2, false, MS + 10 * US)),
    ];
    let (st, _) = gate_run(items, Mode::Purity, 16);
    assert_balanced(&st);
    assert_eq!(st.counts.fired, 1);
    assert_eq!(st.counts.coincident_after_commit, 1);
}

#[test]
fn a_full_queue_drops_and_counts() {
    // Eight targets 200 µs apart, all read at once, early; room for three.
    let items = (0..8)
        .map(|i| (500 * US, decision(i, true, MS + i * 200 * US)))
        .collect();
    let (st, pulses) = gate_run(items, Mode::Yield, 3);
    assert_balanced(&st);
    assert_eq!((st.counts.fired, st.counts.dropped), (3, 5));
    let fired: Vec<u64> = pulses.iter().map(|p| p.trigger.event_index).collect();
    assert_eq!(fired, [0, 1, 2]);
    assert_eq!(
        st.outcomes
            .iter()
            .filter(|e| e.outcome == Outcome::Dropped)
            .count(),
        5
    );
}

#[test]
fn signed_histogram_quantiles() {
    let mut h = SignedHistogram::default();
    for v in [-3000_i64, -1000, 1000, 2000, 3000] {
        h.record(v);
    }
    assert_eq!(h.min(), Some(-3000));
    let near = |a: Option<i64>, b: i64| (a.unwrap() - b).abs() <= b.abs() / 500 + 1;
    assert!(near(h.quantile(0.2), -3000));
    assert!(near(h.quantile(0.4), -1000));
    assert!(near(h.quantile(0.5), 1000));
    assert!(near(h.quantile(1.0), 3000));
    assert_eq!(h.share_below(-2000), 0.2);
    assert_eq!(h.share_below(0), 0.4);
    assert_eq!(h.share_below(1500), 0.6);
    assert_eq!(h.share_below(10_000), 1.0);
}

// --- Poisson arrivals: purity and yield against closed forms -----------------------

fn stream(n: u64, target_share: f64, seed: u64) -> Vec<SortDecision> {
    let mut r = guvsort_core::rng::Rng::new(seed);
    (0..n)
        .map(|i| decision(i, r.uniform() < target_share, 0))
        .collect()
}

fn gate_section(mode: Mode, window_us: f64) -> GateSection {
    GateSection {
        mode,
        delay_us: Some(2000.0),
        pulse_us: window_us,
        window_us: Some(window_us),
        ..GateSection::default()
    }
}

fn quality_of(d: &[SortDecision], st: &GateStats, window_us: f64) -> quality::SortQuality {
    let truth = |_: u32, i: u64| d[i as usize].verdict == Verdict::Sort.code();
    let targets = d
        .iter()
        .filter(|x| x.verdict == Verdict::Sort.code())
        .count() as u64;
    sort_quality(&st.outcomes, (window_us * 1e3) as u64, &truth, targets)
}

#[test]
fn single_mode_fires_a_target_with_probability_exp_minus_rate_times_window() {
    // Every event a target; one fires iff no other arrival within ±w/2: e^(−λw).
    let (rate, w_us) = (4000.0, 100.0);
    let expected = (-rate * w_us * 1e-6_f64).exp();
    for seed in 1..=5 {
        let d = stream(20_000, 1.0, seed);
        let st = simulate_gate(
            &d,
            &Arrivals {
                rate_hz: rate,
                latency_ns: 100 * US,
                seed,
            },
            &gate_section(Mode::Single, w_us),
        )
        .unwrap();
        assert!(st.counts.balanced() && st.counts.pending == 0);
        let f = st.counts.fired as f64 / 20_000.0;
        assert!(
            (f - expected).abs() < 0.015,
            "seed {seed}: {f} vs {expected}"
        );
        let q = quality_of(&d, &st, w_us);
        assert_eq!(q.purity, Some(1.0));
    }
}

#[test]
fn purity_and_yield_modes_match_their_closed_forms() {
    // A share p of targets at rate λ, window w, decisions known before commit.
    // purity mode: a target fires iff no non-target within ±w/2 → yield e^(−λ(1−p)w),
    //   and the sorted fraction holds targets only → purity 1.
    // yield mode: every target fires → yield 1; a non-target is deflected iff a
    //   target lies within ±w/2 → purity p / (p + (1−p)(1 − e^(−λpw))).
    let (rate, w_us, p) = (2000.0, 150.0, 0.3);
    let lw = rate * w_us * 1e-6;
    for seed in 1..=5 {
        let d = stream(20_000, p, seed);
        let arr = Arrivals {
            rate_hz: rate,
            latency_ns: 200 * US,
            seed: seed + 100,
        };
        let share = d
            .iter()
            .filter(|x| x.verdict == Verdict::Sort.code())
            .count() as f64
            / 20_000.0;
        let st = simulate_gate(&d, &arr, &gate_section(Mode::Purity, w_us)).unwrap();
        let q = quality_of(&d, &st, w_us);
        assert_eq!(q.purity, Some(1.0), "seed {seed}");
        let want = (-lw * (1.0 - share)).exp();
        let y = q.yield_.unwrap();
        assert!(
            (y - want).abs() < 0.02,
            "seed {seed}: purity-mode yield {y} vs {want}"
        );

        let st = simulate_gate(&d, &arr, &gate_section(Mode::Yield, w_us)).unwrap();
        let q = quality_of(&d, &st, w_us);
        assert_eq!(q.yield_, Some(1.0));
        let want = share / (share + (1.0 - share) * (1.0 - (-lw * share).exp()));
        let pu = q.purity.unwrap();
        assert!(
            (pu - want).abs() < 0.01,
            "seed {seed}: yield-mode purity {pu} vs {want}"
        );
        assert_eq!(st.counts.late + st.counts.dropped, 0);
    }
}

/// A feed whose reader is stopped (SIGSTOP, a debugger) right after a poll found
/// nothing: the pause outlasts the idle timeout, and what arrived meanwhile waits in
/// the buffer for the next poll.
struct PausedAfterEmpty {
    batches: std::collections::VecDeque<Vec<SortDecision>>,
    pause: std::time::Duration,
}

impl Subscriber<SortDecision> for PausedAfterEmpty {
    fn poll(&mut self, f: &mut dyn FnMut(&SortDecision)) -> Result<usize, TransportError> {
        let batch = self.batches.pop_front().unwrap_or_default();
        if batch.is_empty() {
            std::thread::sleep(std::mem::take(&mut self.pause));
        }
        batch.iter().for_each(&mut *f);
        Ok(batch.len())
    }
    fn wait(
        &mut self,
        _timeout: std::time::Duration,
        f: &mut dyn FnMut(&SortDecision),
    ) -> Result<usize, TransportError> {
        self.poll(f)
    }
}

#[test]
fn a_gate_resumed_after_a_pause_longer_than_its_idle_timeout_reads_its_buffer_first() {
    // Stop 25's CI: a gate SIGSTOPped for 4 s with `--idle-timeout 3` exited on resume
    // and left ~950 decisions unread in its buffer, counted nowhere.
    let idle = std::time::Duration::from_millis(20);
    let mut feed = PausedAfterEmpty {
        batches: [
            vec![decision(0, false, 0)],
            vec![],
            (1..=5).map(|i| decision(i, i % 2 == 0, i * MS)).collect(),
        ]
        .into(),
        pause: 3 * idle,
    };
    let clock = Simulated::new(0, 1);
    let st = run(
        &mut feed,
        &mut Scheduler::new(timing(), Mode::Yield, 16, 1024),
        &clock,
        Waiting {
            setting: WaitSetting::Sleep,
            spin_ns: 10 * US,
            poll_ns: 100 * US,
        },
        Outputs::new(),
        &RunOptions {
            count: None,
            idle_timeout: Some(idle),
            keep_outcomes: false,
        },
        &|| false,
    )
    .unwrap();
    assert_eq!(
        st.decisions, 6,
        "the decisions waiting after the pause were not read"
    );
    assert_eq!(st.counts.read, 6);
    assert!(feed.batches.is_empty());
}
