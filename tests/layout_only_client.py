"""An acquisition client written from ``guvsort proto --layout --json`` alone.

Why: a lab's acquisition software is written by people who read the layout, not the Rust
source or ``clients/python``. This script imports neither: it builds every message with
``struct`` from the JSON's field list (offsets, types), takes service names, settings,
enum values and flag bits from the JSON, and talks to a running ``guvsort serve`` over
iceoryx2 or zenoh. ``tests/it/python_from_layout.rs`` runs it.

Usage: layout_only_client.py LAYOUT.json iceoryx2|zenoh PREFIX INSTRUMENT N [ENDPOINT]

It publishes one good measurement (id 1) and N events, then one measurement with NaN
temperature and NaN viscosity (id 2, which the sorter must refuse naming
temperature_c) and one event of it. Prints one line per received message:

    STATUS <id> <state name> <field name> <message>
    DECISION <measurement_id> <event_index> <verdict name> <reason name>

and ``END`` when it has seen both statuses and N + 1 decisions (or timed out).
"""

import ctypes
import json
import math
import struct
import sys
import time

LAYOUT = json.load(open(sys.argv[1], encoding="utf-8"))
TRANSPORT, PREFIX, INSTRUMENT, N = sys.argv[2], sys.argv[3], sys.argv[4], int(sys.argv[5])
ENDPOINT = sys.argv[6] if len(sys.argv) > 6 else None
TYPES = {t["name"]: t for t in LAYOUT["types"]}
SCALAR = {"u8": "B", "i8": "b", "u16": "H", "i16": "h", "u32": "I", "i32": "i", "u64": "Q", "i64": "q", "f32": "f", "f64": "d"}


def fmt(ty):
    """struct format of a layout type string: ``u16``, ``[u8; 32]``, ``PointU16``."""
    if ty.startswith("["):
        inner, n = ty[1:-1].rsplit(";", 1)
        return fmt(inner.strip()) * int(n)
    if ty in SCALAR:
        return SCALAR[ty]
    return "".join(fmt(f["type"]) for f in TYPES[ty]["fields"])


def count(ty):
    """Number of struct items a field of this type packs into."""
    return len(fmt(ty))


class Codec:
    """Packs and unpacks one wire type as a dict of fields (arrays as flat lists)."""

    def __init__(self, name):
        self.t = TYPES[name]
        self.format = "<" + "".join(fmt(f["type"]) for f in self.t["fields"])
        assert struct.calcsize(self.format) == self.t["size"], name
        offset = 0
        for f in self.t["fields"]:
            assert f["offset"] == offset, (name, f["name"])
            offset += struct.calcsize("<" + fmt(f["type"]))

    def pack(self, **values):
        items = []
        for f in self.t["fields"]:
            v = values.get(f["name"], 0)
            n = count(f["type"])
            if n == 1:
                items.append(v)
            else:
                v = list(v) if not isinstance(v, int) else []
                items.extend(v + [0] * (n - len(v)))
        return struct.pack(self.format, *items)

    def unpack(self, data):
        flat = struct.unpack(self.format, bytes(data)[: self.t["size"]])
        out, i = {}, 0
        for f in self.t["fields"]:
            n = count(f["type"])
            out[f["name"]] = flat[i] if n == 1 else list(flat[i : i + n])
            i += n
        return out


INFO, EVENT, DECISION, STATUS = (Codec(n) for n in ("MeasurementInfo", "ContourEvent", "SortDecision", "MeasurementStatus"))
VERSION = LAYOUT["proto_version"]
ENUMS = {name: {v: k for k, v in codes.items()} for name, codes in LAYOUT["enums"].items()}
SERVICES = {k: v.format(prefix=PREFIX, instrument=INSTRUMENT) for k, v in LAYOUT["services"].items() if k != "default_prefix"}
HEADER = LAYOUT["contour_header_len"]


def circle(cx, cy, r):
    pts = []
    for i in range(360):
        p = (round(cx + r * math.cos(math.radians(i))), round(cy + r * math.sin(math.radians(i))))
        if not pts or (p != pts[-1] and p != pts[0]):
            pts.append(p)
    return pts


def info(mid, temperature, viscosity):
    medium = LAYOUT["enums"]["MediumCode"]["CellCarrierB"]
    iid = list(INSTRUMENT.encode("ascii"))
    return INFO.pack(version=VERSION, medium=medium, measurement_id=mid, pixel_size_um=0.34, flow_rate_ul_s=0.08,
                     channel_width_um=20.0, temperature_c=temperature, viscosity_mpa_s=viscosity, roi_width=250,
                     roi_height=80, instrument_id=iid)


def event(mid, index, k):
    pts = circle(120 + (k % 7), 40, 18 + (k % 5))
    flat = [c for p in pts for c in p]
    whole = EVENT.pack(version=VERSION, measurement_id=mid, event_index=index, timestamp_ns=time.monotonic_ns(),
                       frame=index, n_points=len(pts), points=flat)
    # zenoh takes the header and the used points only; iceoryx2 the whole struct.
    return whole[: HEADER + 4 * len(pts)] if TRANSPORT == "zenoh" else whole


def blob(type_name, size, align):
    """A ctypes carrier for iceoryx2 (which matches type name, size and alignment only)."""
    word = {8: ctypes.c_uint64, 4: ctypes.c_uint32, 2: ctypes.c_uint16, 1: ctypes.c_uint8}[align]
    return type("Blob", (ctypes.Structure,), {"_fields_": [("b", word * (size // align))], "type_name": classmethod(lambda cls: type_name)})


def qos(builder, kind):
    q = LAYOUT["iceoryx2_qos"][kind]
    return (builder.history_size(q["history"]).subscriber_max_buffer_size(q["buffer"]).enable_safe_overflow(q["safe_overflow"])
            .max_subscribers(q["max_subscribers"]).max_publishers(q["max_publishers"]).max_nodes(q["max_nodes"]))


def main():
    out = []
    if TRANSPORT == "iceoryx2":
        import iceoryx2 as iox

        iox.set_log_level_from_env_or(iox.LogLevel.Error)
        node = iox.NodeBuilder.new().signal_handling_mode(iox.SignalHandlingMode.Disabled).create(iox.ServiceType.Ipc)
        blobs = {n: blob(TYPES[n]["type_name"], TYPES[n]["size"], TYPES[n]["align"]) for n in TYPES}

        def service(kind, tname):
            return qos(node.service_builder(iox.ServiceName.new(SERVICES[kind])).publish_subscribe(blobs[tname]), kind).open_or_create()

        ev_svc, mi_svc = service("events", "ContourEvent"), service("measurements", "MeasurementInfo")
        st_sub = service("measurement_status", "MeasurementStatus").subscriber_builder().buffer_size(LAYOUT["iceoryx2_qos"]["measurement_status"]["buffer"]).create()
        de_sub = service("decisions", "SortDecision").subscriber_builder().buffer_size(LAYOUT["iceoryx2_qos"]["decisions"]["buffer"]).create()
        e = LAYOUT["iceoryx2_event"]["events_notify"]
        notify_svc = (node.service_builder(iox.ServiceName.new(SERVICES["events"])).event().max_notifiers(e["max_notifiers"])
                      .max_listeners(e["max_listeners"]).max_nodes(e["max_nodes"]).event_id_max_value(e["event_id_max_value"]).open_or_create())
        notifier = notify_svc.notifier_builder().default_event_id(iox.EventId.new(e["notify_event_id"])).create()
        ev_pub, mi_pub = ev_svc.publisher_builder().create(), mi_svc.publisher_builder().create()
        deadline = time.monotonic() + 20
        while ev_svc.dynamic_config.number_of_subscribers < 1 and time.monotonic() < deadline:
            time.sleep(0.01)

        def send(pub, codec_name, data):
            pub.send_copy(blobs[codec_name].from_buffer_copy(data))
            notifier.notify()

        def receive(sub, size):
            got = []
            while True:
                s = sub.receive()
                if s is None:
                    return got
                got.append(ctypes.string_at(s.payload_ptr, size))
                s.delete()

        send_info = lambda d: send(mi_pub, "MeasurementInfo", d)  # noqa: E731
        send_event = lambda d: (mi_pub.update_connections(), send(ev_pub, "ContourEvent", d))  # noqa: E731
        poll_status = lambda: receive(st_sub, STATUS.t["size"])  # noqa: E731
        poll_decisions = lambda: receive(de_sub, DECISION.t["size"])  # noqa: E731
    else:
        import queue

        import zenoh

        c = zenoh.Config()
        c.insert_json5("mode", '"peer"')
        c.insert_json5("connect/endpoints", json.dumps([ENDPOINT]))
        c.insert_json5("scouting/multicast/enabled", "false")
        c.insert_json5("scouting/gossip/enabled", "false")
        session = zenoh.open(c)
        specs = {s["kind"]: s for s in LAYOUT["service_specs"]}

        def publisher(kind):
            z = specs[kind]["zenoh"]
            cc = zenoh.CongestionControl.BLOCK if z["congestion_control"] == "block" else zenoh.CongestionControl.DROP
            prio = {"data": zenoh.Priority.DATA, "data_high": zenoh.Priority.DATA_HIGH, "real_time": zenoh.Priority.REAL_TIME}[z["priority"]]
            return session.declare_publisher(SERVICES[kind], congestion_control=cc, priority=prio, express=z["express"])

        qs = {k: queue.Queue() for k in ("measurement_status", "decisions")}
        subs = [session.declare_subscriber(SERVICES[k], (lambda q: lambda s: q.put(s.payload.to_bytes()))(q)) for k, q in qs.items()]
        ev_pub, mi_pub = publisher("events"), publisher("measurements")
        deadline = time.monotonic() + 20
        while not (ev_pub.matching_status.matching and mi_pub.matching_status.matching) and time.monotonic() < deadline:
            time.sleep(0.01)

        def drain(q):
            got = []
            while not q.empty():
                got.append(q.get_nowait())
            return got

        send_info = mi_pub.put
        send_event = ev_pub.put
        poll_status = lambda: drain(qs["measurement_status"])  # noqa: E731
        poll_decisions = lambda: drain(qs["decisions"])  # noqa: E731
        out.append(subs)

    statuses, decisions = [], []

    def collect(until, timeout):
        end = time.monotonic() + timeout
        while not until() and time.monotonic() < end:
            for b in poll_status():
                s = STATUS.unpack(b)
                msg = bytes(s["message"]).split(b"\0", 1)[0].decode("utf-8", "replace")
                statuses.append(s)
                print("STATUS", s["measurement_id"], ENUMS["MeasurementState"][s["state"]], ENUMS["MeasurementField"][s["field"]], msg, flush=True)
            for b in poll_decisions():
                d = DECISION.unpack(b)
                decisions.append(d)
                print("DECISION", d["measurement_id"], d["event_index"], ENUMS["Verdict"][d["verdict"]], ENUMS["ReasonCode"][d["reason"]], flush=True)
            time.sleep(0.001)

    send_info(info(1, 23.7, float("nan")))
    collect(lambda: len(statuses) >= 1, 10)
    for i in range(N):
        send_event(event(1, 1000 + i, i))
        time.sleep(0.002)
    send_info(info(2, float("nan"), float("nan")))
    collect(lambda: len(statuses) >= 2, 10)
    send_event(event(2, 0, 0))
    collect(lambda: len(decisions) >= N + 1, 20)
    print("END", flush=True)


main()
