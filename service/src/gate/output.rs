//! Where a fired pulse goes: a printed line, a serial port, a zenoh key. Each output
//! runs on a thread of its own behind a bounded queue; the gate hands a pulse over
//! with `try_send` and never waits: a full queue drops the record, counted per output.

use super::config::{SerialFormat, BAUDS};
use super::schedule::Trigger;
use crossbeam_channel::{bounded, Sender, TrySendError};
use std::io::Write;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

/// One fired pulse.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pulse {
    /// The trigger (its `fire_ns` is the target time).
    pub trigger: Trigger,
    /// When the gate fired it (its clock).
    pub fired_ns: u64,
}

/// Something that takes pulses, on the output's own thread.
pub trait PulseSink {
    /// Writes one pulse.
    ///
    /// # Errors
    /// The output failed (the output stops; the error is in its stats).
    fn write(&mut self, p: &Pulse) -> std::io::Result<()>;
    /// At the end.
    ///
    /// # Errors
    /// The output failed.
    fn finish(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// The `TRIGGER …` line on stdout, one per pulse.
pub struct PrintSink;

impl PulseSink for PrintSink {
    fn write(&mut self, p: &Pulse) -> std::io::Result<()> {
        let t = &p.trigger;
        writeln!(
            std::io::stdout().lock(),
            "TRIGGER event {} class {} posterior {:.3} K {:.3} N/m target {} fired {} ({:+.1} µs) margin {:.1} µs",
            t.event_index,
            t.class,
            t.posterior,
            t.ln_k.exp(),
            t.fire_ns,
            p.fired_ns,
            (p.fired_ns as f64 - t.fire_ns as f64) / 1e3,
            (t.fire_ns as f64 - t.read_ns as f64) / 1e3,
        )
    }
}

/// The serial record of a pulse (see [`SerialFormat`]), appended to `out`.
pub fn serial_record(p: &Pulse, format: SerialFormat, out: &mut Vec<u8>) {
    let t = &p.trigger;
    match format {
        SerialFormat::Text => {
            let _ = writeln!(
                out,
                "P {} {} {} {}",
                t.measurement_id, t.event_index, t.fire_ns, p.fired_ns
            );
        }
        SerialFormat::Binary => {
            out.extend_from_slice(b"GVTP");
            out.extend_from_slice(&t.measurement_id.to_le_bytes());
            out.extend_from_slice(&t.event_index.to_le_bytes());
            out.extend_from_slice(&t.fire_ns.to_le_bytes());
            out.extend_from_slice(&p.fired_ns.to_le_bytes());
        }
    }
}

/// A serial port in raw mode, 8N1, at a standard baud rate.
pub struct SerialSink {
    file: std::fs::File,
    format: SerialFormat,
    buf: Vec<u8>,
}

impl SerialSink {
    /// Opens `path` and sets raw 8N1 at `baud`.
    ///
    /// # Errors
    /// The device cannot be opened, is not a terminal, or refuses the settings (the
    /// message names the path).
    pub fn open(path: &str, baud: u32, format: SerialFormat) -> std::io::Result<SerialSink> {
        use std::os::fd::AsRawFd;
        use std::os::unix::fs::OpenOptionsExt;
        let named = |e: std::io::Error, what: &str| {
            std::io::Error::new(e.kind(), format!("serial port {path}: {what}: {e}"))
        };
        let speed = BAUDS
            .iter()
            .find(|(b, _)| *b == baud)
            .map(|(_, s)| *s)
            .ok_or_else(|| {
                std::io::Error::new(
                    std::io::ErrorKind::InvalidInput,
                    format!("serial port {path}: baud {baud} is not a standard rate"),
                )
            })?;
        let file = std::fs::OpenOptions::new()
            .write(true)
            .custom_flags(libc::O_NOCTTY)
            .open(path)
            .map_err(|e| named(e, "open"))?;
        let fd = file.as_raw_fd();
        // SAFETY: termios is plain data filled by tcgetattr on our open descriptor.
        let mut tio: libc::termios = unsafe { std::mem::zeroed() };
        if unsafe { libc::tcgetattr(fd, &mut tio) } != 0 {
            return Err(named(
                std::io::Error::last_os_error(),
                "not a terminal (tcgetattr)",
            ));
        }
        // SAFETY: the termios is ours; cfmakeraw/cfset*speed only write into it.
        unsafe {
            libc::cfmakeraw(&mut tio);
            libc::cfsetispeed(&mut tio, speed);
            libc::cfsetospeed(&mut tio, speed);
        }
        tio.c_cflag |= libc::CLOCAL | libc::CREAD;
        tio.c_cflag &= !(libc::CSTOPB | libc::PARENB | libc::CRTSCTS);
        if unsafe { libc::tcsetattr(fd, libc::TCSANOW, &tio) } != 0 {
            return Err(named(std::io::Error::last_os_error(), "tcsetattr"));
        }
        Ok(SerialSink {
            file,
            format,
            buf: Vec::with_capacity(64),
        })
    }
}

impl PulseSink for SerialSink {
    fn write(&mut self, p: &Pulse) -> std::io::Result<()> {
        self.buf.clear();
        serial_record(p, self.format, &mut self.buf);
        self.file.write_all(&self.buf)
    }
    fn finish(&mut self) -> std::io::Result<()> {
        self.file.flush()
    }
}

/// The wire record of a pulse, as `…/triggers` carries it.
pub fn gate_trigger(p: &Pulse, mode: super::Mode) -> guvsort_proto::GateTrigger {
    let t = &p.trigger;
    guvsort_proto::GateTrigger {
        version: guvsort_proto::PROTO_VERSION,
        mode: match mode {
            super::Mode::Purity => 0,
            super::Mode::Yield => 1,
            super::Mode::Single => 2,
        },
        class: t.class,
        measurement_id: t.measurement_id,
        event_index: t.event_index,
        acq_timestamp_ns: t.acq_ns,
        target_ns: t.fire_ns,
        fired_ns: p.fired_ns,
        pulse_ns: t.pulse_ns.min(u64::from(u32::MAX)) as u32,
        _pad0: 0,
    }
}

/// `…/triggers` over zenoh.
#[cfg(feature = "zenoh")]
pub struct ZenohTriggers {
    /// The publisher.
    pub publisher: guvsort_transport::zenoh::TriggerPublisher,
    /// The gate's mode, recorded in every trigger.
    pub mode: super::Mode,
}

#[cfg(feature = "zenoh")]
impl PulseSink for ZenohTriggers {
    fn write(&mut self, p: &Pulse) -> std::io::Result<()> {
        self.publisher
            .publish(&gate_trigger(p, self.mode))
            .map_err(|e| std::io::Error::other(e.to_string()))
    }
}

/// `…/triggers` over iceoryx2 (opened on the output's thread: [`Outputs::add_with`]).
#[cfg(feature = "iceoryx2")]
pub struct IceoryxTriggers {
    /// The publisher.
    pub publisher: guvsort_transport::iceoryx2::TriggerPublisher,
    /// The gate's mode, recorded in every trigger.
    pub mode: super::Mode,
}

#[cfg(feature = "iceoryx2")]
impl PulseSink for IceoryxTriggers {
    fn write(&mut self, p: &Pulse) -> std::io::Result<()> {
        self.publisher
            .publish(&gate_trigger(p, self.mode))
            .map_err(|e| std::io::Error::other(e.to_string()))
    }
}

/// What one output did.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct OutputStats {
    /// `print`, `serial /dev/…`, `zenoh <key>`.
    pub name: String,
    /// Records written.
    pub written: u64,
    /// Records dropped because its queue was full (or it had failed).
    pub dropped: u64,
    /// Why it stopped, if it failed.
    pub error: Option<String>,
}

struct Running {
    name: String,
    tx: Option<Sender<Pulse>>,
    dropped: Arc<AtomicU64>,
    join: Option<JoinHandle<(u64, Option<String>)>>,
}

/// The gate's outputs.
#[derive(Default)]
pub struct Outputs {
    running: Vec<Running>,
}

impl Outputs {
    /// No outputs.
    pub fn new() -> Self {
        Outputs::default()
    }

    /// Starts `sink` on its own thread behind a queue of `queue` pulses.
    pub fn add(&mut self, name: impl Into<String>, sink: Box<dyn PulseSink + Send>, queue: usize) {
        self.add_with(name, queue, move || Ok(sink as Box<dyn PulseSink>))
            .expect("a sink that exists starts");
    }

    /// Starts the sink `make` builds on the output's own thread (for ports that must
    /// stay on the thread that opened them, like iceoryx2's), behind a queue of `queue`
    /// pulses.
    ///
    /// # Errors
    /// `make`'s error (the output is not added).
    pub fn add_with(
        &mut self,
        name: impl Into<String>,
        queue: usize,
        make: impl FnOnce() -> Result<Box<dyn PulseSink>, String> + Send + 'static,
    ) -> Result<(), String> {
        let name = name.into();
        let (tx, rx) = bounded::<Pulse>(queue.max(1));
        let (ready_tx, ready_rx) = bounded::<Result<(), String>>(1);
        let join = std::thread::Builder::new()
            .name("guvsort-gate-out".into())
            .spawn(move || {
                let mut sink = match make() {
                    Ok(s) => {
                        let _ = ready_tx.send(Ok(()));
                        s
                    }
                    Err(e) => {
                        let _ = ready_tx.send(Err(e.clone()));
                        return (0, Some(e));
                    }
                };
                let mut written = 0_u64;
                for p in rx.iter() {
                    if let Err(e) = sink.write(&p) {
                        return (written, Some(e.to_string()));
                    }
                    written += 1;
                }
                (written, sink.finish().err().map(|e| e.to_string()))
            })
            .map_err(|e| format!("output {name}: cannot start its thread: {e}"))?;
        match ready_rx.recv() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                let _ = join.join();
                return Err(format!("output {name}: {e}"));
            }
            Err(_) => return Err(format!("output {name}: its thread ended at start")),
        }
        self.running.push(Running {
            name,
            tx: Some(tx),
            dropped: Arc::new(AtomicU64::new(0)),
            join: Some(join),
        });
        Ok(())
    }

    /// Hands `p` to every output without waiting; a full (or failed) output counts a
    /// drop.
    pub fn send(&self, p: &Pulse) {
        for r in &self.running {
            if let Some(tx) = &r.tx {
                match tx.try_send(*p) {
                    Ok(()) => {}
                    Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                        r.dropped.fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
        }
    }

    /// Closes the queues, waits for every output to write what it holds, and says what
    /// each did.
    pub fn finish(mut self) -> Vec<OutputStats> {
        let mut out = Vec::new();
        for r in &mut self.running {
            r.tx = None;
        }
        for mut r in self.running.drain(..) {
            let (written, error) = r
                .join
                .take()
                .map(|j| {
                    j.join()
                        .unwrap_or((0, Some("output thread panicked".into())))
                })
                .unwrap_or((0, None));
            out.push(OutputStats {
                name: r.name,
                written,
                dropped: r.dropped.load(Ordering::Relaxed),
                error,
            });
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pulse(i: u64) -> Pulse {
        Pulse {
            trigger: Trigger {
                measurement_id: 7,
                event_index: i,
                class: 2,
                posterior: 0.99,
                ln_k: 0.9,
                acq_ns: 1000,
                arrival_ns: 3000,
                fire_ns: 2900,
                pulse_ns: 100,
                read_ns: 1500,
            },
            fired_ns: 2901,
        }
    }

    #[test]
    fn records_have_the_documented_layout() {
        let mut b = Vec::new();
        serial_record(&pulse(5), SerialFormat::Text, &mut b);
        assert_eq!(b, b"P 7 5 2900 2901\n");
        b.clear();
        serial_record(&pulse(5), SerialFormat::Binary, &mut b);
        assert_eq!(b.len(), 32);
        assert_eq!(&b[0..4], b"GVTP");
        assert_eq!(u32::from_le_bytes(b[4..8].try_into().unwrap()), 7);
        assert_eq!(u64::from_le_bytes(b[8..16].try_into().unwrap()), 5);
        assert_eq!(u64::from_le_bytes(b[16..24].try_into().unwrap()), 2900);
        assert_eq!(u64::from_le_bytes(b[24..32].try_into().unwrap()), 2901);
    }

    struct Slow(std::sync::mpsc::Receiver<()>, Arc<AtomicU64>);
    impl PulseSink for Slow {
        fn write(&mut self, _: &Pulse) -> std::io::Result<()> {
            let _ = self.0.recv();
            self.1.fetch_add(1, Ordering::Relaxed);
            Ok(())
        }
    }

    #[test]
    fn a_stalled_output_drops_and_counts_and_never_blocks_the_gate() {
        let (go, wait) = std::sync::mpsc::channel();
        let n = Arc::new(AtomicU64::new(0));
        let mut o = Outputs::new();
        o.add("slow", Box::new(Slow(wait, Arc::clone(&n))), 4);
        // The output takes one and blocks on it; 4 more fill its queue; the rest drop.
        for i in 0..20 {
            o.send(&pulse(i));
        }
        for _ in 0..20 {
            go.send(()).unwrap();
        }
        let st = o.finish();
        assert_eq!(st.len(), 1);
        assert_eq!(st[0].written + st[0].dropped, 20);
        assert!(st[0].dropped >= 15 && st[0].written >= 4, "{st:?}");
        assert_eq!(st[0].written, n.load(Ordering::Relaxed));
    }
}
