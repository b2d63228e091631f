//! The whole sort path in one process: [`serve`](crate::serve::serve) in a thread, a
//! gate in a thread, and a replay of contours from the calling thread, over iceoryx2
//! or zenoh — what `guvsort demo` runs and what the end-to-end tests drive.
//!
//! Order of start-up, each wait bounded by [`InProcess::connect_timeout`]: the sorter
//! starts; the gate subscribes to the decisions and says so; the replayer opens its
//! ports and waits until the sorter has subscribed to the events; after
//! [`InProcess::settle`] (zenoh: so that the sorter's decision publisher has learnt of
//! both subscribers before the first decision; a put before that is lost) the
//! measurement and the events go out. The sorter stops after as many events as were
//! sent (`ServeOptions::max_events`), the gate after as many decisions.

use crate::client::{self, Client, ClientTransport, ReplayOptions, ReplayStats};
use crate::gate::{self, GateSection, GateStats, Outputs, RunOptions};
use crate::serve::{self, ServeError, ServeOptions, ServeSummary};
use crate::SorterConfig;
use guvsort_core::geometry::Point;
use guvsort_proto::MeasurementInfo;
use guvsort_transport::{ServiceNames, TransportError};
use std::time::Duration;

/// How the in-process run connects and replays.
#[derive(Debug, Clone)]
pub struct InProcess {
    /// The clients' side of the transport `cfg.transport` names for the sorter.
    pub client: ClientTransport,
    /// The replay (rate, loops, measurement id, drain timeout).
    pub replay: ReplayOptions,
    /// The gate stops after this long without a decision.
    pub gate_idle_timeout: Duration,
    /// The gate's timing, coincidence mode and waiting (its outputs are not opened:
    /// the run keeps every event's outcome instead, [`GateStats::outcomes`]).
    pub gate: GateSection,
    /// Bound on each start-up wait (gate open, sorter subscribed).
    pub connect_timeout: Duration,
    /// Pause between the sorter's subscription and the first event.
    pub settle: Duration,
}

/// What an in-process run gave.
#[derive(Debug)]
pub struct InProcessRun {
    /// The replayer's view: one decision per event, latencies.
    pub replay: ReplayStats,
    /// The sorter's counters and final report.
    pub summary: ServeSummary,
    /// What the gate read and fired, with every event's outcome.
    pub gate: GateStats,
}

/// An in-process run failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum HarnessError {
    /// The replayer's ports or the replay itself.
    #[error("replay: {0}")]
    Replay(#[from] TransportError),
    /// The gate could not subscribe, or failed while consuming.
    #[error("gate: {0}")]
    Gate(String),
    /// The sorter stopped with an error.
    #[error("serve: {0}")]
    Serve(#[from] ServeError),
    /// A thread panicked, or did not answer in time.
    #[error("the {0} thread panicked or did not answer")]
    Thread(&'static str),
}

/// Runs serve + gate + replay of `contours` (announced by `info`) with `cfg`.
///
/// # Errors
/// [`HarnessError`]: which side failed and why.
pub fn run(
    cfg: &SorterConfig,
    contours: &[Vec<Point>],
    info: &MeasurementInfo,
    opts: &InProcess,
) -> Result<InProcessRun, HarnessError> {
    opts.gate
        .timing()
        .map_err(|e| HarnessError::Gate(e.to_string()))?;
    // A config the sorter refuses is said as such, not as the replayer's timeout
    // waiting for a sorter that never started.
    cfg.validate()
        .map_err(|e| HarnessError::Serve(ServeError::Service(e.into())))?;
    let n = (contours.len() * opts.replay.loops.max(1)) as u64;
    let names = ServiceNames::new(&cfg.transport.service_prefix, &cfg.instrument)?;
    let serve_cfg = cfg.clone();
    let server = std::thread::Builder::new()
        .name("harness-serve".into())
        .spawn(move || {
            serve::serve(
                &serve_cfg,
                ServeOptions {
                    max_events: Some(n),
                    ..ServeOptions::default()
                },
            )
        })
        .map_err(|_| HarnessError::Thread("serve"))?;
    // The gate subscribes before any event flows.
    let (ready_tx, ready_rx) = crossbeam_channel::bounded::<Result<(), String>>(1);
    let (gate_names, gate_client) = (names.clone(), opts.client.clone());
    let gate_opts = RunOptions {
        count: Some(n),
        idle_timeout: Some(opts.gate_idle_timeout),
        keep_outcomes: true,
    };
    let gate_cfg = opts.gate.clone();
    let gate = std::thread::Builder::new()
        .name("harness-gate".into())
        .spawn(move || {
            let (_client, mut d) = match Client::open(gate_client, gate_names)
                .and_then(|c| c.decisions().map(|d| (c, d)))
            {
                Ok(x) => x,
                Err(e) => {
                    let _ = ready_tx.send(Err(e.to_string()));
                    return Err(e.to_string());
                }
            };
            let _ = ready_tx.send(Ok(()));
            gate::run_monotonic(
                d.subscriber(),
                &gate_cfg,
                Outputs::new(),
                &gate_opts,
                &|| false,
            )
            .map_err(|e| e.to_string())
        })
        .map_err(|_| HarnessError::Thread("gate"))?;
    ready_rx
        .recv_timeout(opts.connect_timeout)
        .map_err(|_| HarnessError::Thread("gate"))?
        .map_err(HarnessError::Gate)?;
    let c = Client::open(opts.client.clone(), names)?;
    let mut feeder = c.feeder(true)?;
    let mut decisions = c.decisions()?;
    if let Err(e) = feeder.wait_for_sorter(opts.connect_timeout) {
        // The sorter may have stopped with an error of its own: that is the cause.
        if server.is_finished() {
            if let Ok(Err(s)) = server.join() {
                return Err(HarnessError::Serve(s));
            }
        }
        return Err(e.into());
    }
    std::thread::sleep(opts.settle);
    let replay = client::replay(contours, info, &mut feeder, &mut decisions, &opts.replay)?;
    let summary = server.join().map_err(|_| HarnessError::Thread("serve"))??;
    let gate = gate
        .join()
        .map_err(|_| HarnessError::Thread("gate"))?
        .map_err(HarnessError::Gate)?;
    Ok(InProcessRun {
        replay,
        summary,
        gate,
    })
}
