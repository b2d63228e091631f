//! SIGINT and SIGTERM for the commands that run until stopped (`serve`, `gate`,
//! `monitor`). Only the binary installs process-wide handlers; the library's loops
//! stop on a flag they are given ([`crate::service::serve::ServeOptions::stop`], the
//! gate's `stop` callback).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Once, OnceLock};

static STOP: OnceLock<Arc<AtomicBool>> = OnceLock::new();
static INSTALL: Once = Once::new();

extern "C" fn on_signal(_: libc::c_int) {
    // Initialised before the handler is installed: `get` is one atomic load.
    if let Some(s) = STOP.get() {
        s.store(true, Ordering::SeqCst);
    }
}

/// The flag SIGINT and SIGTERM set; installs the handlers on the first call (no other
/// effect of the signals: the loops finish what they hold and print their summary).
pub fn stop_flag() -> Arc<AtomicBool> {
    let s = STOP
        .get_or_init(|| Arc::new(AtomicBool::new(false)))
        .clone();
    INSTALL.call_once(|| {
        // SAFETY: the handler only loads an initialised OnceLock and stores to an
        // atomic, which is async-signal-safe.
        unsafe {
            libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
            libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
        }
    });
    s
}
