"""The paced loop of real-time concurrent execution: the fastest unit (the haptic device) steps in its
worker process on the wall clock and never waits for anyone (docs/design.md, "Real time: the device
never waits").

Written by hand: no co-simulation library we know runs one FMU free on the wall clock beside a master.
``PacedSlave`` is a WorkerSlave until the master's first step of it; from then on its worker runs the
loop (``_loop``) and the two sides meet only in a shared memory block:

- one *slot* per pattern of values the master moves in (a prepared setter) or reads out (a prepared
  getter, or the recorders' reads), each a float64 row ``[seq, stamp, values...]``. A writer makes seq
  odd, writes, makes it even; a reader copies and takes the copy only when seq was even and unchanged
  around it (a seqlock: nobody ever waits on a lock, and nobody sees half a write);
- a control row: the loop's simulated time, its stop flag, its steps taken, a pause flag (``pause``:
  the live session's pause holds the loop too, and its clock moves on by the pause, so that nothing is
  late after it), the master's time, and how far the loop's clock has moved on.

``max_lead`` (a live session): the loop never runs more than that far ahead of the master, and a step
more than LATE_DROP late (the device's process got no CPU) moves its clock on by the lateness instead of
taking the missed steps back to back. When the body falls behind the clock the device holds until the
master is halfway back, and its clock moves on by the hold: the session drops the lost time, as a
sequential live session does, instead of rendering data ever older (in the bridge's test they were 3.9
s old at p50 after 10 s). Without it (a batch run on the haptic loop) the device keeps the clock
whatever happens, and the data's age says how far behind the body is.

The master's writes take effect at the device's next step; the master's reads wait until the device has
reached the master's time (it always gets there: it runs on the clock), so the master cannot run ahead of
real time, and when the master is late the device's values are newer than asked, as a real device's
are. A provider that is late leaves the device on its last data: for a Norton port that is a damper and
a constant force past the interval's end (models/units/device.py clamps theta at 1), which is passive.

What the loop records, per step: lateness (start on the wall clock minus scheduled start) and the age of
its newest input (its simulated time minus the time the data were due for); per input update: how late
it arrived on the wall clock. ``report()`` summarizes them for timing.json, with a trace of the worst
lateness and age in every 10 ms of simulated time (to see what happened at a region switch).
"""

import math
import time
from multiprocessing import shared_memory

import numpy as np

from orchestrator.errors import SimulationError
from orchestrator.workers import WorkerSlave

SLEEP_MARGIN = 3e-4  # s: sleep until this long before a step is due, then spin (time.sleep overshoots)
CONTROL = 7  # control row: [loop's simulated time, stop flag, steps taken, pause flag, the master's time,
# how far the loop's clock has moved on (pauses and dropped time, s), of which dropped]
LOOP_T, STOP, STEPS, PAUSE, MASTER_T, SHIFT, DROPPED = range(CONTROL)
LEAD = 0.02  # s between the master's start of the loop and its first step (the worker's wake-up)
WAIT_TIMEOUT = 30.0  # s of wall time the master waits for the loop to reach its time before it gives up
TRACE_EVERY = 0.01  # s of simulated time per entry of the loop's trace (the worst lateness and age in it)
LATE_DROP = 0.01  # s: with max_lead, a loop later than this drops the lateness instead of catching it up


_TYPES = {"Integer": int, "Boolean": bool}  # the shared block holds float64; what an FMU takes back


def percentiles(x) -> dict:
    """p50 / p99 / p99.9 / max of ``x`` (seconds), or NaN for none."""
    x = np.asarray(x, dtype=float)
    if not x.size:
        return {"p50": math.nan, "p99": math.nan, "p99.9": math.nan, "max": math.nan, "count": 0}
    p = np.percentile(x, [50, 99, 99.9])
    return {"p50": float(p[0]), "p99": float(p[1]), "p99.9": float(p[2]), "max": float(x.max()), "count": int(x.size)}


class Slots:
    """The shared block's layout: slot i is a row of ``2 + size`` float64 at ``offsets[i]``."""

    def __init__(self, sizes: list[int], buffer):
        self.sizes = list(sizes)
        self.offsets = np.cumsum([CONTROL] + [2 + s for s in self.sizes])[:-1].tolist() if sizes else []
        total = CONTROL + sum(2 + s for s in self.sizes)
        self.array = np.ndarray((total,), dtype=np.float64, buffer=buffer)
        self.control = self.array[:CONTROL]
        self.rows = [self.array[o: o + 2 + s] for o, s in zip(self.offsets, self.sizes)]

    @staticmethod
    def nbytes(sizes) -> int:
        return 8 * (CONTROL + sum(2 + s for s in sizes))

    def write(self, i: int, stamp: float, values):
        row = self.rows[i]
        row[0] += 1.0
        row[2:] = values
        row[1] = stamp
        row[0] += 1.0

    def read(self, i: int):
        """(seq, stamp, values) as last written whole."""
        row = self.rows[i]
        while True:
            before = row[0]
            copy = row[1:].copy()
            if before == row[0] and not int(before) & 1:
                return before, float(copy[0]), copy[1:]


class PacedSlave(WorkerSlave):
    """A unit whose worker steps it on the wall clock from its first step on (see the module's text).
    Before that (set-up, initialization) it answers the master as a WorkerSlave does. ``stop_time``, when
    set, ends the loop there."""

    def __init__(self, path, name: str, parameters: dict | None = None):
        super().__init__(path, name, parameters)
        self.stop_time = None
        self.max_lead = None  # s the loop may run ahead of the master (None: no bound)
        self._slots = []  # (kind "in" / "out", vtype, refs, key for the worker)
        self._index = {}  # (kind, vtype, refs) -> slot
        self._shm = None
        self._block = None
        self._report = None
        self.now = None  # the master's simulated time (the end of its last step of this unit)
        self.last_stamp = None  # the simulated time the values last read belong to (the loop's, not the master's)
        self._origin = None  # (wall clock, simulated time) of the loop's first step

    # --- what the master holds ---------------------------------------------------------------------
    def _slot(self, kind, vtype, refs) -> int:
        key = (kind, vtype, tuple(refs))
        if key not in self._index:
            if self._block is not None:
                what = "writing" if kind == "in" else "reading"
                raise SimulationError(f"unit {self.name}: runs on the wall clock; {what} values it was not given "
                                      "before the run started is not supported")
            self._index[key] = len(self._slots)
            self._slots.append((kind, vtype, list(refs), super()._prepare("getter" if kind == "out" else "setter",
                                                                         vtype, refs)))
        return self._index[key]

    def getter(self, vtype, refs):
        i = self._slot("out", vtype, refs)
        key = self._slots[i][3]
        return lambda: self._read(i, vtype) if self._block is not None else self._call("get", key)

    def setter(self, vtype, refs):
        i = self._slot("in", vtype, refs)
        key = self._slots[i][3]
        return lambda values: self._write(i, values) if self._block is not None else self._call("set", key, list(values))

    def get_values(self, vtype, refs):
        if self._block is None:
            self._slot("out", vtype, refs)  # a read before the loop (the recorders' first row): read again in it
            return super().get_values(vtype, refs)
        return self._read(self._slot("out", vtype, refs), vtype)

    def set_values(self, vtype, refs, values):
        if self._block is None:
            return super().set_values(vtype, refs, values)
        self._write(self._slot("in", vtype, refs), values)

    def do_step(self, t: float, h: float):
        """The master's step of this unit: the loop steps it; the first call starts the loop."""
        if self._block is None:
            self._start(t, h)
        self.now = t + h
        self._block.control[MASTER_T] = self.now

    # --- the loop, from the master's side ---------------------------------------------------------
    def _start(self, t: float, h: float):
        sizes = [self._call("count", refs) for _, _, refs, _ in self._slots]
        self._shm = shared_memory.SharedMemory(create=True, size=Slots.nbytes(sizes))
        self._block = Slots(sizes, self._shm.buf)
        self._block.array[:] = 0.0
        self._block.control[LOOP_T] = t
        for i, (kind, vtype, refs, _) in enumerate(self._slots):  # what the outputs are now
            if kind == "out":
                self._block.write(i, t, self._call("get", self._slots[i][3]))
        layout = [(kind, key, vtype) for kind, vtype, _, key in self._slots]
        self._origin = (time.perf_counter() + LEAD, t)
        self._block.control[MASTER_T] = t
        self._conn.send(("run", (loop, (self._shm.name, sizes, layout, t, h, self.stop_time, self._origin[0],
                                        self.max_lead))))

    def pause(self, held: bool):
        """Hold the loop (``held``) or let it go on: its clock moves on by the time it was held."""
        if self._block is not None:
            self._block.control[PAUSE] = 1.0 if held else 0.0

    @property
    def loop_time(self) -> float | None:
        """The simulated time the loop has reached (the end of its last step), once it started."""
        return None if self._block is None else float(self._block.control[LOOP_T])

    def clock_origin(self):
        """(wall clock, simulated time) of the loop's clock, once it started: the run's clock (its first step,
        moved on by the pauses and the time dropped since)."""
        if self._origin is None or self._block is None:
            return self._origin
        return (self._origin[0] + float(self._block.control[SHIFT]), self._origin[1])

    @property
    def dropped(self) -> float:
        """s of lost time the loop dropped (max_lead), so far."""
        return 0.0 if self._block is None else float(self._block.control[DROPPED])

    def _write(self, i, values):
        self._block.write(i, self.now, values)

    def _read(self, i, vtype):
        """The slot's values once the loop has reached the master's time."""
        control, deadline = self._block.control, None
        while control[LOOP_T] < self.now - 1e-12 and not control[STOP]:
            if deadline is None:
                deadline = time.perf_counter() + WAIT_TIMEOUT
            elif time.perf_counter() > deadline:
                raise SimulationError(f"unit {self.name}: its loop stopped at t = {control[LOOP_T]:g} s")
            if self._conn.poll(0):  # the loop ended (an error, or its stop time)
                self._reply_of_loop()
                if control[LOOP_T] < self.now - 1e-12:
                    raise SimulationError(f"unit {self.name}: its loop ended at t = {control[LOOP_T]:g} s, "
                                          f"before t = {self.now:g} s")
            if not self.process.is_alive():
                raise self._died()
            time.sleep(2e-5)
        _, self.last_stamp, values = self._block.read(i)
        kind = _TYPES.get(vtype)
        return values.tolist() if kind is None else [kind(v) for v in values]

    def _reply_of_loop(self):
        if self._report is None:
            self._report = self._reply()
        return self._report

    def report(self) -> dict | None:
        """What the loop measured (lateness, input age and delay, its own step time), once it ended."""
        return None if isinstance(self._report, Exception) else self._report

    def terminate(self):
        if self._block is not None and self._report is None:
            self._block.control[STOP] = 1.0  # stop
            try:
                if self._conn.poll(10.0):
                    self._reply_of_loop()
            except SimulationError as exc:
                self._report = exc
        try:
            super().terminate()
        finally:
            if self._shm is not None:
                self._block = None
                self._shm.close()
                self._shm.unlink()
                self._shm = None


def loop(slave, prepared: dict, args) -> dict:
    """The worker's side: step ``slave`` on the wall clock until told to stop (or its stop time). Returns
    what it measured."""
    name, sizes, layout, t0, h, stop_time, wall0, max_lead = args
    shm = shared_memory.SharedMemory(name=name)
    try:
        return _run(slave, prepared, Slots(sizes, shm.buf), layout, t0, h, stop_time, wall0, max_lead)
    finally:
        shm.close()


def _hold(control, clock, until, drops: bool) -> float:
    """Wait while ``until()`` is false and nobody asked the loop to stop, moving the clock on as it waits
    (so that the master's clock, which follows it, never counts the wait as lateness); the time waited."""
    last = start = clock()
    while not until() and not control[STOP]:
        time.sleep(0.002)
        now = clock()
        control[SHIFT] += now - last
        if drops:
            control[DROPPED] += now - last
        last = now
    return last - start


def _run(slave, prepared, block, layout, t0, h, stop_time, wall0, max_lead=None) -> dict:
    inputs = [(i, prepared[key], _TYPES.get(vtype))
              for i, (kind, key, vtype) in enumerate(layout) if kind == "in"]
    outputs = [(i, prepared[key]) for i, (kind, key, _) in enumerate(layout) if kind == "out"]
    seen = {i: block.rows[i][0] for i, _, _ in inputs}
    stamps = {i: t0 for i, _, _ in inputs}
    control, clock = block.control, time.perf_counter
    n_max = math.inf if stop_time is None else int(round((stop_time - t0) / h))
    lateness, age, delays = [], [], []
    busy, cpu0 = 0.0, time.process_time()
    k = 0
    per_entry = max(1, int(round(TRACE_EVERY / h)))
    while k < n_max and not control[STOP]:
        if control[PAUSE]:  # held (a live session's pause): the clock stands still meanwhile
            wall0 += _hold(control, clock, lambda: not control[PAUSE], False)
            continue
        if max_lead is not None and t0 + k * h - control[MASTER_T] > max_lead:  # the body fell behind: drop it
            wall0 += _hold(control, clock, lambda: t0 + k * h - control[MASTER_T] <= 0.5 * max_lead, True)
            continue
        due = wall0 + k * h
        now = clock()
        if max_lead is not None and now - due > LATE_DROP:  # late (the CPU was elsewhere): go on from now, not
            wall0 += now - due  # with the missed steps back to back (a live session drops lost time)
            control[SHIFT] += now - due
            control[DROPPED] += now - due
            due = now
        if now < due - SLEEP_MARGIN:
            time.sleep(due - SLEEP_MARGIN - now)
        while clock() < due:
            pass
        start = clock()
        lateness.append(start - due)
        for i, set_, kind in inputs:  # the newest data of every input, taken whole
            if block.rows[i][0] != seen[i]:
                seq, stamp, values = block.read(i)
                seen[i], stamps[i] = seq, stamp
                set_(values.tolist() if kind is None else [kind(v) for v in values])
                delays.append(start - (wall0 + (stamp - t0)))
        t = t0 + k * h
        slave.do_step(t, h)
        for i, get in outputs:
            block.write(i, t + h, get())
        k += 1
        control[LOOP_T], control[STEPS] = t + h, k
        if inputs:
            age.append(t + h - max(stamps.values()))
        busy += clock() - start
    return {"steps": k, "step": h, "dropped_seconds": float(control[DROPPED]), "busy_seconds": busy, "cpu_seconds": time.process_time() - cpu0, "lateness": percentiles(lateness),
            "late_steps": int(np.sum(np.asarray(lateness) > h)), "input_age": percentiles(age),
            "input_delay": percentiles(delays), "trace": _trace(lateness, age, t0, h, per_entry)}


def _trace(lateness, age, t0, h, per_entry) -> dict:
    """The worst lateness and input age of every ``per_entry`` steps, from ``t0`` on: enough to see what
    happened at a given time (a region switch) without keeping every step (an hour at 4 kHz is 14 million)."""
    def worst(x):
        x = np.asarray(x, dtype=float)
        if not x.size:
            return []
        pad = -x.size % per_entry
        return np.max(np.pad(x, (0, pad), constant_values=-np.inf).reshape(-1, per_entry), axis=1).tolist()

    return {"start": t0, "every": per_entry * h, "lateness_max": worst(lateness), "age_max": worst(age)}
