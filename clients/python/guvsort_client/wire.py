"""ctypes mirrors of guvsort's wire types (crate ``guvsort-proto``), byte for byte.

Why ctypes: the same Structure is the iceoryx2 payload (iceoryx2's Python binding
shares it through shared memory) and, via ``bytes(obj)``, the zenoh payload. No Rust
needed in a lab's acquisition or gate process.

What keeps these mirrors honest:

* iceoryx2 matches a payload only by **type name, size and alignment**, never by
  fields. Every Structure has a ``type_name()`` classmethod returning the exact,
  versioned Rust type name (``guvsort.ContourEvent.v2``), and every message starts with a
  ``version`` field. ``tests/test_layout.py`` checks every size, alignment, offset and
  element type against ``guvsort proto --layout --json``.
* Receiving always goes through :func:`decode` (or :func:`validate` for an object that
  came from shared memory): a wrong length, a wrong ``version`` or a count beyond its
  array is refused with :class:`WireError`, never misread.
* Field names are the Rust ones, except ``SortDecision.class_`` (``class`` is a Python
  keyword; the C header spells it the same way). Names do not travel, offsets do.
* Integer fields use the fixed-width ctypes (``c_uint8`` for ``u8``, never ``c_byte``,
  which is signed); padding fields are explicit and stay zero.

Little-endian hosts only (x86-64, aarch64), like the Rust side; importing on a
big-endian host fails instead of producing swapped bytes.
"""

from __future__ import annotations

import ctypes
import enum
import math
import sys
from ctypes import (
    c_double,
    c_float,
    c_int8,
    c_uint8,
    c_uint16,
    c_uint32,
    c_uint64,
)
from typing import Any, Dict, Optional, Sequence, Type, TypeVar

if sys.byteorder != "little":  # pragma: no cover - no such host in use
    raise ImportError("guvsort wire types are little-endian; this host is big-endian")

PROTO_VERSION = 2
"""Version of the wire layout; the first field of every message."""
MAX_POINTS = 4096
"""Capacity of ``ContourEvent.points``."""
MAX_CLASSES = 8
"""Capacity of ``PopulationReport.classes``."""
MAX_REASONS = 32
"""Slots of ``PopulationReport.decisions`` (indexed by :class:`ReasonCode`)."""
MAX_DROP_REASONS = 8
"""Slots of ``PopulationReport.drops`` (indexed by :class:`DropReason`)."""
INSTRUMENT_ID_LEN = 32
"""Length of ``MeasurementInfo.instrument_id`` (ASCII, NUL-padded)."""
STATUS_MESSAGE_LEN = 184
"""Length of ``MeasurementStatus.message`` (UTF-8, NUL-padded)."""
CONTOUR_HEADER_LEN = 40
"""Bytes of a ContourEvent before ``points``: a trimmed zenoh payload is this plus 4 per point."""
DEFAULT_PREFIX = "guvsort"
"""Default service-name prefix."""


# ---------------------------------------------------------------------------------------
# Codes (travel as plain integers; unknown values are possible from newer senders)
# ---------------------------------------------------------------------------------------


class ReasonCode(enum.IntEnum):
    """``SortDecision.reason`` (u16); indexes ``PopulationReport.decisions``."""

    SORT = 0
    NOT_TARGET = 1
    LOW_CONFIDENCE = 2
    WARMUP = 3
    REJECT_POROSITY = 4
    REJECT_AREA = 5
    REJECT_DEFORM = 6
    REJECT_CONTOUR = 7
    OUTSIDE_LAW_RANGE = 8
    STIFF_CENSORED = 9
    UNKNOWN_MEASUREMENT = 10
    DEADLINE = 11
    REJECT_TOO_MANY_POINTS = 12
    REJECT_VERSION = 13
    DUPLICATE_INDEX = 14


class DropReason(enum.IntEnum):
    """Index into ``PopulationReport.drops``."""

    QUEUE_FULL = 0
    TRANSPORT_ERROR = 1
    SHUTDOWN = 2
    SEQUENCE_GAP = 3
    MALFORMED = 4
    RECEIVER_FULL = 5


class Verdict(enum.IntEnum):
    """``SortDecision.verdict`` (u8)."""

    NoSort = 0
    Sort = 1
    Reject = 2


class MediumCode(enum.IntEnum):
    """``MeasurementInfo.medium`` (u8)."""

    Unknown = 0
    CellCarrier = 1
    CellCarrierB = 2
    Mc083 = 3
    Water = 4


class MeasurementState(enum.IntEnum):
    """``MeasurementStatus.state`` (u8)."""

    ACCEPTED = 0
    REJECTED = 1


class MeasurementField(enum.IntEnum):
    """``MeasurementStatus.field`` (u8): the MeasurementInfo field a rejection is about."""

    NONE = 0
    VERSION = 1
    PIXEL_SIZE_UM = 2
    FLOW_RATE_UL_S = 3
    CHANNEL_WIDTH_UM = 4
    MEDIUM = 5
    TEMPERATURE_C = 6
    VISCOSITY_MPA_S = 7


class DecisionFlags(enum.IntFlag):
    """``SortDecision.flags``: a number is meaningful only if its bit is set."""

    HAS_LN_K = 1 << 0
    HAS_DEFORM = 1 << 1
    HAS_AREA = 1 << 2
    HAS_POSTERIOR = 1 << 3
    LAW_OUTSIDE_RANGE = 1 << 8
    LAW_STIFF_CENSORED = 1 << 9


class ClassFlags(enum.IntFlag):
    """``ClassStats.flags``."""

    VALID = 1 << 0
    CI_LO_UNBOUNDED = 1 << 1
    CI_HI_UNBOUNDED = 1 << 2
    NO_DIRECT_MEDIAN = 1 << 3
    NO_K_RUNNING = 1 << 4


class ContourEventFlags(enum.IntFlag):
    """``ContourEvent.flags``: no bits are defined; send 0."""


class MeasurementFields(enum.IntFlag):
    """``MeasurementStatus.overridden``/``defaulted`` and the report's copies."""

    PIXEL_SIZE_UM = 1 << 0
    FLOW_RATE_UL_S = 1 << 1
    CHANNEL_WIDTH_UM = 1 << 2
    MEDIUM = 1 << 3
    TEMPERATURE_C = 1 << 4
    VISCOSITY_MPA_S = 1 << 5


class StatusFlags(enum.IntFlag):
    """``MeasurementStatus.flags``."""

    HAS_TEMPERATURE = 1 << 0
    VISCOSITY_FROM_MEDIUM = 1 << 1
    VISCOSITY_EXTRAPOLATED = 1 << 2


ENUMS: Dict[str, Type[enum.IntEnum]] = {
    "ReasonCode": ReasonCode,
    "DropReason": DropReason,
    "Verdict": Verdict,
    "MediumCode": MediumCode,
    "MeasurementState": MeasurementState,
    "MeasurementField": MeasurementField,
}
FLAGS: Dict[str, Type[enum.IntFlag]] = {
    "decision_flags": DecisionFlags,
    "class_flags": ClassFlags,
    "contour_event_flags": ContourEventFlags,
    "measurement_fields": MeasurementFields,
    "status_flags": StatusFlags,
}


def _code_name(enum_type: Type[enum.IntEnum], value: int) -> str:
    try:
        return enum_type(value).name
    except ValueError:
        return f"CODE_{value}"


# ---------------------------------------------------------------------------------------
# Types
# ---------------------------------------------------------------------------------------


class PointU16(ctypes.Structure):
    """One contour point, pixel coordinates in the ROI."""

    _fields_ = [("x", c_uint16), ("y", c_uint16)]

    @classmethod
    def type_name(cls) -> str:
        return "guvsort.PointU16.v2"


class MeasurementInfo(ctypes.Structure):
    """Once per measurement and on change; acquisition -> sorter."""

    _fields_ = [
        ("version", c_uint16),
        ("medium", c_uint8),
        ("_pad0", c_uint8),
        ("measurement_id", c_uint32),
        ("pixel_size_um", c_double),
        ("flow_rate_ul_s", c_double),
        ("channel_width_um", c_double),
        ("temperature_c", c_double),
        ("viscosity_mpa_s", c_double),
        ("roi_width", c_uint16),
        ("roi_height", c_uint16),
        ("_pad1", c_uint32),
        ("instrument_id", c_uint8 * INSTRUMENT_ID_LEN),
    ]

    @classmethod
    def type_name(cls) -> str:
        return "guvsort.MeasurementInfo.v2"


class ContourEvent(ctypes.Structure):
    """One traced vesicle contour (16 424 bytes); acquisition -> sorter."""

    _fields_ = [
        ("version", c_uint16),
        ("flags", c_uint16),
        ("measurement_id", c_uint32),
        ("event_index", c_uint64),
        ("timestamp_ns", c_uint64),
        ("frame", c_uint64),
        ("n_points", c_uint32),
        ("_pad0", c_uint32),
        ("points", PointU16 * MAX_POINTS),
    ]

    @classmethod
    def type_name(cls) -> str:
        return "guvsort.ContourEvent.v2"


class SortDecision(ctypes.Structure):
    """The sorter's answer for one event; sorter -> gate."""

    _fields_ = [
        ("version", c_uint16),
        ("verdict", c_uint8),
        ("class_", c_int8),  # "class" in Rust; a Python keyword
        ("measurement_id", c_uint32),
        ("event_index", c_uint64),
        ("reason", c_uint16),
        ("_pad0", c_uint16),
        ("flags", c_uint32),
        ("posterior", c_float),
        ("deform_corrected", c_float),
        ("ln_k", c_double),
        ("area_um", c_float),
        ("_pad1", c_uint32),
        ("recv_ns", c_uint64),
        ("send_ns", c_uint64),
        ("acq_timestamp_ns", c_uint64),
    ]

    @classmethod
    def type_name(cls) -> str:
        return "guvsort.SortDecision.v2"


class ClassStats(ctypes.Structure):
    """Statistics of one population class inside a PopulationReport."""

    _fields_ = [
        ("flags", c_uint32),
        ("_pad0", c_uint32),
        ("n", c_uint64),
        ("weight", c_double),
        ("lnk_mean", c_double),
        ("lnk_sd", c_double),
        ("k_running", c_double),
        ("k_ci_lo", c_double),
        ("k_ci_hi", c_double),
        ("k_direct_median", c_double),
    ]

    @classmethod
    def type_name(cls) -> str:
        return "guvsort.ClassStats.v2"


class ModelChange(ctypes.Structure):
    """An adopted mixture-model change (``PopulationReport.last_change``)."""

    _fields_ = [
        ("at_event", c_uint64),
        ("snapshot_events", c_uint32),
        ("old_n", c_uint8),
        ("new_n", c_uint8),
        ("_pad", c_uint8 * 2),
        ("ll_gain_nats", c_double),
        ("old_mean", c_double * MAX_CLASSES),
        ("old_weight", c_double * MAX_CLASSES),
        ("new_mean", c_double * MAX_CLASSES),
        ("new_weight", c_double * MAX_CLASSES),
    ]

    @classmethod
    def type_name(cls) -> str:
        return "guvsort.ModelChange.v2"


class PopulationReport(ctypes.Structure):
    """Running population state and counters; sorter -> monitor."""

    _fields_ = [
        ("version", c_uint16),
        ("n_classes", c_uint8),
        ("_pad0", c_uint8),
        ("measurement_id", c_uint32),
        ("report_index", c_uint64),
        ("time_ns", c_uint64),
        ("events_in", c_uint64),
        ("decisions", c_uint64 * MAX_REASONS),
        ("drops", c_uint64 * MAX_DROP_REASONS),
        ("classes", ClassStats * MAX_CLASSES),
        ("model_changes", c_uint64),
        ("last_change", ModelChange),
        ("measurement_overridden", c_uint32),
        ("measurement_defaulted", c_uint32),
    ]

    @classmethod
    def type_name(cls) -> str:
        return "guvsort.PopulationReport.v2"


class MeasurementStatus(ctypes.Structure):
    """The sorter's answer to each MeasurementInfo; sorter -> acquisition."""

    _fields_ = [
        ("version", c_uint16),
        ("state", c_uint8),
        ("field", c_uint8),
        ("measurement_id", c_uint32),
        ("time_ns", c_uint64),
        ("overridden", c_uint32),
        ("defaulted", c_uint32),
        ("pixel_size_um", c_double),
        ("flow_rate_ul_s", c_double),
        ("channel_width_um", c_double),
        ("temperature_c", c_double),
        ("viscosity_mpa_s", c_double),
        ("flags", c_uint32),
        ("_pad0", c_uint32),
        ("message", c_uint8 * STATUS_MESSAGE_LEN),
    ]

    @classmethod
    def type_name(cls) -> str:
        return "guvsort.MeasurementStatus.v2"


class GateTrigger(ctypes.Structure):
    """One fired sort pulse; gate -> DAQ / FPGA (``<prefix>/<instrument>/triggers``)."""

    _fields_ = [
        ("version", c_uint16),
        ("mode", c_uint8),
        ("class_", c_int8),
        ("measurement_id", c_uint32),
        ("event_index", c_uint64),
        ("acq_timestamp_ns", c_uint64),
        ("target_ns", c_uint64),
        ("fired_ns", c_uint64),
        ("pulse_ns", c_uint32),
        ("_pad0", c_uint32),
    ]

    @classmethod
    def type_name(cls) -> str:
        return "guvsort.GateTrigger.v2"


WIRE_TYPES = (PointU16, MeasurementInfo, ContourEvent, SortDecision, ClassStats, ModelChange, PopulationReport, MeasurementStatus, GateTrigger)
"""Every mirrored type, in the order of ``guvsort_proto::layouts()``."""
MESSAGE_TYPES = (MeasurementInfo, ContourEvent, SortDecision, PopulationReport, MeasurementStatus, GateTrigger)
"""The top-level messages (those with a ``version`` field)."""


# ---------------------------------------------------------------------------------------
# Errors and decoding
# ---------------------------------------------------------------------------------------


class WireError(ValueError):
    """Bytes or a received value are not a valid message of this protocol version."""


class WireLengthError(WireError):
    """The byte count is not the type's size."""


class WireVersionError(WireError):
    """The ``version`` field is not :data:`PROTO_VERSION` (another protocol version)."""

    def __init__(self, type_name: str, got: int):
        super().__init__(
            f"{type_name}: protocol version {got}, this client speaks {PROTO_VERSION}; "
            "refusing to interpret the bytes"
        )
        self.type_name = type_name
        self.got = got


class TooManyPoints(WireError):
    """A contour has more points than a ContourEvent holds (never silently truncated)."""


M = TypeVar("M", bound=ctypes.Structure)


def validate(msg: ctypes.Structure) -> None:
    """Checks what a receiver must check before using a message: the version, and for
    events and reports the used lengths. Raises :class:`WireError`."""
    cls = type(msg)
    name = cls.type_name()
    if msg.version != PROTO_VERSION:
        raise WireVersionError(name, msg.version)
    if isinstance(msg, ContourEvent) and msg.n_points > MAX_POINTS:
        raise TooManyPoints(f"{name}: n_points {msg.n_points} exceeds {MAX_POINTS}")
    if isinstance(msg, PopulationReport) and msg.n_classes > MAX_CLASSES:
        raise WireError(f"{name}: n_classes {msg.n_classes} exceeds {MAX_CLASSES}")


def decode(cls: Type[M], data: Any) -> M:
    """Decodes bytes (``bytes``, ``bytearray``, ``memoryview``) produced by the Rust
    ``Wire::as_bytes`` or by ``bytes(obj)`` into a fresh ``cls`` and validates it.

    Raises :class:`WireLengthError` for a wrong size and :class:`WireVersionError` for
    another protocol version."""
    data = memoryview(data).cast("B")
    size = ctypes.sizeof(cls)
    if data.nbytes != size:
        raise WireLengthError(f"{cls.type_name()}: expected {size} bytes, got {data.nbytes}")
    msg = cls.from_buffer_copy(data)
    validate(msg)
    return msg


def decode_sort_decision(data: Any) -> SortDecision:
    """:func:`decode` for a SortDecision."""
    return decode(SortDecision, data)


def decode_population_report(data: Any) -> PopulationReport:
    """:func:`decode` for a PopulationReport."""
    return decode(PopulationReport, data)


def decode_contour_event(data: Any) -> ContourEvent:
    """:func:`decode` for a ContourEvent."""
    return decode(ContourEvent, data)


def decode_measurement_info(data: Any) -> MeasurementInfo:
    """:func:`decode` for a MeasurementInfo."""
    return decode(MeasurementInfo, data)


def copy_from_address(cls: Type[M], address: int) -> M:
    """A validated copy of the ``cls`` at ``address`` (an iceoryx2 sample's payload):
    the sample can then be released at once and a bad version is refused here."""
    msg = cls.from_buffer_copy(ctypes.string_at(address, ctypes.sizeof(cls)))
    validate(msg)
    return msg


# ---------------------------------------------------------------------------------------
# Building messages
# ---------------------------------------------------------------------------------------


def measurement_info(
    measurement_id: int,
    pixel_size_um: float,
    flow_rate_ul_s: float,
    channel_width_um: float,
    *,
    temperature_c: float = math.nan,
    viscosity_mpa_s: float = math.nan,
    medium: int = MediumCode.Unknown,
    roi_width: int = 0,
    roi_height: int = 0,
    instrument_id: str = "",
) -> MeasurementInfo:
    """A MeasurementInfo; NaN temperature / viscosity mean "unknown" (the sorter then
    computes the viscosity from medium and temperature)."""
    raw = instrument_id.encode("ascii")  # UnicodeEncodeError for non-ASCII
    if len(raw) > INSTRUMENT_ID_LEN or b"\0" in raw:
        raise ValueError(
            f"instrument id {instrument_id!r}: at most {INSTRUMENT_ID_LEN} ASCII bytes, no NUL"
        )
    m = MeasurementInfo()
    m.version = PROTO_VERSION
    m.medium = int(medium)
    m.measurement_id = measurement_id
    m.pixel_size_um = pixel_size_um
    m.flow_rate_ul_s = flow_rate_ul_s
    m.channel_width_um = channel_width_um
    m.temperature_c = temperature_c
    m.viscosity_mpa_s = viscosity_mpa_s
    m.roi_width = roi_width
    m.roi_height = roi_height
    ctypes.memmove(m.instrument_id, raw, len(raw))
    return m


def instrument_id_of(m: MeasurementInfo) -> str:
    """The instrument id up to the first NUL."""
    return bytes(m.instrument_id).split(b"\0", 1)[0].decode("ascii", "replace")


def contour_event(
    points: Any,
    measurement_id: int,
    event_index: int,
    timestamp_ns: int,
    frame: int = 0,
    out: Optional[ContourEvent] = None,
) -> ContourEvent:
    """A ContourEvent from an (N, 2) array-like of pixel coordinates (x, y).

    Coordinates must be integers in 0..65535 (an integer-valued float array is accepted).
    More than :data:`MAX_POINTS` points raise :class:`TooManyPoints`: a contour is never
    truncated. Pass ``out`` to reuse one event (16 KiB) per send; its unused point slots
    are zeroed so that no stale contour travels."""
    import numpy as np

    a = np.asarray(points)
    if a.ndim != 2 or a.shape[1] != 2:
        raise ValueError(f"contour must have shape (N, 2), got {a.shape}")
    n = a.shape[0]
    if n > MAX_POINTS:
        raise TooManyPoints(f"contour has {n} points, more than the {MAX_POINTS} a ContourEvent holds")
    if n:
        if not np.issubdtype(a.dtype, np.integer):
            if not np.all(np.isfinite(a)) or not np.all(a == np.round(a)):
                raise ValueError("contour coordinates must be integer pixel positions")
        if a.min() < 0 or a.max() > 0xFFFF:
            raise ValueError(f"contour coordinates must lie in 0..65535, got {a.min()}..{a.max()}")
    e = out if out is not None else ContourEvent()
    e.version = PROTO_VERSION
    e.flags = 0
    e.measurement_id = measurement_id
    e.event_index = event_index
    e.timestamp_ns = timestamp_ns
    e.frame = frame
    e.n_points = n
    e._pad0 = 0
    base = ctypes.addressof(e) + ContourEvent.points.offset
    if n:
        packed = np.ascontiguousarray(a, dtype="<u2")
        ctypes.memmove(base, packed.ctypes.data, packed.nbytes)
    if out is not None:
        ctypes.memset(base + 4 * n, 0, 4 * (MAX_POINTS - n))
    return e


def event_points(e: ContourEvent) -> Any:
    """The used points of an event as an (n_points, 2) uint16 numpy array (a copy)."""
    import numpy as np

    n = min(e.n_points, MAX_POINTS)
    raw = ctypes.string_at(ctypes.addressof(e) + ContourEvent.points.offset, 4 * n)
    return np.frombuffer(raw, dtype="<u2").reshape(n, 2).copy()


# ---------------------------------------------------------------------------------------
# Readable forms
# ---------------------------------------------------------------------------------------


def decision_to_dict(d: SortDecision) -> Dict[str, Any]:
    """A decision with names for codes and ``None`` for absent numbers."""
    f = d.flags
    return {
        "measurement_id": d.measurement_id,
        "event_index": d.event_index,
        "verdict": _code_name(Verdict, d.verdict),
        "reason": _code_name(ReasonCode, d.reason),
        "class": None if d.class_ < 0 else d.class_,
        "posterior": d.posterior if f & DecisionFlags.HAS_POSTERIOR else None,
        "deform_corrected": d.deform_corrected if f & DecisionFlags.HAS_DEFORM else None,
        "ln_k": d.ln_k if f & DecisionFlags.HAS_LN_K else None,
        "area_um": d.area_um if f & DecisionFlags.HAS_AREA else None,
        "recv_ns": d.recv_ns,
        "send_ns": d.send_ns,
        "acq_timestamp_ns": d.acq_timestamp_ns,
    }


def status_message(st: MeasurementStatus) -> str:
    """The status's message up to the first NUL."""
    raw = bytes(st.message)
    return raw.split(b"\0", 1)[0].decode("utf-8", "replace")


def status_to_dict(st: MeasurementStatus) -> Dict[str, Any]:
    """A measurement status with names for codes and ``None`` for absent numbers."""
    accepted = st.state == MeasurementState.ACCEPTED
    num = lambda v: v if accepted else None  # noqa: E731 - a one-line mapping
    return {
        "measurement_id": st.measurement_id,
        "state": _code_name(MeasurementState, st.state),
        "field": _code_name(MeasurementField, st.field),
        "message": status_message(st),
        "overridden": [m.name for m in MeasurementFields if st.overridden & m],
        "defaulted": [m.name for m in MeasurementFields if st.defaulted & m],
        "pixel_size_um": num(st.pixel_size_um),
        "flow_rate_ul_s": num(st.flow_rate_ul_s),
        "channel_width_um": num(st.channel_width_um),
        "temperature_c": st.temperature_c if st.flags & StatusFlags.HAS_TEMPERATURE else None,
        "viscosity_mpa_s": num(st.viscosity_mpa_s),
    }


def decode_measurement_status(data: Any) -> MeasurementStatus:
    """Decodes and validates a MeasurementStatus."""
    return decode(MeasurementStatus, data)


GATE_MODES = ("purity", "yield", "single")
"""``GateTrigger.mode`` codes, in order."""


def decode_gate_trigger(data: Any) -> GateTrigger:
    """:func:`decode` for a GateTrigger."""
    return decode(GateTrigger, data)


def trigger_to_dict(t: GateTrigger) -> Dict[str, Any]:
    """A trigger with the mode's name and the fire jitter."""
    return {
        "measurement_id": t.measurement_id,
        "event_index": t.event_index,
        "class": t.class_,
        "mode": GATE_MODES[t.mode] if t.mode < len(GATE_MODES) else t.mode,
        "acq_timestamp_ns": t.acq_timestamp_ns,
        "target_ns": t.target_ns,
        "fired_ns": t.fired_ns,
        "jitter_ns": t.fired_ns - t.target_ns,
        "pulse_ns": t.pulse_ns,
    }


def trimmed_event_bytes(e: ContourEvent) -> bytes:
    """The event's header and its ``n_points`` used points (40 + 4 * n bytes): what the
    zenoh payload of an event may be."""
    n = min(e.n_points, MAX_POINTS)
    return ctypes.string_at(ctypes.addressof(e), CONTOUR_HEADER_LEN + 4 * n)


def report_to_dict(r: PopulationReport) -> Dict[str, Any]:
    """A report with reasons by name, zero counters omitted, absent numbers ``None``
    (the same shape as the Rust ``PopulationSummary``)."""
    classes = []
    for i in range(min(r.n_classes, MAX_CLASSES)):
        c = r.classes[i]
        if not c.flags & ClassFlags.VALID:
            continue
        classes.append(
            {
                "class": i,
                "n": c.n,
                "weight": c.weight,
                "lnk_mean": c.lnk_mean,
                "lnk_sd": c.lnk_sd,
                "k_running": None if c.flags & ClassFlags.NO_K_RUNNING else c.k_running,
                "k_ci_lo": None if c.flags & ClassFlags.CI_LO_UNBOUNDED else c.k_ci_lo,
                "k_ci_hi": None if c.flags & ClassFlags.CI_HI_UNBOUNDED else c.k_ci_hi,
                "k_direct_median": None if c.flags & ClassFlags.NO_DIRECT_MEDIAN else c.k_direct_median,
            }
        )
    return {
        "version": r.version,
        "measurement_id": r.measurement_id,
        "report_index": r.report_index,
        "time_ns": r.time_ns,
        "events_in": r.events_in,
        "decisions": [(_code_name(ReasonCode, i), n) for i, n in enumerate(r.decisions) if n],
        "drops": [(_code_name(DropReason, i), n) for i, n in enumerate(r.drops) if n],
        "classes": classes,
        "model_changes": r.model_changes,
        "last_change": _model_change_to_dict(r.last_change) if r.model_changes > 0 else None,
    }


def _model_change_to_dict(c: ModelChange) -> Dict[str, Any]:
    """The valid entries of an adopted model change (the Rust ``ModelChangeSummary``)."""
    o, n = min(c.old_n, MAX_CLASSES), min(c.new_n, MAX_CLASSES)
    return {
        "at_event": c.at_event,
        "snapshot_events": c.snapshot_events,
        "ll_gain_nats": c.ll_gain_nats,
        "old_mean": list(c.old_mean[:o]),
        "old_weight": list(c.old_weight[:o]),
        "new_mean": list(c.new_mean[:n]),
        "new_weight": list(c.new_weight[:n]),
    }


# ---------------------------------------------------------------------------------------
# Service names
# ---------------------------------------------------------------------------------------


def _ok_segment(s: str) -> bool:
    return bool(s) and all(c.isascii() and (c.isalnum() or c in "-_.") for c in s)


class ServiceNames:
    """``<prefix>/<instrument>/{events,measurements,decisions,population}`` — the same
    names as the Rust ``transport::ServiceNames`` (iceoryx2 service names and zenoh key
    expressions). Prefix and instrument: ASCII letters, digits, ``-_.``; the prefix may
    contain ``/`` between non-empty segments."""

    def __init__(self, instrument: str, prefix: str = DEFAULT_PREFIX):
        if not all(_ok_segment(p) for p in prefix.split("/")):
            raise ValueError(
                f"service prefix {prefix!r}: use ASCII letters, digits, '-', '_', '.', "
                "and '/' between non-empty segments"
            )
        if not _ok_segment(instrument):
            raise ValueError(f"instrument id {instrument!r}: use ASCII letters, digits, '-', '_', '.'")
        base = f"{prefix}/{instrument}"
        self.events = f"{base}/events"
        self.measurements = f"{base}/measurements"
        self.decisions = f"{base}/decisions"
        self.population = f"{base}/population"
        self.measurement_status = f"{base}/measurement_status"
        self.triggers = f"{base}/triggers"

    def __repr__(self) -> str:
        return f"ServiceNames(events={self.events!r}, ...)"


__all__ = [
    "PROTO_VERSION", "MAX_POINTS", "MAX_CLASSES", "MAX_REASONS", "MAX_DROP_REASONS",
    "INSTRUMENT_ID_LEN", "STATUS_MESSAGE_LEN", "CONTOUR_HEADER_LEN", "DEFAULT_PREFIX",
    "ReasonCode", "DropReason", "Verdict", "MediumCode", "MeasurementState",
    "MeasurementField", "DecisionFlags", "ClassFlags", "ContourEventFlags",
    "MeasurementFields", "StatusFlags", "PointU16", "MeasurementInfo", "ContourEvent",
    "SortDecision", "ClassStats", "ModelChange", "PopulationReport", "MeasurementStatus",
    "WIRE_TYPES", "status_message", "status_to_dict", "decode_measurement_status",
    "trimmed_event_bytes",
    "MESSAGE_TYPES", "WireError", "WireLengthError", "WireVersionError", "TooManyPoints",
    "validate", "decode", "decode_sort_decision", "decode_population_report",
    "decode_contour_event", "decode_measurement_info", "copy_from_address",
    "measurement_info", "instrument_id_of", "contour_event", "event_points",
    "decision_to_dict", "report_to_dict", "ServiceNames", "GateTrigger", "GATE_MODES",
    "decode_gate_trigger", "trigger_to_dict",
]
