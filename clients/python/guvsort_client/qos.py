"""iceoryx2 service settings of guvsort, without importing iceoryx2.

Why a module of its own: iceoryx2 refuses to open a service whose settings differ from
the ones it was created with (``IncompatibleQos``), so these numbers must equal
``src/transport/iceoryx2.rs`` exactly. ``tests/test_layout.py`` compares them with the
``iceoryx2_qos`` part of ``guvsort proto --layout --json`` — also in environments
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


EVENTS_QOS = Qos(history=0, buffer=128, safe_overflow=True, max_subscribers=4)
MEASUREMENTS_QOS = Qos(history=1, buffer=4, safe_overflow=True, max_subscribers=8)
DECISIONS_QOS = Qos(history=0, buffer=1024, safe_overflow=False, max_subscribers=8)
POPULATION_QOS = Qos(history=1, buffer=8, safe_overflow=True, max_subscribers=8)

BY_SERVICE = {
    "events": EVENTS_QOS,
    "measurements": MEASUREMENTS_QOS,
    "decisions": DECISIONS_QOS,
    "population": POPULATION_QOS,
}
