"""iceoryx2 service settings of guvsort, without importing iceoryx2.

Why a module of its own: iceoryx2 refuses to open a service whose settings differ from
the ones it was created with (``IncompatibleQos``), so these numbers must equal
``transport/src/iceoryx2.rs`` exactly. ``tests/test_layout.py`` compares them with the
``iceoryx2_qos`` and ``iceoryx2_event`` parts of ``guvsort proto --layout --json`` — also in environments
without the iceoryx2 binding.
"""

from dataclasses import dataclass


@dataclass(frozen=True)
class Qos:
    """Publish-subscribe settings of one service; must equal the Rust side's."""

    history: int
    """Samples kept for late subscribers."""
    buffer: int
    """Samples a subscriber can hold before overflow / back-pressure."""
    safe_overflow: bool
    """True: a full subscriber loses its oldest sample; False: the publisher decides
    (the sorter discards the decision for that subscriber and counts it)."""
    max_subscribers: int
    """Subscribers the service admits."""
    max_publishers: int
    """Publishers the service admits."""
    max_nodes: int
    """Nodes (processes) that may open the service at once."""


@dataclass(frozen=True)
class EventQos:
    """Settings of the event (wake-up) service; must equal the Rust side's."""

    max_notifiers: int
    max_listeners: int
    max_nodes: int
    event_id_max_value: int
    notify_event_id: int
    """The event id to notify with."""


EVENTS_QOS = Qos(history=0, buffer=128, safe_overflow=True, max_subscribers=4, max_publishers=4, max_nodes=20)
MEASUREMENTS_QOS = Qos(history=1, buffer=4, safe_overflow=True, max_subscribers=8, max_publishers=4, max_nodes=20)
STATUS_QOS = Qos(history=4, buffer=8, safe_overflow=True, max_subscribers=8, max_publishers=2, max_nodes=20)
DECISIONS_QOS = Qos(history=0, buffer=1024, safe_overflow=False, max_subscribers=8, max_publishers=2, max_nodes=20)
POPULATION_QOS = Qos(history=1, buffer=8, safe_overflow=True, max_subscribers=8, max_publishers=2, max_nodes=20)
TRIGGERS_QOS = Qos(history=0, buffer=1024, safe_overflow=False, max_subscribers=8, max_publishers=2, max_nodes=20)
EVENTS_NOTIFY_QOS = EventQos(max_notifiers=16, max_listeners=16, max_nodes=36, event_id_max_value=255, notify_event_id=0)

BY_SERVICE = {
    "events": EVENTS_QOS,
    "measurements": MEASUREMENTS_QOS,
    "measurement_status": STATUS_QOS,
    "decisions": DECISIONS_QOS,
    "population": POPULATION_QOS,
    "triggers": TRIGGERS_QOS,
}
EVENT_SERVICES = {"events_notify": EVENTS_NOTIFY_QOS}
