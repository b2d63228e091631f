//! Real-time settings for `serve` and `gate` (`[realtime]`): CPU affinity, SCHED_FIFO
//! for the hot thread, locked memory. Each is applied at start and reported — applied,
//! or refused with the system's reason (no privilege, no such CPU); a refusal is never
//! a crash, and the run goes on without that setting.
//!
//! * **Affinity** (`sched_setaffinity`) is set on the calling thread before the
//!   service starts its other threads, which inherit it: the whole process runs on
//!   `cpus`. Give a busy-polling sorter a CPU of its own, away from the acquisition or
//!   the replayer; give it two when the background refit should not share its core.
//! * **SCHED_FIFO** (`sched_setscheduler`, with `SCHED_RESET_ON_FORK`) is for the hot
//!   thread only: threads started after it (refit, transports, dashboard) get normal
//!   scheduling, so a FIFO thread that spins never starves them of their own core
//!   forever — but on one CPU it does: pin to two.
//! * **mlockall** (`MCL_CURRENT | MCL_FUTURE`) is process-wide: no page is paged out
//!   or faulted in later on the sort path.
//!
//! Needs CAP_SYS_NICE (or an `rtprio` limit, `ulimit -r`) for SCHED_FIFO and
//! CAP_IPC_LOCK (or a large enough `memlock` limit, `ulimit -l`) for mlockall.

use guvsort_core::sorter::config::RealtimeSection;

/// What became of one setting.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
#[serde(tag = "state", content = "detail", rename_all = "lowercase")]
pub enum Applied {
    /// Not asked for.
    Off,
    /// Applied; what was set.
    Applied(String),
    /// Asked for and refused by the system; why.
    Refused(String),
}

impl Applied {
    fn line(&self, what: &str) -> String {
        match self {
            Applied::Off => format!("{what}: off"),
            Applied::Applied(d) => format!("{what}: {d}"),
            Applied::Refused(e) => format!("{what}: REFUSED ({e}); going on without it"),
        }
    }
}

/// What [`apply`] did, setting by setting.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct RealtimeReport {
    /// CPU affinity.
    pub affinity: Applied,
    /// SCHED_FIFO of the hot thread.
    pub fifo: Applied,
    /// mlockall.
    pub mlock: Applied,
}

impl RealtimeReport {
    /// Nothing was asked for.
    pub fn is_off(&self) -> bool {
        [&self.affinity, &self.fifo, &self.mlock]
            .iter()
            .all(|a| matches!(a, Applied::Off))
    }
    /// Something asked for was refused.
    pub fn any_refused(&self) -> bool {
        [&self.affinity, &self.fifo, &self.mlock]
            .iter()
            .any(|a| matches!(a, Applied::Refused(_)))
    }
    /// One line for the log and the summary, e.g.
    /// `realtime: affinity: CPUs [1]; SCHED_FIFO: priority 50; mlockall: off`.
    pub fn line(&self) -> String {
        format!(
            "realtime: {}; {}; {}",
            self.affinity.line("affinity"),
            self.fifo.line("SCHED_FIFO"),
            self.mlock.line("mlockall")
        )
    }
}

fn os_error(call: &str) -> String {
    let e = std::io::Error::last_os_error();
    let hint = match e.raw_os_error() {
        Some(libc::EPERM) => " — needs CAP_SYS_NICE / CAP_IPC_LOCK or a raised ulimit (-r / -l)",
        Some(libc::EINVAL) => " — a CPU that does not exist or is not allowed (see /proc/self/status Cpus_allowed_list)",
        Some(libc::ENOMEM) => " — over the memlock limit (ulimit -l)",
        _ => "",
    };
    format!("{call}: {e}{hint}")
}

/// Pins the calling thread (and the threads it starts later) to `cpus`.
fn set_affinity(cpus: &[usize]) -> Applied {
    if cpus.is_empty() {
        return Applied::Off;
    }
    // SAFETY: cpu_set_t is plain data; zeroed is the empty set. CPU_SET only writes
    // inside the set for indices < CPU_SETSIZE, which validate() guarantees (< 1024).
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    for &c in cpus {
        if c >= 1024 {
            return Applied::Refused(format!("CPU {c} is out of range"));
        }
        unsafe { libc::CPU_SET(c, &mut set) };
    }
    // SAFETY: pid 0 is the calling thread; the set is ours and of the size given.
    let r = unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) };
    if r == 0 {
        Applied::Applied(format!("CPUs {cpus:?}"))
    } else {
        Applied::Refused(os_error(&format!("sched_setaffinity({cpus:?})")))
    }
}

/// SCHED_FIFO at `priority` for the calling thread, not inherited by its children.
fn set_fifo(priority: u8) -> Applied {
    if priority == 0 {
        return Applied::Off;
    }
    let p = libc::sched_param {
        sched_priority: i32::from(priority),
    };
    // SAFETY: pid 0 is the calling thread; the param is ours.
    let r =
        unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO | libc::SCHED_RESET_ON_FORK, &p) };
    if r == 0 {
        Applied::Applied(format!("priority {priority} (hot thread only)"))
    } else {
        Applied::Refused(os_error(&format!(
            "sched_setscheduler(SCHED_FIFO, {priority})"
        )))
    }
}

fn lock_memory(on: bool) -> Applied {
    if !on {
        return Applied::Off;
    }
    // SAFETY: no pointers; process-wide flag.
    let r = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if r == 0 {
        Applied::Applied("current and future pages locked".into())
    } else {
        Applied::Refused(os_error("mlockall"))
    }
}

/// The CPUs the calling thread may run on (`sched_getaffinity`), to restore after a
/// temporary pinning: `std::thread::available_parallelism` counts only these, so it
/// cannot say what the set was before. Empty if the call fails.
pub fn allowed_cpus() -> Vec<usize> {
    // SAFETY: as in set_affinity; sched_getaffinity fills the set we own.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    let r = unsafe { libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) };
    if r != 0 {
        return Vec::new();
    }
    (0..1024)
        .filter(|&c| unsafe { libc::CPU_ISSET(c, &set) })
        .collect()
}

/// Applies `cfg` to the calling thread (the hot one) and the process, in the order
/// affinity, mlockall, SCHED_FIFO; each refusal is reported, not fatal.
pub fn apply(cfg: &RealtimeSection) -> RealtimeReport {
    let affinity = set_affinity(&cfg.cpus);
    let mlock = lock_memory(cfg.mlock);
    let fifo = set_fifo(cfg.fifo_priority);
    RealtimeReport {
        affinity,
        fifo,
        mlock,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nothing_asked_nothing_done() {
        let r = apply(&RealtimeSection::default());
        assert!(r.is_off() && !r.any_refused());
        assert_eq!(
            r.line(),
            "realtime: affinity: off; SCHED_FIFO: off; mlockall: off"
        );
    }

    #[test]
    fn affinity_is_applied_to_this_thread_and_inherited() {
        // On a thread of its own, so the test runner's threads keep their CPUs.
        std::thread::spawn(|| {
            let before = allowed_cpus();
            let last = *before.last().expect("at least one CPU");
            let r = set_affinity(&[last]);
            assert_eq!(r, Applied::Applied(format!("CPUs [{last}]")));
            assert_eq!(allowed_cpus(), vec![last]);
            // A thread started now inherits the pinning.
            let child = std::thread::spawn(allowed_cpus).join().unwrap();
            assert_eq!(child, vec![last]);
            // What was read before restores it (the bench's gate section does so; a
            // pinned thread's available_parallelism would say 1).
            assert_eq!(
                std::thread::available_parallelism().map(|n| n.get()).ok(),
                Some(1)
            );
            set_affinity(&before);
            assert_eq!(allowed_cpus(), before);
        })
        .join()
        .unwrap();
    }

    #[test]
    fn a_cpu_that_does_not_exist_is_refused_with_the_reason() {
        std::thread::spawn(|| {
            let before = allowed_cpus();
            let r = set_affinity(&[1023]);
            match r {
                Applied::Refused(e) => {
                    assert!(e.contains("sched_setaffinity([1023])"), "{e}");
                    assert!(e.contains("does not exist"), "{e}");
                }
                other => panic!("CPU 1023 accepted on this machine? {other:?}"),
            }
            // Refused means unchanged.
            assert_eq!(allowed_cpus(), before);
        })
        .join()
        .unwrap();
    }

    #[test]
    fn fifo_is_applied_or_refused_never_a_crash_and_not_inherited() {
        std::thread::spawn(|| {
            let r = set_fifo(10);
            // SAFETY: querying the calling thread's policy.
            let policy = unsafe { libc::sched_getscheduler(0) };
            match &r {
                Applied::Applied(d) => {
                    assert!(d.contains("priority 10"));
                    assert_eq!(policy & !libc::SCHED_RESET_ON_FORK, libc::SCHED_FIFO);
                    let child = std::thread::spawn(|| unsafe { libc::sched_getscheduler(0) })
                        .join()
                        .unwrap();
                    assert_eq!(
                        child,
                        libc::SCHED_OTHER,
                        "reset on fork: children are normal"
                    );
                }
                Applied::Refused(e) => {
                    assert!(e.contains("SCHED_FIFO"), "{e}");
                    assert_eq!(policy, libc::SCHED_OTHER);
                }
                Applied::Off => panic!("asked for priority 10"),
            }
            assert!(r.line("SCHED_FIFO").starts_with("SCHED_FIFO: "));
        })
        .join()
        .unwrap();
    }
}
