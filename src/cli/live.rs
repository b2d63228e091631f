//! `guvsort serve`, `replay`, `gate`, `monitor`: the live sort path and its ends.
//! `serve` records (`--record`, `[record]`) and serves the dashboard (`[dashboard]`) as
//! [`crate::service::serve`] describes; `monitor --http` is the dashboard fed over
//! zenoh ([`monitor_http`]).

use super::{exit, CliError, CliResult};
use crate::client::{self, Client, ClientTransport, Rate, ReplayOptions};
use crate::service::config::SorterConfig;
use crate::service::serve::{self, ServeOptions};
use crate::transport::{ServiceNames, DEFAULT_PREFIX};
use clap::{Args, ValueEnum};
use std::path::PathBuf;
use std::time::Duration;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum TransportArg {
    Iceoryx2,
    Zenoh,
}

/// `--zenoh-mode`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ZenohModeArg {
    /// Listen and/or connect on explicit endpoints (e.g. straight to the sorter).
    Peer,
    /// Everything through the one router of --connect (a lab router).
    Client,
}

/// Where a client finds the sorter.
#[derive(Debug, Clone, Args)]
pub struct ClientArgs {
    /// Instrument id (names the services: <prefix>/<instrument>/events, …).
    #[arg(long, default_value = "rtdc1")]
    pub instrument: String,
    /// Service-name prefix.
    #[arg(long, default_value = DEFAULT_PREFIX)]
    pub service_prefix: String,
    /// zenoh endpoint(s) to connect to, e.g. tcp/127.0.0.1:7447.
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// zenoh endpoint(s) to listen on.
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// zenoh: peer, or client of the one router of --connect (behind a lab router,
    /// deploy/zenoh/router-lab.json5: client).
    #[arg(long, value_enum, default_value = "peer")]
    pub zenoh_mode: ZenohModeArg,
    /// zenoh mutual TLS: the lab CA's certificate (PEM); endpoints are then
    /// quic/HOST:PORT (the lab router) or tls/HOST:PORT (deploy/zenoh/make-lab-certs.sh
    /// makes the CA and certificates).
    #[arg(long, value_name = "PEM")]
    pub tls_root_ca: Option<PathBuf>,
    /// zenoh mutual TLS: this process's certificate (PEM, signed by the lab CA); its
    /// common name is the identity the router's access control knows.
    #[arg(long, value_name = "PEM")]
    pub tls_certificate: Option<PathBuf>,
    /// zenoh mutual TLS: the certificate's private key (PEM, mode 0600).
    #[arg(long, value_name = "PEM")]
    pub tls_private_key: Option<PathBuf>,
    /// zenoh user/password authentication: the username (with --zenoh-password-file).
    #[arg(long, value_name = "NAME")]
    pub zenoh_user: Option<String>,
    /// zenoh user/password authentication: a file whose first line is the password.
    #[arg(long, value_name = "FILE")]
    pub zenoh_password_file: Option<PathBuf>,
}

impl ClientArgs {
    pub(crate) fn zenoh_mode(&self) -> crate::transport::ZenohMode {
        match self.zenoh_mode {
            ZenohModeArg::Peer => crate::transport::ZenohMode::Peer,
            ZenohModeArg::Client => crate::transport::ZenohMode::Client,
        }
    }

    /// The zenoh certificates and credentials of the flags.
    pub(crate) fn zenoh_security(&self) -> crate::transport::ZenohSecurity {
        crate::transport::ZenohSecurity {
            root_ca: self.tls_root_ca.clone(),
            certificate: self.tls_certificate.clone(),
            private_key: self.tls_private_key.clone(),
            user: self.zenoh_user.clone(),
            password_file: self.zenoh_password_file.clone(),
        }
    }

    pub(crate) fn open(&self, t: TransportArg) -> Result<Client, CliError> {
        let names = ServiceNames::new(&self.service_prefix, &self.instrument)
            .map_err(CliError::bad_input)?;
        let transport = match t {
            TransportArg::Iceoryx2 => ClientTransport::Iceoryx2,
            TransportArg::Zenoh => ClientTransport::Zenoh {
                listen: self.listen.clone(),
                connect: self.connect.clone(),
                security: self.zenoh_security(),
                mode: self.zenoh_mode(),
            },
        };
        Client::open(transport, names).map_err(CliError::from)
    }
}

#[derive(Debug, Clone, Args)]
#[command(after_help = "\
The scene config (TOML) is documented in guvsort::service::config and in deploy/scenes/.
SIGINT/SIGTERM: the events already received are decided, the final report is emitted,
exit 0 (a recording is finished first: merged into OUT.rtdc with the final report).
--record OUT.rtdc / [record]: every decided event with its result, crash-safe segments;
leftover segments of a run that did not finish are recovered first (OUT.recovered-N.rtdc),
and a finished recording already at OUT.rtdc is moved to OUT.previous-N.rtdc: no run
replaces another's file.
--state S.json / [state]: resume from S.json if it exists (no new warm-up; a corrupt or
mismatching file is exit 3, never a silent fresh start), persist to it every
[state] interval_s (default 5 s) and at shutdown, atomically. Format, field by field:
guvsort::service::state and deploy/README.md.
[dashboard] http = \"127.0.0.1:8080\": the live page served by this process. Example:
  guvsort serve --config deploy/scenes/sort-stiff.toml --record run1.rtdc --state rtdc1.state.json
  guvsort replay mixed.rtdc --to iceoryx2 --rate 4000")]
pub struct ServeArgs {
    /// Scene config (TOML). Without it: defaults (iceoryx2 in, busy-poll, 2 components).
    #[arg(long, value_name = "SCENE.toml")]
    pub config: Option<PathBuf>,
    /// Start from this model instead of warming up: the `analyze --json` output of a
    /// calibration run (its populations' weight, lnk_mean, lnk_sd).
    #[arg(long, value_name = "ANALYSIS.json")]
    pub prior: Option<PathBuf>,
    /// Stop after this many events.
    #[arg(long)]
    pub max_events: Option<u64>,
    /// Print the summary as JSON on stdout.
    #[arg(long)]
    pub json: bool,
    /// Log measurements and each population report on stderr.
    #[arg(long, short)]
    pub verbose: bool,
    /// Record every decided event (contour, features, decision) to this .rtdc file,
    /// crash-safe in segments (`[record] path` in the scene config; this wins).
    #[arg(long, value_name = "OUT.rtdc")]
    pub record: Option<PathBuf>,
    /// Persist the learned state (mixture, per-class running fits, counters) to this
    /// JSON file, and resume from it at start if it exists (`[state] path`; this wins).
    #[arg(long, value_name = "STATE.json")]
    pub state: Option<PathBuf>,
    /// Print a complete scene config (every key at its default, with its type and
    /// meaning as a comment) and exit.
    #[arg(long)]
    pub print_config: bool,
    #[command(flatten)]
    pub realtime: RealtimeArgs,
}

/// `[realtime]` on the command line (serve and gate), over the config file's.
#[derive(Debug, Clone, Args)]
pub struct RealtimeArgs {
    /// Pin to these CPUs (comma-separated; [realtime] cpus).
    #[arg(long, value_delimiter = ',')]
    pub cpus: Vec<usize>,
    /// SCHED_FIFO priority 1–99 of the hot thread ([realtime] fifo_priority).
    #[arg(long)]
    pub fifo_priority: Option<u8>,
    /// Lock all memory at start ([realtime] mlock).
    #[arg(long)]
    pub mlock: bool,
}

impl RealtimeArgs {
    /// Puts the flags given over `r`.
    pub fn apply_to(&self, r: &mut crate::service::config::RealtimeSection) {
        if !self.cpus.is_empty() {
            r.cpus.clone_from(&self.cpus);
        }
        if let Some(p) = self.fifo_priority {
            r.fifo_priority = p;
        }
        r.mlock |= self.mlock;
    }
}

pub fn run_serve(a: &ServeArgs) -> CliResult {
    if a.print_config {
        print!("{}", crate::service::config::reference_toml());
        return Ok(());
    }
    let mut cfg = match &a.config {
        Some(p) => crate::io::config::load_config(p)
            .map_err(|e| CliError::bad_input(anyhow::anyhow!(e)))?,
        None => SorterConfig::default(),
    };
    if let Some(p) = &a.record {
        cfg.record.path = Some(p.clone());
        cfg.validate()
            .map_err(|e| CliError::bad_input(anyhow::anyhow!("--record: {e}")))?;
    }
    if let Some(p) = &a.state {
        cfg.state.path = Some(p.clone());
        cfg.validate()
            .map_err(|e| CliError::bad_input(anyhow::anyhow!("--state: {e}")))?;
    }
    a.realtime.apply_to(&mut cfg.realtime);
    cfg.validate()
        .map_err(|e| CliError::bad_input(anyhow::anyhow!("--cpus/--fifo-priority: {e}")))?;
    // Where the recording and the state go, from the flags or the config: a missing
    // directory is refused now, not found at the first measurement (the recording) or
    // at every state write.
    if let Some(p) = &cfg.record.path {
        super::check_output("--record / [record] path", p)?;
    }
    if let Some(p) = &cfg.state.path {
        super::check_output("--state / [state] path", p)?;
    }
    let prior = a
        .prior
        .as_deref()
        .map(crate::io::prior::load_prior)
        .transpose()
        .map_err(|e| CliError::bad_input(anyhow::anyhow!(e)))?;
    let stop = crate::cli::signals::stop_flag();
    if a.verbose {
        eprintln!(
            "guvsort serve: instrument {}, input {:?} ({:?}), decisions {:?}, reports {:?}",
            cfg.instrument,
            cfg.transport.input,
            cfg.transport.wait,
            cfg.transport.decisions,
            cfg.transport.reports
        );
    }
    let s = serve::serve(
        &cfg,
        ServeOptions {
            max_events: a.max_events,
            stop: Some(stop),
            prior,
            dashboard_addr: None,
        },
    )
    .map_err(|e| match e {
        serve::ServeError::Resume(_) => CliError::bad_input(anyhow::anyhow!(e)),
        e => CliError::from(anyhow::anyhow!(e)),
    })?;
    let c = &s.counters;
    let reasons = client::reason_counts(&c.decisions);
    let drops: Vec<(&str, u64)> = guvsort_proto::DropReason::ALL
        .iter()
        .filter(|r| c.drops[r.code() as usize] > 0)
        .map(|r| (r.name(), c.drops[r.code() as usize]))
        .collect();
    if a.json {
        let v = serde_json::json!({
            "events_in": c.events_in,
            "decisions": c.decided(),
            "drops": c.dropped(),
            "decisions_by_reason": reasons.iter().map(|(k, v)| (k.to_string(), *v)).collect::<std::collections::BTreeMap<_, _>>(),
            "drops_by_reason": drops.iter().map(|(k, v)| (k.to_string(), *v)).collect::<std::collections::BTreeMap<_, _>>(),
            "decisions_unsent": s.decisions_unsent,
            "decisions_discarded": s.decisions_discarded,
            "decisions_discarded_by_reason": { guvsort_proto::DropReason::RECEIVER_FULL.name(): s.decisions_discarded },
            "dead_nodes_cleaned": s.dead_nodes_cleaned,
            "publishers_lost": s.publishers_lost,
            "realtime": s.realtime,
            "reports_sent": s.reports_sent,
            "record_dropped": s.record_dropped,
            "record": s.record.as_ref().map(|r| serde_json::json!({ "path": r.path, "events": r.events, "segments": r.segments })),
            "recovered": s.recovered.as_ref().map(|r| serde_json::json!({ "path": r.path, "events": r.events, "segments": r.segments })),
            "resumed": s.resumed.as_ref().map(|r| serde_json::json!({ "path": r.path, "events_learned": r.events_learned, "events_in": r.events_in, "warmed_up": r.warmed_up })),
            "state_writes": s.state_writes,
            "elapsed_s": s.elapsed.as_secs_f64(),
            "classes": report_json(&s.final_report),
            "model_changes": s.final_report.model_changes,
            "last_model_change": guvsort_proto::PopulationSummary::from(&s.final_report).last_change,
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        println!(
            "guvsort serve: {} events in, {} decisions, {} drops ({:.1} s)",
            c.events_in,
            c.decided(),
            c.dropped(),
            s.elapsed.as_secs_f64()
        );
        println!(
            "  decisions by reason: {}",
            reasons
                .iter()
                .map(|(k, v)| format!("{k} {v}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
        if !drops.is_empty() {
            println!(
                "  drops by reason: {}",
                drops
                    .iter()
                    .map(|(k, v)| format!("{k} {v}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        }
        if s.decisions_discarded > 0 {
            println!(
                "  decision copies discarded for slow receivers: {} {}",
                guvsort_proto::DropReason::RECEIVER_FULL.name(),
                s.decisions_discarded
            );
        }
        println!("  {}", serve::report_line(&s.final_report));
        if s.final_report.model_changes > 0 {
            println!(
                "  mixture-model changes adopted: {} (the last at event {})",
                s.final_report.model_changes, s.final_report.last_change.at_event
            );
        }
        if let Some(r) = &s.resumed {
            println!("  resumed from {} ({} events learned, {} events in before this run); {} state writes", r.path.display(), r.events_learned, r.events_in, s.state_writes);
        }
        if let Some(r) = &s.record {
            println!(
                "  recorded {} events to {} (record_dropped {})",
                r.events,
                r.path.display(),
                s.record_dropped
            );
        }
    }
    Ok(())
}

/// The classes of a report as JSON (NaN-free: unbounded ends are null).
pub fn report_json(r: &guvsort_proto::PopulationReport) -> serde_json::Value {
    // The classes as the recording's log and the dashboard name them
    // (`guvsort_proto::ClassSummary`): one JSON shape of a population report.
    serde_json::to_value(guvsort_proto::PopulationSummary::from(r).classes)
        .expect("a summary serializes")
}

#[derive(Debug, Clone, Args)]
#[command(after_help = "\
Publishes the measurement info, then every contour as a ContourEvent with increasing
event_index and CLOCK_MONOTONIC acquisition timestamps, and collects the decisions:
every event must get exactly one. `--rate max` keeps at most --window events in flight.")]
pub struct ReplayArgs {
    /// Measurement (.rtdc) to replay.
    pub file: PathBuf,
    /// Transport to publish on.
    #[arg(long, value_enum)]
    pub to: TransportArg,
    /// Events per second, or `max`.
    #[arg(long, default_value = "4000")]
    pub rate: String,
    /// Events in flight with `--rate max`.
    #[arg(long, default_value_t = 64)]
    pub window: usize,
    /// Replay the file this many times (indices continue).
    #[arg(long = "loop", default_value_t = 1)]
    pub loops: usize,
    /// Measurement id to publish under.
    #[arg(long, default_value_t = 1)]
    pub measurement_id: u32,
    /// Seconds to wait for a sorter, and for the last decisions.
    #[arg(long, default_value_t = 10.0)]
    pub timeout: f64,
    #[command(flatten)]
    pub client: ClientArgs,
    #[arg(long)]
    pub json: bool,
}

fn parse_rate(s: &str, window: usize) -> Result<Rate, CliError> {
    if s.eq_ignore_ascii_case("max") {
        return Ok(Rate::Max {
            window: window.max(1),
        });
    }
    match s.parse::<f64>() {
        Ok(hz) if hz.is_finite() && hz > 0.0 => Ok(Rate::Hz(hz)),
        _ => Err(CliError::bad_input(anyhow::anyhow!(
            "--rate {s:?}: give events per second (> 0) or `max`"
        ))),
    }
}

pub fn run_replay(a: &ReplayArgs) -> CliResult {
    let refuse = |m: String| Err(CliError::bad_input(anyhow::anyhow!(m)));
    if a.loops == 0 {
        return refuse(
            "--loop 0: give at least 1 (the number of times the file is replayed)".into(),
        );
    }
    if a.window == 0 {
        return refuse("--window 0: give at least 1 (events in flight with --rate max)".into());
    }
    if !(a.timeout.is_finite() && a.timeout > 0.0) {
        return refuse(format!("--timeout {}: give seconds > 0", a.timeout));
    }
    let rate = parse_rate(&a.rate, a.window)?;
    let (meta, contours) = client::load_contours(&a.file).map_err(CliError::bad_input)?;
    if contours.is_empty() {
        return Err(CliError {
            code: exit::NO_EVENTS,
            error: anyhow::anyhow!("{}: no events to replay", a.file.display()),
        });
    }
    let c = a.client.open(a.to)?;
    let mut feeder = c.feeder(true)?;
    let mut decisions = c.decisions()?;
    let mut statuses = c.statuses()?;
    let timeout = Duration::from_secs_f64(a.timeout.max(0.1));
    feeder.wait_for_sorter(timeout).map_err(|e| anyhow::anyhow!("no sorter subscribed to the events ({e}); is `guvsort serve` running with the same --instrument/--service-prefix?"))?;
    let info = client::measurement_info(a.measurement_id, &meta, &a.client.instrument);
    let st = client::replay(
        &contours,
        &info,
        &mut feeder,
        &mut decisions,
        &ReplayOptions {
            rate,
            loops: a.loops,
            measurement_id: a.measurement_id,
            drain_timeout: timeout,
        },
    )?;
    // The sorter answered the measurement before its first event; it is queued by now.
    let status = statuses.status_of(a.measurement_id, Duration::from_secs(1))?;
    if !a.json {
        match &status {
            Some(s) => println!("{}", client::status_line(s)),
            None => println!("measurement {}: no measurement status came (a sorter older than protocol version 2?)", a.measurement_id),
        }
    }
    print_replay(&st, status.as_ref(), a.json)?;
    if st.missing > 0 || st.duplicates > 0 {
        return Err(CliError::from(anyhow::anyhow!(
            "{} events got no decision, {} got more than one",
            st.missing,
            st.duplicates
        )));
    }
    Ok(())
}

/// Latency percentiles of a histogram, µs.
pub fn percentiles(h: &hdrhistogram::Histogram<u64>) -> serde_json::Value {
    if h.is_empty() {
        return serde_json::json!(null);
    }
    serde_json::json!({ "p50": h.value_at_quantile(0.5), "p90": h.value_at_quantile(0.9), "p99": h.value_at_quantile(0.99), "p999": h.value_at_quantile(0.999), "max": h.max(), "n": h.len() })
}

fn print_replay(
    st: &client::ReplayStats,
    status: Option<&guvsort_proto::MeasurementStatus>,
    json: bool,
) -> anyhow::Result<()> {
    let reasons = client::reason_counts(&st.by_reason);
    if json {
        let v = serde_json::json!({
            "measurement_status": status.map(|s| serde_json::json!({
                "state": s.state().map(|x| x.name()), "field": s.field().map(|x| x.name()), "message": s.message(),
                "overridden": crate::service::field_names(s.overridden), "defaulted": crate::service::field_names(s.defaulted),
            })),
            "sent": st.sent, "decisions": st.decisions, "missing": st.missing, "duplicates": st.duplicates, "unexpected": st.unexpected,
            "first_missing": st.per_event.iter().enumerate().filter(|(_, d)| d.is_none()).map(|(i, _)| i).take(20).collect::<Vec<_>>(),
            "rate_hz": st.rate(), "elapsed_s": st.elapsed.as_secs_f64(),
            "by_reason": reasons.iter().map(|(k, v)| (k.to_string(), *v)).collect::<std::collections::BTreeMap<_, _>>(),
            "latency_us": percentiles(&st.latency_us),
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        println!(
            "replay: {} events sent at {:.0} events/s, {} decisions, {} missing, {} duplicate",
            st.sent,
            st.rate(),
            st.decisions,
            st.missing,
            st.duplicates
        );
        println!(
            "  by reason: {}",
            reasons
                .iter()
                .map(|(k, v)| format!("{k} {v}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
        let h = &st.latency_us;
        if !h.is_empty() {
            println!(
                "  send → decision latency µs: p50 {} p90 {} p99 {} p99.9 {} max {}",
                h.value_at_quantile(0.5),
                h.value_at_quantile(0.9),
                h.value_at_quantile(0.99),
                h.value_at_quantile(0.999),
                h.max()
            );
        }
    }
    Ok(())
}

#[derive(Debug, Clone, Args)]
#[command(after_help = "\
Shows each population report as a table: per class weight, n, mean and sd of ln K, the
running collective K with its 95 % CI and the direct-law median, and the counters.
With --http the reports (and the decisions and measurements) of every instrument of the
prefix feed the live web page instead (fit lines derived from the running K).
Example (the sorter listens on tcp/127.0.0.1:7447,
see deploy/scenes/monitor-zenoh.toml):
  guvsort monitor --connect tcp/127.0.0.1:7447
  guvsort monitor --connect tcp/127.0.0.1:7447 --http 127.0.0.1:8080")]
pub struct MonitorArgs {
    /// Transport to read reports from.
    #[arg(long, value_enum, default_value = "zenoh")]
    pub from: TransportArg,
    /// Stop after this many reports.
    #[arg(long)]
    pub count: Option<u64>,
    /// Print each report as one JSON line instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Serve the live dashboard page at this address instead of printing (loopback by
    /// default: the page has no authentication). Subscribes over zenoh to every
    /// instrument of the prefix: `<prefix>/*/population`, `<prefix>/*/decisions`
    /// (down-sampled, see --events-every) and `<prefix>/*/measurements`.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8080")]
    pub http: Option<String>,
    /// With --http: keep every n-th decision for the page's scatter and histogram.
    #[arg(long, default_value_t = 10)]
    pub events_every: u64,
    #[command(flatten)]
    pub client: ClientArgs,
}

pub fn run_monitor(a: &MonitorArgs) -> CliResult {
    if a.count == Some(0) {
        return Err(CliError::bad_input(anyhow::anyhow!(
            "--count 0: give at least 1 (the reports to print before stopping), or leave it out to run until stopped"
        )));
    }
    if a.events_every == 0 {
        return Err(CliError::bad_input(anyhow::anyhow!(
            "--events-every 0: give at least 1 (1 keeps every decision for the page)"
        )));
    }
    if let Some(addr) = &a.http {
        #[cfg(all(feature = "zenoh", feature = "dashboard"))]
        return monitor_http::run(a, addr);
        #[cfg(not(all(feature = "zenoh", feature = "dashboard")))]
        return Err(CliError::bad_input(anyhow::anyhow!(
            "--http {addr}: this binary is built without the zenoh or dashboard feature"
        )));
    }
    let c = a.client.open(a.from)?;
    let mut r = c.reports()?;
    let stop = crate::cli::signals::stop_flag();
    let mut seen = 0u64;
    let mut last: Option<(u64, u64)> = None;
    // On stderr, so that stdout stays the table (or JSON lines): a silent screen looks
    // like a hang when no sorter is running yet.
    let from = a.from.to_possible_value().expect("no variant is skipped");
    let from = from.get_name();
    let what = format!(
        "population reports of instrument {:?} over {from} (prefix {:?})",
        a.client.instrument, a.client.service_prefix
    );
    eprintln!("guvsort monitor: waiting for {what}");
    let started = std::time::Instant::now();
    let mut hinted = false;
    while !stop.load(std::sync::atomic::Ordering::SeqCst) && a.count.is_none_or(|n| seen < n) {
        let mut out = Vec::new();
        r.wait(Duration::from_millis(200), |rep| out.push(*rep))?;
        if seen == 0 && out.is_empty() && !hinted && started.elapsed() >= Duration::from_secs(5) {
            hinted = true;
            eprintln!(
                "guvsort monitor: no report in 5 s. Is `guvsort serve` running for instrument \
                 {:?}, with {from} in transport.reports?{}",
                a.client.instrument,
                if a.from == TransportArg::Zenoh && a.client.connect.is_empty() {
                    " (A sorter on another host: --connect tcp/HOST:PORT.)"
                } else {
                    ""
                }
            );
        }
        for rep in out {
            seen += 1;
            let decided: u64 = rep.decisions.iter().sum();
            let rate = last.map(|(t, n)| {
                (decided.saturating_sub(n)) as f64
                    / ((rep.time_ns.saturating_sub(t)) as f64 * 1e-9).max(1e-9)
            });
            last = Some((rep.time_ns, decided));
            if a.json {
                let v = serde_json::json!({ "report": rep.report_index, "measurement": rep.measurement_id, "events_in": rep.events_in, "decisions": decided, "drops": rep.drops.iter().sum::<u64>(), "decisions_per_s": rate, "by_reason": client::reason_counts(&rep.decisions).into_iter().map(|(k, v)| (k.to_string(), v)).collect::<std::collections::BTreeMap<_, _>>(), "classes": report_json(&rep) });
                println!("{v}");
            } else {
                println!(
                    "report {} (measurement {}): {} events in, {} decisions, {} drops{}",
                    rep.report_index,
                    rep.measurement_id,
                    rep.events_in,
                    decided,
                    rep.drops.iter().sum::<u64>(),
                    rate.map_or(String::new(), |r| format!(", {r:.0} decisions/s"))
                );
                println!("  class  weight      n  ln K mean  ln K sd   K running [95 % CI] (N/m)   K direct median");
                for (i, c) in rep.classes().iter().enumerate() {
                    let v = |x: Option<f64>| x.map_or("-".to_string(), |x| format!("{x:.3}"));
                    println!(
                        "  {i:>5} {:>7.3} {:>6} {:>10.3} {:>8.3}   {:>7} [{}, {}]   {:>10}",
                        c.weight,
                        c.n,
                        c.lnk_mean,
                        c.lnk_sd,
                        v(c.running_k()),
                        v(c.ci_lo()),
                        v(c.ci_hi()),
                        v(c.direct_median())
                    );
                }
                println!(
                    "  decisions: {}",
                    client::reason_counts(&rep.decisions)
                        .iter()
                        .map(|(k, v)| format!("{k} {v}"))
                        .collect::<Vec<_>>()
                        .join(", ")
                );
            }
        }
    }
    Ok(())
}

/// `guvsort monitor --http`: the dashboard fed from zenoh, for every instrument.
///
/// Fit lines: the wire report has no collective fit line, only each class's running
/// collective K (`k_running`). The slope is derived from it by the collective law,
/// `s = CollectiveLaw::slope_for(k_running, L, ln_scale)` (L and `ln_scale` — viscosity,
/// flow rate, channel width — from the instrument's `MeasurementInfo` on
/// `<prefix>/<instrument>/measurements`), and the line is placed through the mean
/// (A, D) of that class's recent decisions that the monitor has seen (the last
/// [`monitor_http::RECENT`] kept ones): `intercept = mean D − s · mean A`. Without a
/// measurement seen (e.g. the acquisition feeds the sorter over iceoryx2) there are no
/// fit lines and L is taken as 20 µm for the validity box. `record_dropped` and the
/// sorted class are not on the wire: shown as 0 and none. Latency p50/p99.9 is that of
/// the decisions received since the previous report (`send_ns − recv_ns`).
#[cfg(all(feature = "zenoh", feature = "dashboard"))]
pub mod monitor_http {
    use super::*;
    use crate::dashboard::{
        dashboard_channel, ClassFit, DashboardConfig, DashboardEvent, DashboardReport,
        DashboardServer, DashboardUpdate, EventBatcher,
    };
    use crate::measurement::{Measurement, Overrides};
    use crate::physics::CollectiveLaw;
    use crate::transport::zenoh::{KeyedSubscription, Session, SessionConfig};
    use guvsort_proto::{MeasurementInfo, PopulationReport, SortDecision};
    use std::collections::{BTreeMap, VecDeque};

    /// Recent kept decisions per instrument used for the fit lines' mean (A, D).
    pub const RECENT: usize = 2000;

    struct Instrument {
        batcher: EventBatcher,
        recent: VecDeque<DashboardEvent>,
        seen: u64,
        every: u64,
        /// (channel width L, ln_scale) of the last measurement.
        meas: Option<(f64, f64)>,
        latency_us: hdrhistogram::Histogram<u64>,
    }

    impl Instrument {
        fn new(id: &str, every: u64) -> Self {
            Instrument {
                batcher: EventBatcher::new(id, every, 32),
                recent: VecDeque::with_capacity(RECENT),
                seen: 0,
                every: every.max(1),
                meas: None,
                latency_us: hdrhistogram::Histogram::new_with_bounds(1, 60_000_000, 3)
                    .expect("valid bounds"),
            }
        }
    }

    /// The fit line of each class of `rep`: slope from `k_running` by the collective
    /// law, through the mean (A, D) of the class's `recent` events.
    pub fn derived_fits(
        rep: &PopulationReport,
        recent: &VecDeque<DashboardEvent>,
        law: &CollectiveLaw,
        channel_width_um: f64,
        ln_scale: f64,
    ) -> Vec<ClassFit> {
        use guvsort_proto::class_flags as f;
        rep.classes()
            .iter()
            .enumerate()
            .map(|(i, c)| {
                if c.flags & f::NO_K_RUNNING != 0 || !(c.k_running.is_finite() && c.k_running > 0.0)
                {
                    return ClassFit::default();
                }
                let (mut n, mut sa, mut sd) = (0.0, 0.0, 0.0);
                for e in recent.iter().filter(|e| e.class as i64 == i as i64) {
                    n += 1.0;
                    sa += f64::from(e.area_um);
                    sd += f64::from(e.deform_corrected);
                }
                if n < 1.0 {
                    return ClassFit::default();
                }
                let s = law.slope_for(c.k_running, channel_width_um, ln_scale);
                ClassFit {
                    slope_per_um2: Some(s),
                    intercept: Some(sd / n - s * sa / n),
                }
            })
            .collect()
    }

    fn instrument_of<'k>(key: &'k str, prefix: &str) -> &'k str {
        key.strip_prefix(prefix)
            .and_then(|k| k.strip_prefix('/'))
            .and_then(|k| k.split('/').next())
            .unwrap_or(key)
    }

    pub fn run(a: &MonitorArgs, addr: &str) -> CliResult {
        let addr: std::net::SocketAddr = addr.parse().map_err(|e| {
            CliError::bad_input(anyhow::anyhow!(
                "--http {addr:?}: {e} (give ip:port, e.g. 127.0.0.1:8080)"
            ))
        })?;
        let prefix = a.client.service_prefix.trim_end_matches('/').to_string();
        let names =
            ServiceNames::new(&prefix, &a.client.instrument).map_err(CliError::bad_input)?;
        let session = Session::open(
            &names,
            &SessionConfig {
                listen: a.client.listen.clone(),
                connect: a.client.connect.clone(),
                security: a.client.zenoh_security(),
                mode: a.client.zenoh_mode(),
            },
        )?;
        let mut reports = KeyedSubscription::<PopulationReport>::new(
            &session,
            &format!("{prefix}/*/population"),
            64,
        )?;
        let mut decisions = KeyedSubscription::<SortDecision>::new(
            &session,
            &format!("{prefix}/*/decisions"),
            65_536,
        )?;
        let mut measurements = KeyedSubscription::<MeasurementInfo>::new(
            &session,
            &format!("{prefix}/*/measurements"),
            64,
        )?;
        let (tx, feed) = dashboard_channel(1024);
        let server = DashboardServer::start(
            DashboardConfig {
                addr,
                title: format!("guvsort monitor · {prefix}"),
                ..DashboardConfig::default()
            },
            feed,
        )?;
        eprintln!("guvsort monitor: dashboard on http://{}/ (zenoh {prefix}/*/population, decisions, measurements)", server.local_addr());
        if let Some(w) = crate::dashboard::exposure_warning(server.local_addr()) {
            eprintln!("guvsort monitor: {w}");
        }
        let stop = crate::cli::signals::stop_flag();
        let law = CollectiveLaw::default();
        let mut inst: BTreeMap<String, Instrument> = BTreeMap::new();
        let mut seen_reports = 0u64;
        let every = a.events_every;
        while !stop.load(std::sync::atomic::Ordering::SeqCst)
            && a.count.is_none_or(|n| seen_reports < n)
        {
            measurements.wait(Duration::from_millis(1), |key, m| {
                let id = instrument_of(key, &prefix).to_string();
                let meas =
                    Measurement::resolve(&crate::service::raw_meta(m), &Overrides::default());
                match meas {
                    Ok(meas) => {
                        inst.entry(id.clone())
                            .or_insert_with(|| Instrument::new(&id, every))
                            .meas = Some((meas.channel_width_um, meas.ln_scale()))
                    }
                    Err(e) => eprintln!(
                        "guvsort monitor: {id}: measurement {}: {e}",
                        m.measurement_id
                    ),
                }
            })?;
            decisions.wait(Duration::from_millis(20), |key, d| {
                let id = instrument_of(key, &prefix).to_string();
                let s = inst
                    .entry(id.clone())
                    .or_insert_with(|| Instrument::new(&id, every));
                if d.recv_ns != 0 && d.send_ns >= d.recv_ns {
                    let _ = s.latency_us.record(((d.send_ns - d.recv_ns) / 1000).max(1));
                }
                if let Some(e) = DashboardEvent::from_decision(d) {
                    s.seen += 1;
                    if (s.seen - 1).is_multiple_of(s.every) {
                        if s.recent.len() == RECENT {
                            s.recent.pop_front();
                        }
                        s.recent.push_back(e);
                    }
                }
                if let Some(u) = s.batcher.push(d) {
                    tx.try_send(u);
                }
            })?;
            reports.wait(Duration::from_millis(20), |key, rep| {
                seen_reports += 1;
                let id = instrument_of(key, &prefix).to_string();
                let s = inst
                    .entry(id.clone())
                    .or_insert_with(|| Instrument::new(&id, every));
                if let Some(u) = s.batcher.flush() {
                    tx.try_send(u);
                }
                let (l, fits) = match s.meas {
                    Some((l, ln_scale)) => (l, derived_fits(rep, &s.recent, &law, l, ln_scale)),
                    None => (20.0, Vec::new()),
                };
                let h = &s.latency_us;
                let lat = if h.is_empty() {
                    (None, None)
                } else {
                    (
                        Some(h.value_at_quantile(0.5) as f64),
                        Some(h.value_at_quantile(0.999) as f64),
                    )
                };
                s.latency_us.reset();
                // No mixture kind: the wire report does not carry it (the page says
                // "model kind not reported"); model changes come with the report.
                let report = DashboardReport::from_report(rep, l, &fits, lat, 0, None);
                tx.try_send(DashboardUpdate::Report {
                    instrument: id,
                    report,
                });
            })?;
        }
        server.stop()?;
        Ok(())
    }

    #[cfg(test)]
    mod tests {
        use super::*;
        use guvsort_proto::{class_flags, ClassStats};

        #[test]
        fn derived_fit_line_has_the_law_slope_through_the_class_mean() {
            let law = CollectiveLaw::default();
            let (l, ln_scale) = (20.0, crate::physics::laws::ln_scale(4.7, 0.08, 20.0));
            let mut rep = PopulationReport::new(1, 0, 0);
            rep.n_classes = 2;
            rep.classes[0] = ClassStats {
                flags: class_flags::VALID | class_flags::NO_K_RUNNING,
                ..ClassStats::default()
            };
            rep.classes[1] = ClassStats {
                flags: class_flags::VALID,
                k_running: 0.2,
                n: 3,
                ..ClassStats::default()
            };
            let ev = |a: f32, d: f32, class: i8| DashboardEvent {
                event_index: 0,
                area_um: a,
                deform_corrected: d,
                ln_k: None,
                class,
                verdict: 0,
                reason: 0,
            };
            let recent: VecDeque<_> = [ev(100.0, 0.01, 1), ev(140.0, 0.03, 1), ev(50.0, 0.5, 0)]
                .into_iter()
                .collect();
            let f = derived_fits(&rep, &recent, &law, l, ln_scale);
            assert_eq!(f[0], ClassFit::default(), "no running K: no line");
            let s = f[1].slope_per_um2.unwrap();
            // The slope gives back the class's K through the law, and the line passes
            // through the class mean (120, 0.02).
            let k = law.ln_k(s, l, ln_scale).unwrap().exp();
            assert!((k - 0.2).abs() < 1e-9, "{k}");
            assert!((s * 120.0 + f[1].intercept.unwrap() - 0.02).abs() < 1e-7);
            assert_eq!(
                instrument_of("guvsort/rtdc-2/population", "guvsort"),
                "rtdc-2"
            );
        }
    }
}
