"""``python -m guvsort_client.replay FILE.rtdc --to iceoryx2|zenoh`` — publish a recorded
measurement exactly as acquisition software would, then report what the sorter decided.

Why: it is the reference for a lab's own acquisition hook (the same calls in the same
order) and a way to check a running ``guvsort serve`` with real data from Python.

Order of things (what the sorter expects):

1. Subscribe to decisions and reports first, so that no answer is missed.
2. Open the event publisher and wait (bounded, ``--wait-sorter``) until a sorter is
   subscribed; zenoh would drop anything put earlier, iceoryx2 keeps no event history.
3. Publish ``MeasurementInfo`` (from the file's root attributes ``imaging:pixel size``,
   ``setup:flow rate``, ``setup:channel width``, ``setup:medium``, ``setup:temperature``,
   ``imaging:roi size x/y``; a missing temperature or viscosity travels as NaN).
4. Publish every ``events/contour/<i>`` as a ``ContourEvent``: ``event_index`` counts from
   0, ``timestamp_ns`` is this process's monotonic clock at publication (strictly
   increasing), ``frame`` comes from ``events/frame`` when present. ``--rate`` paces the
   events (default 500 Hz; 0 = as fast as possible — on iceoryx2 a sorter that falls
   more than 128 events behind then loses the oldest). ``--window N`` keeps at most N
   events without a decision in flight (flow control for offline replays: nothing is
   lost however slow the sorter is; N below the events buffer of 128).
5. Collect decisions until every event has one or nothing arrived for ``--timeout``
   seconds, then print a summary (``--json``: one JSON object).

Exit codes: 0 every event was decided; 1 transport failure; 2 usage; 3 bad input file;
4 some decisions missing (the summary says which).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections import Counter
from typing import Any, Dict, List, Optional

from . import wire
from ._cli import Ports, add_transport_args

_MEDIA = {
    "cellcarrier": wire.MediumCode.CellCarrier, "0.49%": wire.MediumCode.CellCarrier,
    "cellcarrierb": wire.MediumCode.CellCarrierB, "0.59%": wire.MediumCode.CellCarrierB,
    "0.83%": wire.MediumCode.Mc083, "water": wire.MediumCode.Water,
}


class BadInput(Exception):
    """The file cannot be replayed; the message names file and attribute."""


def medium_code(name: Optional[str]) -> wire.MediumCode:
    """The MediumCode for a ``setup:medium`` string (the names the Rust side accepts);
    Unknown for anything else — the sorter then needs a viscosity."""
    if name is None:
        return wire.MediumCode.Unknown
    key = "".join(c for c in name.strip().lower() if not c.isspace() and c not in "-_")
    return _MEDIA.get(key, wire.MediumCode.Unknown)


def _attr(f, key: str, path: str, required: bool) -> Any:
    v = f.attrs.get(key)
    if v is None and required:
        raise BadInput(f"{path}: root attribute {key!r} is missing")
    if isinstance(v, bytes):
        v = v.decode("utf-8", "replace")
    return v


def read_measurement(path: str, measurement_id: int, instrument: str):
    """(MeasurementInfo, list of (N, 2) contours, list of frames) from an .rtdc file."""
    try:
        # Registers the Zstd filter (32015) with h5py: Shape-In, dclab and
        # `guvsort simulate` write Zstd-compressed datasets, which h5py alone cannot read.
        import hdf5plugin  # noqa: F401
    except ImportError:
        pass
    import h5py
    import numpy as np

    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise BadInput(f"{path}: cannot open as HDF5 (.rtdc): {e}") from e
    with f:
        pixel = float(_attr(f, "imaging:pixel size", path, True))
        flow = float(_attr(f, "setup:flow rate", path, True))
        width = float(_attr(f, "setup:channel width", path, True))
        temp = _attr(f, "setup:temperature", path, False)
        visc = _attr(f, "setup:viscosity", path, False)
        medium = _attr(f, "setup:medium", path, False)
        roi_x = _attr(f, "imaging:roi size x", path, False)
        roi_y = _attr(f, "imaging:roi size y", path, False)
        m = wire.measurement_info(
            measurement_id, pixel, flow, width,
            temperature_c=float(temp) if temp is not None else math.nan,
            viscosity_mpa_s=float(visc) if visc is not None else math.nan,
            medium=medium_code(medium),
            roi_width=int(roi_x or 0), roi_height=int(roi_y or 0),
            instrument_id=instrument[: wire.INSTRUMENT_ID_LEN],
        )
        if "events" not in f or "contour" not in f["events"]:
            raise BadInput(
                f"{path}: no events/contour (masks only); this replay needs stored contours "
                "(guvsort itself traces masks when it reads a file)"
            )
        group = f["events/contour"]
        n = len(group)
        contours: List[Any] = []
        for i in range(n):
            key = str(i)
            if key not in group:
                raise BadInput(f"{path}: events/contour/{i} missing (contours must be numbered 0..{n - 1})")
            c = np.asarray(group[key][()])
            if c.ndim != 2 or c.shape[1] != 2:
                raise BadInput(f"{path}: events/contour/{i} has shape {c.shape}, expected (N, 2)")
            contours.append(c)
        frames = [int(x) for x in f["events/frame"][:n]] if "frame" in f["events"] else list(range(n))
    return m, contours, frames


def replay(args: argparse.Namespace) -> Dict[str, Any]:
    m, contours, frames = read_measurement(args.file, args.measurement_id, args.instrument)
    ports = Ports(args)
    try:
        decisions_sub = ports.decisions()
        reports_sub = ports.reports()
        status_sub = ports.statuses()
        pub = ports.events()
        ports.wait_for_sorter(pub, args.wait_sorter)
        if ports.transport == "zenoh":
            # The decision publisher must know us before the first answer is put.
            deadline = time.monotonic() + args.wait_sorter
            while ports.session.peers() == 0 and time.monotonic() < deadline:
                time.sleep(0.01)

        decided: Dict[int, wire.SortDecision] = {}
        duplicates = 0
        foreign = 0
        rtt_ns: List[int] = []
        reports: List[wire.PopulationReport] = []

        def take(ds) -> None:
            nonlocal duplicates, foreign
            now = time.monotonic_ns()
            for d in ds:
                if d.measurement_id != m.measurement_id:
                    foreign += 1
                elif d.event_index in decided:
                    duplicates += 1
                else:
                    decided[d.event_index] = d
                    rtt_ns.append(now - d.acq_timestamp_ns)

        pub.publish_measurement(m)
        # The sorter answers the measurement: accepted (with the values it uses) or
        # rejected (field and why; its events will come back UNKNOWN_MEASUREMENT).
        status = None
        status_deadline = time.monotonic() + min(args.timeout, 5.0)
        while status is None and time.monotonic() < status_deadline:
            for st in status_sub.wait(0.05):
                if st.measurement_id == m.measurement_id:
                    status = st
        event = wire.ContourEvent()
        period = 1.0 / args.rate if args.rate > 0 else 0.0
        start = time.monotonic()
        last_ts = 0
        refused: List[str] = []
        not_sent = set()
        for i, (c, frame) in enumerate(zip(contours, frames)):
            if period:
                delay = start + i * period - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            ts = max(time.monotonic_ns(), last_ts + 1)
            last_ts = ts
            try:
                wire.contour_event(c, m.measurement_id, i, ts, frame, out=event)
            except wire.TooManyPoints as e:
                refused.append(f"event {i}: {e}")  # never truncated; the index stays a gap
                not_sent.add(i)
                continue
            pub.publish_event(event)
            take(decisions_sub.poll())
            if args.window > 0:
                # Flow control: at most `window` events of this replay without a decision.
                deadline = time.monotonic() + args.timeout
                while (i + 1 - len(refused)) - len(decided) >= args.window and time.monotonic() < deadline:
                    take(decisions_sub.wait(0.01))
        sent = len(contours) - len(refused)
        expected = set(range(len(contours))) - not_sent

        quiet_until = time.monotonic() + args.timeout
        while len(decided) < sent and time.monotonic() < quiet_until:
            got = decisions_sub.wait(0.05)
            if got:
                take(got)
                quiet_until = time.monotonic() + args.timeout
        reports.extend(reports_sub.poll())
    finally:
        ports.close()

    verdicts = Counter(wire.decision_to_dict(d)["verdict"] for d in decided.values())
    reasons = Counter(wire.decision_to_dict(d)["reason"] for d in decided.values())
    rtt_sorted = sorted(rtt_ns)

    def pct(q: float) -> Optional[float]:
        if not rtt_sorted:
            return None
        return rtt_sorted[min(len(rtt_sorted) - 1, int(q * len(rtt_sorted)))] / 1000.0

    missing = sorted(expected - set(decided))
    summary: Dict[str, Any] = {
        "file": args.file,
        "transport": ports.transport,
        "events_in_file": len(contours),
        "events_sent": sent,
        "events_not_sent": refused,
        "decisions": len(decided),
        "missing": missing[:50],
        "n_missing": len(missing),
        "duplicates": duplicates,
        "other_measurement": foreign,
        "refused_decisions": decisions_sub.refusals[:20],
        "verdicts": dict(verdicts),
        "reasons": dict(reasons),
        "sorted_event_indices": sorted(i for i, d in decided.items() if d.verdict == wire.Verdict.Sort),
        "round_trip_us": {"p50": pct(0.5), "p99": pct(0.99), "max": pct(1.0)},
        "last_report": wire.report_to_dict(reports[-1]) if reports else None,
        "measurement_status": wire.status_to_dict(status) if status is not None else None,
    }
    if args.per_event:
        summary["per_event"] = [
            {k: v for k, v in wire.decision_to_dict(decided[i]).items() if k in ("event_index", "verdict", "reason", "class")}
            for i in sorted(decided)
        ]
    return summary


def print_summary(s: Dict[str, Any]) -> None:
    st = s.get("measurement_status")
    if st is None:
        print("measurement: no measurement status came from the sorter")
    else:
        field = "" if st["field"] == "NONE" else f" (field {st['field']})"
        print(f"measurement {st['measurement_id']}: {st['state']}{field} - {st['message']}")
    print(f"replayed {s['events_sent']} of {s['events_in_file']} events from {s['file']} over {s['transport']}")
    for r in s["events_not_sent"]:
        print(f"  not sent: {r}")
    print(f"decisions: {s['decisions']}  missing: {s['n_missing']}  duplicates: {s['duplicates']}")
    if s["missing"]:
        print(f"  missing event indices: {s['missing']}{' ...' if s['n_missing'] > len(s['missing']) else ''}")
    for r in s["refused_decisions"]:
        print(f"  refused: {r}")
    print("verdicts: " + ", ".join(f"{k} {v}" for k, v in sorted(s["verdicts"].items())))
    print("reasons:  " + ", ".join(f"{k} {v}" for k, v in sorted(s["reasons"].items())))
    rt = s["round_trip_us"]
    if rt["p50"] is not None:
        print(f"round trip (publish -> decision received): p50 {rt['p50']:.0f} us, p99 {rt['p99']:.0f} us")


def main(argv: Optional[List[str]] = None) -> int:
    p = argparse.ArgumentParser(prog="python -m guvsort_client.replay", description=__doc__.split("\n\n")[0])
    p.add_argument("file", help=".rtdc measurement with events/contour")
    add_transport_args(p, "--to")
    p.add_argument("--rate", type=float, default=500.0, help="events per second; 0 = unthrottled (default: %(default)s)")
    p.add_argument("--window", type=int, default=0,
                   help="at most this many events without a decision in flight; 0 = no flow control (default: %(default)s)")
    p.add_argument("--per-event", action="store_true",
                   help="with --json: add per_event, the decision (event_index, verdict, reason, class) of every event")
    p.add_argument("--measurement-id", type=int, default=1)
    p.add_argument("--wait-sorter", type=float, default=30.0, help="seconds to wait for a sorter (default: %(default)s)")
    p.add_argument("--timeout", type=float, default=5.0,
                   help="stop collecting after this many seconds without a decision (default: %(default)s)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    args = p.parse_args(argv)
    try:
        s = replay(args)
    except BadInput as e:
        print(f"error: {e}", file=sys.stderr)
        return 3
    except TimeoutError as e:
        print(f"error: no sorter: timed out {e}", file=sys.stderr)
        return 1
    except RuntimeError as e:  # iox / zen TransportError
        print(f"error: {e}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(s))
    else:
        print_summary(s)
    return 0 if s["n_missing"] == 0 else 4


if __name__ == "__main__":
    sys.exit(main())
