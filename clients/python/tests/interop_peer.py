"""The Python half of ``tests/python_interop.rs`` (not a pytest module).

Why a separate process: the interop test must show that a real Python client, using
only ``guvsort_client`` and the PyPI bindings, talks to the real Rust transport. The
Rust test starts this script, talks to it over the transport under test and reads its
stdout; every line it prints is a fact the Rust side checks.

Commands:

``publish``   publish one MeasurementInfo and N deterministic ContourEvents
              (:func:`test_event`, reproduced on the Rust side byte for byte), print
              ``SENT n``, then stay alive until a line arrives on stdin (bounded), so that
              no sample disappears with its publisher. ``--version 0`` sends events with a
              wrong version field; ``--type-name-version 0`` uses a mirror whose iceoryx2
              type name ends in ``.v0`` (same layout) and prints ``REFUSED <class>: <why>``
              and exits 3 when the transport refuses it.
``decisions`` subscribe, print ``READY``, then one ``DECISION <hex> <json>`` line per valid
              decision and ``REFUSED <why>`` per refused one until N arrived in total
              (bounded), then ``END <valid> <refused>``.
``reports``   the same for PopulationReports (``REPORT <hex> <json>`` lines).
``hold``      create the events service with a ``.v0`` type name, print ``READY``, wait for
              stdin (to show that the Rust source is refused).
"""

import argparse
import json
import select
import sys
import time

sys.path.insert(0, __file__.rsplit("/tests/", 1)[0])  # the package, installed or not

from guvsort_client import wire  # noqa: E402

TIMEOUT = 30.0


def say(*parts):
    print(*parts, flush=True)


def test_measurement():
    return wire.measurement_info(
        5, 0.34, 0.04, 20.0, temperature_c=22.5, medium=wire.MediumCode.CellCarrierB,
        roi_width=250, roi_height=80, instrument_id="inst",
    )


def test_event(i, version=wire.PROTO_VERSION):
    """Event ``i``: contents depend on ``i`` so that reordering or corruption shows.
    ``tests/python_interop.rs::expected_event`` builds the same bytes in Rust."""
    n = 20 + (i * 37) % 500
    pts = [(((k * 3) & 0xFFFF) ^ (i & 0xFFFF), (k + i) & 0xFFFF) for k in range(n)]
    e = wire.contour_event(pts, measurement_id=5, event_index=i, timestamp_ns=1000 + i, frame=10 * i)
    e.version = version
    return e


def versioned(cls, v):
    """The same layout under another protocol version's type name."""
    name = cls.type_name().rsplit(".v", 1)[0] + f".v{v}"
    return type(cls.__name__, (cls,), {"type_name": classmethod(lambda c: name)})


def wait_stdin(timeout=TIMEOUT):
    r, _, _ = select.select([sys.stdin], [], [], timeout)
    if r:
        sys.stdin.readline()


def cmd_publish(a):
    if a.transport == "iceoryx2":
        from guvsort_client import iox

        event_type = versioned(wire.ContourEvent, a.type_name_version) if a.type_name_version is not None else wire.ContourEvent
        try:
            pub = iox.EventPublisher(a.instrument, a.prefix, event_type=event_type)
        except iox.IncompatibleTypes as e:
            say(f"REFUSED IncompatibleTypes: {e}")
            return 3
        pub.wait_for_subscribers(1, TIMEOUT)
    else:
        from guvsort_client import zen

        session = zen.Session(a.instrument, a.prefix, connect=[a.endpoint])
        pub = zen.EventPublisher(session)
        pub.wait_for_subscribers(TIMEOUT)
    pub.publish_measurement(test_measurement())
    for i in range(a.n):
        pub.publish_event(test_event(i, a.version))
    say(f"SENT {a.n}")
    wait_stdin()
    return 0


def cmd_decisions(a):
    reports = a.command == "reports"
    if a.transport == "iceoryx2":
        from guvsort_client import iox

        sub = (iox.ReportSubscriber if reports else iox.DecisionSubscriber)(a.instrument, a.prefix)
    else:
        from guvsort_client import zen

        session = zen.Session(a.instrument, a.prefix, connect=[a.endpoint])
        session.wait_for_peer(TIMEOUT)
        sub = (zen.ReportSubscriber if reports else zen.DecisionSubscriber)(session)
    to_dict, tag = (wire.report_to_dict, "REPORT") if reports else (wire.decision_to_dict, "DECISION")
    say("READY")
    valid, reported = 0, 0
    deadline = time.monotonic() + TIMEOUT
    while valid + len(sub.refusals) < a.n and time.monotonic() < deadline:
        for d in sub.wait(0.2):
            say(tag, bytes(d).hex(), json.dumps(to_dict(d)))
            valid += 1
        for r in sub.refusals[reported:]:
            say("REFUSED", r)
        reported = len(sub.refusals)
    say("END", valid, len(sub.refusals))
    return 0


def cmd_hold(a):
    from guvsort_client import iox

    node = iox._node("guvsort-py-hold")
    service = iox._open_pubsub(node, wire.ServiceNames(a.instrument, a.prefix).events,
                               versioned(wire.ContourEvent, 0), iox.EVENTS_QOS)
    say("READY", service.name)
    wait_stdin()
    return 0


def main():
    p = argparse.ArgumentParser()
    p.add_argument("command", choices=["publish", "decisions", "reports", "hold"])
    p.add_argument("--transport", choices=["iceoryx2", "zenoh"], default="iceoryx2")
    p.add_argument("--prefix", required=True)
    p.add_argument("--instrument", default="inst")
    p.add_argument("--endpoint", help="zenoh endpoint to connect to")
    p.add_argument("--n", type=int, default=10)
    p.add_argument("--version", type=int, default=wire.PROTO_VERSION)
    p.add_argument("--type-name-version", type=int)
    a = p.parse_args()
    return {"publish": cmd_publish, "decisions": cmd_decisions, "reports": cmd_decisions, "hold": cmd_hold}[a.command](a)


if __name__ == "__main__":
    sys.exit(main())
