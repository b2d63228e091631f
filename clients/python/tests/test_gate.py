"""The example gate's receive loop, without a transport.

Why: a gate that stops on ``--idle`` with decisions still in its buffer loses them
silently. The Rust gate did (stop 25: ~950 decisions unread after a SIGSTOP longer than
its idle timeout); this loop had the same rule. A fake subscription and a fake clock
stand in for the ports and the pause.
"""

from guvsort_client import gate, wire


def decision(i, sort=False):
    d = wire.SortDecision()
    d.version = wire.PROTO_VERSION
    d.measurement_id = 1
    d.event_index = i
    d.verdict = wire.Verdict.Sort if sort else wire.Verdict.NoSort
    d.reason = wire.ReasonCode.SORT if sort else wire.ReasonCode.NOT_TARGET
    return d


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


class PausedAfterEmpty:
    """One decision, then an empty wait after which the process is stopped for
    ``pause`` seconds (the clock jumps), then five decisions that queued meanwhile."""

    def __init__(self, clock, pause):
        self.clock, self.pause = clock, pause
        self.batches = [[decision(0)], [], [decision(i, i % 2 == 0) for i in range(1, 6)]]
        self.refusals = []

    def wait(self, _timeout):
        batch = self.batches.pop(0) if self.batches else []
        self.clock.t += 0.1
        if not batch and self.pause:
            self.clock.t += self.pause
            self.pause = 0.0
        return batch


class NoReports:
    def poll(self):
        return []


def test_a_pause_longer_than_the_idle_timeout_reads_the_buffer_first():
    clock = Clock()
    sub = PausedAfterEmpty(clock, pause=4.0)
    tally, sorted_ = gate.Tally(), []
    gate.receive(sub, NoReports(), tally, count=0, idle=3.0, on_sort=sorted_.append, clock=clock)
    assert tally.n == 6, "the decisions waiting after the pause were not read"
    assert [d.event_index for d in sorted_] == [2, 4]
    assert tally.gaps == 0
    # And then idle: it stopped 3 s (30 empty waits) after the last decision.
    assert sub.batches == []
    assert 3.0 <= clock.t - 4.0 - 0.3 <= 3.2


def test_count_stops_without_waiting_for_idle():
    clock = Clock()
    sub = PausedAfterEmpty(clock, pause=0.0)
    tally = gate.Tally()
    gate.receive(sub, NoReports(), tally, count=6, idle=0.0, on_sort=lambda d: None, clock=clock)
    assert tally.n == 6
