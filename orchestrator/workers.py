"""Units in worker processes (``execution = "concurrent"``): each FMU is loaded and stepped in a process
of its own, behind the slave protocol, so a unit that crashes takes only its process with it.

Written by hand: the master's algorithm is ours (orchestrator/master.py), and this is its transport.
``WorkerSlave`` is what the master holds; ``_serve`` runs in the worker, an orchestrator.fmi.FmuSlave
inside. Each call is one request and one reply over a pipe; the master's prepared getters and setters
are prepared in the worker too, so a move sends a short key and its values, not the value references.

A worker never outlives the master: it asks the kernel to kill it when its parent dies
(PR_SET_PDEATHSIG, Linux), ignores Ctrl-C (the master stops the run and then its workers), and exits
when its pipe closes. Values go through the pipe, pickled; a unit on the wall clock (orchestrator.paced)
meets the master in a shared memory block instead, so that its loop never waits for a reply
(docs/design.md, "Real time: the device never waits").
"""

import multiprocessing
import os
import signal
import sys
import time
from pathlib import Path

from orchestrator.errors import Finished, ScenarioError, SimulationError

START_TIMEOUT = 120.0  # s for a worker to import, extract its FMU and instantiate it


class WorkerSlave:
    """An FMU in a worker process, behind FmuSlave's protocol (setup, get/set values, prepared getters
    and setters, step, terminate). Raises SimulationError naming the unit when its worker dies."""

    def __init__(self, path, name: str, parameters: dict | None = None):
        self.path, self.name = Path(path), name
        self._warnings: list[str] = []  # what the unit logged as warnings, once each (kept at terminate)
        self._prepared = 0
        self._stepping = False  # a step started (start_step) whose reply has not been read
        ctx = multiprocessing.get_context("spawn")  # a fresh interpreter: nothing of the master's FMUs inherited
        self._conn, child = ctx.Pipe()
        self.process = ctx.Process(target=_serve, args=(child, str(path), name, dict(parameters or {}), os.getpid()),
                                   name=f"norton-cosim unit {name}", daemon=True)
        self.process.start()
        child.close()
        if not self._conn.poll(START_TIMEOUT):
            self._kill()
            raise SimulationError(f"unit {name}: its worker process did not start within {START_TIMEOUT:g} s")
        info = self._reply()
        self.resources = Path(info["resources"])

    # --- the protocol ------------------------------------------------------------------------------
    def configure(self, start_time=0.0):
        self._call("configure", start_time)

    def parameter_problems(self) -> list[str]:
        return self._call("parameter_problems")

    def setup(self, start_time=0.0):
        self._call("setup", start_time)

    def get_values(self, vtype: str, refs: list) -> list:
        return self._call("get_values", vtype, list(refs))

    def set_values(self, vtype: str, refs: list, values):
        self._call("set_values", vtype, list(refs), list(values))

    def getter(self, vtype: str, refs: list):
        key = self._prepare("getter", vtype, refs)
        return lambda: self._call("get", key)

    def setter(self, vtype: str, refs: list):
        key = self._prepare("setter", vtype, refs)
        return lambda values: self._call("set", key, list(values))

    def do_step(self, t: float, h: float):
        self._call("do_step", t, h)

    def start_step(self, t: float, h: float):
        """Start the step and return: the worker steps while the master goes on (``overlap = true``).
        The next call waits for it first; ``finish_step`` waits for it alone."""
        self._send("do_step", t, h)
        self._stepping = True

    def finish_step(self):
        """Wait for the step ``start_step`` started (raises what it raised); nothing when none is."""
        if self._stepping:
            self._stepping = False
            self._reply()

    def get(self, names) -> dict:
        return self._call("get", None, list(names))

    def set(self, values: dict):
        self._call("set", None, dict(values))

    @property
    def warnings(self) -> list[str]:
        """What the unit logged with status warning, each once."""
        if self.process.is_alive() and not self._conn.closed:
            try:
                self._warnings = self._call("warnings")
            except SimulationError:
                pass
        return self._warnings

    def cpu_seconds(self) -> float | None:
        """The worker process's CPU time so far (its FMU's set-up and steps), s; None when it cannot say."""
        try:
            return float(self._call("cpu"))
        except (SimulationError, OSError, EOFError):  # a worker that died, or its pipe closed
            return None

    def terminate(self):
        """Terminate the FMU in its worker, which then exits; a worker that does not is killed."""
        try:
            if self.process.is_alive() and not self._conn.closed:
                try:
                    self.finish_step()
                except SimulationError:  # a step that failed: the run reports it; the worker still stops
                    pass
                self._warnings = self._call("terminate")
        except SimulationError:
            pass
        finally:
            self._conn.close()
            self.process.join(10.0)
            if self.process.is_alive():
                self._kill()

    # --- transport ---------------------------------------------------------------------------------
    def _prepare(self, kind, vtype, refs) -> int:
        self._prepared += 1
        self._call("prepare", self._prepared, kind, vtype, list(refs))
        return self._prepared

    def _call(self, op, *args):
        self.finish_step()
        self._send(op, *args)
        return self._reply()

    def _send(self, op, *args):
        try:
            self._conn.send((op, args))
        except (BrokenPipeError, ConnectionResetError, OSError):
            raise self._died() from None

    def _reply(self):
        try:
            status, value = self._conn.recv()
        except (EOFError, ConnectionResetError, OSError):
            raise self._died() from None
        if status == "ok":
            return value
        if status == "finished":
            raise Finished(*value)
        if status == "scenario":
            raise ScenarioError(value)
        raise SimulationError(value)

    def _died(self) -> SimulationError:
        self.process.join(2.0)
        code = self.process.exitcode
        how = f"signal {-code}" if code is not None and code < 0 else f"exit code {code}"
        return SimulationError(f"unit {self.name}: its worker process (pid {self.process.pid}) died ({how})")

    def _kill(self):
        self.process.kill()
        self.process.join(5.0)


def die_with_parent(parent: int):
    """Have the kernel kill this process when the master dies (Linux), and make sure it has not already."""
    if sys.platform.startswith("linux"):
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    if os.getppid() != parent:
        os._exit(1)


def _serve(conn, path: str, name: str, parameters: dict, parent: int):
    """The worker: an FmuSlave answering the master's requests until terminate or a closed pipe."""
    die_with_parent(parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the master's to handle
    from threadpoolctl import threadpool_limits

    from orchestrator.fmi import FmuSlave

    with threadpool_limits(limits=1):  # one BLAS thread, as the master's own process uses
        try:
            slave = FmuSlave(path, name, parameters)
        except Exception as exc:
            conn.send(_failure(exc))
            return
        conn.send(("ok", {"resources": str(slave.resources), "variables": list(slave.variables)}))
        prepared = {}
        while True:
            try:
                op, args = conn.recv()
            except (EOFError, OSError):  # the master is gone: free the FMU and go
                slave.terminate()
                return
            try:
                if op == "get":
                    key, *rest = args
                    value = prepared[key]() if key is not None else slave.get(*rest)
                elif op == "set":
                    key, values = args
                    value = prepared[key](values) if key is not None else slave.set(values)
                elif op == "prepare":
                    key, kind, vtype, refs = args
                    prepared[key] = getattr(slave, kind)(vtype, refs)
                    value = None
                elif op == "run":  # a module-level function of another module's, sent by reference:
                    operation, rest = args  # the paced loop (orchestrator.paced.loop) plugs in so
                    value = operation(slave, prepared, rest)
                elif op == "warnings":
                    value = list(slave.warnings)
                elif op == "cpu":  # this process's CPU time so far, s (timing.json)
                    value = time.process_time()
                elif op == "terminate":
                    slave.terminate()
                    conn.send(("ok", list(slave.warnings)))
                    return
                else:
                    value = getattr(slave, op)(*args)
                conn.send(("ok", value))
            except Exception as exc:
                conn.send(_failure(exc))


def _failure(exc) -> tuple:
    """An exception as a reply the master raises again (exceptions with their own arguments do not
    pickle back as they were)."""
    if isinstance(exc, Finished):
        return "finished", (exc.unit, exc.time)
    if isinstance(exc, ScenarioError):
        return "scenario", exc.problems
    if isinstance(exc, SimulationError):
        return "simulation", str(exc)
    return "simulation", f"{type(exc).__name__}: {exc}"
