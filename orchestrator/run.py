"""Running a system description: FMUs opened, the master run, results written as it goes.

A run writes results/<system>-<timestamp>/: run.toml (the description as resolved), signals.csv
(flushed as it goes, so a failed run keeps what it had), fields/*.npz (field snapshots at the visual
rate), timing.json (wall time per unit, achieved rates) and signals.png.
"""

import json
import sys
import time
from datetime import datetime
from pathlib import Path

from threadpoolctl import threadpool_limits

from orchestrator.errors import Finished, Interrupted, ScenarioError, SimulationError
from orchestrator.figures import picture_of, plot_signals
from orchestrator.master import Master
from orchestrator.opening import consistency_warnings, on_the_clock, open_system, operator_warnings, stale_warnings
from orchestrator.passivity import guard_tool_ports, passivity_report
from orchestrator.protocols import reported
from orchestrator.recorders import FieldRecorder, SignalRecorder
from orchestrator.timing import ActiveClock, Progress, RealTimePacer, TimedSlave, unit_rates
from orchestrator.writing import write_resolved


def new_run_folder(root: Path, name: str) -> Path:
    """results/<name>-<timestamp>, never an existing folder."""
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    root.mkdir(parents=True, exist_ok=True)
    folder, k = root / f"{name}-{stamp}", 1
    while True:
        try:
            folder.mkdir()  # (exists or made: atomic, so two runs started in one second get two folders)
            return folder
        except FileExistsError:
            k += 1
            folder = root / f"{name}-{stamp}-{k}"


LOCK_NAME = ".run.lock"


def _occupied(folder) -> ScenarioError:
    return ScenarioError(f"{folder}: exists and is not empty; a run never overwrites another (choose another --out)")


def claim_folder(folder: Path):
    """Hold ``folder`` for this run: an exclusive lock on a file in it (the system releases it when the
    process ends, however it ends, so a crashed run leaves nothing stuck), and the folder otherwise empty.
    Two runs given one --out and started together both found it empty, wrote into it, and crashed with
    one run's header over both runs' rows. Returns the lock's file, for release_folder."""
    lock = open(folder / LOCK_NAME, "a")
    try:
        import fcntl

        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except ImportError:  # (no fcntl: not a POSIX system; the emptiness check alone)
        pass
    except OSError:
        lock.close()
        raise ScenarioError(f"{folder}: another run is writing into it; choose another --out") from None
    if any(p.name != LOCK_NAME for p in folder.iterdir()):
        release_folder(folder, lock)
        raise _occupied(folder)
    return lock


def release_folder(folder: Path, lock):
    (folder / LOCK_NAME).unlink(missing_ok=True)
    lock.close()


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
        raise _occupied(out)  # (before the FMUs are opened; claim_folder checks again, holding the folder)
    opened = time.perf_counter()
    desc, system, slaves = open_system(path, stop_time, execution, real_time)
    opened = time.perf_counter() - opened  # reading, resolving and checking; the FMUs loaded and configured
    if execution and execution != desc.execution:  # run.toml says how it ran
        import dataclasses

        desc = dataclasses.replace(desc, execution=execution)
    execution = desc.execution
    for line in stale_warnings(desc) + consistency_warnings(desc, system) + (
            [] if attach else operator_warnings(desc, system)):
        print(f"warning: {line}", file=sys.stderr)
    folder = Path(out) if out else new_run_folder(Path(results), desc.name)
    folder.mkdir(parents=True, exist_ok=True)
    try:
        lock = claim_folder(folder)
    except ScenarioError:
        for s in slaves.values():  # opened, not set up: let go of them before saying why
            try:
                s.terminate()
            except Exception:  # (the refusal is what matters)
                pass
        raise
    try:
        return _run(desc, system, slaves, folder, stop_time, execution, real_time, attach, progress, opened)
    finally:
        release_folder(folder, lock)


def _run(desc, system, slaves, folder, stop_time, execution, real_time, attach, progress, opened) -> Path:
    stop = desc.stop_time if stop_time is None else stop_time
    paced = (desc.real_time if real_time is None else real_time) or execution == "haptic-loop"
    write_resolved(desc, system, folder, stop, paced)
    on_clock = on_the_clock(slaves)
    for slave in on_clock.values():  # a unit on the wall clock ends its loop at the stop time
        slave.stop_time = stop
    guards = guard_tool_ports(system, slaves, on_clock)  # passivity at the ports of a device on the clock
    timed = {u: TimedSlave(s) for u, s in slaves.items()}
    ticks_total = system.tick_of(stop - desc.start_time)
    out_every = system.tick_of(desc.output_interval) if desc.output_interval else 1
    vis_every = system.tick_of(desc.visual_interval) if desc.visual_interval else max(out_every, 1)
    signals = SignalRecorder(system, folder / "signals.csv", out_every, own_time=on_clock)
    fields = FieldRecorder(system, folder / "fields", vis_every, slaves)
    origin = next(iter(on_clock.values())).clock_origin if on_clock else None
    pacer = RealTimePacer(system, origin, on_clock) if paced else None
    extra = list(attach(desc, system, slaves, pacer, folder)) if attach else []
    shown = Progress(ticks_total) if progress else None
    active = ActiveClock(system.ticks)
    observers = [signals, fields, active] + extra + ([pacer] if pacer else []) + ([shown] if shown else [])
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
        active.close()  # the loop's end: its last span ends with the loop, not with the writing after it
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
        timing = {"execution": execution, "cpu_seconds": time.process_time() - cpu0, "open_seconds": opened,
                  "wall_seconds": wall,
                  "setup_seconds": setup, "loop_seconds": loop, "simulated_seconds": simulated,
                  "real_time_factor": simulated / wall if wall > 0 else None,
                  "loop_real_time_factor": simulated / loop if loop > 0 else None,
                  "units": {u: {"steps": master.steps[u], "calls": master.calls[u], "step_seconds": master.step_seconds[u],
                                "exchange_seconds": t.exchange_seconds}
                            | unit_rates(master.steps[u], active.seconds[u], loop, desc.units[u].step)
                            | ({"overlapped_steps": master.overlapped_steps} if desc.units[u].overlap else {})
                            for u, t in timed.items()}}
        for u, slave in slaves.items():  # a worker's own CPU time (a unit on the clock reports its loop's)
            if u not in on_clock and hasattr(slave, "cpu_seconds") and u in timing["units"]:
                timing["units"][u]["worker_cpu_seconds"] = slave.cpu_seconds()
        if pacer is not None:
            from orchestrator.paced import percentiles

            timing["real_time"] = {"deadline_misses": pacer.misses, "worst_lag_seconds": pacer.worst_lag,
                                   "dropped_seconds": pacer.dropped,
                                   "master_lag": percentiles(pacer.lags)}
        if on_clock:
            for s in on_clock.values():  # the loop's figures arrive when it stops
                if s.report() is None:
                    s.terminate()
            timing.setdefault("real_time", {})["on_the_clock"] = {u: s.report() for u, s in on_clock.items()}
            timing["real_time"]["passivity"] = passivity_report(guards)
        if finished is not None:
            timing["ended_by"] = {"unit": finished.unit, "time": finished.time}
        (folder / "timing.json").write_text(json.dumps(timing, indent=1))
        if error is None and interrupt.caught:
            error = KeyboardInterrupt()
        if isinstance(error, KeyboardInterrupt):
            error = Interrupted(f"interrupted at t = {master.time_of(master.tick):g} s; results so far in {folder} "
                                f"(`norton-cosim plot {folder}` draws their figures)")
        if error is not None:  # before the FMUs are torn down: a unit that raised may crash that (README)
            said = [f"\nwhat unit {u} logged last:\n" + "\n".join(messages[-4:])
                    for u, (failed, messages, _) in ((u, reported(s)) for u, s in slaves.items()) if failed and messages]
            (folder / "error.txt").write_text(f"{error}\n" + "".join(said))
        for u, slave in slaves.items():  # what the units warned of, once each
            for text in reported(slave)[2]:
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
