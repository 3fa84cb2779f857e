"""What a run measures of itself: the time spent reading and writing each unit (TimedSlave), the pacer
that keeps a real-time run to the wall clock and counts its missed deadlines, the progress bar, and
timing.json's record."""

import time
from array import array

from orchestrator.batches import prepared


class TimedSlave:
    """Wraps a slave and adds up the wall time of the values read from and written to it (an output
    computed when first read, like a port's free step, counts as exchange). Its steps go straight to the
    slave: the master times them (Master.step_seconds)."""

    def __init__(self, slave):
        self.slave, self.exchange_seconds = slave, 0.0
        self.do_step = slave.do_step

    def get_values(self, vtype, refs):
        t0 = time.perf_counter()
        try:
            return self.slave.get_values(vtype, refs)
        finally:
            self.exchange_seconds += time.perf_counter() - t0

    def set_values(self, vtype, refs, values):
        t0 = time.perf_counter()
        try:
            return self.slave.set_values(vtype, refs, values)
        finally:
            self.exchange_seconds += time.perf_counter() - t0

    def getter(self, vtype, refs):
        get, clock = prepared(self.slave, "getter", vtype, refs), time.perf_counter

        def timed():
            t0 = clock()
            values = get()
            self.exchange_seconds += clock() - t0
            return values
        return timed

    def setter(self, vtype, refs):
        set_, clock = prepared(self.slave, "setter", vtype, refs), time.perf_counter

        def timed(values):
            t0 = clock()
            set_(values)
            self.exchange_seconds += clock() - t0
        return timed

    def __getattr__(self, name):
        return getattr(self.slave, name)


class RealTimePacer:
    """Sleeps so that simulated time keeps to the wall clock; counts deadlines missed per unit.

    A unit misses a deadline at tick T, where its step ended, when the wall clock is already past T's
    simulated time by more than its own step (its data for the next step came later than a step).

    ``drop_lost_time`` (a live session): a tick later than a base tick moves the clock's origin by its
    lateness instead of running the ticks after it faster than the wall clock to pay the time back: the
    simulation goes on at the clock's pace from where it is, ``dropped`` adds up the time given up. A
    person's hand is where it is now, not where the clock says the body should have been.
    """

    def __init__(self, system, origin=None, on_clock=()):
        self.system = system
        self.start = None
        self.on_clock = set(on_clock)  # units that keep the clock themselves: their lateness is their own
        self._clocks = list(on_clock.values()) if isinstance(on_clock, dict) else []  # (their slaves)
        self.origin = origin  # () -> (wall, simulated) time the clock started at, when a unit on the clock set it
        self.sleeps = origin is None
        self.lags = array("d")  # per tick after the first: how late the master finished it, s (0: early)
        self.misses = {u: 0 for u in system.ticks if u not in self.on_clock}
        self.worst_lag = 0.0
        self.drop_lost_time, self._dropped = False, 0.0
        self._active = frozenset()  # the units active over the interval that ends at this tick

    def on_tick(self, master, tick):
        now = time.perf_counter()
        # master.active is already the next interval's: a unit that becomes active at this tick did not step
        # to it, so its deadline is not counted (the misses would exceed the steps)
        stepped, self._active = self._active, master.active
        clock = self.origin() if self.origin is not None else None
        if clock is not None:  # the device's loop keeps the clock (moved on by its pauses and the time it
            wall, simulated = clock  # dropped: read at every tick)
            self.start = wall - (simulated - master.time_of(0))
        if self.start is None:
            self.start = now
            return
        due = self.due(master, tick)
        if now < due:
            self.lags.append(0.0)
            if self.sleeps:  # (not when a unit on the clock keeps it: the master waits for its values)
                time.sleep(due - now)
            return
        lag = now - due
        self.lags.append(lag)
        self.worst_lag = max(self.worst_lag, lag)
        if lag > float(self.system.base_tick):
            base = float(self.system.base_tick)
            for u, k in self.system.ticks.items():
                if tick % k == 0 and u in stepped and lag > k * base and u in self.misses:
                    self.misses[u] += 1
            if self.drop_lost_time and self.sleeps:  # (a unit on the clock keeps it: nothing to drop here)
                self.start += lag
                self._dropped += lag

    @property
    def dropped(self) -> float:
        """s of lost time given up: by this pacer (drop_lost_time), and by a unit on the clock (max_lead)."""
        return self._dropped + sum(getattr(u, "dropped", 0.0) for u in self._clocks)

    def due(self, master, tick) -> float | None:
        """The wall time (time.perf_counter) at which tick ``tick``'s simulated time is due on this clock,
        or None before the clock has started."""
        if self.start is None:
            return None
        return self.start + (master.time_of(tick) - master.time_of(0))

    def close(self):
        pass


class ActiveClock:
    """The wall time during which each unit was active, an observer of every tick: a unit's achieved rate
    is its steps over this time, not over the whole loop (a child active for a third of the run is not
    three times late). Ticks of one active set make one span; only a change of the set costs a reading of
    the clock."""

    touches_units = False  # (the master may give a unit several steps per call between its ticks)

    def __init__(self, units):
        self.seconds = dict.fromkeys(units, 0.0)
        self._active, self._since = None, 0.0

    def on_tick(self, master, tick):
        if master.active is not self._active:  # the master replaces its frozenset when the set changes
            now = time.perf_counter()
            self._close(now)
            self._active, self._since = master.active, now

    def _close(self, now):
        for u in self._active or ():
            if u in self.seconds:
                self.seconds[u] += now - self._since

    def close(self):
        self._close(time.perf_counter())
        self._active = None


def unit_rates(steps: int, active_seconds: float, loop: float, step: float) -> dict:
    """A unit's figures in timing.json: its achieved rate over the time it was active, that time's share
    of the stepping loop, and its nominal rate."""
    return {"achieved_rate_hz": steps / active_seconds if active_seconds > 0 and steps else None,
            "active_seconds": active_seconds, "active_share": active_seconds / loop if loop > 0 else None,
            "nominal_rate_hz": 1.0 / step}


class Progress:
    touches_units = False

    def __init__(self, total_ticks):
        from tqdm import tqdm

        self.bar = tqdm(total=total_ticks, unit="tick", desc="co-simulation", disable=None, mininterval=0.5)

    def setting_up(self, unit, index, count):
        """Name the unit being set up on the bar (with its elapsed time) until the loop starts."""
        self.bar.set_description(f"setting up {unit} ({index + 1} of {count})")

    def on_tick(self, master, tick):
        if tick == 0:
            self.bar.set_description("co-simulation")
        self.bar.update(1)

    def close(self):
        self.bar.close()
