//! The scene configuration of the live service (`guvsort serve --config SCENE.toml`).
//!
//! Every section and key is optional and has a default; an unknown key or a bad value
//! is an error that names it. A complete, commented example is `deploy/scenes/sort-stiff.toml`.
//!
//! ```toml
//! instrument = "rtdc1"                 # names services and key expressions
//!
//! [transport]
//! input = "iceoryx2"                   # events in: "iceoryx2" | "zenoh"
//! decisions = ["iceoryx2"]             # decisions out to any of "iceoryx2", "zenoh"
//! reports = ["zenoh"]                  # population reports out (empty: none)
//! wait = "busy"                        # iceoryx2 wait mode: "busy" | "event"
//! service_prefix = "guvsort"           # iceoryx2 services "<prefix>/<instrument>/events" …
//! idle_timeout_ms = 0                  # exit after this long without events (0 = never)
//!
//! [zenoh]
//! listen = []                          # e.g. ["tcp/127.0.0.1:7447"]
//! connect = []
//!
//! [stages]
//! pixelation_correction = true         # off when the feed is pre-corrected
//! mixture = true                       # off for a fixed K gate (policy.target = { k_min, k_max })
//! population = true                    # running K reports
//!
//! [warmup]
//! events = 500                         # batch EM on the first N accepted events
//! background = true                    # fit on its own thread (false: in line, reproducible)
//!
//! [mixture]
//! components = { fixed = 3 }           # or { auto = { max = 4 } }
//! seed = 0
//! model = "deconvolved"                # or "plain" (the paper's mixture on measured ln K)
//! shape_sd = 3e-4                      # vesicle's own D scatter, added to the pixel grid's
//! [mixture.online]                     # see mixture::online for the update rule
//!
//! [refit]                              # background refit, see service::refit
//! enabled = true
//! background = true                    # false: in line (reproducible; the hot path waits)
//! reservoir = 5000                     # recent events kept for the refit
//! every = 5000                         # largest gap between refits (accepted events)
//! min_gain_nats = 10.0                 # adopt only a refit this much better
//!
//! [population]
//! forgetting = 1.0                     # 1 = none; 0.999 ≈ memory of 1000 events
//! posterior_weighting = false          # weight the running fit by the posterior
//! report_interval_ms = 500
//!
//! [policy]                             # see policy.rs
//! target = "stiff"
//! min_posterior = 0.95
//! deadline_us = 1000
//!
//! [measurement]                        # overrides of what the acquisition sends
//! # viscosity_mpa_s = 4.7
//!
//! [record]                             # off unless path is set (or serve --record)
//! path = "run1.rtdc"                   # every decided event + result, crash-safe segments
//! flush_every_events = 5000            # close a segment (survives a kill) after N events
//! flush_every_ms = 2000                # … or after this long with events pending
//!
//! [state]                              # off unless path is set (or serve --state)
//! path = "rtdc1.state.json"            # resume from it at start; persist to it
//! interval_s = 5.0                     # persist every so often, and at shutdown
//!
//! [dashboard]                          # off unless http is set
//! http = "127.0.0.1:8080"              # live page served by this process (no zenoh)
//! events_every = 10                    # every n-th decision goes to the scatter/histogram
//! ```

use crate::measurement::Overrides;
use crate::mixture::{Components, MixtureKind, OnlineParams};
use crate::service::refit::RefitSection;
use crate::physics::{CollectiveLaw, DirectLaw};
use crate::policy::PolicyConfig;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Which transport carries what.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TransportKind {
    Iceoryx2,
    Zenoh,
}

/// How the iceoryx2 receiver waits for events.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum WaitMode {
    /// Spin on the subscriber: lowest latency, one core busy.
    Busy,
    /// Sleep on an iceoryx2 event until the publisher notifies.
    Event,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TransportSection {
    pub input: TransportKind,
    pub decisions: Vec<TransportKind>,
    pub reports: Vec<TransportKind>,
    pub wait: WaitMode,
    pub service_prefix: String,
    pub idle_timeout_ms: u64,
}

impl Default for TransportSection {
    fn default() -> Self {
        TransportSection {
            input: TransportKind::Iceoryx2,
            decisions: vec![TransportKind::Iceoryx2],
            reports: vec![],
            wait: WaitMode::Busy,
            service_prefix: "guvsort".into(),
            idle_timeout_ms: 0,
        }
    }
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ZenohSection {
    pub listen: Vec<String>,
    pub connect: Vec<String>,
    /// Decisions wait for a congested link instead of being dropped (offline replays
    /// and tests that must see every decision; never on the live sort path).
    pub block_when_congested: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Stages {
    pub pixelation_correction: bool,
    pub mixture: bool,
    pub population: bool,
}

impl Default for Stages {
    fn default() -> Self {
        Stages { pixelation_correction: true, mixture: true, population: true }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WarmupSection {
    pub events: usize,
    /// Fit the warm-up model on a thread of its own (the hot path keeps deciding, with
    /// `WARMUP`, while EM runs). `false`: fit in line — the events that arrive meanwhile
    /// wait in the transport's queue, and every run of the same input gives the same
    /// decisions (tests, reproducible replays). A background fit that has not finished
    /// when another `events` accepted events have arrived is waited for (a slow or
    /// overloaded machine), so the warm-up never lasts more than twice `events`.
    pub background: bool,
}

impl Default for WarmupSection {
    fn default() -> Self {
        WarmupSection { events: 500, background: true }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MixtureSection {
    pub components: Components,
    pub seed: u64,
    /// `"deconvolved"` (default: components of the true ln K, each event's
    /// measurement error deconvolved) or `"plain"` (the paper's mixture on the measured
    /// ln K); see [`crate::mixture::model`].
    pub model: MixtureKind,
    /// Scatter of a vesicle's own D added to the pixel grid's in the per-event error
    /// ([`crate::physics::resolution`]), ≥ 0.
    pub shape_sd: f64,
    pub online: OnlineParams,
}

impl Default for MixtureSection {
    fn default() -> Self {
        MixtureSection { components: Components::Fixed(2), seed: 0, model: MixtureKind::Deconvolved, shape_sd: crate::physics::resolution::DEFAULT_SHAPE_SD, online: OnlineParams::default() }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PopulationSection {
    pub forgetting: f64,
    pub posterior_weighting: bool,
    pub report_interval_ms: u64,
}

impl Default for PopulationSection {
    fn default() -> Self {
        PopulationSection { forgetting: 1.0, posterior_weighting: false, report_interval_ms: 500 }
    }
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LawsSection {
    pub direct: DirectLaw,
    pub collective: CollectiveLaw,
}

/// `[record]`: record every decided event with its result to an `.rtdc` file
/// ([`crate::record`]). Off unless `path` is set (or `serve --record OUT.rtdc`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecordSection {
    /// The final file; segments `<stem>.seg<k>.rtdc` and the index go next to it.
    pub path: Option<std::path::PathBuf>,
    /// Close (make crash-safe) a segment after this many events.
    pub flush_every_events: usize,
    /// … or after this long with events pending.
    pub flush_every_ms: u64,
}

impl Default for RecordSection {
    fn default() -> Self {
        RecordSection { path: None, flush_every_events: 5000, flush_every_ms: 2000 }
    }
}

/// `[state]`: persist the sorter's learned state ([`crate::service::state`]) and resume
/// from it after a restart. Off unless `path` is set (or `serve --state PATH`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StateSection {
    /// The JSON state file: read at start if it exists (then no warm-up), written every
    /// `interval_s` (atomically: a temp file in the same directory, fsync, rename) and
    /// at shutdown.
    pub path: Option<std::path::PathBuf>,
    /// Seconds between two persists while serving (> 0).
    pub interval_s: f64,
}

impl Default for StateSection {
    fn default() -> Self {
        StateSection { path: None, interval_s: 5.0 }
    }
}

/// `[dashboard]`: serve the live page from the serve process itself, fed in-process
/// (no zenoh). Off unless `http` is set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DashboardSection {
    /// Listen address, e.g. `"127.0.0.1:8080"` (port 0: any free port). The page has no
    /// authentication: a non-loopback address exposes it to the network.
    pub http: Option<String>,
    /// Keep every n-th plottable decision for the page's scatter and histogram.
    pub events_every: u64,
}

impl Default for DashboardSection {
    fn default() -> Self {
        DashboardSection { http: None, events_every: 10 }
    }
}

/// The whole scene configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SorterConfig {
    pub instrument: String,
    pub transport: TransportSection,
    pub zenoh: ZenohSection,
    pub stages: Stages,
    pub warmup: WarmupSection,
    pub mixture: MixtureSection,
    pub refit: RefitSection,
    pub population: PopulationSection,
    pub policy: PolicyConfig,
    pub laws: LawsSection,
    pub measurement: Overrides,
    pub record: RecordSection,
    pub state: StateSection,
    pub dashboard: DashboardSection,
}

impl Default for SorterConfig {
    fn default() -> Self {
        SorterConfig {
            instrument: "rtdc1".into(),
            transport: TransportSection::default(),
            zenoh: ZenohSection::default(),
            stages: Stages::default(),
            warmup: WarmupSection::default(),
            mixture: MixtureSection::default(),
            refit: RefitSection::default(),
            population: PopulationSection::default(),
            policy: PolicyConfig::default(),
            laws: LawsSection::default(),
            measurement: Overrides::default(),
            record: RecordSection::default(),
            state: StateSection::default(),
            dashboard: DashboardSection::default(),
        }
    }
}

impl SorterConfig {
    /// Parses a TOML scene config. `origin` names the file in errors.
    ///
    /// # Errors
    /// The TOML error (it names the key and line), or a semantic check failure.
    pub fn from_toml(text: &str, origin: &str) -> Result<SorterConfig, String> {
        let c: SorterConfig = toml::from_str(text).map_err(|e| format!("{origin}: {e}"))?;
        c.validate().map_err(|e| format!("{origin}: {e}"))?;
        Ok(c)
    }

    /// Reads and parses a scene config file.
    ///
    /// # Errors
    /// As [`SorterConfig::from_toml`], or the file cannot be read.
    pub fn load(path: &Path) -> Result<SorterConfig, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// Semantic checks that TOML types cannot express.
    ///
    /// # Errors
    /// A message naming the key.
    pub fn validate(&self) -> Result<(), String> {
        self.policy.validate().map_err(|e| e.to_string())?;
        if self.stages.mixture && self.warmup.events < 2 {
            return Err(format!("warmup.events = {} must be ≥ 2 when the mixture stage is on", self.warmup.events));
        }
        self.refit.validate()?;
        let sd = self.mixture.shape_sd;
        if !(sd.is_finite() && sd >= 0.0) {
            return Err(format!("mixture.shape_sd = {sd} must be finite and ≥ 0"));
        }
        let f = self.population.forgetting;
        if !(f > 0.0 && f <= 1.0) {
            return Err(format!("population.forgetting = {f} must be in (0, 1]"));
        }
        if !self.stages.mixture && !matches!(self.policy.target, crate::policy::Target::KRange { .. }) {
            return Err("stages.mixture = false needs a K-range target: policy.target = { k_min = …, k_max = … }".into());
        }
        if !(self.laws.direct.d_floor.is_finite() && self.laws.direct.d_floor > 0.0) {
            return Err(format!("laws.direct.d_floor = {} must be > 0", self.laws.direct.d_floor));
        }
        if self.record.flush_every_events == 0 {
            return Err("record.flush_every_events must be ≥ 1".into());
        }
        if self.record.path.as_ref().is_some_and(|p| p.file_stem().is_none()) {
            return Err(format!("record.path = {:?} needs a file name", self.record.path));
        }
        let iv = self.state.interval_s;
        if !(iv.is_finite() && iv > 0.0) {
            return Err(format!("state.interval_s = {iv} must be finite and > 0 (seconds between two persists)"));
        }
        if self.state.path.as_ref().is_some_and(|p| p.file_name().is_none()) {
            return Err(format!("state.path = {:?} needs a file name", self.state.path));
        }
        if let Some(a) = &self.dashboard.http {
            a.parse::<std::net::SocketAddr>().map_err(|e| format!("dashboard.http = {a:?}: {e} (give ip:port, e.g. \"127.0.0.1:8080\")"))?;
        }
        if self.instrument.is_empty() || !self.instrument.chars().all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c)) {
            return Err(format!("instrument = {:?} must be non-empty ASCII letters, digits, '-', '_' or '.'", self.instrument));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn record_and_dashboard_sections_parse_and_round_trip() {
        let c = SorterConfig::from_toml("[record]\npath = \"out/run1.rtdc\"\nflush_every_events = 100\n[dashboard]\nhttp = \"127.0.0.1:0\"\nevents_every = 5\n", "t").unwrap();
        assert_eq!(c.record.path.as_deref(), Some(Path::new("out/run1.rtdc")));
        assert_eq!((c.record.flush_every_events, c.record.flush_every_ms), (100, 2000));
        assert_eq!((c.dashboard.http.as_deref(), c.dashboard.events_every), (Some("127.0.0.1:0"), 5));
        // The effective config is what the recorder stores as its log: it must read back.
        let text = toml::to_string(&c).unwrap();
        assert_eq!(SorterConfig::from_toml(&text, "round trip").unwrap(), c);
        assert_eq!(toml::from_str::<SorterConfig>(&toml::to_string(&SorterConfig::default()).unwrap()).unwrap(), SorterConfig::default());
        assert!(SorterConfig::from_toml("[dashboard]\nhttp = \"localhost\"\n", "t").unwrap_err().contains("dashboard.http"));
        assert!(SorterConfig::from_toml("[record]\nflush_every = 3\n", "t").unwrap_err().contains("flush_every"));
        let c = SorterConfig::from_toml("[state]\npath = \"s/rtdc1.state.json\"\ninterval_s = 0.5\n", "t").unwrap();
        assert_eq!((c.state.path.as_deref(), c.state.interval_s), (Some(Path::new("s/rtdc1.state.json")), 0.5));
        assert_eq!(SorterConfig::from_toml(&toml::to_string(&c).unwrap(), "round trip").unwrap(), c);
        assert_eq!(SorterConfig::default().state.interval_s, 5.0);
        assert!(SorterConfig::from_toml("[state]\ninterval_s = 0\n", "t").unwrap_err().contains("state.interval_s"));
    }
}
