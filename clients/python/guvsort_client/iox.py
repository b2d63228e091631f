"""iceoryx2 (shared memory, same host) for guvsort clients: publish ``MeasurementInfo``
and ``ContourEvent`` as acquisition software does, subscribe to ``SortDecision`` and
``PopulationReport`` as a sort gate or monitor does.

Why these settings: iceoryx2 refuses to open an existing service whose settings differ
from the requested ones (``IncompatibleQos``) and refuses another payload type name,
size or alignment (``IncompatibleTypes``). Whoever comes first creates the service, so
a Python client must ask for exactly what the Rust sorter asks for
(``transport/src/iceoryx2.rs``: ``EVENTS_QOS``, ``MEASUREMENTS_QOS``, ``DECISIONS_QOS``,
``POPULATION_QOS``; mirrored in :mod:`guvsort_client.qos` and compared with the Rust
values by ``tests/test_layout.py``):

============== ======= ====== ============= ===============
service        history buffer safe overflow max subscribers
============== ======= ====== ============= ===============
…/events       0       128    yes           4
…/measurements 1       4      yes           8
…/decisions    0       1024   no            8
…/population   1       8      yes           8
============== ======= ====== ============= ===============

Behaviour:

* Events and decisions have no history: a subscriber sees only what is sent after it
  connected. Measurement info and reports keep the latest (history 1); a late sorter
  receives the measurement with the next event (``publish_event`` updates the
  measurement publisher's connections first, like the Rust publisher).
* A sorter in event-driven mode sleeps on the event service ``…/events``; the publisher
  here notifies after every send so that it wakes.
* Every received message is copied out of shared memory, the sample released at once,
  and the copy validated: a message of another protocol version is **refused** (kept in
  :attr:`Subscription.refusals` with the reason), never handed out.
* A publisher that goes away while its samples are unread may take them along: keep the
  publisher open until the receivers had their chance (``replay`` waits for decisions).
"""

from __future__ import annotations

import ctypes
import time
from typing import Callable, List, Optional, Type, TypeVar

import iceoryx2 as iox

from . import wire
from .qos import DECISIONS_QOS, EVENTS_NOTIFY_QOS, EVENTS_QOS, MEASUREMENTS_QOS, POPULATION_QOS, STATUS_QOS, Qos

_LOG_LEVEL_SET = False


class TransportError(RuntimeError):
    """A service or port could not be created, or sending failed."""


class IncompatibleTypes(TransportError):
    """The service exists with another payload type (name, size or alignment) — another
    protocol version, or a mismatched mirror."""


class IncompatibleQos(TransportError):
    """The service exists with other settings (history, buffer, overflow, limits)."""


def _node(name: str) -> "iox.Node":
    global _LOG_LEVEL_SET
    if not _LOG_LEVEL_SET:
        # Without a config file every process warns "No config file was loaded".
        iox.set_log_level_from_env_or(iox.LogLevel.Error)
        _LOG_LEVEL_SET = True
    try:
        node = (
            iox.NodeBuilder.new()
            .name(iox.NodeName.new(name))
            .signal_handling_mode(iox.SignalHandlingMode.Disabled)
            .create(iox.ServiceType.Ipc)
        )
    except Exception as e:  # iceoryx2 raises its own exception types
        raise TransportError(f"cannot create iceoryx2 node {name!r}: {e!r}") from e
    try:
        node.try_cleanup_dead_nodes()
    except Exception:  # best effort, as on the Rust side
        pass
    return node


def _open_pubsub(node: "iox.Node", name: str, cls: Type[ctypes.Structure], qos: Qos):
    try:
        return (
            node.service_builder(iox.ServiceName.new(name))
            .publish_subscribe(cls)
            .history_size(qos.history)
            .subscriber_max_buffer_size(qos.buffer)
            .enable_safe_overflow(qos.safe_overflow)
            .max_subscribers(qos.max_subscribers)
            .max_publishers(qos.max_publishers)
            .max_nodes(qos.max_nodes)
            .open_or_create()
        )
    except iox.PublishSubscribeOpenOrCreateError as e:
        detail = str(e)
        if "IncompatibleTypes" in detail:
            raise IncompatibleTypes(
                f"service {name!r} carries a different payload type than "
                f"{cls.type_name()!r} ({ctypes.sizeof(cls)} bytes, align "
                f"{ctypes.alignment(cls)}): protocol version mismatch? ({detail})"
            ) from e
        if any(k in detail for k in ("Incompatible", "DoesNotSupport")):
            raise IncompatibleQos(f"service {name!r} exists with incompatible settings: {detail}") from e
        raise TransportError(f"cannot open iceoryx2 service {name!r}: {detail}") from e


def _wait_until(timeout: float, cond: Callable[[], bool]) -> bool:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.001)
    return True


class EventPublisher:
    """The acquisition side: publishes measurement info and contour events and wakes an
    event-driven sorter after each send."""

    def __init__(
        self,
        instrument: str,
        prefix: str = wire.DEFAULT_PREFIX,
        node_name: str = "guvsort-py-acquisition",
        event_type: Type[ctypes.Structure] = wire.ContourEvent,
        measurement_type: Type[ctypes.Structure] = wire.MeasurementInfo,
    ):
        # event_type / measurement_type exist for tests of mismatched mirrors only.
        self.names = wire.ServiceNames(instrument, prefix)
        self._node = _node(node_name)
        self._events_service = _open_pubsub(self._node, self.names.events, event_type, EVENTS_QOS)
        self._measurements_service = _open_pubsub(
            self._node, self.names.measurements, measurement_type, MEASUREMENTS_QOS
        )
        try:
            q = EVENTS_NOTIFY_QOS
            self._wakeup_service = (
                self._node.service_builder(iox.ServiceName.new(self.names.events))
                .event()
                .max_notifiers(q.max_notifiers)
                .max_listeners(q.max_listeners)
                .max_nodes(q.max_nodes)
                .event_id_max_value(q.event_id_max_value)
                .open_or_create()
            )
            self._events = self._events_service.publisher_builder().create()
            self._measurements = self._measurements_service.publisher_builder().create()
            self._notifier = (
                self._wakeup_service.notifier_builder()
                .default_event_id(iox.EventId.new(q.notify_event_id))
                .create()
            )
        except Exception as e:
            raise TransportError(f"cannot create iceoryx2 ports on {self.names.events!r}: {e!r}") from e

    def publish_measurement(self, m: ctypes.Structure) -> None:
        """Publishes measurement info (kept as history for late sorters) and notifies."""
        try:
            self._measurements.send_copy(m)
            self._notifier.notify()
        except Exception as e:
            raise TransportError(f"sending on {self.names.measurements!r} failed: {e!r}") from e

    def publish_event(self, e: ctypes.Structure) -> None:
        """Publishes one event (one 16 KiB copy into shared memory) and notifies. Never
        blocks: a sorter that falls behind loses its oldest events (safe overflow)."""
        try:
            self._measurements.update_connections()
            self._events.send_copy(e)
            self._notifier.notify()
        except Exception as err:
            raise TransportError(f"sending on {self.names.events!r} failed: {err!r}") from err

    def subscribers(self) -> int:
        """Sorters currently subscribed to ``…/events``."""
        return self._events_service.dynamic_config.number_of_subscribers

    def wait_for_subscribers(self, n: int = 1, timeout: float = 10.0) -> None:
        """Waits (bounded) until ``n`` sorters are subscribed; raises TimeoutError."""
        if not _wait_until(timeout, lambda: self.subscribers() >= n):
            raise TimeoutError(f"waiting for {n} subscribers on {self.names.events!r}")

    def close(self) -> None:
        """Releases the ports (also done when the object is collected)."""
        for attr in ("_notifier", "_events", "_measurements"):
            port = getattr(self, attr, None)
            if port is not None:
                port.delete()
                setattr(self, attr, None)

    def __enter__(self) -> "EventPublisher":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


M = TypeVar("M", bound=ctypes.Structure)


class Subscription:
    """A subscription to ``…/decisions`` or ``…/population``. Waiting polls (these
    services have no wake-up), sleeping ``poll_interval`` seconds between polls."""

    def __init__(self, service: str, cls: Type[M], qos: Qos, node_name: str, poll_interval: float = 0.0002):
        self.service = service
        self.cls = cls
        self.poll_interval = poll_interval
        self.refusals: List[str] = []
        """Why received messages were refused (another protocol version, bad counts)."""
        self._node = _node(node_name)
        self._service = _open_pubsub(self._node, service, cls, qos)
        try:
            self._sub = self._service.subscriber_builder().buffer_size(qos.buffer).create()
        except Exception as e:
            raise TransportError(f"cannot create iceoryx2 subscriber on {service!r}: {e!r}") from e

    def poll(self) -> List[M]:
        """Everything received so far, validated copies; refused ones are recorded in
        :attr:`refusals` and left out."""
        out: List[M] = []
        while True:
            try:
                sample = self._sub.receive()
            except Exception as e:
                raise TransportError(f"receiving on {self.service!r} failed: {e!r}") from e
            if sample is None:
                return out
            try:
                out.append(wire.copy_from_address(self.cls, sample.payload_ptr))
            except wire.WireError as e:
                self.refusals.append(str(e))
            finally:
                sample.delete()

    def wait(self, timeout: float) -> List[M]:
        """Like :meth:`poll` after waiting up to ``timeout`` seconds for something to
        arrive; an empty list when nothing did (a refused message also ends the wait)."""
        deadline = time.monotonic() + timeout
        n_refused = len(self.refusals)
        while True:
            got = self.poll()
            if got or len(self.refusals) > n_refused or time.monotonic() >= deadline:
                return got
            time.sleep(self.poll_interval)

    def close(self) -> None:
        if getattr(self, "_sub", None) is not None:
            self._sub.delete()
            self._sub = None


class DecisionSubscriber(Subscription):
    """A gate's view of ``…/decisions``. Decisions sent before it existed are not
    delivered. A gate that does not poll for 1024 decisions loses the newest ones (the
    sorter counts them); it never slows the sorter down."""

    def __init__(self, instrument: str, prefix: str = wire.DEFAULT_PREFIX, node_name: str = "guvsort-py-gate",
                 decision_type: Type[ctypes.Structure] = wire.SortDecision):
        self.names = wire.ServiceNames(instrument, prefix)
        super().__init__(self.names.decisions, decision_type, DECISIONS_QOS, node_name)


class ReportSubscriber(Subscription):
    """A monitor's view of ``…/population``; the latest report arrives first."""

    def __init__(self, instrument: str, prefix: str = wire.DEFAULT_PREFIX, node_name: str = "guvsort-py-monitor"):
        self.names = wire.ServiceNames(instrument, prefix)
        super().__init__(self.names.population, wire.PopulationReport, POPULATION_QOS, node_name)


class StatusSubscriber(Subscription):
    """The acquisition's view of ``…/measurement_status``: one MeasurementStatus per
    MeasurementInfo the sorter received (the last few are kept for late subscribers).
    Subscribe before publishing the measurement."""

    def __init__(self, instrument: str, prefix: str = wire.DEFAULT_PREFIX, node_name: str = "guvsort-py-status"):
        self.names = wire.ServiceNames(instrument, prefix)
        super().__init__(self.names.measurement_status, wire.MeasurementStatus, STATUS_QOS, node_name)


__all__ = [
    "TransportError", "IncompatibleTypes", "IncompatibleQos", "Qos", "EVENTS_QOS",
    "MEASUREMENTS_QOS", "STATUS_QOS", "DECISIONS_QOS", "POPULATION_QOS", "EVENTS_NOTIFY_QOS",
    "EventPublisher", "Subscription", "DecisionSubscriber", "ReportSubscriber", "StatusSubscriber",
]
