"""zenoh (TCP, same host or network) for guvsort clients: the same four messages as
:mod:`guvsort_client.iox`, each one zenoh sample whose payload is the raw bytes of the
repr(C) struct (``bytes(obj)``), on the key expressions
``<prefix>/<instrument>/{events,measurements,decisions,population}``.

Why this configuration (the same as ``transport/src/zenoh.rs``): peer mode on explicit
endpoints only, multicast and gossip scouting off — no UDP socket is opened and nothing
on the lab network is discovered by accident. Usually the sorter listens
(``tcp/127.0.0.1:PORT``) and clients connect; connecting is retried every 100 ms (rising
to 1 s) until the listener is there.

Behaviour:

* ``zenoh.open`` returns before the link is up, and a put before a subscriber is known
  is dropped. :meth:`EventPublisher.wait_for_subscribers` waits (bounded) for matching
  sorters; call it before publishing the measurement. zenoh keeps no history.
* Publisher settings follow the Rust client side: events ``CongestionControl.BLOCK``
  (a replay must be complete; pass ``block_when_congested=False`` for live acquisition
  that must never wait), measurements ``BLOCK`` at priority ``DATA_HIGH``.
* Received payloads go through :func:`wire.decode`: a wrong length or another protocol
  version is refused and recorded in :attr:`Subscription.refusals`, never misread.
* Samples are handed from zenoh's threads to the caller through a bounded queue; when
  it is full, new arrivals are dropped and counted (:attr:`Subscription.dropped`), so
  a slow gate never blocks zenoh.
"""

from __future__ import annotations

import ctypes
import json
import queue
import time
from typing import Iterable, List, Optional, Type, TypeVar

import zenoh

from . import wire


class TransportError(RuntimeError):
    """A session, publisher or subscriber could not be created, or a put failed."""


def config(listen: Iterable[str] = (), connect: Iterable[str] = ()) -> "zenoh.Config":
    """The zenoh configuration guvsort uses on both sides (see the module docs)."""
    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("listen/endpoints", json.dumps(list(listen)))
    c.insert_json5("connect/endpoints", json.dumps(list(connect)))
    c.insert_json5("connect/exit_on_failure", "false")
    c.insert_json5("connect/retry", "{ period_init_ms: 100, period_max_ms: 1000, period_increase_factor: 2 }")
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("scouting/gossip/enabled", "false")
    return c


class Session:
    """A zenoh session in peer mode plus the key expressions of one instrument.

    ``listen`` / ``connect``: endpoint lists such as ``["tcp/127.0.0.1:7447"]``."""

    def __init__(
        self,
        instrument: str,
        prefix: str = wire.DEFAULT_PREFIX,
        listen: Iterable[str] = (),
        connect: Iterable[str] = (),
    ):
        self.names = wire.ServiceNames(instrument, prefix)
        try:
            self.session = zenoh.open(config(listen, connect))
        except Exception as e:  # zenoh.ZError
            raise TransportError(f"cannot open zenoh session (listen {list(listen)}, connect {list(connect)}): {e}") from e

    def peers(self) -> int:
        """zenoh peers currently connected."""
        return len(list(self.session.info.peers_zid()))

    def wait_for_peer(self, timeout: float = 10.0) -> None:
        """Waits (bounded) until at least one peer is connected; raises TimeoutError."""
        deadline = time.monotonic() + timeout
        while self.peers() == 0:
            if time.monotonic() >= deadline:
                raise TimeoutError("waiting for a zenoh peer")
            time.sleep(0.01)

    def close(self) -> None:
        self.session.close()

    def __enter__(self) -> "Session":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _wait_for_match(pub, key: str, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while not pub.matching_status.matching:
        if time.monotonic() >= deadline:
            raise TimeoutError(f"waiting for a subscriber on {key!r}")
        time.sleep(0.005)


class EventPublisher:
    """The acquisition side over zenoh: puts measurement info and events."""

    def __init__(self, session: Session, block_when_congested: bool = True):
        self.names = session.names
        self._session = session
        cc = zenoh.CongestionControl.BLOCK if block_when_congested else zenoh.CongestionControl.DROP
        try:
            self._events = session.session.declare_publisher(
                self.names.events, congestion_control=cc, priority=zenoh.Priority.DATA
            )
            self._measurements = session.session.declare_publisher(
                self.names.measurements,
                congestion_control=zenoh.CongestionControl.BLOCK,
                priority=zenoh.Priority.DATA_HIGH,
            )
        except Exception as e:
            raise TransportError(f"cannot declare zenoh publishers on {self.names.events!r}: {e}") from e

    def wait_for_subscribers(self, timeout: float = 10.0) -> None:
        """Waits (bounded) until a sorter subscribes to both ``…/events`` and
        ``…/measurements``; raises TimeoutError."""
        deadline = time.monotonic() + timeout
        _wait_for_match(self._events, self.names.events, timeout)
        _wait_for_match(self._measurements, self.names.measurements, max(0.0, deadline - time.monotonic()))

    def publish_measurement(self, m: ctypes.Structure) -> None:
        try:
            self._measurements.put(bytes(m))
        except Exception as e:
            raise TransportError(f"put on {self.names.measurements!r} failed: {e}") from e

    def publish_event(self, e: ctypes.Structure) -> None:
        """Puts one event, trimmed to its header and used points (40 + 4 * n_points
        bytes) when it is a :class:`wire.ContourEvent` (the sorter accepts both forms)."""
        payload = wire.trimmed_event_bytes(e) if isinstance(e, wire.ContourEvent) else bytes(e)
        try:
            self._events.put(payload)
        except Exception as err:
            raise TransportError(f"put on {self.names.events!r} failed: {err}") from err

    def close(self) -> None:
        self._events.undeclare()
        self._measurements.undeclare()


M = TypeVar("M", bound=ctypes.Structure)


class Subscription:
    """A subscription to ``…/decisions`` or ``…/population`` over zenoh."""

    def __init__(self, session: Session, key: str, cls: Type[M], capacity: int = 4096):
        self.key = key
        self.cls = cls
        self.refusals: List[str] = []
        """Why received payloads were refused (wrong length, another protocol version)."""
        self.dropped = 0
        """Payloads dropped because the queue was full."""
        self._q: "queue.Queue[bytes]" = queue.Queue(maxsize=max(1, capacity))

        def on_sample(sample) -> None:
            try:
                self._q.put_nowait(sample.payload.to_bytes())
            except queue.Full:
                self.dropped += 1

        try:
            self._sub = session.session.declare_subscriber(key, on_sample)
        except Exception as e:
            raise TransportError(f"cannot declare zenoh subscriber on {key!r}: {e}") from e

    def _decode(self, b: bytes, out: List[M]) -> None:
        try:
            out.append(wire.decode(self.cls, b))
        except wire.WireError as e:
            self.refusals.append(str(e))

    def poll(self) -> List[M]:
        """Everything received so far, decoded; refused payloads are left out."""
        out: List[M] = []
        while True:
            try:
                b = self._q.get_nowait()
            except queue.Empty:
                return out
            self._decode(b, out)

    def wait(self, timeout: float) -> List[M]:
        """Like :meth:`poll` after waiting up to ``timeout`` seconds for a payload; an
        empty list when none came (or only refused ones)."""
        out: List[M] = []
        try:
            b = self._q.get(timeout=timeout)
        except queue.Empty:
            return out
        self._decode(b, out)
        out.extend(self.poll())
        return out

    def close(self) -> None:
        self._sub.undeclare()


class DecisionSubscriber(Subscription):
    """A gate's view of ``…/decisions``."""

    def __init__(self, session: Session, capacity: int = 4096, decision_type: Type[ctypes.Structure] = wire.SortDecision):
        super().__init__(session, session.names.decisions, decision_type, capacity)


class ReportSubscriber(Subscription):
    """A monitor's view of ``…/population``."""

    def __init__(self, session: Session, capacity: int = 64):
        super().__init__(session, session.names.population, wire.PopulationReport, capacity)


class StatusSubscriber(Subscription):
    """The acquisition's view of ``…/measurement_status``: one MeasurementStatus per
    MeasurementInfo the sorter received. Subscribe before publishing the measurement."""

    def __init__(self, session: Session, capacity: int = 64):
        super().__init__(session, session.names.measurement_status, wire.MeasurementStatus, capacity)


__all__ = ["TransportError", "config", "Session", "EventPublisher", "Subscription", "DecisionSubscriber", "ReportSubscriber", "StatusSubscriber"]
