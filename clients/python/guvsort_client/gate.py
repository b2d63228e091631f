"""``python -m guvsort_client.gate --from iceoryx2|zenoh`` — an example sort-gate driver.

Why: it shows in a few lines what a lab's gate code does with guvsort's output —
subscribe to ``…/decisions``, act on every ``SORT`` verdict, ignore the rest — and how
to tell a healthy feed from a broken one (refused messages, gaps in ``event_index``).
Replace :func:`trigger` with the call that fires the lab's actuator.

Prints one line per SORT decision::

    SORT measurement=1 event=17 class=1 posterior=0.97 ln_k=-2.81 latency_us=84

and at exit (Ctrl-C, ``--count`` decisions, or ``--idle`` seconds without one) a summary
(``--json``: one JSON object): decisions by verdict and reason, sorted events, gaps in
``event_index`` (decisions lost on the way or never sent), refused messages (another
protocol version), and the latest population report.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from typing import Any, Dict, List, Optional

from . import wire
from ._cli import Ports, add_transport_args


def trigger(d: wire.SortDecision) -> None:
    """Fire the gate for decision ``d``. The example prints; a lab calls its actuator."""
    dd = wire.decision_to_dict(d)
    lat = (d.send_ns - d.recv_ns) / 1000.0 if d.send_ns >= d.recv_ns else None

    def fmt(v, spec):
        return "-" if v is None else format(v, spec)

    print(
        f"SORT measurement={d.measurement_id} event={d.event_index} class={fmt(dd['class'], 'd')} "
        f"posterior={fmt(dd['posterior'], '.2f')} ln_k={fmt(dd['ln_k'], '.2f')} "
        f"latency_us={fmt(lat, '.0f')}",
        flush=True,
    )


class Tally:
    """Counts what a gate saw: verdicts, reasons, sorted events, index gaps."""

    def __init__(self) -> None:
        self.verdicts: Counter = Counter()
        self.reasons: Counter = Counter()
        self.sorted: List[List[int]] = []
        self.gaps = 0
        self.n = 0
        self._last: Dict[int, int] = {}

    def add(self, d: wire.SortDecision) -> None:
        dd = wire.decision_to_dict(d)
        self.n += 1
        self.verdicts[dd["verdict"]] += 1
        self.reasons[dd["reason"]] += 1
        last = self._last.get(d.measurement_id)
        if last is not None and d.event_index > last + 1:
            self.gaps += d.event_index - last - 1
        self._last[d.measurement_id] = max(d.event_index, last if last is not None else d.event_index)
        if d.verdict == wire.Verdict.Sort:
            self.sorted.append([d.measurement_id, d.event_index])


def receive(sub, reports, tally: Tally, count: int, idle: float, on_sort,
            clock=time.monotonic) -> Optional[Any]:
    """The gate's loop: decisions into ``tally`` (``on_sort`` for each SORT), until
    ``count`` decisions (0: no limit) or ``idle`` seconds without one (0: never).
    Returns the latest population report seen.

    Idle is proven only by a wait that began after the timeout had run out and found
    nothing: a process stopped after an empty wait (SIGSTOP, a debugger) resumes past
    the timeout with its buffer full, and reads it first.
    """
    last_report = None
    idle_since = clock()
    while True:
        timed_out = bool(idle) and clock() - idle_since >= idle
        got = sub.wait(0.1)
        for d in got:
            tally.add(d)
            if d.verdict == wire.Verdict.Sort:
                on_sort(d)
        for r in reports.poll():
            last_report = r
        if got:
            idle_since = clock()
        if count and tally.n >= count:
            return last_report
        if timed_out and not got:
            return last_report


def main(argv: Optional[List[str]] = None) -> int:
    p = argparse.ArgumentParser(prog="python -m guvsort_client.gate", description=__doc__.split("\n\n")[0])
    add_transport_args(p, "--from")
    p.add_argument("--count", type=int, default=0, help="exit after this many decisions (0 = no limit)")
    p.add_argument("--idle", type=float, default=0.0,
                   help="exit after this many seconds without a decision (0 = never; Ctrl-C ends)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    args = p.parse_args(argv)
    try:
        ports = Ports(args)
        sub = ports.decisions()
        reports = ports.reports()
    except RuntimeError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(f"gate: listening on {args.prefix}/{args.instrument}/decisions "
          f"({args.transport})", file=sys.stderr, flush=True)
    tally = Tally()
    last_report = None
    try:
        last_report = receive(sub, reports, tally, args.count, args.idle, trigger)
    except KeyboardInterrupt:
        pass
    finally:
        for r in reports.poll():
            last_report = r
        ports.close()
    summary: Dict[str, Any] = {
        "decisions": tally.n,
        "verdicts": dict(tally.verdicts),
        "reasons": dict(tally.reasons),
        "sorted": tally.sorted,
        "index_gaps": tally.gaps,
        "refused": sub.refusals[:20],
        "n_refused": len(sub.refusals),
        "last_report": wire.report_to_dict(last_report) if last_report is not None else None,
    }
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"gate summary: {tally.n} decisions, {len(tally.sorted)} sorted, {tally.gaps} missing by index, "
              f"{len(sub.refusals)} refused")
        print("  verdicts: " + ", ".join(f"{k} {v}" for k, v in sorted(tally.verdicts.items())))
        print("  reasons:  " + ", ".join(f"{k} {v}" for k, v in sorted(tally.reasons.items())))
        for r in sub.refusals[:5]:
            print(f"  refused: {r}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
