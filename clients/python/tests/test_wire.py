"""Building, encoding and decoding in ``guvsort_client.wire``, without a transport.

Why: a lab's code builds events from numpy arrays and decodes decisions from bytes; the
refusals (too many points, wrong version, wrong length) are what keeps a mismatched
client from misreading, so each is exercised here with real bytes.
"""

import ctypes
import math
import struct

import numpy as np
import pytest

from guvsort_client import wire


def test_event_bytes_are_little_endian_at_the_documented_offsets():
    pts = np.array([[1, 999], [2, 998], [65535, 0]])
    e = wire.contour_event(pts, measurement_id=7, event_index=42, timestamp_ns=10**12, frame=99)
    b = bytes(e)
    assert len(b) == 16424
    assert struct.unpack_from("<HHIQQQI", b, 0) == (wire.PROTO_VERSION, 0, 7, 42, 10**12, 99, 3)
    assert struct.unpack_from("<6H", b, 40) == (1, 999, 2, 998, 65535, 0)
    assert b[52:] == bytes(len(b) - 52)  # unused slots and nothing else non-zero


def test_event_round_trip_and_points():
    pts = np.random.default_rng(1).integers(0, 300, size=(500, 2))
    e = wire.contour_event(pts, 1, 5, 123)
    back = wire.decode_contour_event(bytes(e))
    assert back.n_points == 500
    assert np.array_equal(wire.event_points(back), pts)


def test_too_many_points_is_refused_not_truncated():
    with pytest.raises(wire.TooManyPoints, match="4097 points"):
        wire.contour_event(np.zeros((wire.MAX_POINTS + 1, 2), dtype=int), 1, 0, 0)
    e = wire.contour_event(np.zeros((wire.MAX_POINTS, 2), dtype=int), 1, 0, 0)
    assert e.n_points == wire.MAX_POINTS


def test_bad_coordinates_are_refused():
    for bad in ([[-1, 0]], [[0, 65536]], [[0.5, 1]], [[math.nan, 1]]):
        with pytest.raises(ValueError):
            wire.contour_event(np.array(bad), 1, 0, 0)
    with pytest.raises(ValueError, match="shape"):
        wire.contour_event(np.zeros((3, 3)), 1, 0, 0)


def test_reused_event_does_not_carry_a_stale_contour():
    e = wire.contour_event(np.full((100, 2), 7), 1, 0, 0)
    wire.contour_event(np.full((10, 2), 3), 1, 1, 0, out=e)
    assert e.n_points == 10
    assert bytes(e)[40 + 40:] == bytes(16424 - 80)


def test_decision_decode_and_refusals():
    d = wire.SortDecision()
    d.version = wire.PROTO_VERSION
    d.verdict = wire.Verdict.Sort
    d.class_ = 1
    d.event_index = 17
    d.reason = wire.ReasonCode.SORT
    d.flags = wire.DecisionFlags.HAS_LN_K
    d.ln_k = -2.5
    got = wire.decode_sort_decision(bytes(d))
    assert bytes(got) == bytes(d)
    dd = wire.decision_to_dict(got)
    assert (dd["verdict"], dd["reason"], dd["class"], dd["ln_k"], dd["posterior"]) == ("Sort", "SORT", 1, -2.5, None)

    with pytest.raises(wire.WireLengthError, match="expected 72 bytes, got 71"):
        wire.decode_sort_decision(bytes(d)[:71])
    d.version = 0
    with pytest.raises(wire.WireVersionError, match="protocol version 0"):
        wire.decode_sort_decision(bytes(d))
    d.version = 1  # the previous protocol: refused
    with pytest.raises(wire.WireVersionError, match="protocol version 1"):
        wire.decode_sort_decision(bytes(d))


def test_report_decode_and_summary():
    r = wire.PopulationReport()
    r.version = wire.PROTO_VERSION
    r.n_classes = 2
    r.events_in = 10
    r.decisions[wire.ReasonCode.SORT] = 4
    r.decisions[wire.ReasonCode.WARMUP] = 6
    r.drops[wire.DropReason.SEQUENCE_GAP] = 1
    r.classes[0].flags = wire.ClassFlags.VALID | wire.ClassFlags.CI_HI_UNBOUNDED
    r.classes[0].k_ci_lo = 0.1
    r.classes[0].k_ci_hi = 0.0
    got = wire.report_to_dict(wire.decode_population_report(bytes(r)))
    assert got["decisions"] == [("SORT", 4), ("WARMUP", 6)]
    assert got["drops"] == [("SEQUENCE_GAP", 1)]
    assert [c["class"] for c in got["classes"]] == [0]  # class 1 not VALID
    assert (got["classes"][0]["k_ci_lo"], got["classes"][0]["k_ci_hi"]) == (0.1, None)
    r.n_classes = wire.MAX_CLASSES + 1
    with pytest.raises(wire.WireError, match="n_classes"):
        wire.decode_population_report(bytes(r))


def test_measurement_info():
    m = wire.measurement_info(3, 0.34, 0.04, 20.0, medium=wire.MediumCode.CellCarrierB, instrument_id="acc-7")
    b = bytes(m)
    assert struct.unpack_from("<HBBI", b, 0) == (wire.PROTO_VERSION, 2, 0, 3)
    assert math.isnan(struct.unpack_from("<d", b, 32)[0])
    assert wire.instrument_id_of(wire.decode_measurement_info(b)) == "acc-7"
    with pytest.raises(ValueError):
        wire.measurement_info(3, 0.34, 0.04, 20.0, instrument_id="x" * 33)


def test_service_names_follow_the_rust_scheme():
    n = wire.ServiceNames("acc-7")
    assert (n.events, n.measurements, n.decisions, n.population) == (
        "guvsort/acc-7/events", "guvsort/acc-7/measurements",
        "guvsort/acc-7/decisions", "guvsort/acc-7/population",
    )
    assert wire.ServiceNames("x", prefix="lab/guvsort").events == "lab/guvsort/x/events"
    for p, i in [("guvsort", "a*"), ("guv$", "a"), ("a//b", "x"), ("", "x"), ("g", ""), ("g", "a/b")]:
        with pytest.raises(ValueError):
            wire.ServiceNames(i, prefix=p)
