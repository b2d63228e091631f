//! `guvsort gate`: the sort-gate driver. Reads every decision, times each SORT
//! decision's pulse to the vesicle's arrival at the actuator, applies the coincidence
//! rule, fires to its outputs, and at exit says what became of every decision
//! ([`crate::gate`]).

use super::live::{percentiles, ClientArgs, RealtimeArgs, TransportArg};
use super::{CliError, CliResult};
use crate::client;
use crate::gate::config::SerialFormat;
use crate::gate::output::{PrintSink, SerialSink};
use crate::gate::{self, GateConfig, GateStats, Mode, Outputs, RunOptions, WaitSetting};
use crate::realtime::{self, RealtimeReport};
use clap::{Args, ValueEnum};
use std::path::PathBuf;
use std::time::Duration;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ModeArg {
    Purity,
    Yield,
    Single,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum WaitArg {
    Sleep,
    Spin,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SerialFormatArg {
    Text,
    Binary,
}

#[derive(Debug, Clone, Args)]
#[command(after_help = "\
Timing: an event acquired at t (SortDecision.acq_timestamp_ns, CLOCK_MONOTONIC) reaches
the actuator at t + delay; its pulse fires at t + delay − lead, and whether it fires is
decided at fire − setup. A SORT decision read after that is LATE (a lost sort). The delay
is --delay-us, or --distance-um over the vesicle's speed from --flow-rate and the
channel (Poiseuille centre line, 2.096 × the mean speed in a square channel;
--speed-factor to calibrate).

Coincidence (--mode): every event occupies a window (--window-us, default the pulse
width) around its arrival. purity: abort a target's pulse when a non-target is in its
window; yield: fire anyway; single: abort when any other event is in it.

Outputs: a TRIGGER line per pulse on stdout (not with --quiet or --json), --serial DEV
(one record per pulse, see --serial-format), each behind a bounded queue: the gate
never waits for an output, a full one drops the record (counted).

At exit (--count, --idle-timeout, SIGINT/SIGTERM; pending pulses are fired first): every
decision read is fired, late, aborted, not a target or dropped; the decision margin
(fire − read) and the fire jitter (fired − target). Settings in a file: --config F
(print every key with --print-config); flags override it.
Example: guvsort gate --from iceoryx2 --distance-um 1000 --flow-rate 0.04 --mode purity")]
pub struct GateArgs {
    /// Transport to read decisions from.
    #[arg(long, value_enum, required_unless_present = "print_config")]
    pub from: Option<TransportArg>,
    /// Gate config (TOML: [gate], [gate.serial], [gate.triggers], [realtime]).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Print every config key with its default and meaning, and exit.
    #[arg(long)]
    pub print_config: bool,
    /// Acquisition → actuator transit, µs.
    #[arg(long)]
    pub delay_us: Option<f64>,
    /// Imaging region → actuator distance, µm (with --flow-rate, for the delay).
    #[arg(long)]
    pub distance_um: Option<f64>,
    /// Total flow rate (sample + sheath), µL/s (with --distance-um, for the delay).
    #[arg(long)]
    pub flow_rate: Option<f64>,
    /// Channel width, µm.
    #[arg(long)]
    pub channel_width: Option<f64>,
    /// Vesicle speed / mean flow speed (default: the Poiseuille centre line).
    #[arg(long)]
    pub speed_factor: Option<f64>,
    /// Fire this long before the vesicle arrives, µs.
    #[arg(long)]
    pub lead_us: Option<f64>,
    /// Pulse width, µs.
    #[arg(long)]
    pub pulse_us: Option<f64>,
    /// Window an event occupies at the actuator, µs (default: the pulse width).
    #[arg(long)]
    pub window_us: Option<f64>,
    /// Set-up margin: a SORT decision must be read this long before its fire time, µs.
    #[arg(long)]
    pub setup_us: Option<f64>,
    /// Coincidence rule.
    #[arg(long, value_enum)]
    pub mode: Option<ModeArg>,
    /// How to wait for a fire time: sleep to the deadline then spin, or spin always.
    #[arg(long, value_enum)]
    pub wait: Option<WaitArg>,
    /// With --wait sleep: spin this long before each fire time, µs.
    #[arg(long)]
    pub spin_us: Option<f64>,
    /// With --wait sleep: read decisions at least this often, µs.
    #[arg(long)]
    pub poll_us: Option<f64>,
    /// Serial device for one record per pulse.
    #[arg(long, value_name = "DEV")]
    pub serial: Option<String>,
    /// Serial baud rate.
    #[arg(long)]
    pub baud: Option<u32>,
    /// Serial record format.
    #[arg(long, value_enum)]
    pub serial_format: Option<SerialFormatArg>,
    /// Publish every pulse as a GateTrigger on <prefix>/<instrument>/triggers over zenoh
    /// (with --connect / --listen).
    #[arg(long)]
    pub zenoh_triggers: bool,
    /// The same over iceoryx2, for a DAQ process on this host.
    #[arg(long)]
    pub iceoryx2_triggers: bool,
    /// Real-time settings of the gate's timing thread (output and transport threads
    /// keep normal scheduling and any CPU).
    #[command(flatten)]
    pub realtime: RealtimeArgs,
    /// Stop after this many decisions.
    #[arg(long)]
    pub count: Option<u64>,
    /// Stop after this many seconds without a decision (after the first).
    #[arg(long)]
    pub idle_timeout: Option<f64>,
    /// Do not print a line per pulse.
    #[arg(long, short)]
    pub quiet: bool,
    #[command(flatten)]
    pub client: ClientArgs,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

/// The config file (if any) with the flags on top.
fn config(a: &GateArgs) -> Result<GateConfig, CliError> {
    let mut c = match &a.config {
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|e| {
                CliError::bad_input(anyhow::anyhow!("gate config {}: {e}", p.display()))
            })?;
            GateConfig::from_toml(&text, &p.display().to_string()).map_err(CliError::bad_input)?
        }
        None => GateConfig::default(),
    };
    let g = &mut c.gate;
    let set = |dst: &mut Option<f64>, v: Option<f64>| {
        if v.is_some() {
            *dst = v;
        }
    };
    set(&mut g.delay_us, a.delay_us);
    set(&mut g.distance_um, a.distance_um);
    set(&mut g.flow_rate_ul_s, a.flow_rate);
    set(&mut g.speed_factor, a.speed_factor);
    set(&mut g.window_us, a.window_us);
    if a.delay_us.is_none() && a.distance_um.is_some() {
        // A distance on the command line means: work the delay out from it.
        g.delay_us = None;
    }
    for (dst, v) in [
        (&mut g.channel_width_um, a.channel_width),
        (&mut g.lead_us, a.lead_us),
        (&mut g.pulse_us, a.pulse_us),
        (&mut g.setup_us, a.setup_us),
        (&mut g.spin_us, a.spin_us),
        (&mut g.poll_us, a.poll_us),
    ] {
        if let Some(v) = v {
            *dst = v;
        }
    }
    if let Some(m) = a.mode {
        g.mode = match m {
            ModeArg::Purity => Mode::Purity,
            ModeArg::Yield => Mode::Yield,
            ModeArg::Single => Mode::Single,
        };
    }
    if let Some(w) = a.wait {
        g.wait = match w {
            WaitArg::Sleep => WaitSetting::Sleep,
            WaitArg::Spin => WaitSetting::Spin,
        };
    }
    if a.serial.is_some() {
        g.serial.path.clone_from(&a.serial);
    }
    if let Some(b) = a.baud {
        g.serial.baud = b;
    }
    if let Some(f) = a.serial_format {
        g.serial.format = match f {
            SerialFormatArg::Text => SerialFormat::Text,
            SerialFormatArg::Binary => SerialFormat::Binary,
        };
    }
    c.gate.triggers.zenoh |= a.zenoh_triggers;
    c.gate.triggers.iceoryx2 |= a.iceoryx2_triggers;
    a.realtime.apply_to(&mut c.realtime);
    c.validate().map_err(CliError::bad_input)?;
    Ok(c)
}

pub fn run_gate(a: &GateArgs) -> CliResult {
    if a.print_config {
        print!("{}", GateConfig::reference_toml());
        return Ok(());
    }
    let cfg = config(a)?;
    let (_, delay_how) = cfg.gate.delay().map_err(CliError::bad_input)?;
    let from = a.from.expect("clap requires --from without --print-config");
    let mut outputs = Outputs::new();
    if !a.quiet && !a.json {
        outputs.add("print", Box::new(PrintSink), 1 << 16);
    }
    if let Some(path) = &cfg.gate.serial.path {
        let s = SerialSink::open(path, cfg.gate.serial.baud, cfg.gate.serial.format)
            .map_err(CliError::bad_input)?;
        outputs.add(format!("serial {path}"), Box::new(s), cfg.gate.serial.queue);
    }
    let c = a.client.open(from)?;
    add_trigger_outputs(&mut outputs, &cfg, &a.client, &c)?;
    let mut d = c.decisions()?;
    // After the transport's threads exist (they keep normal scheduling), before the
    // timing loop.
    let rt = realtime::apply(&cfg.realtime);
    if !rt.is_off() {
        eprintln!("guvsort gate: {}", rt.line());
    }
    eprintln!(
        "guvsort gate: {} mode, {delay_how}, lead {} µs, pulse {} µs, set-up {} µs, wait {}",
        cfg.gate.mode.name(),
        cfg.gate.lead_us,
        cfg.gate.pulse_us,
        cfg.gate.setup_us,
        cfg.gate.wait.name()
    );
    let stop = crate::cli::signals::stop_flag();
    let opts = RunOptions {
        count: a.count,
        idle_timeout: a.idle_timeout.map(Duration::from_secs_f64),
        keep_outcomes: false,
    };
    let st = gate::run_monotonic(d.subscriber(), &cfg.gate, outputs, &opts, &|| {
        stop.load(std::sync::atomic::Ordering::SeqCst)
    })
    .map_err(|e| match e {
        gate::GateError::Transport(t) => CliError::from(t),
        e => CliError::bad_input(e),
    })?;
    print_gate(&st, &cfg, &delay_how, &rt, a.json)?;
    Ok(())
}

/// The `…/triggers` publishers `[gate.triggers]` asks for.
fn add_trigger_outputs(
    outputs: &mut Outputs,
    cfg: &GateConfig,
    client: &ClientArgs,
    decisions_client: &client::Client,
) -> Result<(), CliError> {
    #[cfg(not(feature = "zenoh"))]
    let _ = decisions_client;
    let t = &cfg.gate.triggers;
    let names = crate::transport::ServiceNames::new(&client.service_prefix, &client.instrument)
        .map_err(CliError::bad_input)?;
    if t.zenoh {
        #[cfg(feature = "zenoh")]
        {
            use crate::transport::zenoh::{Session, SessionConfig, TriggerPublisher};
            // Decisions over zenoh: the same session (and endpoints); else one of its own.
            let publisher = match decisions_client.zenoh_session() {
                Some(s) => TriggerPublisher::new(s)?,
                None => TriggerPublisher::new(&Session::open(
                    &names,
                    &SessionConfig {
                        listen: client.listen.clone(),
                        connect: client.connect.clone(),
                        security: client.zenoh_security(),
                        mode: client.zenoh_mode(),
                    },
                )?)?,
            };
            outputs.add(
                format!("zenoh {}", names.triggers),
                Box::new(crate::gate::output::ZenohTriggers {
                    publisher,
                    mode: cfg.gate.mode,
                }),
                t.queue,
            );
        }
        #[cfg(not(feature = "zenoh"))]
        return Err(CliError::bad_input(anyhow::anyhow!(
            "gate.triggers.zenoh: this binary is built without the zenoh feature"
        )));
    }
    if t.iceoryx2 {
        #[cfg(feature = "iceoryx2")]
        {
            let (n, mode) = (names.clone(), cfg.gate.mode);
            outputs
                .add_with(format!("iceoryx2 {}", names.triggers), t.queue, move || {
                    let publisher = crate::transport::iceoryx2::TriggerPublisher::new(&n)
                        .map_err(|e| e.to_string())?;
                    Ok(Box::new(crate::gate::output::IceoryxTriggers {
                        publisher,
                        mode,
                    }))
                })
                .map_err(|e| CliError::from(anyhow::anyhow!(e)))?;
        }
        #[cfg(not(feature = "iceoryx2"))]
        return Err(CliError::bad_input(anyhow::anyhow!(
            "gate.triggers.iceoryx2: this binary is built without the iceoryx2 feature"
        )));
    }
    Ok(())
}

fn us(v: Option<i64>) -> serde_json::Value {
    v.map_or(serde_json::Value::Null, |x| {
        serde_json::json!(x as f64 / 1e3)
    })
}

/// Percentiles of a ns histogram, in µs.
fn ns_percentiles_us(h: &hdrhistogram::Histogram<u64>) -> serde_json::Value {
    if h.is_empty() {
        return serde_json::Value::Null;
    }
    let q = |x: f64| h.value_at_quantile(x) as f64 / 1e3;
    serde_json::json!({ "p50": q(0.5), "p99": q(0.99), "p99_9": q(0.999), "max": h.max() as f64 / 1e3, "n": h.len() })
}

/// The gate's summary as JSON.
pub fn gate_json(
    st: &GateStats,
    cfg: &GateConfig,
    delay: &str,
    rt: &RealtimeReport,
) -> serde_json::Value {
    let reasons = client::reason_counts(&st.by_reason);
    let m = &st.margin_ns;
    serde_json::json!({
        "decisions": st.decisions,
        "triggers": st.counts.fired,
        "outcomes": st.counts,
        "verdicts": { "no_sort": st.by_verdict[0], "sort": st.by_verdict[1], "reject": st.by_verdict[2] },
        "by_reason": reasons.iter().map(|(k, v)| (k.to_string(), *v)).collect::<std::collections::BTreeMap<_, _>>(),
        "mode": cfg.gate.mode.name(),
        "wait": cfg.gate.wait.name(),
        "delay": delay,
        "timing_us": { "lead": cfg.gate.lead_us, "pulse": cfg.gate.pulse_us,
            "window": cfg.gate.window_us.unwrap_or(cfg.gate.pulse_us), "setup": cfg.gate.setup_us },
        // pXX: XX % of the SORT decisions were read at least this long before their
        // fire time (the low tail is what loses sorts).
        "margin_us": if m.is_empty() { serde_json::Value::Null } else { serde_json::json!({
            "p50": us(m.quantile(0.5)), "p99": us(m.quantile(0.01)), "p99_9": us(m.quantile(0.001)),
            "min": us(m.min()), "n": m.len() }) },
        "late_by_us": ns_percentiles_us(&st.late_by_ns),
        "jitter_us": ns_percentiles_us(&st.jitter_ns),
        "decision_age_us": percentiles(&st.age_us),
        "outputs": st.outputs,
        "realtime": rt,
    })
}

/// Prints the gate's summary.
fn print_gate(
    st: &GateStats,
    cfg: &GateConfig,
    delay: &str,
    rt: &RealtimeReport,
    json: bool,
) -> anyhow::Result<()> {
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&gate_json(st, cfg, delay, rt))?
        );
        return Ok(());
    }
    let c = &st.counts;
    println!(
        "gate: {} decisions: fired {}, late {}, aborted {} ({} mode), not a target {}, dropped {}",
        st.decisions,
        c.fired,
        c.late,
        c.aborted,
        cfg.gate.mode.name(),
        c.not_target,
        c.dropped
    );
    println!(
        "  verdicts: sort {}, no-sort {}, reject {}; by reason: {}",
        st.by_verdict[1],
        st.by_verdict[0],
        st.by_verdict[2],
        client::reason_counts(&st.by_reason)
            .iter()
            .map(|(k, v)| format!("{k} {v}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    if c.coincident_after_commit + c.history_overflow > 0 {
        println!(
            "  {} decisions came after a pulse that deflected their event was committed; {} events left the window history early",
            c.coincident_after_commit, c.history_overflow
        );
    }
    let m = &st.margin_ns;
    if !m.is_empty() {
        let f = |v: Option<i64>| v.map_or("-".into(), |x| format!("{:.1}", x as f64 / 1e3));
        println!(
            "  decision margin (fire − read) µs: p50 {}, 99 % ≥ {}, 99.9 % ≥ {}, min {}",
            f(m.quantile(0.5)),
            f(m.quantile(0.01)),
            f(m.quantile(0.001)),
            f(m.min())
        );
    }
    let j = &st.jitter_ns;
    if !j.is_empty() {
        let q = |x: f64| j.value_at_quantile(x) as f64 / 1e3;
        println!(
            "  fire jitter (fired − target) µs: p50 {:.1} p99 {:.1} p99.9 {:.1} max {:.1}",
            q(0.5),
            q(0.99),
            q(0.999),
            j.max() as f64 / 1e3
        );
    }
    for o in &st.outputs {
        println!(
            "  output {}: {} written, {} dropped{}",
            o.name,
            o.written,
            o.dropped,
            o.error
                .as_ref()
                .map_or(String::new(), |e| format!(", failed: {e}"))
        );
    }
    if !rt.is_off() {
        println!("  {}", rt.line());
    }
    Ok(())
}
