//! Live dashboard: one web page at the instrument showing what the sorter sees.
//!
//! Why a page and not a GUI: the sorter runs headless next to the acquisition PC; a
//! browser on that PC (or, if the operator configures a non-loopback address, on a
//! laptop) is all it takes. One page, no build step and no CDN (the instrument PCs are
//! offline): HTML, inline JS and inline SVG embedded with `include_str!`.
//!
//! # Data flow
//! The service (or its zenoh subscriber of `guvsort/<instrument>/population` and of a
//! down-sampled decision stream) pushes [`DashboardUpdate`]s into a bounded channel
//! ([`dashboard_channel`]; [`DashboardSender::try_send`] never blocks and counts what
//! it refuses). An ingest thread applies them to a [`DashboardState`] (per instrument:
//! a ring of the last [`Limits::events`] events, a history of [`Limits::history`]
//! points built from successive reports, the last report; at most
//! [`Limits::instruments`] instruments — memory is bounded however long it runs) and
//! every `push_interval` broadcasts what changed to the pages over server-sent events
//! (`GET /api/events`: a `snapshot` event first, then `delta`s numbered by `seq`; a page
//! that lags behind the 64-delta broadcast buffer is sent a fresh snapshot).
//! `GET /api/snapshot` gives the state as JSON.
//!
//! # Where it runs
//! - In the sorter: `[dashboard] http = "127.0.0.1:8080"` (and `events_every`) in the
//!   scene config of `guvsort serve` serves the page from the serve process, fed
//!   in-process after each decision is published (see [`crate::serve`]); fit
//!   lines are the sorter's own running collective fits.
//! - Apart from it: `guvsort monitor --http [ADDR] --connect tcp/…` subscribes over
//!   zenoh to `<prefix>/*/population`, `<prefix>/*/decisions` and
//!   `<prefix>/*/measurements` (every instrument of the prefix, told apart by the key;
//!   [`guvsort_transport::zenoh::KeyedSubscription`]). The wire report has no fit line:
//!   the monitor derives the slope from each class's `k_running` by the collective law
//!   and draws it through the class's mean (A, D) of the recent decisions it has seen
//!   (`guvsort monitor --http`).
//!
//! # What the page shows, per instrument
//! D (corrected) vs A of the recent events coloured by class, with each class's running
//! collective fit line and the direct law's validity box (Â in [0.12, 0.56], i.e.
//! A in [48, 224] µm² at L = 20 µm; D in (0, 0.06]); the ln K histogram of the recent
//! events; the running K per class with its 95 % CI over time (log axis); decisions per
//! second by reason; decision latency p50/p99.9; sort fraction and drops; a table per
//! class. The class with the lowest mean ln K is drawn grey as the outlier class
//! (SCIENCE §6).
//!
//! **Histogram: measured values and components.** The bars are the *measured* ln K of
//! the recent events (censored and rejected events have none). Over them each class's
//! component w·N(x; μ, σ) from the report (`weight`, `lnk_mean`, `lnk_sd`: the live
//! mixture's effective parameters), scaled to the bars by bin width × events in the
//! histogram. With the default deconvolved mixture the components describe the
//! vesicles' *true* ln K, so each curve is labelled "deconvolved component (population
//! spread)" and is narrower than its bars, which add each event's measurement error;
//! with `[mixture] model = "plain"` they are the components of the measured ln K. The
//! kind comes with [`DashboardReport::mixture_model`] (`guvsort serve` sets it; the
//! wire report does not carry it, so `guvsort monitor` labels the curves "model kind
//! not reported").
//!
//! **Model changes.** When a report's `model_changes` is higher than the previous
//! report's (a background refit was adopted), the history point made from the two
//! carries a [`ModelChangeMarker`] (the report's `last_change`: at_event, snapshot
//! size, gain, old → new ln K means and weights). The page draws it as a dashed
//! vertical line on all four time axes with a hover tooltip (old → new ln K and K =
//! exp per class), lists the changes in view under the running-K plot and shows the
//! sorter's total as a "model changes" figure. Kept on the history points, markers are
//! bounded by [`Limits::history`], drop out with their point, and reach the page in the
//! snapshot and the deltas with the history. A lower count than before (a sorter
//! restarted without state) marks nothing; two adoptions between two reports give one
//! marker with `new_changes` = 2 and the newest change.
//!
//! The page's `section.panel` elements carry `data-*` attributes (classes, events-in,
//! updates, points, model-changes, change-markers, mixture-model), the histogram its
//! scales (`data-lo`, `data-hi`, `data-bin-width`, `data-ymax`, `data-box`) and each
//! curve its parameters, for tests.

/// The warning to print when the dashboard listens on `addr`: `Some` unless it is a
/// loopback address. The page and its JSON have no authentication and no TLS: anyone
/// who can reach the address sees the live results (read-only: nothing on the page
/// changes the sorter).
pub fn exposure_warning(addr: std::net::SocketAddr) -> Option<String> {
    (!addr.ip().is_loopback()).then(|| {
        format!(
            "warning: the dashboard listens on {addr}, not on loopback: the page has no authentication and no TLS, so anyone who can reach this address can watch the live results (read-only). Restrict it with the host firewall, or listen on 127.0.0.1 and reach it through an SSH tunnel"
        )
    })
}

#[cfg(test)]
mod exposure_tests {
    use super::exposure_warning;

    #[test]
    fn only_non_loopback_addresses_warn() {
        for quiet in ["127.0.0.1:8080", "127.3.4.5:0", "[::1]:8080"] {
            assert_eq!(exposure_warning(quiet.parse().unwrap()), None, "{quiet}");
        }
        for loud in ["0.0.0.0:8080", "192.168.1.20:8080", "[::]:8080"] {
            let w = exposure_warning(loud.parse().unwrap()).expect(loud);
            assert!(w.contains("no authentication") && w.contains(loud), "{w}");
        }
    }
}

mod types;
pub use types::{
    verdict_name, ClassFit, ClassPoint, ClassView, DashboardEvent, DashboardReport, DashboardState,
    DashboardUpdate, EventBatcher, HistoryPoint, Limits, ModelChangeMarker, Panel, PanelDelta,
    Snapshot,
};

#[cfg(feature = "dashboard")]
mod server;
#[cfg(feature = "dashboard")]
pub use server::{
    dashboard_channel, serve_dashboard, DashboardConfig, DashboardError, DashboardFeed,
    DashboardSender, DashboardServer,
};
