//! The scene configuration of the live service (`guvsort serve --config SCENE.toml`).
//!
//! Every section and key is optional and has a default; an unknown key or a bad value
//! is an error that names it. Every key with its type, default and meaning:
//! `guvsort serve --print-config` ([`reference_toml`], from [`CONFIG_KEYS`]; a test keeps
//! the list equal to the structs). A scene for a real setup: `deploy/scenes/sort-stiff.toml`.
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
//! acquisition_clock = "monotonic"      # timestamp_ns clock: "monotonic" (this host) | "foreign"
//!
//! [zenoh]
//! mode = "peer"                        # or "client": everything through one router
//! listen = []                          # e.g. ["tcp/127.0.0.1:7447"]
//! connect = []                         # e.g. ["quic/192.0.2.10:7447"] (a lab router)
//! # tls_root_ca = "/etc/guvsort/tls/ca.pem"         # mutual TLS (feature zenoh-tls)
//! # tls_certificate = "/etc/guvsort/tls/sorter-rtdc1.pem"
//! # tls_private_key = "/etc/guvsort/tls/sorter-rtdc1.key"
//! # user = "sorter-rtdc1"                           # user/password authentication
//! # password_file = "/etc/guvsort/tls/sorter-rtdc1.password"
//!
//! [stages]
//! pixelation_correction = true         # off when the feed is pre-corrected
//! mixture = true                       # off for a fixed K gate (policy.target = { k_min, k_max })
//! population = true                    # running K reports
//!
//! [warmup]
//! events = 500                         # batch EM on the first N accepted events
//! background = true                    # fit on its own thread (false: in line, reproducible)
//! wait_after = 0                       # block for a background fit still running N events later (0: never)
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
//! min_gain_nats = 10.0                 # adopt a refit this much better than the local optimum
//! max_disagreement = 0.02              # … or classifying this share of events differently
//! min_deficit_nats_per_event = 0.02    # … while fitting them this much worse than its optimum
//! nice = 0                             # refit thread's nice value (19: never takes CPU from decide)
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
//! [measurement.defaults]               # only where the acquisition sends NaN / medium 0
//! # temperature_c = 23.0
//! [measurement.overrides]              # replace what the acquisition sends (logged, announced)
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
use crate::physics::{CollectiveLaw, DirectLaw};
use crate::policy::PolicyConfig;
use serde::{Deserialize, Serialize};

/// Which transport carries what.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TransportKind {
    Iceoryx2,
    Zenoh,
}

/// How the zenoh session takes part: a peer (listens for clients, or connects to a
/// peer) or a client of one router (a lab router with access control).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ZenohMode {
    #[default]
    Peer,
    Client,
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

/// Which clock `ContourEvent::timestamp_ns` is on, i.e. where the deadline counts from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AcquisitionClock {
    /// `CLOCK_MONOTONIC` of this host (an acquisition on the same PC): the deadline
    /// counts from `timestamp_ns`, so transport and queueing time count too. An event
    /// stamped 0 (not stamped) counts from its receipt.
    Monotonic,
    /// Not comparable with this host's clock (a remote zenoh feed): the deadline counts
    /// from the event's receipt.
    Foreign,
}

/// `[transport]`: what carries what.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TransportSection {
    pub input: TransportKind,
    pub decisions: Vec<TransportKind>,
    pub reports: Vec<TransportKind>,
    pub wait: WaitMode,
    pub service_prefix: String,
    pub idle_timeout_ms: u64,
    /// The clock of the events' `timestamp_ns` (the deadline counts from it).
    pub acquisition_clock: AcquisitionClock,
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
            acquisition_clock: AcquisitionClock::Monotonic,
        }
    }
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ZenohSection {
    /// Peer, or client of one router (behind a lab router: client).
    pub mode: ZenohMode,
    pub listen: Vec<String>,
    pub connect: Vec<String>,
    /// Decisions wait for a congested link instead of being dropped (offline replays
    /// and tests that must see every decision; never on the live sort path).
    pub block_when_congested: bool,
    /// The lab CA's certificate (PEM): mutual TLS (feature `zenoh-tls`).
    pub tls_root_ca: Option<std::path::PathBuf>,
    /// This sorter's certificate (PEM, signed by the lab CA; its common name is the
    /// identity the router's access control knows).
    pub tls_certificate: Option<std::path::PathBuf>,
    /// The certificate's private key (PEM, mode 0600).
    pub tls_private_key: Option<std::path::PathBuf>,
    /// Username for zenoh's user/password authentication.
    pub user: Option<String>,
    /// File whose first line is the password (mode 0600; never the password itself
    /// in the scene config).
    pub password_file: Option<std::path::PathBuf>,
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
        Stages {
            pixelation_correction: true,
            mixture: true,
            population: true,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WarmupSection {
    pub events: usize,
    /// Fit the warm-up model on a thread of its own (the hot path keeps deciding, with
    /// `WARMUP`, while EM runs). `false`: fit in line — the events that arrive meanwhile
    /// wait in the transport's queue, and every run of the same input gives the same
    /// decisions (tests, reproducible replays). The hot path never waits for a
    /// background fit unless `wait_after` says so.
    pub background: bool,
    /// Wait (block the hot path) for a background fit that is still running after this
    /// many more accepted events; 0 (default): never. Waiting bounds the warm-up at
    /// `events + wait_after` on a machine too slow for the fit, but while the hot path
    /// waits the events service loses the oldest events of a paced feed (a camera does
    /// not wait): `guvsort demo` at 4000 events/s lost 795 of 2000 events when this
    /// waited after 500. Only for flow-controlled replays on slow machines.
    pub wait_after: usize,
}

impl Default for WarmupSection {
    fn default() -> Self {
        WarmupSection {
            events: 500,
            background: true,
            wait_after: 0,
        }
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
        MixtureSection {
            components: Components::Fixed(2),
            seed: 0,
            model: MixtureKind::Deconvolved,
            shape_sd: crate::physics::resolution::DEFAULT_SHAPE_SD,
            online: OnlineParams::default(),
        }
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
        PopulationSection {
            forgetting: 1.0,
            posterior_weighting: false,
            report_interval_ms: 500,
        }
    }
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LawsSection {
    pub direct: DirectLaw,
    pub collective: CollectiveLaw,
}

/// `[measurement]`: how the sorter completes and corrects what the acquisition announces
/// in its `MeasurementInfo`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MeasurementSection {
    /// Used only where the acquisition sends NaN (or medium 0 = unknown); a viscosity
    /// default only where the viscosity cannot be computed from medium and temperature.
    pub defaults: Overrides,
    /// Replace what the acquisition announces, whatever it is: logged at start, and
    /// announced in every `MeasurementStatus` and `PopulationReport`.
    pub overrides: Overrides,
}

/// `[record]`: record every decided event with its result to an `.rtdc` file
/// (`guvsort_io::record`). Off unless `path` is set (or `serve --record OUT.rtdc`).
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
        RecordSection {
            path: None,
            flush_every_events: 5000,
            flush_every_ms: 2000,
        }
    }
}

/// `[state]`: persist the sorter's learned state ([`crate::sorter::state`]) and resume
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
        StateSection {
            path: None,
            interval_s: 5.0,
        }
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
        DashboardSection {
            http: None,
            events_every: 10,
        }
    }
}

/// `[realtime]`: what the hot thread asks of the operating system at start (each
/// applied and reported, or refused with the system's reason; never a crash). The
/// same section configures `guvsort gate`.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RealtimeSection {
    /// Pin the process to these CPUs (empty: leave it to the scheduler).
    pub cpus: Vec<usize>,
    /// SCHED_FIFO priority 1–99 for the hot thread (0: normal scheduling).
    pub fifo_priority: u8,
    /// Lock all memory (`mlockall(MCL_CURRENT | MCL_FUTURE)`): no page faults later.
    pub mlock: bool,
}

impl RealtimeSection {
    /// Semantic checks.
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] naming the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.fifo_priority > 99 {
            return Err(ConfigError::invalid(
                "realtime.fifo_priority",
                format!(
                    "realtime.fifo_priority = {} must be 0 (off) or 1–99",
                    self.fifo_priority
                ),
            ));
        }
        if let Some(c) = self.cpus.iter().find(|&&c| c >= 1024) {
            return Err(ConfigError::invalid(
                "realtime.cpus",
                format!("realtime.cpus: CPU {c} is out of range (0–1023)"),
            ));
        }
        Ok(())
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
    pub measurement: MeasurementSection,
    pub record: RecordSection,
    pub state: StateSection,
    pub dashboard: DashboardSection,
    pub realtime: RealtimeSection,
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
            measurement: MeasurementSection::default(),
            record: RecordSection::default(),
            state: StateSection::default(),
            dashboard: DashboardSection::default(),
            realtime: RealtimeSection::default(),
        }
    }
}

/// What is wrong with a scene config: the file, and the key where there is one.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{}: {source}", path.display())]
    Read {
        path: std::path::PathBuf,
        source: std::io::Error,
    },
    /// Not TOML, an unknown key or a wrong type (toml's message names key and line).
    #[error("{origin}: {message}")]
    Parse { origin: String, message: String },
    /// A value out of range; `key` is its dotted path (`warmup.events`), `message`
    /// says what is allowed (and names the key too).
    #[error("{}{message}", origin.as_ref().map(|o| format!("{o}: ")).unwrap_or_default())]
    Invalid {
        origin: Option<String>,
        key: String,
        message: String,
    },
}

impl ConfigError {
    pub(crate) fn invalid(key: impl Into<String>, message: impl Into<String>) -> ConfigError {
        ConfigError::Invalid {
            origin: None,
            key: key.into(),
            message: message.into(),
        }
    }

    fn with_origin(self, origin: &str) -> ConfigError {
        match self {
            ConfigError::Invalid { key, message, .. } => ConfigError::Invalid {
                origin: Some(origin.to_owned()),
                key,
                message,
            },
            e => e,
        }
    }

    /// The dotted key of an [`ConfigError::Invalid`] value.
    pub fn key(&self) -> Option<&str> {
        match self {
            ConfigError::Invalid { key, .. } => Some(key),
            _ => None,
        }
    }
}

impl SorterConfig {
    /// Parses a TOML scene config. `origin` names the file in errors.
    ///
    /// # Errors
    /// The TOML error (it names the key and line), or a semantic check failure.
    pub fn from_toml(text: &str, origin: &str) -> Result<SorterConfig, ConfigError> {
        let c: SorterConfig = toml::from_str(text).map_err(|e| ConfigError::Parse {
            origin: origin.to_owned(),
            message: e.to_string(),
        })?;
        c.validate().map_err(|e| e.with_origin(origin))?;
        Ok(c)
    }

    /// Semantic checks that TOML types cannot express.
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] naming the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.policy
            .validate()
            .map_err(|e| ConfigError::invalid("policy", e.to_string()))?;
        if self.stages.mixture && self.warmup.events < 2 {
            return Err(ConfigError::invalid(
                "warmup.events",
                format!(
                    "warmup.events = {} must be ≥ 2 when the mixture stage is on",
                    self.warmup.events
                ),
            ));
        }
        self.refit.validate()?;
        self.realtime.validate()?;
        let sd = self.mixture.shape_sd;
        if !(sd.is_finite() && sd >= 0.0) {
            return Err(ConfigError::invalid(
                "mixture.shape_sd",
                format!("mixture.shape_sd = {sd} must be finite and ≥ 0"),
            ));
        }
        let f = self.population.forgetting;
        if !(f > 0.0 && f <= 1.0) {
            return Err(ConfigError::invalid(
                "population.forgetting",
                format!("population.forgetting = {f} must be in (0, 1]"),
            ));
        }
        if !self.stages.mixture
            && !matches!(self.policy.target, crate::policy::Target::KRange { .. })
        {
            return Err(ConfigError::invalid("stages.mixture", "stages.mixture = false needs a K-range target: policy.target = { k_min = …, k_max = … }"));
        }
        if !(self.laws.direct.d_floor.is_finite() && self.laws.direct.d_floor > 0.0) {
            return Err(ConfigError::invalid(
                "laws.direct.d_floor",
                format!(
                    "laws.direct.d_floor = {} must be > 0",
                    self.laws.direct.d_floor
                ),
            ));
        }
        if self.policy.gates.max_deform <= self.laws.direct.d_floor {
            return Err(ConfigError::invalid(
                "policy.gates.max_deform",
                format!(
                    "policy.gates.max_deform = {} must be above laws.direct.d_floor = {}: every \
                     event kept would be censored",
                    self.policy.gates.max_deform, self.laws.direct.d_floor
                ),
            ));
        }
        if self.record.flush_every_events == 0 {
            return Err(ConfigError::invalid(
                "record.flush_every_events",
                "record.flush_every_events must be ≥ 1",
            ));
        }
        if self
            .record
            .path
            .as_ref()
            .is_some_and(|p| p.file_stem().is_none())
        {
            return Err(ConfigError::invalid(
                "record.path",
                format!("record.path = {:?} needs a file name", self.record.path),
            ));
        }
        let iv = self.state.interval_s;
        if !(iv.is_finite() && iv > 0.0) {
            return Err(ConfigError::invalid(
                "state.interval_s",
                format!(
                    "state.interval_s = {iv} must be finite and > 0 (seconds between two persists)"
                ),
            ));
        }
        if self
            .state
            .path
            .as_ref()
            .is_some_and(|p| p.file_name().is_none())
        {
            return Err(ConfigError::invalid(
                "state.path",
                format!("state.path = {:?} needs a file name", self.state.path),
            ));
        }
        if let Some(a) = &self.dashboard.http {
            a.parse::<std::net::SocketAddr>().map_err(|e| {
                ConfigError::invalid(
                    "dashboard.http",
                    format!("dashboard.http = {a:?}: {e} (give ip:port, e.g. \"127.0.0.1:8080\")"),
                )
            })?;
        }
        for (part, o) in [
            ("defaults", &self.measurement.defaults),
            ("overrides", &self.measurement.overrides),
        ] {
            if let Some(m) = &o.medium {
                if m.parse::<crate::physics::Medium>().is_err() {
                    return Err(ConfigError::invalid(format!("measurement.{part}.medium"), format!("measurement.{part}.medium = {m:?}: known media are CellCarrier, CellCarrierB, 0.83%, water")));
                }
            }
            for (key, v) in [
                ("pixel_size_um", o.pixel_size_um),
                ("flow_rate_ul_s", o.flow_rate_ul_s),
                ("channel_width_um", o.channel_width_um),
                ("viscosity_mpa_s", o.viscosity_mpa_s),
            ] {
                if v.is_some_and(|v| !(v.is_finite() && v > 0.0)) {
                    return Err(ConfigError::invalid(
                        format!("measurement.{part}.{key}"),
                        format!(
                            "measurement.{part}.{key} = {} must be a positive finite number",
                            v.unwrap_or_default()
                        ),
                    ));
                }
            }
            if o.temperature_c.is_some_and(|t| !t.is_finite()) {
                return Err(ConfigError::invalid(
                    format!("measurement.{part}.temperature_c"),
                    format!("measurement.{part}.temperature_c must be finite"),
                ));
            }
        }
        if self.instrument.is_empty()
            || !self
                .instrument
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
        {
            return Err(ConfigError::invalid(
                "instrument",
                format!(
                    "instrument = {:?} must be non-empty ASCII letters, digits, '-', '_' or '.'",
                    self.instrument
                ),
            ));
        }
        Ok(())
    }
}

/// One documented key of the scene config: its dotted path, TOML type, and meaning.
/// [`CONFIG_KEYS`] lists every key; `guvsort serve --print-config` prints them as a
/// complete commented config ([`reference_toml`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct KeyDoc {
    /// Dotted path, e.g. `"policy.deadline_us"`.
    pub key: &'static str,
    /// TOML type and allowed values.
    pub ty: &'static str,
    /// What it does.
    pub meaning: &'static str,
    /// For a key without a default value (optional): an example value, printed commented.
    pub example: &'static str,
}

impl KeyDoc {
    /// A key with a default value.
    pub const fn new(key: &'static str, ty: &'static str, meaning: &'static str) -> KeyDoc {
        KeyDoc {
            key,
            ty,
            meaning,
            example: "",
        }
    }
    /// An optional key (no default), with an example value.
    pub const fn optional(
        key: &'static str,
        ty: &'static str,
        meaning: &'static str,
        example: &'static str,
    ) -> KeyDoc {
        KeyDoc {
            key,
            ty,
            meaning,
            example,
        }
    }
}

const fn k(key: &'static str, ty: &'static str, meaning: &'static str) -> KeyDoc {
    KeyDoc::new(key, ty, meaning)
}

const fn opt(
    key: &'static str,
    ty: &'static str,
    meaning: &'static str,
    example: &'static str,
) -> KeyDoc {
    KeyDoc::optional(key, ty, meaning, example)
}

/// Every key of the scene config (a test keeps this list equal to [`SorterConfig`]).
pub const CONFIG_KEYS: &[KeyDoc] = &[
    k("instrument", "string (ASCII letters, digits, - _ .)", "instrument id: names the services and key expressions <prefix>/<instrument>/…"),
    k("transport.input", "\"iceoryx2\" | \"zenoh\"", "where events and measurement infos come in (the measurement status goes back on it too)"),
    k("transport.decisions", "array of \"iceoryx2\" | \"zenoh\"", "where decisions go out (any of them, or both)"),
    k("transport.reports", "array of \"iceoryx2\" | \"zenoh\"", "where population reports go out (empty: none)"),
    k("transport.wait", "\"busy\" | \"event\"", "iceoryx2 input: busy = spin on the subscriber (lowest latency, one core at 100 %; while the warm-up fit or a refit runs on its thread it sleeps between events instead, woken by the acquisition's notify or after 100 µs, so that the fit does not take its core by preemption); event = sleep until the acquisition notifies the events event service (see proto/README.md)"),
    k("transport.service_prefix", "string", "prefix of the service names / key expressions"),
    k("transport.idle_timeout_ms", "integer, ms", "exit after this long without events (0 = never)"),
    k("transport.acquisition_clock", "\"monotonic\" | \"foreign\"", "clock of ContourEvent.timestamp_ns: monotonic = this host's CLOCK_MONOTONIC, the deadline counts from it (an event stamped 0 counts from receipt); foreign = not comparable (a remote zenoh feed), the deadline counts from receipt"),
    k("zenoh.mode", "\"peer\" | \"client\"", "peer = listen and/or connect on explicit endpoints (clients may connect to it); client = everything through the one router of connect (a lab router with access control: deploy/zenoh/router-lab.json5); a client does not listen"),
    k("zenoh.listen", "array of endpoints", "zenoh endpoints to listen on, e.g. [\"tcp/127.0.0.1:7447\"]"),
    k("zenoh.connect", "array of endpoints", "zenoh endpoints to connect to (retried until they answer)"),
    k("zenoh.block_when_congested", "bool", "zenoh decisions wait for a congested link instead of being dropped (offline replays and tests; never on the live sort path)"),
    opt("zenoh.tls_root_ca", "path", "the lab CA's certificate (PEM; mutual TLS, endpoints tls/HOST:PORT; feature zenoh-tls; see deploy/zenoh/)", "\"/etc/guvsort/tls/ca.pem\""),
    opt("zenoh.tls_certificate", "path", "this sorter's certificate (PEM, signed by the lab CA); its common name is the identity the router's access control knows", "\"/etc/guvsort/tls/sorter-rtdc1.pem\""),
    opt("zenoh.tls_private_key", "path", "the certificate's private key (PEM, mode 0600)", "\"/etc/guvsort/tls/sorter-rtdc1.key\""),
    opt("zenoh.user", "string", "username for zenoh's user/password authentication (with password_file)", "\"sorter-rtdc1\""),
    opt("zenoh.password_file", "path", "file whose first line is the password (mode 0600; never the password itself here)", "\"/etc/guvsort/tls/sorter-rtdc1.password\""),
    k("stages.pixelation_correction", "bool", "correct D for pixelation (off when the feed is pre-corrected)"),
    k("stages.mixture", "bool", "online mixture on ln K (off: a fixed K gate, policy.target = { k_min, k_max })"),
    k("stages.population", "bool", "running per-class K and population reports"),
    k("warmup.events", "integer ≥ 2", "batch EM on the first N accepted events; they get WARMUP"),
    k("warmup.background", "bool", "fit the warm-up model on its own thread (false: in line, reproducible decisions)"),
    k("warmup.wait_after", "integer ≥ 0", "block the hot path for a background fit still running after N more events (0: never; a paced feed loses events meanwhile)"),
    k("mixture.components", "{ fixed = k } | { auto = { max = k } }", "number of mixture components (auto: lowest BIC up to max)"),
    k("mixture.seed", "integer", "seed of the warm-up fit's starts"),
    k("mixture.model", "\"deconvolved\" | \"plain\"", "deconvolved = components of the vesicles' true ln K, each event's measurement error of D deconvolved (default); plain = the paper's mixture on the measured ln K"),
    k("mixture.shape_sd", "float ≥ 0", "scatter of a vesicle's own D (shape, focus), added to the pixel grid's in the per-event measurement error"),
    k("refit.enabled", "bool", "refit the mixture on recent events off the hot path and adopt a clearly better decomposition (an announced model change)"),
    k("refit.background", "bool", "refit on a thread of its own (false: in line inside learn, reproducible; the hot path waits and allocates)"),
    k("refit.reservoir", "integer ≥ 100", "most recent accepted events kept for the refit (the per-class statistics are rebuilt from them at a change)"),
    k("refit.every", "integer ≥ 1, events", "largest gap between two refits in accepted events (earlier ones at 2× the warm-up, then every half warm-up up to 4×, then ×1.25)"),
    k("refit.min_gain_nats", "float ≥ 0, nats", "adopt a refit when it beats the current model's local optimum on the same events by more than this"),
    k("refit.max_disagreement", "float in [0, 1]", "… or when the current model classifies more than this share of the reservoir's events differently from the refit"),
    k("refit.min_deficit_nats_per_event", "float ≥ 0, nats", "… and explains them worse than its own local optimum by more than this per event (above the noise of a model made from a few hundred events)"),
    k("refit.nice", "integer 0–19", "nice value of the refit thread (Linux): 19 keeps it from taking CPU from a busy sorter, but then it may wait long for a core (0 = the sorter's priority)"),
    k("mixture.online.alpha", "float in (0.5, 1]", "step exponent of the online update"),
    k("mixture.online.lambda", "float in [0, 1)", "step floor: memory of about 1/lambda events once warmed up"),
    k("mixture.online.warmup_events", "float ≥ 1", "evidence of the warm-up model in events"),
    k("mixture.online.var_floor", "float > 0, (ln(N/m))²", "variance floor of a component"),
    k("mixture.online.prior_strength", "float > 0", "prior pseudo-count towards the warm-up model"),
    k("mixture.online.starve_weight", "float in (0, 1)", "a component whose weight stays below this is starving"),
    k("mixture.online.starve_patience", "integer ≥ 1", "updates a component may starve before it is re-seeded"),
    k("mixture.online.reseed_weight", "float in (starve_weight, 1)", "weight given to a re-seeded component"),
    k("population.forgetting", "float in (0, 1]", "forgetting factor of the running D(A) fits (1 = none; 0.999 ≈ memory of 1000 events)"),
    k("population.posterior_weighting", "bool", "weight the running fit by each event's posterior"),
    k("population.report_interval_ms", "integer, ms", "time between population reports"),
    k("policy.target", "\"stiff\" | \"soft\" | class index | { k_min = N/m, k_max = N/m }", "what to sort: a named class, a class label, or a direct-K range"),
    k("policy.min_posterior", "float in [0, 1]", "minimum posterior of the target class to sort (else LOW_CONFIDENCE)"),
    k("policy.deadline_us", "integer, µs", "an event older than this when decided gets the fail-safe verdict and DEADLINE (0 = no deadline); its age counts from timestamp_ns (see transport.acquisition_clock)"),
    k("policy.fail_safe", "\"no_sort\" | \"sort\"", "verdict of a late event"),
    k("policy.censored", "\"decide\" | \"no_sort\"", "too stiff to resolve (STIFF_CENSORED): decide as usual (stiffest class) or never sort"),
    k("policy.outside_law_range", "\"decide\" | \"no_sort\"", "outside the K law's validity: decide as usual or never sort"),
    k("policy.gates.max_area_ratio", "float", "maximum porosity (convex / contour area) of a clean vesicle (else REJECT_POROSITY)"),
    k("policy.gates.area_um", "[min, max], µm²", "area range (else REJECT_AREA)"),
    k("policy.gates.max_deform", "float", "maximum corrected deformation (else REJECT_DEFORM)"),
    k("laws.direct.gamma", "float", "direct law coefficient γ (Kloppe et al.)"),
    k("laws.direct.beta", "float", "direct law exponent β"),
    k("laws.direct.d_floor", "float > 0", "resolution floor of the corrected D: below it K is a lower bound (STIFF_CENSORED)"),
    k("laws.collective.a", "float", "collective law coefficient a"),
    k("laws.collective.b", "float", "collective law exponent b"),
    opt("measurement.defaults.pixel_size_um", "float > 0, µm/px", "used only where the acquisition announces NaN", "0.34"),
    opt("measurement.defaults.flow_rate_ul_s", "float > 0, µL/s", "used only where the acquisition announces NaN", "0.08"),
    opt("measurement.defaults.channel_width_um", "float > 0, µm", "used only where the acquisition announces NaN", "20.0"),
    opt("measurement.defaults.medium", "\"CellCarrier\" | \"CellCarrierB\" | \"0.83%\" | \"water\"", "used only where the acquisition announces medium 0 (unknown)", "\"CellCarrierB\""),
    opt("measurement.defaults.temperature_c", "float, °C", "used only where the acquisition announces NaN (needed to compute the viscosity from the medium)", "23.0"),
    opt("measurement.defaults.viscosity_mpa_s", "float > 0, mPa·s", "used only where the viscosity cannot be computed (medium or temperature unknown)", "4.7"),
    opt("measurement.overrides.pixel_size_um", "float > 0, µm/px", "replaces what the acquisition announces (logged at start, announced in the status and reports)", "0.34"),
    opt("measurement.overrides.flow_rate_ul_s", "float > 0, µL/s", "replaces what the acquisition announces", "0.08"),
    opt("measurement.overrides.channel_width_um", "float > 0, µm", "replaces what the acquisition announces", "20.0"),
    opt("measurement.overrides.medium", "\"CellCarrier\" | \"CellCarrierB\" | \"0.83%\" | \"water\"", "replaces the announced medium; the viscosity is then computed (unless overrides.viscosity_mpa_s)", "\"CellCarrierB\""),
    opt("measurement.overrides.temperature_c", "float, °C", "replaces the announced temperature", "23.0"),
    opt("measurement.overrides.viscosity_mpa_s", "float > 0, mPa·s", "replaces the announced (or computed) viscosity", "4.7"),
    opt("record.path", "path", "record every decided event with its result to this .rtdc file, crash-safe in segments (off unless set, or serve --record)", "\"run1.rtdc\""),
    k("record.flush_every_events", "integer ≥ 1", "close (make crash-safe) a segment after this many events"),
    k("record.flush_every_ms", "integer, ms", "… or after this long with events pending"),
    opt("state.path", "path", "persist the learned state to this JSON file and resume from it at start (off unless set, or serve --state)", "\"rtdc1.state.json\""),
    k("state.interval_s", "float > 0, s", "persist every so often (when events came), and at shutdown"),
    opt("dashboard.http", "\"ip:port\"", "serve the live page from this process (no authentication: keep it on loopback)", "\"127.0.0.1:8080\""),
    k("dashboard.events_every", "integer ≥ 1", "every n-th decision goes to the page's scatter and histogram"),
    k("realtime.cpus", "array of CPU numbers", "pin the process to these CPUs (empty: any); e.g. [2] keeps the sorter off the replayer's or acquisition's core"),
    k("realtime.fifo_priority", "integer 0–99", "SCHED_FIFO priority of the hot thread (0: normal scheduling; needs CAP_SYS_NICE or an rtprio limit, else refused with a message)"),
    k("realtime.mlock", "bool", "lock all memory at start (mlockall): no page faults on the sort path later (needs CAP_IPC_LOCK or a memlock limit, else refused with a message)"),
];

/// Every key of `cfg` as `(dotted path, value)`, stopping at the documented keys (a
/// documented key whose value is a table or array is one value); `Err` names a key
/// that [`CONFIG_KEYS`] does not document.
#[cfg(test)]
fn config_values(cfg: &SorterConfig) -> Result<Vec<(String, serde_json::Value)>, String> {
    documented_values(
        &serde_json::to_value(cfg).map_err(|e| e.to_string())?,
        CONFIG_KEYS,
    )
}

/// Every key of a config turned into JSON as `(dotted path, value)`, stopping at the
/// documented `keys` (a documented key whose value is a table or array is one value);
/// `Err` names a key that `keys` does not document.
fn documented_values(
    v: &serde_json::Value,
    keys: &[KeyDoc],
) -> Result<Vec<(String, serde_json::Value)>, String> {
    fn walk(
        path: &str,
        v: &serde_json::Value,
        keys: &[KeyDoc],
        out: &mut Vec<(String, serde_json::Value)>,
    ) -> Result<(), String> {
        if keys.iter().any(|d| d.key == path) {
            out.push((path.to_owned(), v.clone()));
            return Ok(());
        }
        match v {
            serde_json::Value::Object(m) if !m.is_empty() => {
                for (k, x) in m {
                    let p = if path.is_empty() {
                        k.clone()
                    } else {
                        format!("{path}.{k}")
                    };
                    walk(&p, x, keys, out)?;
                }
                Ok(())
            }
            _ => Err(format!("config key {path} is not documented")),
        }
    }
    let mut out = Vec::new();
    walk("", v, keys, &mut out)?;
    Ok(out)
}

/// A complete scene config with every key at its default value, each with its type and
/// meaning as a comment (keys without a default are commented out with an example):
/// what `guvsort serve --print-config` prints. It parses back to
/// `SorterConfig::default()`.
///
/// # Panics
/// If a key of [`SorterConfig`] is not documented in [`CONFIG_KEYS`] (a test catches
/// that before a release).
pub fn reference_toml() -> String {
    reference_toml_of(
        &serde_json::to_value(SorterConfig::default()).expect("the config serialises"),
        CONFIG_KEYS,
        "# guvsort scene configuration: every key with its default value (guvsort serve --print-config).",
    )
    .expect("every config key is documented")
}

/// A config (its defaults as JSON) written as commented TOML, one key of `keys` after
/// the other under a `title` line: the shape of [`reference_toml`], for any config.
///
/// # Errors
/// A key of `defaults` that `keys` does not document (named).
pub fn reference_toml_of(
    defaults: &serde_json::Value,
    keys: &[KeyDoc],
    title: &str,
) -> Result<String, String> {
    let values = documented_values(defaults, keys)?;
    let mut s = format!("{title}\n# Every key is optional; an unknown key or a bad value is an error that names it.\n");
    let mut section = String::new();
    for d in keys {
        let (sec, name) = d.key.rsplit_once('.').unwrap_or(("", d.key));
        if sec != section {
            section = sec.to_owned();
            s.push_str(&format!("\n[{sec}]\n"));
        }
        let v = values
            .iter()
            .find(|(k, _)| k == d.key)
            .map(|(_, v)| v)
            .ok_or_else(|| format!("documented key {} is not in the config", d.key))?;
        s.push_str(&format!("# {} ({})\n", d.meaning, d.ty));
        match toml_value(v) {
            Some(t) => s.push_str(&format!("{name} = {t}\n")),
            None => s.push_str(&format!("# {name} = {}\n", d.example)),
        }
    }
    Ok(s)
}

/// A JSON value as an inline TOML value; `None` for null (an unset optional key).
fn toml_value(v: &serde_json::Value) -> Option<String> {
    use serde_json::Value as J;
    Some(match v {
        J::Null => return None,
        J::Bool(b) => b.to_string(),
        J::Number(n) if n.is_f64() => {
            let x = n.as_f64().unwrap_or_default();
            if x.fract() == 0.0 && x.abs() < 1e15 {
                format!("{x:.1}")
            } else {
                format!("{x:?}")
            }
        }
        J::Number(n) => n.to_string(),
        J::String(t) => format!("{t:?}"),
        J::Array(a) => format!(
            "[{}]",
            a.iter()
                .filter_map(toml_value)
                .collect::<Vec<_>>()
                .join(", ")
        ),
        J::Object(m) => format!(
            "{{ {} }}",
            m.iter()
                .filter_map(|(k, x)| toml_value(x).map(|t| format!("{k} = {t}")))
                .collect::<Vec<_>>()
                .join(", ")
        ),
    })
}

/// `[refit]` of the scene config.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RefitSection {
    /// Run the background refit at all.
    pub enabled: bool,
    /// Run it on a thread of its own (default). `false`: in line, inside `learn`, so
    /// that every run of the same input gives the same decisions (tests); the hot path
    /// then waits for the fit and allocates during it.
    pub background: bool,
    /// Events kept for the refit (the most recent accepted ones), ≥ 100.
    pub reservoir: usize,
    /// Largest gap between two refits, in accepted events, ≥ 1.
    pub every: u64,
    /// Gain (nats, see the module docs) above which a refit is adopted, ≥ 0.
    pub min_gain_nats: f64,
    /// Share of the snapshot's events the current model classifies differently from
    /// the refit above which the refit is adopted, in [0, 1] — when the current
    /// model also explains the snapshot worse than its local optimum by more than
    /// `min_deficit_nats_per_event` (see `refit`, "The criterion").
    pub max_disagreement: f64,
    /// Mean log-likelihood per event by which the current model must fall short of
    /// its local optimum on the snapshot for a disagreement to count, ≥ 0.
    pub min_deficit_nats_per_event: f64,
    /// Nice value of the background refit thread, 0–19 (Linux; 0 = the sorter's own
    /// priority, the default). See `refit::set_nice` for the trade-off.
    pub nice: i32,
}

impl Default for RefitSection {
    fn default() -> Self {
        RefitSection {
            enabled: true,
            background: true,
            reservoir: 5000,
            every: 5000,
            min_gain_nats: 10.0,
            max_disagreement: 0.02,
            min_deficit_nats_per_event: 0.02,
            nice: 0,
        }
    }
}

impl RefitSection {
    /// # Errors
    /// The first key out of range, named as in the config file.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.reservoir < 100 {
            return Err(ConfigError::invalid(
                "refit.reservoir",
                format!("refit.reservoir = {} must be at least 100", self.reservoir),
            ));
        }
        if self.every < 1 {
            return Err(ConfigError::invalid(
                "refit.every",
                "refit.every must be at least 1",
            ));
        }
        if !(self.min_gain_nats.is_finite() && self.min_gain_nats >= 0.0) {
            return Err(ConfigError::invalid(
                "refit.min_gain_nats",
                format!(
                    "refit.min_gain_nats = {} must be finite and ≥ 0",
                    self.min_gain_nats
                ),
            ));
        }
        if !(0..=19).contains(&self.nice) {
            return Err(ConfigError::invalid(
                "refit.nice",
                format!("refit.nice = {} must be in 0–19", self.nice),
            ));
        }
        if !(self.min_deficit_nats_per_event.is_finite() && self.min_deficit_nats_per_event >= 0.0)
        {
            return Err(ConfigError::invalid(
                "refit.min_deficit_nats_per_event",
                format!(
                    "refit.min_deficit_nats_per_event = {} must be finite and ≥ 0",
                    self.min_deficit_nats_per_event
                ),
            ));
        }
        if !(0.0..=1.0).contains(&self.max_disagreement) {
            return Err(ConfigError::invalid(
                "refit.max_disagreement",
                format!(
                    "refit.max_disagreement = {} must be in [0, 1]",
                    self.max_disagreement
                ),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    /// A key added to the config structs without a line in CONFIG_KEYS fails here, and
    /// so does a documented key the structs no longer have.
    #[test]
    fn every_config_key_is_documented_and_every_documented_key_exists() {
        let got = config_values(&SorterConfig::default()).unwrap_or_else(|e| panic!("{e}"));
        let mut have: Vec<&str> = got.iter().map(|(k, _)| k.as_str()).collect();
        let mut doc: Vec<&str> = CONFIG_KEYS.iter().map(|d| d.key).collect();
        have.sort_unstable();
        doc.sort_unstable();
        assert_eq!(have, doc, "CONFIG_KEYS vs the config structs");
        for d in CONFIG_KEYS {
            assert!(d.meaning.len() > 10 && !d.ty.is_empty(), "{}", d.key);
        }
        // The walker itself notices an undocumented key.
        let mut v = serde_json::to_value(SorterConfig::default()).unwrap();
        v["warmup"]["new_key"] = serde_json::json!(1);
        assert!(documented_values(&v, CONFIG_KEYS)
            .unwrap_err()
            .to_string()
            .contains("warmup.new_key"));
    }

    /// `serve --print-config` is a config: it parses, with every default, and names
    /// every key.
    #[test]
    fn the_reference_config_parses_back_to_the_defaults() {
        let text = reference_toml();
        assert_eq!(
            SorterConfig::from_toml(&text, "--print-config").unwrap(),
            SorterConfig::default()
        );
        for d in CONFIG_KEYS {
            let name = d.key.rsplit('.').next().unwrap();
            assert!(
                text.contains(&format!("\n{name} = ")) || text.contains(&format!("\n# {name} = ")),
                "{} missing",
                d.key
            );
        }
        // The commented examples are valid values too.
        let uncommented: String = text
            .lines()
            .map(|l| {
                l.strip_prefix("# ")
                    .filter(|r| r.contains(" = ") && !r.contains('('))
                    .unwrap_or(l)
            })
            .collect::<Vec<_>>()
            .join("\n");
        let c = SorterConfig::from_toml(&uncommented, "examples").unwrap();
        assert_eq!(
            c.measurement.defaults.medium.as_deref(),
            Some("CellCarrierB")
        );
        assert_eq!(c.dashboard.http.as_deref(), Some("127.0.0.1:8080"));
    }

    /// A deformation gate at or below the resolution floor leaves only censored events
    /// (no K but a lower bound): refused, naming both keys.
    #[test]
    fn a_deform_gate_below_the_floor_is_refused() {
        let e = SorterConfig::from_toml("[policy.gates]\nmax_deform = 0.0\n", "t")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("policy.gates.max_deform") && e.contains("laws.direct.d_floor"),
            "{e}"
        );
        let ok = SorterConfig::from_toml("[policy.gates]\nmax_deform = 0.05\n", "t").unwrap();
        assert_eq!(ok.policy.gates.max_deform, 0.05);
    }

    #[test]
    fn record_and_dashboard_sections_parse_and_round_trip() {
        let c = SorterConfig::from_toml("[record]\npath = \"out/run1.rtdc\"\nflush_every_events = 100\n[dashboard]\nhttp = \"127.0.0.1:0\"\nevents_every = 5\n", "t").unwrap();
        assert_eq!(c.record.path.as_deref(), Some(Path::new("out/run1.rtdc")));
        assert_eq!(
            (c.record.flush_every_events, c.record.flush_every_ms),
            (100, 2000)
        );
        assert_eq!(
            (c.dashboard.http.as_deref(), c.dashboard.events_every),
            (Some("127.0.0.1:0"), 5)
        );
        // The effective config is what the recorder stores as its log: it must read back.
        let text = toml::to_string(&c).unwrap();
        assert_eq!(SorterConfig::from_toml(&text, "round trip").unwrap(), c);
        assert_eq!(
            toml::from_str::<SorterConfig>(&toml::to_string(&SorterConfig::default()).unwrap())
                .unwrap(),
            SorterConfig::default()
        );
        assert!(
            SorterConfig::from_toml("[dashboard]\nhttp = \"localhost\"\n", "t")
                .unwrap_err()
                .to_string()
                .contains("dashboard.http")
        );
        assert!(SorterConfig::from_toml("[record]\nflush_every = 3\n", "t")
            .unwrap_err()
            .to_string()
            .contains("flush_every"));
        let c = SorterConfig::from_toml(
            "[state]\npath = \"s/rtdc1.state.json\"\ninterval_s = 0.5\n",
            "t",
        )
        .unwrap();
        assert_eq!(
            (c.state.path.as_deref(), c.state.interval_s),
            (Some(Path::new("s/rtdc1.state.json")), 0.5)
        );
        assert_eq!(
            SorterConfig::from_toml(&toml::to_string(&c).unwrap(), "round trip").unwrap(),
            c
        );
        assert_eq!(SorterConfig::default().state.interval_s, 5.0);
        assert!(SorterConfig::from_toml("[state]\ninterval_s = 0\n", "t")
            .unwrap_err()
            .to_string()
            .contains("state.interval_s"));
    }
}
