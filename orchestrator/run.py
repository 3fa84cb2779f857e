"""Running a system description: FMUs opened, the master run, results written as it goes.

A run writes results/<system>-<timestamp>/: run.toml (the description as resolved), signals.csv
(flushed as it goes, so a failed run keeps what it had), fields/*.npz (field snapshots at the visual
rate), timing.json (wall time per unit, achieved rates) and signals.png.
"""

import collections
import csv
import json
import sys
import time
from array import array
from datetime import datetime
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from orchestrator.description import load_description
from orchestrator.errors import CosimError, Finished, Interrupted, ScenarioError, SimulationError
from orchestrator.fmi import FmuSlave, binary_problem, read_dependencies, read_variables, stale_sources, unsupported
from orchestrator.master import Master, prepared
from orchestrator.system import FILE_PATH, _expand, elements, file_value, resolve, stop_problems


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


class SignalRecorder:
    """Writes the recorded signals to CSV every ``every`` ticks, flushing as it goes. Reads each unit's
    values of one type with one call."""

    def __init__(self, system, path: Path, every: int):
        self.every = max(1, every)
        self.columns = []  # (unit, column name): one per entry, an FMI 3 array's too
        self.groups = {}  # (unit, type) -> (value references, the columns of their values)
        for unit, name in system.description.record_signals:
            for n in _expand(system.variables[unit], name):
                v = system.variables[unit][n]
                refs, cols = self.groups.setdefault((unit, v.type), ([], []))
                refs.append(v.value_reference)
                for entry in elements(v):
                    self.columns.append((unit, entry))
                    cols.append(len(self.columns))
        units = {}
        for unit, name in system.description.record_signals:
            found = [system.variables[unit][n].unit for n in _expand(system.variables[unit], name)]
            if found and found[0]:
                units[f"{unit}.{name}"] = found[0]
        Path(path).with_suffix(".units.json").write_text(json.dumps(units, indent=1))
        self.file = open(path, "w", newline="")
        self.writer = csv.writer(self.file)
        self.writer.writerow(["time"] + [f"{u}.{name}" for u, name in self.columns])
        self.rows, self.written = 0, None  # rows written, and the tick of the last
        self._pending = collections.deque()  # [row, reads still to come] not yet written, in order

    @property
    def idle(self) -> bool:
        """Nothing to record (the header alone): the master does not call it."""
        return not self.columns

    def on_tick(self, master, tick):
        if tick % self.every:
            return
        self._write(master, tick)

    def last_row(self, master):
        """The row of the master's current tick, unless it was written: a run a unit ended between
        output points keeps where it ended."""
        if self.written != master.tick:
            self._write(master, master.tick)

    def _write(self, master, tick):
        """The row of ``tick``; a unit whose step is in flight (overlap) fills its columns when that step
        has ended, and the rows behind it wait: written in order, one coarse step late."""
        self.written = tick
        row = [master.time_of(tick)] + [""] * len(self.columns)
        entry = [row, 1]  # the row, and how many of its units' reads are still to come (1: being made)
        self._pending.append(entry)
        for (unit, vtype), (refs, cols) in self.groups.items():
            if unit in master.active:
                entry[1] += 1
                master.when_settled(unit, lambda slave, vtype=vtype, refs=refs, cols=cols: self._fill(
                    entry, cols, slave.get_values(vtype, refs)))
        self._fill(entry, [], [])

    def _fill(self, entry, cols, values):
        row = entry[0]
        for col, value in zip(cols, values):
            row[col] = value.hex() if isinstance(value, bytes) else value  # a Binary as hex digits
        entry[1] -= 1
        self._flush()

    def _flush(self):
        while self._pending and self._pending[0][1] == 0:
            self.writer.writerow(self._pending.popleft()[0])
            self.rows += 1
            if self.rows % 50 == 0:
                self.file.flush()

    def close(self):
        for row, _ in self._pending:  # rows still waiting for a unit whose step never ended (it failed)
            self.writer.writerow(row)
        self._pending.clear()
        self.file.close()


class FieldRecorder:
    """Snapshots of vector outputs (node displacements) at the visual rate, streamed to disk as they
    come: a VTU series per field whose FMU ships its mesh, and raw frames turned into <field>.npz at
    close. Memory holds only the last frame of each field."""

    def __init__(self, system, folder: Path, every: int, slaves=None):
        from orchestrator.fields import VtuSeries, field_mesh

        self.every, self.folder = max(1, every), folder
        self.fields = {f"{u}.{n}": (u, [system.variables[u][x].value_reference for x in _expand(system.variables[u], n)])
                       for u, n in system.description.record_fields}
        self.sizes = {f"{u}.{n}": sum(system.variables[u][x].size for x in _expand(system.variables[u], n))
                      for u, n in system.description.record_fields}  # values per frame
        folder.mkdir(parents=True, exist_ok=True)
        self.meshes, self.series, self.regions, self.cell_fields = {}, {}, {}, {}
        for u, n in system.description.record_fields:
            key = f"{u}.{n}"
            resources = getattr((slaves or {}).get(u), "resources", None)
            given = system.parameters.get(u, system.description.units[u].parameters)
            mesh = None if resources is None else field_mesh(resources, n, given)
            if mesh is not None and 3 * len(mesh.points) > self.sizes[key]:
                print(f"warning: {key} has {self.sizes[key]} values, too few for the {len(mesh.points)} "
                      "nodes of its unit's mesh: recorded as numbers only (no VTU, no picture)", file=sys.stderr)
                mesh = None
            self.meshes[key] = mesh
            self.regions[key] = given.get("region_index")
            if mesh is not None:
                self.series[key] = VtuSeries(folder, key, mesh)
                # the unit's other field.<name> outputs with one entry per cell: cell data of the frames
                cells, variables = sum(len(c.data) for c in mesh.cells), system.variables[u]
                prefix = n.rsplit(".", 1)[0] + "."
                bases = {x.split("[")[0] for x in variables if x.startswith(prefix) and x.split("[")[0] != n}
                entries = {b: _expand(variables, b) for b in sorted(bases)}
                self.cell_fields[key] = {b[len(prefix):]: [variables[x].value_reference for x in names]
                                         for b, names in entries.items()
                                         if sum(variables[x].size for x in names) == cells
                                         and variables[names[0]].causality == "output"}
        self.times = []
        self.raw = {k: open(folder / f"{k}.raw", "wb") for k in self.fields}
        self.last = {k: None for k in self.fields}  # the last finite frame
        self.last_time = {k: None for k in self.fields}  # and when it was taken
        self.last_cells = {k: {} for k in self.fields}  # and its cell data

    @property
    def idle(self) -> bool:
        return not self.fields

    def on_tick(self, master, tick):
        if tick % self.every:
            return
        t = master.time_of(tick)
        self.times.append(t)
        for key, (unit, refs) in self.fields.items():
            if unit in master.active:  # (a unit whose step is in flight: when it has ended, frames in order)
                master.when_settled(unit, lambda slave, key=key, refs=refs: self._frame(key, t, slave, refs))
            else:
                self._frame(key, t, None, refs)

    def _frame(self, key, t, slave, refs):
        """The frame of ``key`` at ``t`` from ``slave`` (None: the unit is inactive, a frame of NaN)."""
        values = (np.asarray(slave.get_values("Real", refs), dtype="<f8") if slave is not None
                  else np.full(self.sizes[key], np.nan))
        self.raw[key].write(values.tobytes())
        cells = {}
        if slave is not None:
            cells = {name: slave.get_values("Real", refs) for name, refs in self.cell_fields.get(key, {}).items()}
        if key in self.series:
            self.series[key].add(t, values, cells)
        if np.all(np.isfinite(values)):
            self.last[key], self.last_time[key], self.last_cells[key] = values, t, cells

    def close(self):
        for key, f in self.raw.items():
            f.close()
            raw = self.folder / f"{key}.raw"
            n = self.sizes[key]
            values = np.fromfile(raw, dtype="<f8")
            rows = min(values.size // n, len(self.times))  # a run stopped mid-tick may leave a frame short
            np.savez_compressed(self.folder / f"{key}.npz", time=np.array(self.times[:rows]),
                                values=values[: rows * n].reshape(rows, n))
            raw.unlink()
        for series in self.series.values():
            series.write_collection()


class RealTimePacer:
    """Sleeps so that simulated time keeps to the wall clock; counts deadlines missed per unit.

    A unit misses a deadline at tick T, where its step ended, when the wall clock is already past T's
    simulated time by more than its own step (its data for the next step came later than a step).
    """

    def __init__(self, system, origin=None, on_clock=()):
        self.system = system
        self.start = None
        self.on_clock = set(on_clock)  # units that keep the clock themselves: their lateness is their own
        self.origin = origin  # () -> (wall, simulated) time the clock started at, when a unit on the clock set it
        self.sleeps = origin is None
        self.lags = array("d")  # per tick after the first: how late the master finished it, s (0: early)
        self.misses = {u: 0 for u in system.ticks if u not in self.on_clock}
        self.worst_lag = 0.0

    def on_tick(self, master, tick):
        now = time.perf_counter()
        if self.origin is not None and self.origin() is not None:  # the device's loop keeps the clock
            self.start = self.origin()[0] - (self.origin()[1] - master.time_of(0))
            self.origin = None
        if self.start is None:
            self.start = now
            return
        due = self.start + (master.time_of(tick) - master.time_of(0))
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
                if tick % k == 0 and u in master.active and lag > k * base and u in self.misses:
                    self.misses[u] += 1

    def close(self):
        pass


class Progress:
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


def new_run_folder(root: Path, name: str) -> Path:
    """results/<name>-<timestamp>, never an existing folder."""
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    folder, k = root / f"{name}-{stamp}", 1
    while folder.exists():
        k += 1
        folder = root / f"{name}-{stamp}-{k}"
    folder.mkdir(parents=True)
    return folder


def check_system(path):
    """Description and system resolved against its FMUs, nothing instantiated. Raises ScenarioError."""
    desc = load_description(path)
    variables, dependencies, problems = {}, {}, []
    for u in desc.units.values():
        try:
            variables[u.name] = read_variables(u.fmu)
            dependencies[u.name] = read_dependencies(u.fmu)
            why = unsupported(u.fmu) or binary_problem(u.fmu)
            if why:
                problems.append(f"{desc.path}: unit {u.name}: {why}")
        except ScenarioError as exc:  # report every unreadable FMU, not just the first
            problems += [f"{desc.path}: unit {u.name}: {p}" for p in exc.problems]
    if problems:
        raise ScenarioError(problems)
    return desc, resolve(desc, variables, dependencies)


def stale_warnings(desc) -> list[str]:
    """One line per FMU built from sources that have changed since."""
    out = []
    for fmu in dict.fromkeys(u.fmu for u in desc.units.values()):
        changed = stale_sources(fmu)
        if changed:
            units = ", ".join(u.name for u in desc.units.values() if u.fmu == fmu)
            more = f" and {len(changed) - 3} more" if len(changed) > 3 else ""
            out.append(f"{fmu.name} (units {units}) is older than its sources: {', '.join(changed[:3])}{more} changed "
                       "since it was built; rebuild it (`make fmus` or `norton-cosim build`)")
    return out


def start_values(desc, system, unit) -> dict:
    """What a unit is given before t = 0: its parameters and fixed inputs ([body]'s included), a file
    path made absolute from the description's folder, and its own ``step`` parameter (when it has one)
    following the description."""
    values = dict(system.parameters.get(unit, desc.units[unit].parameters))
    for name, value in values.items():
        if getattr(system.variables[unit].get(name), "declared_type", None) == FILE_PATH:
            values[name] = file_value(desc.path, value)
    if "step" in system.variables[unit] and "step" not in values:
        values["step"] = desc.units[unit].step
    return values


def paced_unit(desc, system) -> str:
    """The unit real-time concurrent execution steps on the wall clock: the one at the base tick (the
    haptic device); ScenarioError when that is not one unconditioned unit."""
    fastest = [u for u, k in system.ticks.items() if k == 1]
    if len(fastest) != 1:
        raise ScenarioError([f"{desc.path}: real-time concurrent execution steps one unit on the wall clock, the "
                             f"fastest; {' and '.join(fastest) or 'no unit'} step at the smallest step"])
    if desc.units[fastest[0]].active_when is not None:
        raise ScenarioError([f"{desc.path}: unit {fastest[0]} steps on the wall clock in real-time concurrent "
                             f"execution, so it cannot have active_when"])
    return fastest[0]


def on_the_clock(slaves: dict) -> dict:
    """The units whose worker steps them on the wall clock (name -> PacedSlave)."""
    from orchestrator.paced import PacedSlave

    return {u: s for u, s in slaves.items() if isinstance(s, PacedSlave)}


def open_system(path, stop_time=None, execution=None, real_time=None):
    """Description, resolved system and slaves, configured (parameters set, nothing built yet) and
    checked: a ``stop_time`` that overrides the description's (before any unit is opened), every
    unit's ``parameter_problems`` and every value an FMU refuses are reported as a ScenarioError
    before t = 0. ``execution`` overrides the description's: "concurrent" opens each unit in a worker
    process of its own (orchestrator.workers.WorkerSlave); with ``real_time`` too, the fastest unit's
    worker steps it on the wall clock (orchestrator.paced.PacedSlave). A unit with ``overlap = true``
    is in a worker of its own in every execution."""
    desc, system = check_system(path)
    wrong = stop_problems(desc, system.ticks, system.base_tick, stop_time)
    if wrong:
        raise ScenarioError([f"--stop-time: {p}" for p in wrong])
    kind, paced, execution = FmuSlave, None, execution or desc.execution
    if execution == "concurrent":
        from orchestrator.workers import WorkerSlave as kind
    if execution == "haptic-loop" or (execution == "concurrent" and (desc.real_time if real_time is None else real_time)):
        paced = paced_unit(desc, system)
    slaves = {}
    try:
        for u in desc.units.values():
            if u.name == paced:
                from orchestrator.paced import PacedSlave

                slaves[u.name] = PacedSlave(u.fmu, u.name, start_values(desc, system, u.name))
            elif u.overlap and kind is FmuSlave:  # it steps alongside the others: in a worker of its own
                from orchestrator.workers import WorkerSlave

                slaves[u.name] = WorkerSlave(u.fmu, u.name, start_values(desc, system, u.name))
            else:
                slaves[u.name] = kind(u.fmu, u.name, start_values(desc, system, u.name))
        problems = []
        for name, slave in slaves.items():
            try:
                slave.configure(desc.start_time)
                problems += [f"{desc.path}: unit {name}: {p}" for p in slave.parameter_problems()]
            except SimulationError as exc:  # a value the FMU refused
                problems.append(f"{desc.path}: {exc}")
        if problems:
            raise ScenarioError(problems)
    except CosimError:
        for s in slaves.values():
            s.terminate()
        raise
    return desc, system, slaves


def check_units(path):
    """``run --check-only``: the description checked against its FMUs, and each unit instantiated with
    its parameters and asked what is wrong with them (nothing is built or run). Returns (description,
    resolved system); raises ScenarioError listing every problem."""
    desc, system, slaves = open_system(path)
    for s in slaves.values():
        s.terminate()
    return desc, system


BODY_KEYS = ("E", "nu", "rho", "alpha", "beta")  # the body's material and damping


def consistency_warnings(desc, system) -> list[str]:
    """One line per body parameter (material, damping, and whatever [body] names) that the units which
    have it are given different values of: the coarse and fine meshes would model different bodies."""
    out = []
    for key in dict.fromkeys(BODY_KEYS + tuple(desc.body)):
        values = {}
        for unit, variables in system.variables.items():
            v = variables.get(key)
            if v is None or v.causality != "parameter":
                continue
            given = system.parameters.get(unit, {}).get(key, v.start)
            try:
                values[unit] = float(given)
            except (TypeError, ValueError):
                continue
        if len(set(values.values())) > 1:
            listed = ", ".join(f"{u} {x:g}" for u, x in values.items())
            out.append(f"the units model different bodies: {key} is {listed}; give it once under [body]")
    return out


def operator_warnings(desc, system) -> list[str]:
    """One line per unit whose hand is to be driven live (operator = "mouse" or "bridge") in a batch run,
    where nothing drives it: its tool would stay where operator.target is, silently."""
    out = []
    for unit in desc.units:
        value = system.parameters.get(unit, desc.units[unit].parameters).get("operator")
        if value in ("mouse", "bridge"):
            out.append(f"unit {unit}: operator = {value!r}, but nothing drives the hand in this run: the tool stays "
                       f"at operator.target; `norton-cosim live` connects the {value}, and operator = \"script\" "
                       "follows operator.preset or operator.csv")
    return out


def resolved_description(desc, system, stop: float, real_time: bool) -> dict:
    """The description exactly as it runs: command-line overrides applied, FMU and file paths absolute,
    every connection and record. ``norton-cosim run`` of it runs the same system again."""
    units = {}
    for u in desc.units.values():
        entry = {"fmu": str(u.fmu), "step": u.step}
        own = {k: v for k, v in start_values(desc, system, u.name).items() if k in u.parameters}
        if own:
            entry["parameters"] = own
        if u.active_when:
            entry["active_when"] = str(u.active_when)
        if u.overlap:
            entry["overlap"] = True
        units[u.name] = entry
    data = {"name": desc.name, "stop_time": stop, "start_time": desc.start_time, "base_tick": float(system.base_tick),
            "real_time": bool(real_time), "algorithm": desc.algorithm, "execution": desc.execution}
    for key in ("output_interval", "visual_interval"):
        if getattr(desc, key) is not None:
            data[key] = getattr(desc, key)
    if desc.body:
        data["body"] = dict(desc.body)
    data["units"] = units
    data["connections"] = [{c.kind: [".".join(c.source), ".".join(c.target)]}
                           | ({"active_when": str(c.condition)} if c.condition else {}) for c in desc.connections]
    record = {k: [".".join(e) for e in v] for k, v in (("signals", desc.record_signals), ("fields", desc.record_fields))
              if v}
    if record:
        data["record"] = record
    return data


def write_resolved(desc, system, folder: Path, stop: float, real_time: bool):
    """run.toml: what ran (resolved_description), with the base tick's counts per unit as a comment."""
    import tomli_w

    ticks = ", ".join(f"{u} {k}" for u, k in system.ticks.items())
    (folder / "run.toml").write_text(
        f"# What ran, as a description: `norton-cosim run {folder / 'run.toml'}` runs it again.\n"
        f"# {len(system.links)} links between the units; base ticks per step: {ticks}\n"
        + tomli_w.dumps(resolved_description(desc, system, stop, real_time)))


class _Interrupt:
    """While active, the first SIGINT (Ctrl-C) asks the master to stop at the next tick instead of
    raising wherever Python happens to be (inside an FMU's step, an interrupt would surface as that
    unit's failure); a second one interrupts at once."""

    def __init__(self, notify):
        self.caught = False
        self._previous = None
        self._notify = notify  # called on the first one (the master's request_stop)

    def _handle(self, signum, frame):
        if self.caught:
            raise KeyboardInterrupt
        self.caught = True
        self._notify()

    def __enter__(self):
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handle)
        return self

    def __exit__(self, *exc):
        import signal

        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
        return False


def run_system(path, results=Path("results"), stop_time=None, out=None, progress=True, real_time=None,
               execution=None, attach=None) -> Path:
    """Run the description at ``path``; returns the run folder. Raises ScenarioError or SimulationError.
    ``execution``: "sequential", "concurrent" or "haptic-loop", overriding the description's.
    ``attach(desc, system, slaves, pacer, folder)`` -> further observers of the master (the live page's)."""
    if out and Path(out).exists() and (not Path(out).is_dir() or any(Path(out).iterdir())):
        raise ScenarioError(f"{out}: exists and is not empty; a run never overwrites another (choose another --out)")
    desc, system, slaves = open_system(path, stop_time, execution, real_time)
    if execution and execution != desc.execution:  # run.toml says how it ran
        import dataclasses

        desc = dataclasses.replace(desc, execution=execution)
    execution = desc.execution
    for line in stale_warnings(desc) + consistency_warnings(desc, system) + (
            [] if attach else operator_warnings(desc, system)):
        print(f"warning: {line}", file=sys.stderr)
    folder = Path(out) if out else new_run_folder(Path(results), desc.name)
    folder.mkdir(parents=True, exist_ok=True)
    stop = desc.stop_time if stop_time is None else stop_time
    paced = (desc.real_time if real_time is None else real_time) or execution == "haptic-loop"
    write_resolved(desc, system, folder, stop, paced)
    on_clock = on_the_clock(slaves)
    for slave in on_clock.values():  # a unit on the wall clock ends its loop at the stop time
        slave.stop_time = stop
    timed = {u: TimedSlave(s) for u, s in slaves.items()}
    ticks_total = system.tick_of(stop - desc.start_time)
    out_every = system.tick_of(desc.output_interval) if desc.output_interval else 1
    vis_every = system.tick_of(desc.visual_interval) if desc.visual_interval else max(out_every, 1)
    signals = SignalRecorder(system, folder / "signals.csv", out_every)
    fields = FieldRecorder(system, folder / "fields", vis_every, slaves)
    origin = next(iter(on_clock.values())).clock_origin if on_clock else None
    pacer = RealTimePacer(system, origin, on_clock) if paced else None
    extra = list(attach(desc, system, slaves, pacer, folder)) if attach else []
    shown = Progress(ticks_total) if progress else None
    observers = [signals, fields] + extra + ([pacer] if pacer else []) + ([shown] if shown else [])
    master = Master(system, timed, observers)
    wall0, cpu0 = time.perf_counter(), time.process_time()
    setup = None
    error = finished = None
    interrupt = _Interrupt(master.request_stop)
    try:
        # one BLAS thread: the units' products are small, and on a busy 2-core machine the default
        # threads made the stepping loop 4.5x slower (16.7 s against 3.7 s for the same 0.5 s run)
        with interrupt, threadpool_limits(limits=1):
            # the units build their matrices and factors here, before the first step
            master.initialize(on_setup=shown.setting_up if shown else None)
            setup = time.perf_counter() - wall0
            master.run(stop)
    except Finished as exc:  # a unit asked to end the simulation: a normal end, where it asked
        finished = exc
    except (SimulationError, KeyboardInterrupt) as exc:
        error = exc
    finally:
        wall = time.perf_counter() - wall0
        try:  # an overlapped step still in flight ends, and the rows waiting for it are written
            master.settle()
        except Finished as exc:
            finished = finished or exc
        except SimulationError as exc:
            error = error or exc
        if finished is not None:
            signals.last_row(master)
        for o in observers:
            o.close()
        setup = wall if setup is None else setup
        loop = wall - setup  # the stepping loop: what has to keep up with the clock (as the pacer does)
        simulated = master.time_of(master.tick) - desc.start_time
        timing = {"execution": execution, "cpu_seconds": time.process_time() - cpu0, "wall_seconds": wall,
                  "setup_seconds": setup, "loop_seconds": loop, "simulated_seconds": simulated,
                  "real_time_factor": simulated / wall if wall > 0 else None,
                  "loop_real_time_factor": simulated / loop if loop > 0 else None,
                  "units": {u: {"steps": master.steps[u], "step_seconds": master.step_seconds[u],
                                "exchange_seconds": t.exchange_seconds,
                                "achieved_rate_hz": master.steps[u] / loop if loop > 0 else None,
                                "nominal_rate_hz": 1.0 / desc.units[u].step}
                            | ({"overlapped_steps": master.overlapped_steps} if desc.units[u].overlap else {})
                            for u, t in timed.items()}}
        for u, slave in slaves.items():  # a worker's own CPU time (a unit on the clock reports its loop's)
            if u not in on_clock and hasattr(slave, "cpu_seconds") and u in timing["units"]:
                timing["units"][u]["worker_cpu_seconds"] = slave.cpu_seconds()
        if pacer is not None:
            from orchestrator.paced import percentiles

            timing["real_time"] = {"deadline_misses": pacer.misses, "worst_lag_seconds": pacer.worst_lag,
                                   "master_lag": percentiles(pacer.lags)}
        if on_clock:
            for s in on_clock.values():  # the loop's figures arrive when it stops
                if s.report() is None:
                    s.terminate()
            timing.setdefault("real_time", {})["on_the_clock"] = {u: s.report() for u, s in on_clock.items()}
        if finished is not None:
            timing["ended_by"] = {"unit": finished.unit, "time": finished.time}
        (folder / "timing.json").write_text(json.dumps(timing, indent=1))
        if error is None and interrupt.caught:
            error = KeyboardInterrupt()
        if isinstance(error, KeyboardInterrupt):
            error = Interrupted(f"interrupted at t = {master.time_of(master.tick):g} s; results so far in {folder}")
        if error is not None:  # before the FMUs are torn down: a unit that raised may crash that (README)
            (folder / "error.txt").write_text(f"{error}\n")
        for u, slave in slaves.items():  # what the units warned of, once each
            for text in getattr(slave, "warnings", []):
                print(f"warning: unit {u}: {text}", file=sys.stderr)
        try:
            master.terminate()
        except SimulationError:
            pass
    if error is not None:
        raise error if isinstance(error, Interrupted) else SimulationError(f"{error} (results up to then in {folder})")
    if finished is not None:
        print(f"{finished}: the run ended there", file=sys.stderr)
    plot_signals(folder)
    picture_of(folder, fields)
    return folder


def replot(folder) -> list[Path]:
    """``norton-cosim plot``: every figure of a run drawn again from its files (signals.png, rates.png,
    deformed.png), or a sweep's summary.png. Raises ScenarioError when ``folder`` is neither."""
    import tomllib

    from orchestrator.fields import last_frames

    folder = Path(folder)
    if not folder.is_dir():
        raise ScenarioError(f"{folder}: no such results folder")
    if (folder / "summary.csv").is_file():
        from orchestrator.sweep import replot_summary

        out = replot_summary(folder)
        if out is None:
            raise ScenarioError(f"{folder}: the sweep has no run that finished, so nothing to plot")
        return [out]
    if not (folder / "signals.csv").is_file():
        raise ScenarioError(f"{folder}: neither a run's results (no signals.csv) nor a sweep's (no summary.csv)")
    written = plot_signals(folder)
    if not written:
        raise ScenarioError(f"{folder}: signals.csv has no rows to plot")
    units = {}
    if (folder / "run.toml").is_file():
        units = tomllib.loads((folder / "run.toml").read_text()).get("units", {})
    layers = {key: (mesh, u, t, units.get(key.split(".")[0], {}).get("parameters", {}).get("region_index"),
                    np.concatenate(mesh.cell_data["removed"]) if "removed" in mesh.cell_data else None)
              for key, (mesh, u, t) in last_frames(folder / "fields").items()}
    return written + draw_body(folder, layers)


def picture_of(folder: Path, fields: "FieldRecorder") -> list[Path]:
    """deformed.png: the body at the last frame the FieldRecorder kept (draw_body)."""
    layers = {k: (mesh, fields.last[k], fields.last_time[k], fields.regions[k], fields.last_cells[k].get("removed"))
              for k, mesh in fields.meshes.items() if mesh is not None and fields.last[k] is not None}
    return draw_body(folder, layers)


def draw_body(folder: Path, layers: dict) -> list[Path]:
    """deformed.png (and deformed.<unit>.png of a cut child no longer active) from ``layers``: field key -> (mesh, displacement, time of the frame, region_index,
    cells removed (one value per cell, nonzero: removed) or None).

    The parent is the field whose mesh marks its regions (cell data region_mask); a child field whose
    last frame is the newest (its unit was active at the end) is drawn in the place of its region, the
    parent's cells there left out. The region is outlined when the coarse unit's active_region is
    recorded, and the tool tip drawn when device.tool.position is."""
    from orchestrator.fields import deformed_picture, in_region

    if not layers:
        return []
    parents = [k for k, (mesh, *_) in layers.items() if "region_mask" in mesh.cell_data]
    parent = parents[0] if parents else next(iter(layers))
    newest = max(t for _, _, t, _, _ in layers.values())
    children = [k for k, (_, _, t, region, _) in layers.items() if k != parent and t == newest and region is not None]
    header, data = read_signals(Path(folder) / "signals.csv") if (Path(folder) / "signals.csv").is_file() else ([], [])
    last = dict(zip(header, data[-1])) if len(data) and data.size else {}
    tool = [last.get(f"device.tool.position[{i}]") for i in (1, 2, 3)]
    tool = None if None in tool else np.array(tool)
    mesh, u, _, _, removed = layers[parent]
    unit = parent.split(".")[0]
    masks = mesh.cell_data.get("region_mask")
    highlight, label, overlay, title = None, "", None, parent
    hidden = None if removed is None else np.asarray(removed) != 0
    if masks is not None and f"{unit}.active_region" in last:
        active = int(last[f"{unit}.active_region"])
        highlight, label = in_region(masks, active), f"active region {active}"
    if masks is not None and children:
        child = children[0]
        child_mesh, child_u, _, region, cut = layers[child]
        hidden = in_region(masks, int(region)) | (False if hidden is None else hidden)
        overlay = (child_mesh, child_u, None if cut is None else np.asarray(cut) != 0)
        title = f"{parent} with {child} (region {region}) in its place"
        if cut is not None and np.any(cut):
            title += f":\n{int(np.count_nonzero(cut))} elements cut away"
    pictures = [deformed_picture(mesh, u, Path(folder) / "deformed.png", tool, title=title, highlight=highlight,
                                 highlight_label=label, hidden=hidden, overlay=overlay,
                                 overlay_label=f"{children[0]}: fine mesh" if overlay else "")]
    # a child that was cut and is not active at the end: a picture of its own, its last frame
    for child, (child_mesh, child_u, t, region, cut) in layers.items():
        if child != parent and child not in children[:1] and cut is not None and np.any(cut):
            pictures.append(deformed_picture(
                child_mesh, child_u, Path(folder) / f"deformed.{child.split('.')[0]}.png", None,
                title=f"{child} at t = {t:g} s, when it was last active:\n{int(np.count_nonzero(cut))} elements cut away",
                hidden=np.asarray(cut) != 0))
    return pictures


def read_signals(path) -> tuple[list, np.ndarray]:
    """(header, numbers below it as (rows, columns)) of a signals.csv; no rows gives an empty array. A
    Boolean reads as 0 or 1; text (a String's, a Binary's hex digits) and empty cells as NaN."""
    def number(cell):
        try:
            return float(cell)
        except ValueError:
            return {"True": 1.0, "False": 0.0}.get(cell, np.nan)

    with open(path, newline="") as f:
        reader = csv.reader(f)
        header = next(reader, [])
        rows = [[number(c) for c in row] for row in reader if row]
    return header, np.array(rows, dtype=float).reshape(len(rows), -1) if rows else np.empty((0, 0))


COMPONENTS = ("x", "y", "z")


def plot_signals(folder: Path) -> list[Path]:
    """signals.png: one panel per recorded signal, with its unit (signals.units.json) and a 3-vector's
    entries named x, y, z; a vector of more than 8 entries is drawn as an image over time, not as lines
    (its legend would overflow). rates.png from timing.json. Returns the files written."""
    import re

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = Path(folder)
    path = folder / "signals.csv"
    if not path.is_file():
        return []
    header, data = read_signals(path)
    if data.size == 0 or len(header) < 2:
        return []
    units_file = folder / "signals.units.json"
    units = json.loads(units_file.read_text()) if units_file.is_file() else {}
    groups = {}
    for k, h in enumerate(header[1:], start=1):
        if np.isfinite(data[:, k]).any():  # a text column (String, Binary) has nothing to draw
            groups.setdefault(re.sub(r"\[[\d,]+\]$", "", h), []).append((k, h))
    if not groups:
        return []
    fig, axes = plt.subplots(len(groups), 1, figsize=(9, 1.9 * len(groups) + 0.6), sharex=True, squeeze=False)
    t = data[:, 0]
    for ax, (name, cols) in zip(axes[:, 0], groups.items()):
        unit = units.get(name)
        label = f"{name} ({unit})" if unit else name
        if len(cols) > 8:
            image = ax.imshow(data[:, [k for k, _ in cols]].T, aspect="auto", origin="lower", interpolation="nearest",
                              extent=(t[0], t[-1], 0.5, len(cols) + 0.5))
            fig.colorbar(image, ax=ax, pad=0.01, label=unit or "")
            ax.set_ylabel(f"{name}\nentry", fontsize=8)
            continue
        names = COMPONENTS if len(cols) == 3 else [h[len(name):] for _, h in cols]
        for (k, h), entry in zip(cols, names):
            ax.plot(t, data[:, k], lw=0.9, label=entry or name)
        ax.set_ylabel(label, fontsize=8)
        if len(cols) > 1:
            ax.legend(fontsize=7, loc="upper right", ncol=len(cols))
    axes[-1, 0].set_xlabel("time (s)")
    # fixed margins, in inches, instead of tight_layout (which took about 0.4 s of a 2.5 s demo run)
    height = fig.get_figheight()
    fig.subplots_adjust(left=0.1, right=0.985, top=1 - 0.2 / height, bottom=0.5 / height, hspace=0.3 / 1.9)
    out = folder / "signals.png"
    fig.savefig(out, dpi=110)
    plt.close(fig)
    written = [out]
    timing = folder / "timing.json"
    if timing.is_file():
        units = json.loads(timing.read_text())["units"]
        fig, ax = plt.subplots(figsize=(6, 3))
        names = list(units)
        x = np.arange(len(names))
        ax.bar(x - 0.2, [units[u]["nominal_rate_hz"] for u in names], 0.4, label="nominal")
        ax.bar(x + 0.2, [units[u]["achieved_rate_hz"] or 0 for u in names], 0.4, label="achieved (stepping loop, wall clock)")
        ax.set_xticks(x, names)
        ax.set_yscale("log")
        ax.set_ylabel("steps per second")
        ax.legend(fontsize=8)
        fig.subplots_adjust(left=0.13, right=0.98, top=0.95, bottom=0.1)
        fig.savefig(folder / "rates.png", dpi=110)
        plt.close(fig)
        written.append(folder / "rates.png")
    return written
