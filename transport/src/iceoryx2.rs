//! iceoryx2 transport: zero-copy shared memory between processes on one host.
//!
//! The fast path of guvsort: an event is written once by the acquisition into shared
//! memory and read in place by the sorter ([`Source::poll`] hands out a reference into
//! the sample). Services (publish-subscribe, one per message type, plus an event service
//! for wake-ups) are named by [`ServiceNames`]:
//!
//! | service | payload type name | history | subscriber buffer | overflow | why |
//! |---|---|---|---|---|---|
//! | `…/events` | `guvsort.ContourEvent.v2` | 0 | 128 | safe overflow (oldest lost) | a stale event is worthless (the vesicle has passed the gate) and the camera must never wait; losses show as `event_index` gaps |
//! | `…/events` (event service) | – | – | – | – | wake-up for [`WaitMode::EventDriven`]; publishers notify after each send |
//! | `…/measurements` | `guvsort.MeasurementInfo.v2` | 1 | 4 | safe overflow | a sorter that starts mid-measurement must still get the current info |
//! | `…/decisions` | `guvsort.SortDecision.v2` | 0 | 1024 | **no** overflow, publisher discards for a full receiver and counts it | a slow gate must never block the sorter; the sorter knows how many it lost ([`SinkStats::decisions_discarded`]) |
//! | `…/population` | `guvsort.PopulationReport.v2` | 1 | 8 | safe overflow | a monitor wants the latest report, also when it starts late |
//! | `…/measurement_status` | `guvsort.MeasurementStatus.v2` | 4 | 8 | safe overflow | the acquisition learns whether its measurement was taken, also when it subscribes a moment late |
//!
//! The numbers (and `max_subscribers`, `max_publishers`, `max_nodes`, and the event
//! service's `max_notifiers`, `max_listeners`, `max_nodes`, `event_id_max_value` and the
//! event id to notify) are defined once in `guvsort_proto::SERVICES` and printed by
//! `guvsort proto --layout`. A client in another language must open the services with
//! exactly these settings and the same type names, sizes and alignment.
//!
//! # Behaviour you will run into
//!
//! **Type mismatch.** iceoryx2 compares type name, size and alignment when a port opens a
//! service. A peer with another protocol version (`….v2`) gets
//! [`TransportError::IncompatibleTypes`] — on whichever side opens second.
//!
//! **Settings mismatch.** Opening an existing service with a larger buffer or history than
//! it was created with, or another overflow behaviour, fails with
//! [`TransportError::IncompatibleQos`].
//!
//! **Waiting.** [`WaitMode::BusyPoll`] spins on the subscriber (lowest latency, p50 ≈ 3 µs
//! on our VM, one core at 100 %); [`WaitMode::EventDriven`] sleeps on the event service
//! until a publisher notifies (p50 ≈ 85 µs, no CPU while idle). [`Source::run`] does the
//! same with an iceoryx2 `WaitSet` and a deadline, calling back [`Wake::Silent`] each time
//! the feed is quiet for the deadline. An event-driven sorter only wakes for publishers
//! that notify: a Python acquisition must call `notifier.notify()` on the event service
//! `…/events` after sending (busy-poll works without).
//!
//! **Late joiners.** Measurement info and reports are kept (history 1) and delivered to a
//! late subscriber the next time the publisher sends or updates its connections;
//! [`EventPublisher::publish_event`] updates the measurement publisher's connections so
//! that a sorter joining mid-run receives the current measurement with the next event.
//!
//! **Crashed peers.** Creating any port here first removes resources of dead nodes
//! (`Node::try_cleanup_dead_nodes`), and so does [`EventSource::maintain`], which the
//! serve loop calls about twice a second. A publisher that exits is not an error: the
//! source goes silent; a restarted one is picked up with the next receive.
//!
//! **Process-wide effects.** The iceoryx2 log level is set to `Error` once (unless
//! `IOX2_LOG_LEVEL` says otherwise), which hides the "No config file was loaded" warning
//! every process would print; nodes are created with signal handling disabled, so
//! Ctrl-C stays the application's business.

use core::fmt::Debug;
use core::ops::ControlFlow;
use core::time::Duration;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Once};
use std::time::Instant;

use ::iceoryx2::port::backpressure_strategy::BackpressureStrategy;
use ::iceoryx2::port::listener::{Listener, ListenerWaitError};
use ::iceoryx2::port::notifier::Notifier;
use ::iceoryx2::port::publisher::Publisher;
use ::iceoryx2::port::subscriber::Subscriber;
use ::iceoryx2::port::update_connections::UpdateConnections;
use ::iceoryx2::port::{BackpressureAction, BackpressureInfo};
use ::iceoryx2::prelude::*;
use ::iceoryx2::service::builder::event::EventOpenOrCreateError;
use ::iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use ::iceoryx2::service::port_factory::{event as event_factory, publish_subscribe};
use ::iceoryx2::waitset::WaitSetRunResult;
use guvsort_proto::{
    ContourEvent, GateTrigger, Iceoryx2Service, MeasurementInfo, MeasurementStatus,
    PopulationReport, SortDecision, Wire,
};

use super::{
    count_gap, DecisionSink, EventSource, Incoming, Maintenance, ServiceNames, SinkStats,
    SourceStats, TransportError,
};

type Ipc = ipc::Service;

/// Publish-subscribe settings of one service: the numbers of its
/// [`guvsort_proto::ServiceSpec`] (one definition, printed by `guvsort proto --layout`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Samples kept for late subscribers.
    pub history: usize,
    /// Samples a subscriber can hold before overflow / back-pressure.
    pub buffer: usize,
    /// `true`: a full subscriber loses its oldest sample; `false`: the publisher's
    /// back-pressure strategy applies (here: discard for that subscriber and count).
    pub safe_overflow: bool,
    /// Subscribers the service admits.
    pub max_subscribers: usize,
    /// Publishers the service admits.
    pub max_publishers: usize,
    /// Nodes (processes) that may open the service at once.
    pub max_nodes: usize,
}

const fn qos_of(spec: &guvsort_proto::ServiceSpec) -> Qos {
    match spec.iceoryx2 {
        Iceoryx2Service::PublishSubscribe {
            history,
            buffer,
            safe_overflow,
            max_subscribers,
            max_publishers,
            max_nodes,
        } => Qos {
            history,
            buffer,
            safe_overflow,
            max_subscribers,
            max_publishers,
            max_nodes,
        },
        Iceoryx2Service::Event { .. } => panic!("not a publish-subscribe service"),
    }
}

/// The event id publishers notify `…/events` (event service) with.
pub const NOTIFY_EVENT_ID: usize = match guvsort_proto::EVENTS_NOTIFY_SERVICE.iceoryx2 {
    Iceoryx2Service::Event {
        notify_event_id, ..
    } => notify_event_id,
    Iceoryx2Service::PublishSubscribe { .. } => {
        panic!("the events_notify service is an event service")
    }
};

/// `…/events`: see the module table.
pub const EVENTS_QOS: Qos = qos_of(&guvsort_proto::EVENTS_SERVICE);
/// `…/measurements`.
pub const MEASUREMENTS_QOS: Qos = qos_of(&guvsort_proto::MEASUREMENTS_SERVICE);
/// `…/measurement_status`.
pub const STATUS_QOS: Qos = qos_of(&guvsort_proto::STATUS_SERVICE);
/// `…/decisions`.
pub const DECISIONS_QOS: Qos = qos_of(&guvsort_proto::DECISIONS_SERVICE);
/// `…/population`.
pub const POPULATION_QOS: Qos = qos_of(&guvsort_proto::POPULATION_SERVICE);
/// `…/triggers`.
pub const TRIGGERS_QOS: Qos = qos_of(&guvsort_proto::TRIGGERS_SERVICE);

/// How [`Source::wait`] waits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum WaitMode {
    /// Spin on the subscriber: lowest latency, one core busy.
    BusyPoll,
    /// Sleep on the `…/events` event service until a publisher notifies.
    #[default]
    EventDriven,
}

/// What [`Source::run`] hands to its callback.
#[derive(Debug, Clone, Copy)]
pub enum Wake<'a> {
    /// A message arrived.
    Message(Incoming<'a>),
    /// Nothing arrived for a whole deadline.
    Silent,
}

static LOG_LEVEL: Once = Once::new();

/// iceoryx2 logs errors only, unless `IOX2_LOG_LEVEL` says otherwise. Called before
/// anything of iceoryx2 runs in this process: the first read of its global config
/// otherwise warns on stderr that no config file was loaded (what every guvsort
/// process does; the settings come from `guvsort_proto::SERVICES`).
pub(crate) fn quiet_logs() {
    LOG_LEVEL.call_once(|| set_log_level_from_env_or(LogLevel::Error));
}

fn node(name: &str) -> Result<Node<Ipc>, TransportError> {
    quiet_logs();
    let node_name = NodeName::new(name)
        .map_err(|e| TransportError::Config(format!("iceoryx2 node name {name:?}: {e:?}")))?;
    let node = NodeBuilder::new()
        .name(&node_name)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .map_err(|e| TransportError::Setup {
            what: format!("iceoryx2 node {name:?}"),
            detail: format!("{e:?}"),
        })?;
    // Resources of crashed processes would otherwise keep services half-alive.
    let _ = node.try_cleanup_dead_nodes();
    Ok(node)
}

fn service_name(name: &str) -> Result<ServiceName, TransportError> {
    ServiceName::new(name)
        .map_err(|e| TransportError::Config(format!("iceoryx2 service name {name:?}: {e:?}")))
}

fn open_pubsub<T: Debug + ZeroCopySend + Wire>(
    node: &Node<Ipc>,
    name: &str,
    qos: Qos,
) -> Result<publish_subscribe::PortFactory<Ipc, T, ()>, TransportError> {
    node.service_builder(&service_name(name)?)
        .publish_subscribe::<T>()
        .history_size(qos.history)
        .subscriber_max_buffer_size(qos.buffer)
        .enable_safe_overflow(qos.safe_overflow)
        .max_subscribers(qos.max_subscribers)
        .max_publishers(qos.max_publishers)
        .max_nodes(qos.max_nodes)
        .open_or_create()
        .map_err(|e| open_error(e, name, T::TYPE_NAME))
}

fn open_error(
    e: PublishSubscribeOpenOrCreateError,
    name: &str,
    type_name: &'static str,
) -> TransportError {
    use PublishSubscribeOpenError as O;
    match e {
        PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(O::IncompatibleTypes) => {
            TransportError::IncompatibleTypes {
                service: name.to_owned(),
                type_name,
            }
        }
        PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
            o @ (O::IncompatibleOverflowBehavior
            | O::IncompatibleAttributes
            | O::IncompatibleMessagingPattern
            | O::DoesNotSupportRequestedMinBufferSize
            | O::DoesNotSupportRequestedMinHistorySize
            | O::DoesNotSupportRequestedMinSubscriberBorrowedSamples
            | O::DoesNotSupportRequestedAmountOfPublishers
            | O::DoesNotSupportRequestedAmountOfSubscribers
            | O::DoesNotSupportRequestedAmountOfNodes),
        ) => TransportError::IncompatibleQos {
            service: name.to_owned(),
            detail: format!("{o:?}"),
        },
        other => TransportError::Setup {
            what: format!("iceoryx2 service {name:?}"),
            detail: format!("{other:?}"),
        },
    }
}

fn open_event(
    node: &Node<Ipc>,
    name: &str,
) -> Result<event_factory::PortFactory<Ipc>, TransportError> {
    let Iceoryx2Service::Event {
        max_notifiers,
        max_listeners,
        max_nodes,
        event_id_max_value,
        ..
    } = guvsort_proto::EVENTS_NOTIFY_SERVICE.iceoryx2
    else {
        unreachable!("the events_notify service is an event service")
    };
    node.service_builder(&service_name(name)?)
        .event()
        .max_notifiers(max_notifiers)
        .max_listeners(max_listeners)
        .max_nodes(max_nodes)
        .event_id_max_value(event_id_max_value)
        .open_or_create()
        .map_err(|e: EventOpenOrCreateError| TransportError::Setup {
            what: format!("iceoryx2 event service {name:?}"),
            detail: format!("{e:?}"),
        })
}

fn port_error(what: &str, name: &str, e: impl Debug) -> TransportError {
    TransportError::Setup {
        what: format!("iceoryx2 {what} on {name:?}"),
        detail: format!("{e:?}"),
    }
}

/// Loans a sample of `publisher` (of service `service`, for the error), copies `value`
/// into it and sends it: one copy into shared memory, no allocation.
fn send_copy<T: Debug + Copy + ZeroCopySend>(
    publisher: &Publisher<Ipc, T, ()>,
    service: &str,
    value: T,
) -> Result<(), TransportError> {
    let sample = publisher
        .loan_uninit()
        .map_err(|e| send_error(service, e))?;
    sample
        .write_payload(value)
        .send()
        .map_err(|e| send_error(service, e))?;
    Ok(())
}

fn send_error(name: &str, e: impl Debug) -> TransportError {
    TransportError::Send {
        service: name.to_owned(),
        detail: format!("{e:?}"),
    }
}

fn recv_error(name: &str, e: impl Debug) -> TransportError {
    TransportError::Receive {
        service: name.to_owned(),
        detail: format!("{e:?}"),
    }
}

fn wait_error(name: &str, e: ListenerWaitError) -> TransportError {
    match e {
        ListenerWaitError::InterruptSignal => TransportError::Interrupted,
        other => recv_error(name, other),
    }
}

// ---------------------------------------------------------------------------------------
// Sorter side
// ---------------------------------------------------------------------------------------

/// The sorter's input: events and measurement info from `…/events` and `…/measurements`.
pub struct Source {
    names: ServiceNames,
    mode: WaitMode,
    /// [`EventSource::yield_while_idle`]: busy-poll sleeps on the listener meanwhile.
    yield_cpu: bool,
    events: Subscriber<Ipc, ContourEvent, ()>,
    measurements: Subscriber<Ipc, MeasurementInfo, ()>,
    listener: Listener<Ipc>,
    stats: SourceStats,
    last: Option<(u32, u64)>,
    _events_service: publish_subscribe::PortFactory<Ipc, ContourEvent, ()>,
    _measurements_service: publish_subscribe::PortFactory<Ipc, MeasurementInfo, ()>,
    _wakeup_service: event_factory::PortFactory<Ipc>,
    _node: Node<Ipc>,
}

impl Source {
    /// Opens (or creates) the input services and subscribes.
    ///
    /// # Errors
    ///
    /// [`TransportError::IncompatibleTypes`] if a service exists with another payload
    /// type (protocol version), [`TransportError::IncompatibleQos`] if it exists with
    /// other settings, [`TransportError::Setup`] for anything else iceoryx2 refuses.
    pub fn new(names: &ServiceNames, mode: WaitMode) -> Result<Self, TransportError> {
        let node = node("guvsort-sorter-in")?;
        let events_service = open_pubsub::<ContourEvent>(&node, &names.events, EVENTS_QOS)?;
        let measurements_service =
            open_pubsub::<MeasurementInfo>(&node, &names.measurements, MEASUREMENTS_QOS)?;
        let wakeup_service = open_event(&node, &names.events)?;
        // Measurements first: a publisher waits for the *events* subscriber
        // (`wait_for_subscribers`) and then sends the measurement info, which must reach
        // this subscriber directly. Created the other way round, a publisher that saw
        // the events subscriber sent the measurement info before the measurement
        // subscriber existed; it then came with a later event's connection update, and
        // the events before were rejected UNKNOWN_MEASUREMENT (seen: the first 10 of a
        // replay into a `guvsort serve` process on a loaded machine).
        let measurements = measurements_service
            .subscriber_builder()
            .buffer_size(MEASUREMENTS_QOS.buffer)
            .create()
            .map_err(|e| port_error("subscriber", &names.measurements, e))?;
        let events = events_service
            .subscriber_builder()
            .buffer_size(EVENTS_QOS.buffer)
            .create()
            .map_err(|e| port_error("subscriber", &names.events, e))?;
        let listener = wakeup_service
            .listener_builder()
            .create()
            .map_err(|e| port_error("listener", &names.events, e))?;
        Ok(Source {
            names: names.clone(),
            mode,
            yield_cpu: false,
            events,
            measurements,
            listener,
            stats: SourceStats::default(),
            last: None,
            _events_service: events_service,
            _measurements_service: measurements_service,
            _wakeup_service: wakeup_service,
            _node: node,
        })
    }

    /// Waits for messages with an iceoryx2 `WaitSet` and hands each to `f`; calls
    /// `f(Wake::Silent)` whenever nothing arrived for `deadline`. Returns when `f` returns
    /// `ControlFlow::Break`. Messages not yet received at that point stay queued for the
    /// next call.
    ///
    /// # Errors
    ///
    /// [`TransportError::Interrupted`] if a signal ended the wait,
    /// [`TransportError::Receive`] if receiving failed, [`TransportError::Setup`] if the
    /// `WaitSet` could not be created.
    pub fn run(
        &mut self,
        deadline: Duration,
        mut f: impl FnMut(Wake<'_>) -> ControlFlow<()>,
    ) -> Result<(), TransportError> {
        // Anything that arrived before the WaitSet existed would not wake it.
        let mut stop = false;
        drain(
            &self.events,
            &self.measurements,
            &self.names,
            &mut self.stats,
            &mut self.last,
            &mut |m| {
                let r = f(Wake::Message(m));
                stop = r.is_break();
                r
            },
        )?;
        if stop {
            return Ok(());
        }
        let waitset = WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .map_err(|e| port_error("waitset", &self.names.events, e))?;
        let guard = waitset
            .attach_deadline(&self.listener, deadline)
            .map_err(|e| port_error("waitset attachment", &self.names.events, e))?;
        let mut failure = None;
        loop {
            let result = waitset.wait_and_process_once(|id| {
                if id.has_event_from(&guard) {
                    if let Err(e) = self.listener.try_wait(|_| {}) {
                        failure = Some(wait_error(&self.names.events, e));
                        return CallbackProgression::Stop;
                    }
                    let r = drain(
                        &self.events,
                        &self.measurements,
                        &self.names,
                        &mut self.stats,
                        &mut self.last,
                        &mut |m| {
                            let r = f(Wake::Message(m));
                            stop = r.is_break();
                            r
                        },
                    );
                    if let Err(e) = r {
                        failure = Some(e);
                    }
                } else if id.has_missed_deadline(&guard) {
                    self.stats.silent_timeouts += 1;
                    stop = f(Wake::Silent).is_break();
                }
                if stop || failure.is_some() {
                    CallbackProgression::Stop
                } else {
                    CallbackProgression::Continue
                }
            });
            if let Some(e) = failure {
                return Err(e);
            }
            match result {
                Ok(WaitSetRunResult::Interrupt | WaitSetRunResult::TerminationRequest) => {
                    return Err(TransportError::Interrupted)
                }
                Ok(_) if stop => return Ok(()),
                Ok(_) => {}
                Err(e) => return Err(recv_error(&self.names.events, e)),
            }
        }
    }

    /// The service names in use.
    pub fn names(&self) -> &ServiceNames {
        &self.names
    }
}

/// Receives everything queued: measurements first (so that a new measurement precedes
/// its events as far as possible), then events, stopping early when `f` breaks.
fn drain(
    events: &Subscriber<Ipc, ContourEvent, ()>,
    measurements: &Subscriber<Ipc, MeasurementInfo, ()>,
    names: &ServiceNames,
    stats: &mut SourceStats,
    last: &mut Option<(u32, u64)>,
    f: &mut dyn FnMut(Incoming<'_>) -> ControlFlow<()>,
) -> Result<usize, TransportError> {
    let mut n = 0;
    while let Some(s) = measurements
        .receive()
        .map_err(|e| recv_error(&names.measurements, e))?
    {
        stats.measurements += 1;
        n += 1;
        if f(Incoming::Measurement(*s.payload())).is_break() {
            return Ok(n);
        }
    }
    while let Some(s) = events.receive().map_err(|e| recv_error(&names.events, e))? {
        let e = s.payload();
        count_gap(stats, last, e);
        stats.events += 1;
        n += 1;
        if f(Incoming::Event(e)).is_break() {
            return Ok(n);
        }
    }
    Ok(n)
}

impl EventSource for Source {
    fn poll(&mut self, f: &mut dyn FnMut(Incoming<'_>)) -> Result<usize, TransportError> {
        drain(
            &self.events,
            &self.measurements,
            &self.names,
            &mut self.stats,
            &mut self.last,
            &mut |m| {
                f(m);
                ControlFlow::Continue(())
            },
        )
    }

    fn wait(
        &mut self,
        timeout: Duration,
        f: &mut dyn FnMut(Incoming<'_>),
    ) -> Result<usize, TransportError> {
        let deadline = Instant::now() + timeout;
        loop {
            let n = self.poll(f)?;
            if n > 0 {
                return Ok(n);
            }
            let now = Instant::now();
            if now >= deadline {
                self.stats.silent_timeouts += 1;
                return Ok(0);
            }
            match self.mode {
                WaitMode::BusyPoll if !self.yield_cpu => core::hint::spin_loop(),
                WaitMode::BusyPoll => {
                    // Asked to leave the core to a fit: sleep until a notify, at most
                    // YIELD_WAIT (a publisher that does not notify is still read).
                    self.listener
                        .timed_wait(|_| {}, (deadline - now).min(crate::YIELD_WAIT))
                        .map_err(|e| wait_error(&self.names.events, e))?;
                }
                WaitMode::EventDriven => {
                    // A notification for samples already drained makes this return early;
                    // the loop then polls, finds nothing and waits for the rest.
                    self.listener
                        .timed_wait(|_| {}, deadline - now)
                        .map_err(|e| wait_error(&self.names.events, e))?;
                }
            }
        }
    }

    fn stats(&self) -> SourceStats {
        self.stats
    }

    fn yield_while_idle(&mut self, on: bool) {
        self.yield_cpu = on;
    }

    fn maintain(&mut self) -> Maintenance {
        // Dead nodes anywhere on the host (a SIGKILLed replayer, a killed gate whose
        // subscriber would otherwise stay connected with a full buffer); their ports
        // leave every service's dynamic config.
        let c = self._node.try_cleanup_dead_nodes();
        Maintenance {
            dead_nodes_cleaned: c.cleanups,
            publishers: Some(self._events_service.dynamic_config().number_of_publishers()),
        }
    }
}

/// The sorter's output: decisions on `…/decisions`, reports on `…/population`.
pub struct Sink {
    names: ServiceNames,
    decisions: Publisher<Ipc, SortDecision, ()>,
    population: Publisher<Ipc, PopulationReport, ()>,
    status: Publisher<Ipc, MeasurementStatus, ()>,
    _status_service: publish_subscribe::PortFactory<Ipc, MeasurementStatus, ()>,
    discarded: Arc<AtomicU64>,
    stats: SinkStats,
    decisions_service: publish_subscribe::PortFactory<Ipc, SortDecision, ()>,
    _population_service: publish_subscribe::PortFactory<Ipc, PopulationReport, ()>,
    _node: Node<Ipc>,
}

impl Sink {
    /// Opens (or creates) the output services and their publishers.
    ///
    /// # Errors
    ///
    /// As [`Source::new`].
    pub fn new(names: &ServiceNames) -> Result<Self, TransportError> {
        let node = node("guvsort-sorter-out")?;
        let decisions_service =
            open_pubsub::<SortDecision>(&node, &names.decisions, DECISIONS_QOS)?;
        let population_service =
            open_pubsub::<PopulationReport>(&node, &names.population, POPULATION_QOS)?;
        let discarded = Arc::new(AtomicU64::new(0));
        let counter = Arc::clone(&discarded);
        let decisions = decisions_service
            .publisher_builder()
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .set_backpressure_handler(move |_: &BackpressureInfo| {
                counter.fetch_add(1, Ordering::Relaxed);
                BackpressureAction::DiscardData
            })
            .create()
            .map_err(|e| port_error("publisher", &names.decisions, e))?;
        let population = population_service
            .publisher_builder()
            .create()
            .map_err(|e| port_error("publisher", &names.population, e))?;
        let status_service =
            open_pubsub::<MeasurementStatus>(&node, &names.measurement_status, STATUS_QOS)?;
        let status = status_service
            .publisher_builder()
            .create()
            .map_err(|e| port_error("publisher", &names.measurement_status, e))?;
        Ok(Sink {
            names: names.clone(),
            decisions,
            population,
            status,
            _status_service: status_service,
            discarded,
            stats: SinkStats::default(),
            decisions_service,
            _population_service: population_service,
            _node: node,
        })
    }

    /// Subscribers currently connected to `…/decisions` (gates, recorders).
    pub fn decision_subscribers(&self) -> usize {
        self.decisions_service
            .dynamic_config()
            .number_of_subscribers()
    }
}

impl DecisionSink for Sink {
    fn send_decision(&mut self, d: &SortDecision) -> Result<(), TransportError> {
        send_copy(&self.decisions, &self.names.decisions, *d)?;
        self.stats.decisions_sent += 1;
        Ok(())
    }

    fn send_report(&mut self, r: &PopulationReport) -> Result<(), TransportError> {
        send_copy(&self.population, &self.names.population, *r)?;
        self.stats.reports_sent += 1;
        Ok(())
    }

    fn send_status(&mut self, st: &MeasurementStatus) -> Result<(), TransportError> {
        send_copy(&self.status, &self.names.measurement_status, *st)
    }

    fn stats(&self) -> SinkStats {
        SinkStats {
            decisions_discarded: self.discarded.load(Ordering::Relaxed),
            ..self.stats
        }
    }
}

// ---------------------------------------------------------------------------------------
// Client side
// ---------------------------------------------------------------------------------------

/// Publishes events and measurement info (replay, an acquisition simulator) and wakes an
/// event-driven sorter after each send.
pub struct EventPublisher {
    names: ServiceNames,
    events: Publisher<Ipc, ContourEvent, ()>,
    measurements: Publisher<Ipc, MeasurementInfo, ()>,
    notifier: Notifier<Ipc>,
    events_service: publish_subscribe::PortFactory<Ipc, ContourEvent, ()>,
    _measurements_service: publish_subscribe::PortFactory<Ipc, MeasurementInfo, ()>,
    _wakeup_service: event_factory::PortFactory<Ipc>,
    _node: Node<Ipc>,
}

impl EventPublisher {
    /// Opens (or creates) the input services and creates publishers and a notifier.
    ///
    /// # Errors
    ///
    /// As [`Source::new`].
    pub fn new(names: &ServiceNames) -> Result<Self, TransportError> {
        let node = node("guvsort-event-publisher")?;
        let events_service = open_pubsub::<ContourEvent>(&node, &names.events, EVENTS_QOS)?;
        let measurements_service =
            open_pubsub::<MeasurementInfo>(&node, &names.measurements, MEASUREMENTS_QOS)?;
        let wakeup_service = open_event(&node, &names.events)?;
        let events = events_service
            .publisher_builder()
            .create()
            .map_err(|e| port_error("publisher", &names.events, e))?;
        let measurements = measurements_service
            .publisher_builder()
            .create()
            .map_err(|e| port_error("publisher", &names.measurements, e))?;
        let notifier = wakeup_service
            .notifier_builder()
            .default_event_id(EventId::new(NOTIFY_EVENT_ID))
            .create()
            .map_err(|e| port_error("notifier", &names.events, e))?;
        Ok(EventPublisher {
            names: names.clone(),
            events,
            measurements,
            notifier,
            events_service,
            _measurements_service: measurements_service,
            _wakeup_service: wakeup_service,
            _node: node,
        })
    }

    /// Publishes measurement info (kept as history for late sorters) and notifies.
    ///
    /// # Errors
    ///
    /// [`TransportError::Send`] if no sample could be loaned or sending failed.
    pub fn publish_measurement(&mut self, m: &MeasurementInfo) -> Result<(), TransportError> {
        send_copy(&self.measurements, &self.names.measurements, *m)?;
        self.notify()
    }

    /// Publishes one event (one 16 KiB copy into shared memory) and notifies. Never
    /// blocks: a full sorter loses its oldest event.
    ///
    /// # Errors
    ///
    /// [`TransportError::Send`] if no sample could be loaned or sending failed.
    pub fn publish_event(&mut self, e: &ContourEvent) -> Result<(), TransportError> {
        // Deliver measurement history to sorters that joined since the last send.
        self.measurements
            .update_connections()
            .map_err(|err| send_error(&self.names.measurements, err))?;
        let mut sample = self
            .events
            .loan_uninit()
            .map_err(|err| send_error(&self.names.events, err))?;
        sample.payload_mut().write(*e);
        // SAFETY: the payload was fully written on the line above.
        let sample = unsafe { sample.assume_init() };
        sample
            .send()
            .map_err(|err| send_error(&self.names.events, err))?;
        self.notify()
    }

    fn notify(&self) -> Result<(), TransportError> {
        self.notifier
            .notify()
            .map(|_| ())
            .map_err(|e| send_error(&self.names.events, e))
    }

    /// Sorters (subscribers) currently connected to `…/events`.
    pub fn subscribers(&self) -> usize {
        self.events_service.dynamic_config().number_of_subscribers()
    }

    /// Waits until at least `n` subscribers are connected to `…/events`.
    ///
    /// # Errors
    ///
    /// [`TransportError::Timeout`] if they are not there within `timeout`.
    pub fn wait_for_subscribers(&self, n: usize, timeout: Duration) -> Result<(), TransportError> {
        wait_until(timeout, || self.subscribers() >= n).map_err(|()| {
            TransportError::Timeout(format!(
                "waiting for {n} subscribers on {:?}",
                self.names.events
            ))
        })
    }
}

fn wait_until(timeout: Duration, mut cond: impl FnMut() -> bool) -> Result<(), ()> {
    let deadline = Instant::now() + timeout;
    while !cond() {
        if Instant::now() >= deadline {
            return Err(());
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    Ok(())
}

/// A client subscription to `…/decisions` ([`DecisionSubscriber`]) or `…/population`
/// ([`ReportSubscriber`]). Waiting busy-polls (with `yield`): these services have no
/// wake-up.
pub struct Subscription<T: Debug + ZeroCopySend + Wire> {
    service_name: String,
    sub: Subscriber<Ipc, T, ()>,
    _service: publish_subscribe::PortFactory<Ipc, T, ()>,
    _node: Node<Ipc>,
}

/// A gate's (or recorder's) view of the decisions.
pub type DecisionSubscriber = Subscription<SortDecision>;
/// A monitor's view of the population reports.
pub type ReportSubscriber = Subscription<PopulationReport>;
/// An acquisition's view of the sorter's answers to its measurements.
pub type StatusSubscriber = Subscription<MeasurementStatus>;

impl Subscription<MeasurementStatus> {
    /// Subscribes to `…/measurement_status`; the last few statuses (history) arrive
    /// first.
    ///
    /// # Errors
    ///
    /// As [`Source::new`].
    pub fn new(names: &ServiceNames) -> Result<Self, TransportError> {
        Self::open(
            &names.measurement_status,
            STATUS_QOS,
            "guvsort-status-subscriber",
        )
    }
}

impl Subscription<SortDecision> {
    /// Subscribes to `…/decisions`. Decisions sent before this call are not delivered.
    ///
    /// # Errors
    ///
    /// As [`Source::new`].
    pub fn new(names: &ServiceNames) -> Result<Self, TransportError> {
        Self::open(
            &names.decisions,
            DECISIONS_QOS,
            "guvsort-decision-subscriber",
        )
    }
}

impl Subscription<GateTrigger> {
    /// Subscribes to `…/triggers` (a DAQ's view of the gate's pulses).
    ///
    /// # Errors
    ///
    /// As [`Source::new`].
    pub fn new(names: &ServiceNames) -> Result<Self, TransportError> {
        Self::open(&names.triggers, TRIGGERS_QOS, "guvsort-trigger-subscriber")
    }
}

/// The gate's publisher of fired pulses on `…/triggers`. A full subscriber loses the
/// new trigger (counted by the subscriber's absence of it; the gate never waits).
pub struct TriggerPublisher {
    publisher: Publisher<Ipc, GateTrigger, ()>,
    name: String,
    _service: publish_subscribe::PortFactory<Ipc, GateTrigger, ()>,
    _node: Node<Ipc>,
}

impl TriggerPublisher {
    /// Opens (or creates) `…/triggers` and a publisher on it.
    ///
    /// # Errors
    ///
    /// As [`Source::new`].
    pub fn new(names: &ServiceNames) -> Result<Self, TransportError> {
        let node = node("guvsort-gate-triggers")?;
        let service = open_pubsub::<GateTrigger>(&node, &names.triggers, TRIGGERS_QOS)?;
        let publisher = service
            .publisher_builder()
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| port_error("publisher", &names.triggers, e))?;
        Ok(TriggerPublisher {
            publisher,
            name: names.triggers.clone(),
            _service: service,
            _node: node,
        })
    }

    /// Publishes one trigger.
    ///
    /// # Errors
    ///
    /// The sample could not be loaned or sent.
    pub fn publish(&mut self, t: &GateTrigger) -> Result<(), TransportError> {
        send_copy(&self.publisher, &self.name, *t)
    }
}

impl Subscription<PopulationReport> {
    /// Subscribes to `…/population`; the latest report (if any) arrives first.
    ///
    /// # Errors
    ///
    /// As [`Source::new`].
    pub fn new(names: &ServiceNames) -> Result<Self, TransportError> {
        Self::open(
            &names.population,
            POPULATION_QOS,
            "guvsort-report-subscriber",
        )
    }
}

impl<T: Debug + ZeroCopySend + Wire> Subscription<T> {
    fn open(name: &str, qos: Qos, node_name: &str) -> Result<Self, TransportError> {
        let node = node(node_name)?;
        let service = open_pubsub::<T>(&node, name, qos)?;
        let sub = service
            .subscriber_builder()
            .buffer_size(qos.buffer)
            .create()
            .map_err(|e| port_error("subscriber", name, e))?;
        Ok(Subscription {
            service_name: name.to_owned(),
            sub,
            _service: service,
            _node: node,
        })
    }

    /// Hands every received message to `f` without waiting; returns how many.
    ///
    /// # Errors
    ///
    /// [`TransportError::Receive`] if receiving failed.
    pub fn poll(&mut self, mut f: impl FnMut(&T)) -> Result<usize, TransportError> {
        let mut n = 0;
        while let Some(s) = self
            .sub
            .receive()
            .map_err(|e| recv_error(&self.service_name, e))?
        {
            f(s.payload());
            n += 1;
        }
        Ok(n)
    }

    /// Like [`poll`](Self::poll) after waiting up to `timeout` for something to arrive;
    /// `Ok(0)` when nothing did.
    ///
    /// # Errors
    ///
    /// As [`poll`](Self::poll).
    pub fn wait(
        &mut self,
        timeout: Duration,
        mut f: impl FnMut(&T),
    ) -> Result<usize, TransportError> {
        let deadline = Instant::now() + timeout;
        loop {
            let n = self.poll(&mut f)?;
            if n > 0 || Instant::now() >= deadline {
                return Ok(n);
            }
            std::thread::yield_now();
        }
    }
}

impl crate::EventFeed for EventPublisher {
    fn publish_measurement(&mut self, m: &MeasurementInfo) -> Result<(), TransportError> {
        EventPublisher::publish_measurement(self, m)
    }
    fn publish_event(&mut self, e: &ContourEvent) -> Result<(), TransportError> {
        EventPublisher::publish_event(self, e)
    }
    fn wait_for_sorter(&self, timeout: Duration) -> Result<(), TransportError> {
        self.wait_for_subscribers(1, timeout)
    }
}

impl<T: Debug + ZeroCopySend + Wire> crate::Subscriber<T> for Subscription<T> {
    fn poll(&mut self, f: &mut dyn FnMut(&T)) -> Result<usize, TransportError> {
        Subscription::poll(self, f)
    }
    fn wait(&mut self, timeout: Duration, f: &mut dyn FnMut(&T)) -> Result<usize, TransportError> {
        Subscription::wait(self, timeout, f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_util::{event, unique_prefix};
    use guvsort_proto::{ReasonCode, Verdict};

    const TIMEOUT: Duration = Duration::from_secs(10);

    fn names(test: &str) -> ServiceNames {
        ServiceNames::new(&unique_prefix(test), "inst").unwrap()
    }

    /// Receives until `n` events arrived (bounded by TIMEOUT), copying them out.
    fn collect(src: &mut Source, n: usize) -> (Vec<MeasurementInfo>, Vec<ContourEvent>) {
        let (mut ms, mut es) = (Vec::new(), Vec::new());
        let deadline = Instant::now() + TIMEOUT;
        while es.len() < n {
            assert!(
                Instant::now() < deadline,
                "only {} of {n} events arrived",
                es.len()
            );
            src.wait(Duration::from_millis(200), &mut |m| match m {
                Incoming::Measurement(m) => ms.push(m),
                Incoming::Event(e) => es.push(*e),
            })
            .unwrap();
        }
        (ms, es)
    }

    fn round_trip(test: &str, mode: WaitMode) {
        let names = names(test);
        let mut src = Source::new(&names, mode).unwrap();
        let mut publ = EventPublisher::new(&names).unwrap();
        publ.wait_for_subscribers(1, TIMEOUT).unwrap();
        let mut m = MeasurementInfo::new(5, 0.34, 0.04, 20.0);
        m.set_instrument_id("inst").unwrap();
        publ.publish_measurement(&m).unwrap();
        const N: u64 = 50; // < EVENTS_QOS.buffer: nothing may overflow
        let sent: Vec<ContourEvent> = (0..N).map(|i| event(5, i)).collect();
        for e in &sent {
            publ.publish_event(e).unwrap();
        }
        let (ms, got) = collect(&mut src, N as usize);
        assert_eq!(ms.len(), 1);
        assert_eq!(ms[0].as_bytes(), m.as_bytes());
        assert_eq!(got.len(), sent.len());
        for (g, s) in got.iter().zip(&sent) {
            assert_eq!(g.as_bytes(), s.as_bytes(), "event {}", s.event_index);
        }
        let st = src.stats();
        assert_eq!((st.events, st.measurements, st.sequence_gaps), (N, 1, 0));
    }

    #[test]
    fn events_round_trip_busy_poll() {
        round_trip("busy", WaitMode::BusyPoll);
    }

    #[test]
    fn events_round_trip_event_driven() {
        round_trip("evdriven", WaitMode::EventDriven);
    }

    /// A busy-polling source told to yield while a fit runs (`yield_while_idle`) still
    /// gets every event: a notifying publisher's (the round trip), one sent by a
    /// publisher that never notifies (read after a sleep of at most YIELD_WAIT, long
    /// before the wait's 10 s timeout), and a silent wait ends at its timeout with
    /// nothing. Spinning again afterwards reads the next event too.
    #[test]
    fn a_yielding_busy_poll_source_reads_every_publisher() {
        let names = names("yield");
        let mut src = Source::new(&names, WaitMode::BusyPoll).unwrap();
        src.yield_while_idle(true);
        let mut publ = EventPublisher::new(&names).unwrap();
        publ.wait_for_subscribers(1, TIMEOUT).unwrap();
        publ.publish_measurement(&MeasurementInfo::new(5, 0.34, 0.04, 20.0))
            .unwrap();
        for i in 0..10 {
            publ.publish_event(&event(5, i)).unwrap();
        }
        let (_, got) = collect(&mut src, 10);
        assert_eq!(got.len(), 10);
        // A publisher without a notifier on the same service.
        let node = node("guvsort-test-silent").unwrap();
        let svc = open_pubsub::<ContourEvent>(&node, &names.events, EVENTS_QOS).unwrap();
        let raw = svc.publisher_builder().create().unwrap();
        let silent_send = |i: u64| {
            let mut sample = raw.loan_uninit().unwrap();
            sample.payload_mut().write(event(5, i));
            // SAFETY: written on the line above.
            unsafe { sample.assume_init() }.send().unwrap();
        };
        let wait_one = |src: &mut Source| {
            let t = Instant::now();
            let mut seen = Vec::new();
            while seen.is_empty() && t.elapsed() < Duration::from_secs(10) {
                src.wait(Duration::from_secs(10), &mut |m| {
                    if let Incoming::Event(e) = m {
                        seen.push(e.event_index);
                    }
                })
                .unwrap();
            }
            (seen, t.elapsed())
        };
        silent_send(10);
        let (seen, took) = wait_one(&mut src);
        assert_eq!(seen, [10]);
        assert!(took < Duration::from_secs(5), "{took:?}");
        let t = Instant::now();
        let n = src.wait(Duration::from_millis(30), &mut |_| {}).unwrap();
        assert_eq!(n, 0);
        assert!(t.elapsed() >= Duration::from_millis(30));
        src.yield_while_idle(false);
        silent_send(11);
        assert_eq!(wait_one(&mut src).0, [11]);
    }

    #[test]
    fn waitset_run_delivers_and_reports_silence() {
        let names = names("waitset");
        let mut src = Source::new(&names, WaitMode::EventDriven).unwrap();
        let mut publ = EventPublisher::new(&names).unwrap();
        publ.wait_for_subscribers(1, TIMEOUT).unwrap();
        let sent: Vec<ContourEvent> = (0..20).map(|i| event(1, i)).collect();
        for e in &sent {
            publ.publish_event(e).unwrap();
        }
        let mut got = Vec::new();
        let mut silent = 0;
        let started = Instant::now();
        // Stop at the first silence after all events: proves both the delivery and the
        // deadline path without asserting on timing.
        src.run(Duration::from_millis(50), |w| {
            match w {
                Wake::Message(Incoming::Event(e)) => got.push(*e),
                Wake::Message(Incoming::Measurement(_)) => {}
                Wake::Silent => silent += 1,
            }
            if (got.len() == sent.len() && silent > 0) || started.elapsed() > TIMEOUT {
                ControlFlow::Break(())
            } else {
                ControlFlow::Continue(())
            }
        })
        .unwrap();
        assert_eq!(got.len(), sent.len());
        assert!(got
            .iter()
            .zip(&sent)
            .all(|(g, s)| g.as_bytes() == s.as_bytes()));
        assert!(silent >= 1 && src.stats().silent_timeouts >= 1);
    }

    #[test]
    fn silent_feed_returns_zero() {
        let names = names("silent");
        let mut src = Source::new(&names, WaitMode::EventDriven).unwrap();
        let n = src
            .wait(Duration::from_millis(20), &mut |_| {
                panic!("nothing was sent")
            })
            .unwrap();
        assert_eq!(n, 0);
        assert_eq!(src.stats().silent_timeouts, 1);
    }

    #[test]
    fn late_sorter_gets_measurement_history() {
        let names = names("history");
        let mut publ = EventPublisher::new(&names).unwrap();
        let m = MeasurementInfo::new(9, 0.68, 0.16, 30.0);
        publ.publish_measurement(&m).unwrap();
        let mut src = Source::new(&names, WaitMode::BusyPoll).unwrap();
        publ.wait_for_subscribers(1, TIMEOUT).unwrap();
        publ.publish_event(&event(9, 0)).unwrap();
        let (ms, es) = collect(&mut src, 1);
        assert_eq!(ms.len(), 1);
        assert_eq!(ms[0].as_bytes(), m.as_bytes());
        assert_eq!(es[0].event_index, 0);
    }

    #[test]
    fn wrong_version_event_is_handed_on_for_the_sorter_to_reject() {
        let names = names("version");
        let mut src = Source::new(&names, WaitMode::BusyPoll).unwrap();
        let mut publ = EventPublisher::new(&names).unwrap();
        publ.wait_for_subscribers(1, TIMEOUT).unwrap();
        let mut e = event(1, 0);
        e.version = guvsort_proto::PROTO_VERSION + 1;
        publ.publish_event(&e).unwrap();
        let (_, es) = collect(&mut src, 1);
        assert_eq!(
            es[0].validate(),
            Err(guvsort_proto::WireError::Version {
                type_name: ContourEvent::TYPE_NAME,
                got: guvsort_proto::PROTO_VERSION + 1
            })
        );
    }

    #[test]
    fn gaps_in_event_index_are_counted() {
        let names = names("gaps");
        let mut src = Source::new(&names, WaitMode::BusyPoll).unwrap();
        let mut publ = EventPublisher::new(&names).unwrap();
        publ.wait_for_subscribers(1, TIMEOUT).unwrap();
        for i in [0u64, 1, 4, 5, 9] {
            publ.publish_event(&event(2, i)).unwrap();
        }
        collect(&mut src, 5);
        assert_eq!(src.stats().sequence_gaps, 2 + 3);
    }

    #[test]
    fn decisions_and_reports_come_back() {
        let names = names("decisions");
        let mut gate = DecisionSubscriber::new(&names).unwrap();
        let mut monitor = ReportSubscriber::new(&names).unwrap();
        let mut sink = Sink::new(&names).unwrap();
        assert_eq!(sink.decision_subscribers(), 1);
        let sent: Vec<SortDecision> = (0..100)
            .map(|i| {
                let mut d = SortDecision::new(&event(3, i), Verdict::Sort, ReasonCode::SORT);
                d.set_ln_k(Some(-2.0 - i as f64 * 0.01));
                d.recv_ns = i;
                d
            })
            .collect();
        for d in &sent {
            sink.send_decision(d).unwrap();
        }
        let mut r = PopulationReport::new(3, 0, 42);
        r.events_in = 100;
        sink.send_report(&r).unwrap();

        let mut got = Vec::new();
        let deadline = Instant::now() + TIMEOUT;
        while got.len() < sent.len() && Instant::now() < deadline {
            gate.wait(Duration::from_millis(100), |d| got.push(*d))
                .unwrap();
        }
        assert_eq!(got.len(), sent.len());
        assert!(got
            .iter()
            .zip(&sent)
            .all(|(g, s)| g.as_bytes() == s.as_bytes()));
        let mut reports = Vec::new();
        monitor.wait(TIMEOUT, |r| reports.push(*r)).unwrap();
        assert_eq!(reports.len(), 1);
        assert_eq!(reports[0].as_bytes(), r.as_bytes());
        assert_eq!(
            sink.stats(),
            SinkStats {
                decisions_sent: 100,
                decisions_discarded: 0,
                reports_sent: 1
            }
        );
    }

    #[test]
    fn late_monitor_gets_the_last_report_with_the_next_one() {
        let names = names("latemonitor");
        let mut sink = Sink::new(&names).unwrap();
        let r1 = PopulationReport::new(1, 0, 100);
        sink.send_report(&r1).unwrap();
        let mut monitor = ReportSubscriber::new(&names).unwrap();
        let r2 = PopulationReport::new(1, 1, 200);
        sink.send_report(&r2).unwrap(); // also delivers the history to the new monitor
        let mut got = Vec::new();
        let deadline = Instant::now() + TIMEOUT;
        while got.len() < 2 && Instant::now() < deadline {
            monitor
                .wait(Duration::from_millis(100), |r| got.push(r.report_index))
                .unwrap();
        }
        assert_eq!(got, vec![0, 1]);
    }

    #[test]
    fn slow_gate_never_blocks_the_sorter_and_losses_are_counted() {
        let names = names("slowgate");
        let mut gate = DecisionSubscriber::new(&names).unwrap();
        let mut sink = Sink::new(&names).unwrap();
        // A gate that has received once is connected; only then does iceoryx2 consult the
        // back-pressure handler (before, a full buffer is dropped without it).
        assert_eq!(gate.poll(|_| panic!("nothing sent yet")).unwrap(), 0);
        let extra = 10;
        let total = DECISIONS_QOS.buffer + extra;
        for i in 0..total as u64 {
            let d = SortDecision::new(&event(1, i), Verdict::NoSort, ReasonCode::NOT_TARGET);
            sink.send_decision(&d).unwrap(); // returns although the gate reads nothing
        }
        let mut got = Vec::new();
        gate.poll(|d| got.push(d.event_index)).unwrap();
        assert_eq!(sink.stats().decisions_discarded, extra as u64);
        // The newest are the ones discarded: the gate holds the first `buffer` decisions.
        assert_eq!(got, (0..DECISIONS_QOS.buffer as u64).collect::<Vec<_>>());
    }

    /// The same layout under another version's type name.
    #[derive(Debug, Clone, Copy, ZeroCopySend)]
    #[type_name("guvsort.ContourEvent.v3")]
    #[repr(C)]
    struct ContourEventOther {
        raw: [u64; 16_424 / 8],
    }

    #[test]
    fn other_type_version_is_refused_with_incompatible_types() {
        let names = names("typever");
        let node = node("guvsort-test-other-version").unwrap();
        let _v2 = node
            .service_builder(&service_name(&names.events).unwrap())
            .publish_subscribe::<ContourEventOther>()
            .history_size(EVENTS_QOS.history)
            .subscriber_max_buffer_size(EVENTS_QOS.buffer)
            .max_subscribers(EVENTS_QOS.max_subscribers)
            .max_publishers(EVENTS_QOS.max_publishers)
            .max_nodes(EVENTS_QOS.max_nodes)
            .create()
            .unwrap();
        let err = Source::new(&names, WaitMode::BusyPoll)
            .err()
            .expect("must be refused");
        assert_eq!(
            err,
            TransportError::IncompatibleTypes {
                service: names.events.clone(),
                type_name: "guvsort.ContourEvent.v2"
            }
        );
        assert!(err.to_string().contains("guvsort.ContourEvent.v2"));
        let err = EventPublisher::new(&names).err().expect("must be refused");
        assert!(matches!(err, TransportError::IncompatibleTypes { .. }));
    }

    #[test]
    fn other_overflow_setting_is_refused_with_incompatible_qos() {
        let names = names("qos");
        let node = node("guvsort-test-qos").unwrap();
        let _other = node
            .service_builder(&service_name(&names.decisions).unwrap())
            .publish_subscribe::<SortDecision>()
            .subscriber_max_buffer_size(DECISIONS_QOS.buffer)
            .max_subscribers(DECISIONS_QOS.max_subscribers)
            .enable_safe_overflow(true)
            .create()
            .unwrap();
        let err = DecisionSubscriber::new(&names)
            .err()
            .expect("must be refused");
        assert!(
            matches!(err, TransportError::IncompatibleQos { .. }),
            "{err:?}"
        );
    }
}
