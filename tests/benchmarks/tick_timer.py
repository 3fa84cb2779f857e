"""Each tick of a master timed by an observer given to it last, for the benchmarks.

Imports nothing of the project, so that bench_compare.py can load this file by its path into a run of
an earlier commit's tree (whose own benchmarks may differ) and time that tree's ticks the same way.
"""

import time
from contextlib import contextmanager


class TickTimer:
    """An observer that times each tick: from its call at the end of one tick to its call at the end of
    the next (the master calls it last). Keeps (seconds, simulated time at the tick's end) of the ticks
    longer than ``longer_than`` s in ``ticks``; costs about 0.2 us a tick. It reads no unit, so a master
    may still give a unit several steps per call (orchestrator.master, "Steps inside one call")."""

    touches_units = False

    def __init__(self, ticks: list, longer_than: float = 0.0, clock=time.perf_counter):
        self.ticks, self.longer_than, self.clock, self.last = ticks, longer_than, clock, None

    def on_tick(self, master, T):
        now = self.clock()
        if self.last is not None and now - self.last > self.longer_than:
            self.ticks.append((now - self.last, master.time_of(T)))
        self.last = now


@contextmanager
def timed_masters(master_class, longer_than: float = 0.0):
    """Within it, every ``master_class`` made gets a TickTimer last: yields the list they fill."""
    init, ticks = master_class.__init__, []

    def with_timer(m, system, slaves, observers=()):
        init(m, system, slaves, [*observers, TickTimer(ticks, longer_than)])
    master_class.__init__ = with_timer
    try:
        yield ticks
    finally:
        master_class.__init__ = init
