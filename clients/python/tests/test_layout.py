"""Every ctypes mirror in ``guvsort_client.wire`` has the byte layout of the Rust type.

Why: iceoryx2 would connect a mirror with the right size and alignment even if its
fields were shuffled, and zenoh carries raw bytes — only this test notices a drift.
The reference is ``guvsort proto --layout --json`` (computed from the Rust definitions
with ``offset_of!``): read from the file named by ``GUVSORT_LAYOUT_JSON`` (what
``tests/python_layout.rs`` provides), otherwise from running the binary given by
``GUVSORT_BIN`` (default: ``cargo run -q -- proto --layout --json`` in the repository).
Sizes, alignments, type names, every field's name, order, offset, size and element type,
the enum codes, flag bits and constants are compared.
"""

import ctypes
import json
import os
import pathlib
import subprocess

import pytest

from guvsort_client import wire

REPO = pathlib.Path(__file__).resolve().parents[3]


def _load_layout():
    path = os.environ.get("GUVSORT_LAYOUT_JSON")
    if path:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    binary = os.environ.get("GUVSORT_BIN")
    cmd = [binary] if binary else ["cargo", "run", "-q", "--"]
    cmd += ["proto", "--layout", "--json"]
    try:
        out = subprocess.run(cmd, cwd=REPO, check=True, capture_output=True, timeout=600)
    except (OSError, subprocess.SubprocessError) as e:
        pytest.fail(
            f"no layout reference: set GUVSORT_LAYOUT_JSON to the output of "
            f"`guvsort proto --layout --json` (running {cmd} failed: {e})"
        )
    return json.loads(out.stdout)


LAYOUT = _load_layout()
TYPES = {t["name"]: t for t in LAYOUT["types"]}

_SCALARS = {
    ctypes.c_uint8: "u8",
    ctypes.c_int8: "i8",
    ctypes.c_uint16: "u16",
    ctypes.c_int16: "i16",
    ctypes.c_uint32: "u32",
    ctypes.c_int32: "i32",
    ctypes.c_uint64: "u64",
    ctypes.c_int64: "i64",
    ctypes.c_float: "f32",
    ctypes.c_double: "f64",
}


# Python spellings of Rust field names that are Python keywords.
PY_FIELD = {"class": "class_"}


def rust_type(ct):
    """The Rust layout spelling of a ctypes field type: ``u16``, ``[u8; 32]``, ``PointU16``."""
    for c, name in _SCALARS.items():
        if ct is c:
            return name
    if issubclass(ct, ctypes.Array):
        return f"[{rust_type(ct._type_)}; {ct._length_}]"
    if issubclass(ct, ctypes.Structure):
        return ct.__name__
    raise AssertionError(f"unmapped ctypes type {ct!r}")


def test_every_rust_type_has_a_mirror_and_no_extra():
    assert [t.__name__ for t in wire.WIRE_TYPES] == [t["name"] for t in LAYOUT["types"]]


@pytest.mark.parametrize("cls", wire.WIRE_TYPES, ids=lambda c: c.__name__)
def test_size_alignment_type_name(cls):
    ref = TYPES[cls.__name__]
    assert ctypes.sizeof(cls) == ref["size"]
    assert ctypes.alignment(cls) == ref["align"]
    assert cls.type_name() == ref["type_name"]
    # iceoryx2's Python binding takes the name from type_name(): check what it will use.
    try:
        import iceoryx2
    except ImportError:
        return
    assert iceoryx2.get_type_name(cls) == ref["type_name"]


@pytest.mark.parametrize("cls", wire.WIRE_TYPES, ids=lambda c: c.__name__)
def test_fields(cls):
    ref = TYPES[cls.__name__]["fields"]
    assert [f[0] for f in cls._fields_] == [PY_FIELD.get(f["name"], f["name"]) for f in ref], "field names / order"
    for (name, ct), rf in zip(cls._fields_, ref):
        desc = getattr(cls, name)
        got = (desc.offset, desc.size, rust_type(ct))
        assert got == (rf["offset"], rf["size"], rf["type"]), f"{cls.__name__}.{name}"


def test_enums_match_both_ways():
    assert set(LAYOUT["enums"]) == set(wire.ENUMS)
    for name, codes in LAYOUT["enums"].items():
        py = {m.name: int(m) for m in wire.ENUMS[name]}
        assert py == codes, name


def test_flags_match_both_ways():
    assert set(LAYOUT["flags"]) == set(wire.FLAGS)
    for name, bits in LAYOUT["flags"].items():
        py = {m.name: int(m) for m in wire.FLAGS[name]}
        assert py == bits, name


def test_constants():
    assert wire.PROTO_VERSION == LAYOUT["proto_version"]
    assert wire.MAX_POINTS == LAYOUT["max_points"]
    assert wire.MAX_CLASSES == LAYOUT["max_classes"]
    assert wire.MAX_REASONS == LAYOUT["max_reasons"]
    assert wire.MAX_DROP_REASONS == LAYOUT["max_drop_reasons"]
    assert wire.INSTRUMENT_ID_LEN == LAYOUT["instrument_id_len"]


@pytest.mark.parametrize("cls", wire.MESSAGE_TYPES, ids=lambda c: c.__name__)
def test_version_field_first(cls):
    # Receivers check the version before anything else; it must be the u16 at 0.
    f = TYPES[cls.__name__]["fields"][0]
    assert (f["name"], f["offset"], f["type"]) == ("version", 0, "u16")


def test_service_names_follow_the_rust_patterns():
    svc = LAYOUT["services"]
    assert wire.DEFAULT_PREFIX == svc["default_prefix"]
    n = wire.ServiceNames("inst-1", prefix="lab/guvsort")
    for kind in ("events", "measurements", "decisions", "population", "measurement_status"):
        want = svc[kind].format(prefix="lab/guvsort", instrument="inst-1")
        assert getattr(n, kind) == want, kind


def test_iceoryx2_settings_equal_the_rust_side():
    # A client asking for other settings than the sorter is refused (IncompatibleQos).
    from guvsort_client import qos

    ref = LAYOUT.get("iceoryx2_qos")
    assert ref is not None, "guvsort was built without the iceoryx2 feature"
    assert set(ref) == set(qos.BY_SERVICE)
    for kind, q in qos.BY_SERVICE.items():
        got = {"history": q.history, "buffer": q.buffer, "safe_overflow": q.safe_overflow,
               "max_subscribers": q.max_subscribers, "max_publishers": q.max_publishers,
               "max_nodes": q.max_nodes}
        assert got == ref[kind], kind
    # The wake-up (event) service an acquisition notifies, and the event id.
    ev = LAYOUT["iceoryx2_event"]
    assert set(ev) == set(qos.EVENT_SERVICES)
    for kind, q in qos.EVENT_SERVICES.items():
        got = {"max_notifiers": q.max_notifiers, "max_listeners": q.max_listeners,
               "max_nodes": q.max_nodes, "event_id_max_value": q.event_id_max_value,
               "notify_event_id": q.notify_event_id}
        assert got == ev[kind], kind


def test_every_field_has_a_meaning_and_every_code_one_too():
    # What a client writer reads instead of the Rust source.
    for t in LAYOUT["types"]:
        for f in t["fields"]:
            assert f["meaning"], f"{t['name']}.{f['name']}"
    for kind in ("enums", "flags"):
        for name, values in LAYOUT[kind].items():
            assert set(LAYOUT["meanings"][kind][name]) == set(values), name


def test_report_to_dict_says_none_where_rust_says_null():
    # NO_K_RUNNING: k_running is absent (0.0 on the wire), not 0.0 N/m.
    r = wire.PopulationReport()
    r.version = wire.PROTO_VERSION
    r.n_classes = 1
    r.classes[0].flags = wire.ClassFlags.VALID | wire.ClassFlags.NO_K_RUNNING
    assert wire.report_to_dict(r)["classes"][0]["k_running"] is None
