//! The gate's configuration: `[gate]` (timing, coincidence mode, waiting, queues),
//! `[gate.serial]` and `[gate.triggers]` (outputs) and `[realtime]`, as a TOML file
//! (`guvsort gate --config F`; `guvsort gate --print-config` prints every key with its
//! default) whose values the command-line flags override.

use super::schedule::{Mode, Timing};
use super::transit;
use super::WaitSetting;
use guvsort_core::sorter::config::{reference_toml_of, ConfigError, KeyDoc, RealtimeSection};
use serde::{Deserialize, Serialize};

/// `[gate.serial]`: one record per pulse on a serial port.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SerialSection {
    /// Device, e.g. `/dev/ttyUSB0` (unset: no serial output).
    pub path: Option<String>,
    /// Baud rate (a standard rate, 1200–4 000 000).
    pub baud: u32,
    /// Record format.
    pub format: SerialFormat,
    /// Pulses queued for the port before one is dropped (counted).
    pub queue: usize,
}

impl Default for SerialSection {
    fn default() -> Self {
        SerialSection {
            path: None,
            baud: 115_200,
            format: SerialFormat::Text,
            queue: 4096,
        }
    }
}

/// How a pulse is written to the serial port.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SerialFormat {
    /// `P <measurement_id> <event_index> <target_ns> <fire_ns>\n`, ASCII decimal.
    Text,
    /// 32 bytes, little-endian: `b"GVTP"`, u32 measurement_id, u64 event_index, u64
    /// target_ns, u64 fire_ns.
    Binary,
}

/// `[gate.triggers]`: every pulse as a `GateTrigger` on `<prefix>/<instrument>/triggers`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TriggersSection {
    /// Publish over zenoh (a DAQ or FPGA box on the network).
    pub zenoh: bool,
    /// Publish over iceoryx2 (a DAQ process on this host).
    pub iceoryx2: bool,
    /// Pulses queued for zenoh before one is dropped (counted).
    pub queue: usize,
}

impl Default for TriggersSection {
    fn default() -> Self {
        TriggersSection {
            zenoh: false,
            iceoryx2: false,
            queue: 4096,
        }
    }
}

/// `[gate]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GateSection {
    /// Coincidence rule.
    pub mode: Mode,
    /// Acquisition → actuator transit, µs (unset: from `distance_um` and the flow).
    pub delay_us: Option<f64>,
    /// Imaging region → actuator distance along the channel, µm.
    pub distance_um: Option<f64>,
    /// Total flow rate (sample + sheath), µL/s, as the measurement's `setup:flow rate`
    /// (for the delay from `distance_um`).
    pub flow_rate_ul_s: Option<f64>,
    /// Channel width, µm.
    pub channel_width_um: f64,
    /// Channel height, µm (unset: the width, a square channel).
    pub channel_height_um: Option<f64>,
    /// Vesicle speed over the mean flow speed (unset: the centre line of Poiseuille
    /// flow in the channel, 2.096 for a square one; see `gate::transit`).
    pub speed_factor: Option<f64>,
    /// Fire this long before the vesicle's arrival (the actuator's response time), µs.
    pub lead_us: f64,
    /// Pulse width, µs.
    pub pulse_us: f64,
    /// Full width of the window an event occupies at the actuator, µs (unset: the
    /// pulse width).
    pub window_us: Option<f64>,
    /// The fire/abort choice is made this long before the fire time; a SORT decision
    /// read later is LATE, µs.
    pub setup_us: f64,
    /// How the gate waits for a fire time.
    pub wait: WaitSetting,
    /// With `wait = "sleep"`: spin this long before each fire time, µs.
    pub spin_us: f64,
    /// With `wait = "sleep"`: look for decisions at least this often while a trigger is
    /// pending, µs.
    pub poll_us: f64,
    /// Pending triggers held at most (more: dropped, counted).
    pub queue: usize,
    /// Recent events kept for the coincidence rule.
    pub history: usize,
    pub serial: SerialSection,
    pub triggers: TriggersSection,
}

impl Default for GateSection {
    fn default() -> Self {
        GateSection {
            mode: Mode::Purity,
            delay_us: None,
            distance_um: None,
            flow_rate_ul_s: None,
            channel_width_um: 20.0,
            channel_height_um: None,
            speed_factor: None,
            lead_us: 0.0,
            pulse_us: 100.0,
            window_us: None,
            setup_us: 50.0,
            wait: WaitSetting::Sleep,
            spin_us: 100.0,
            poll_us: 100.0,
            queue: 4096,
            history: 65_536,
            serial: SerialSection::default(),
            triggers: TriggersSection::default(),
        }
    }
}

/// The gate's whole config file.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GateConfig {
    pub gate: GateSection,
    pub realtime: RealtimeSection,
}

/// Every key of [`GateConfig`] (a test keeps the list equal to the struct).
pub const GATE_KEYS: &[KeyDoc] = &[
    KeyDoc::new("gate.mode", "\"purity\" | \"yield\" | \"single\"", "coincidence rule: purity = abort a target's pulse when a non-target event is in its window; yield = fire anyway; single = abort when any other event is in it"),
    KeyDoc::optional("gate.delay_us", "float, µs", "acquisition → actuator transit of a vesicle (unset: distance_um over the vesicle's speed from the flow)", "2000.0"),
    KeyDoc::optional("gate.distance_um", "float, µm", "distance from the imaging region to the actuator along the channel (with flow_rate_ul_s, when delay_us is unset)", "1000.0"),
    KeyDoc::optional("gate.flow_rate_ul_s", "float, µL/s", "total flow rate, sample + sheath, as the measurement's setup:flow rate (for the delay from distance_um)", "0.04"),
    KeyDoc::new("gate.channel_width_um", "float, µm", "channel width (for the delay from distance_um)"),
    KeyDoc::optional("gate.channel_height_um", "float, µm", "channel height (unset: the width, a square channel)", "20.0"),
    KeyDoc::optional("gate.speed_factor", "float > 0", "vesicle speed / mean flow speed (unset: Poiseuille centre line, 2.096 in a square channel; large vesicles lag: calibrate, or set delay_us)", "1.8"),
    KeyDoc::new("gate.lead_us", "float ≥ 0, µs", "fire this long before the vesicle arrives (the actuator's response time)"),
    KeyDoc::new("gate.pulse_us", "float > 0, µs", "pulse width"),
    KeyDoc::optional("gate.window_us", "float ≥ 0, µs", "full width of the window an event occupies at the actuator, centred on its arrival (unset: pulse_us)", "150.0"),
    KeyDoc::new("gate.setup_us", "float ≥ 0, µs", "fire/abort is decided this long before the fire time; a SORT decision read later is LATE (a lost sort)"),
    KeyDoc::new("gate.wait", "\"sleep\" | \"spin\"", "sleep = absolute-deadline sleep, then spin the last spin_us; spin = spin always (least jitter, one core busy)"),
    KeyDoc::new("gate.spin_us", "float ≥ 0, µs", "with wait = sleep: spin this long before each fire time"),
    KeyDoc::new("gate.poll_us", "float > 0, µs", "with wait = sleep: read decisions at least this often while a trigger is pending"),
    KeyDoc::new("gate.queue", "integer ≥ 1", "pending triggers held at most (a full queue drops a trigger, counted)"),
    KeyDoc::new("gate.history", "integer ≥ 2", "recent events kept for the coincidence rule (overflow is counted)"),
    KeyDoc::optional("gate.serial.path", "string", "serial device for one record per pulse (unset: none)", "\"/dev/ttyUSB0\""),
    KeyDoc::new("gate.serial.baud", "integer", "baud rate: 1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600, 1000000, 2000000, 3000000, 4000000"),
    KeyDoc::new("gate.serial.format", "\"text\" | \"binary\"", "text = \"P <measurement_id> <event_index> <target_ns> <fire_ns>\\n\"; binary = 32 bytes LE: \"GVTP\", u32 measurement_id, u64 event_index, u64 target_ns, u64 fire_ns"),
    KeyDoc::new("gate.serial.queue", "integer ≥ 1", "pulses queued for the port (full: dropped, counted; the gate never waits for the port)"),
    KeyDoc::new("gate.triggers.zenoh", "bool", "publish every pulse as a GateTrigger on <prefix>/<instrument>/triggers over zenoh, for a DAQ or FPGA box on the network (the gate's --connect/--listen endpoints; layout: proto/README.md)"),
    KeyDoc::new("gate.triggers.iceoryx2", "bool", "the same over iceoryx2, for a DAQ process on this host"),
    KeyDoc::new("gate.triggers.queue", "integer ≥ 1", "pulses queued for each trigger publisher (full: dropped, counted)"),
    KeyDoc::new("realtime.cpus", "array of CPU numbers", "pin the gate to these CPUs (empty: any)"),
    KeyDoc::new("realtime.fifo_priority", "integer 0–99", "SCHED_FIFO priority of the gate's timing thread (0: normal scheduling)"),
    KeyDoc::new("realtime.mlock", "bool", "lock all memory at start (mlockall)"),
];

/// Standard baud rates and their termios codes.
pub(crate) const BAUDS: &[(u32, libc::speed_t)] = &[
    (1200, libc::B1200),
    (2400, libc::B2400),
    (4800, libc::B4800),
    (9600, libc::B9600),
    (19_200, libc::B19200),
    (38_400, libc::B38400),
    (57_600, libc::B57600),
    (115_200, libc::B115200),
    (230_400, libc::B230400),
    (460_800, libc::B460800),
    (921_600, libc::B921600),
    (1_000_000, libc::B1000000),
    (2_000_000, libc::B2000000),
    (3_000_000, libc::B3000000),
    (4_000_000, libc::B4000000),
];

fn us_to_ns(us: f64) -> u64 {
    (us * 1e3).round() as u64
}

impl GateConfig {
    /// Parses a gate config. `origin` names the file in errors.
    ///
    /// # Errors
    /// TOML errors (naming key and line), or [`GateConfig::validate`]'s.
    pub fn from_toml(text: &str, origin: &str) -> Result<GateConfig, ConfigError> {
        let c: GateConfig = toml::from_str(text).map_err(|e| ConfigError::Parse {
            origin: origin.to_owned(),
            message: e.to_string(),
        })?;
        c.validate().map_err(|e| match e {
            ConfigError::Invalid { key, message, .. } => ConfigError::Invalid {
                origin: Some(origin.to_owned()),
                key,
                message,
            },
            e => e,
        })?;
        Ok(c)
    }

    /// Semantic checks, including that the delay can be worked out.
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] naming the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.realtime.validate()?;
        self.gate.timing().map(|_| ())
    }

    /// Every key with its default, commented: `guvsort gate --print-config`.
    pub fn reference_toml() -> String {
        reference_toml_of(
            &serde_json::to_value(GateConfig::default()).expect("the config serialises"),
            GATE_KEYS,
            "# guvsort gate configuration: every key with its default value (guvsort gate --print-config).",
        )
        .expect("every gate key is documented")
    }
}

fn invalid(key: &str, message: String) -> ConfigError {
    ConfigError::Invalid {
        origin: None,
        key: key.to_owned(),
        message,
    }
}

fn finite_at_least(key: &str, v: f64, min: f64, strict: bool) -> Result<f64, ConfigError> {
    let ok = v.is_finite() && if strict { v > min } else { v >= min };
    if ok {
        Ok(v)
    } else {
        let rel = if strict { ">" } else { "≥" };
        Err(invalid(
            key,
            format!("{key} = {v} must be finite and {rel} {min}"),
        ))
    }
}

impl GateSection {
    /// The transit delay, µs, and how it was worked out.
    ///
    /// # Errors
    /// Neither `delay_us` nor `distance_um` with `flow_rate_ul_s`; a value out of range.
    pub fn delay(&self) -> Result<(f64, String), ConfigError> {
        if let Some(d) = self.delay_us {
            let d = finite_at_least("gate.delay_us", d, 0.0, false)?;
            return Ok((d, format!("delay {d} µs (set)")));
        }
        let Some(dist) = self.distance_um else {
            return Err(invalid(
                "gate.delay_us",
                "the gate needs its transit delay: set gate.delay_us (--delay-us), or gate.distance_um with gate.flow_rate_ul_s (--distance-um, --flow-rate)".into(),
            ));
        };
        let dist = finite_at_least("gate.distance_um", dist, 0.0, false)?;
        let Some(q) = self.flow_rate_ul_s else {
            return Err(invalid(
                "gate.flow_rate_ul_s",
                format!("gate.distance_um = {dist} needs gate.flow_rate_ul_s (--flow-rate) for the vesicle's speed"),
            ));
        };
        let q = finite_at_least("gate.flow_rate_ul_s", q, 0.0, true)?;
        let w = finite_at_least("gate.channel_width_um", self.channel_width_um, 0.0, true)?;
        let h = finite_at_least(
            "gate.channel_height_um",
            self.channel_height_um.unwrap_or(w),
            0.0,
            true,
        )?;
        let (factor, which) = match self.speed_factor {
            Some(f) => (finite_at_least("gate.speed_factor", f, 0.0, true)?, "set"),
            None => (transit::centre_line_factor(w, h), "Poiseuille centre line"),
        };
        let mean = transit::mean_speed_m_s(q, w, h);
        let speed = mean * factor;
        let d = transit::transit_ns(dist, speed) / 1e3;
        Ok((
            d,
            format!(
                "delay {d:.1} µs = {dist} µm at {speed:.4} m/s ({q} µL/s through {w} × {h} µm: mean {mean:.4} m/s × {factor:.4}, {which})"
            ),
        ))
    }

    /// The scheduler's times.
    ///
    /// # Errors
    /// As [`GateSection::delay`], or a time out of range.
    pub fn timing(&self) -> Result<Timing, ConfigError> {
        let (delay, _) = self.delay()?;
        let lead = finite_at_least("gate.lead_us", self.lead_us, 0.0, false)?;
        let pulse = finite_at_least("gate.pulse_us", self.pulse_us, 0.0, true)?;
        let window = finite_at_least(
            "gate.window_us",
            self.window_us.unwrap_or(pulse),
            0.0,
            false,
        )?;
        let setup = finite_at_least("gate.setup_us", self.setup_us, 0.0, false)?;
        finite_at_least("gate.spin_us", self.spin_us, 0.0, false)?;
        finite_at_least("gate.poll_us", self.poll_us, 0.0, true)?;
        if lead > delay {
            return Err(invalid(
                "gate.lead_us",
                format!("gate.lead_us = {lead} is more than the transit delay {delay:.1} µs: the pulse would be due before the vesicle is imaged"),
            ));
        }
        if self.queue < 1 {
            return Err(invalid(
                "gate.queue",
                "gate.queue must be at least 1".into(),
            ));
        }
        if self.history < 2 {
            return Err(invalid(
                "gate.history",
                "gate.history must be at least 2".into(),
            ));
        }
        if self.serial.queue < 1 || self.triggers.queue < 1 {
            return Err(invalid(
                "gate.serial.queue",
                "gate.serial.queue and gate.triggers.queue must be at least 1".into(),
            ));
        }
        if !BAUDS.iter().any(|(b, _)| *b == self.serial.baud) {
            return Err(invalid(
                "gate.serial.baud",
                format!(
                    "gate.serial.baud = {} is not a standard rate ({})",
                    self.serial.baud,
                    BAUDS
                        .iter()
                        .map(|(b, _)| b.to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            ));
        }
        Ok(Timing {
            delay_ns: us_to_ns(delay),
            lead_ns: us_to_ns(lead),
            pulse_ns: us_to_ns(pulse),
            window_ns: us_to_ns(window),
            setup_ns: us_to_ns(setup),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gate_keys_document_every_key_and_the_reference_parses_back() {
        let t = GateConfig::reference_toml();
        for d in GATE_KEYS {
            let name = d.key.rsplit_once('.').map_or(d.key, |(_, n)| n);
            assert!(
                t.contains(&format!("{name} =")),
                "{} missing in\n{t}",
                d.key
            );
        }
        let back: GateConfig = toml::from_str(&t).unwrap();
        assert_eq!(back, GateConfig::default());
    }

    #[test]
    fn delay_from_distance_and_flow_follows_the_centre_line() {
        let g = GateSection {
            distance_um: Some(1000.0),
            flow_rate_ul_s: Some(0.04),
            ..GateSection::default()
        };
        let (d, how) = g.delay().unwrap();
        // 1 mm at 2.0962 × 0.1 m/s.
        assert!((d - 4770.6).abs() < 2.0, "{d}");
        assert!(how.contains("Poiseuille centre line"), "{how}");
        let t = g.timing().unwrap();
        assert_eq!(t.window_ns, t.pulse_ns);
    }

    #[test]
    fn missing_or_bad_values_name_their_key() {
        let e = GateSection::default().timing().unwrap_err();
        assert_eq!(e.key(), Some("gate.delay_us"));
        let e = GateSection {
            distance_um: Some(500.0),
            ..GateSection::default()
        }
        .timing()
        .unwrap_err();
        assert_eq!(e.key(), Some("gate.flow_rate_ul_s"));
        let base = GateSection {
            delay_us: Some(1000.0),
            ..GateSection::default()
        };
        let e = GateSection {
            lead_us: 2000.0,
            ..base.clone()
        }
        .timing()
        .unwrap_err();
        assert_eq!(e.key(), Some("gate.lead_us"));
        let e = GateSection {
            pulse_us: f64::NAN,
            ..base.clone()
        }
        .timing()
        .unwrap_err();
        assert_eq!(e.key(), Some("gate.pulse_us"));
        let mut s = base.clone();
        s.serial.baud = 12345;
        assert_eq!(s.timing().unwrap_err().key(), Some("gate.serial.baud"));
        let e = GateConfig::from_toml("[gate]\nmode = \"fast\"\n", "g.toml").unwrap_err();
        assert!(
            e.to_string().contains("g.toml") && e.to_string().contains("mode"),
            "{e}"
        );
    }
}
