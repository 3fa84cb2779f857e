"""What the master asks of a unit (a slave) and of an observer, written down: the methods every one has,
and the optional capabilities some offer, each a protocol the master checks once, when it is made.

A slave is anything with Slave's five methods: orchestrator.fmi.FmuSlave for an FMU, WorkerSlave for one
in a worker process, a test's mock. What it may offer beyond them:

- PreparesExchange: ``getter(vtype, refs)`` -> a function reading those values, ``setter`` likewise
  (FmuSlave builds the ctypes buffers once; without it each read goes through get_values);
- StepsInBackground: ``start_step(t, h)`` and ``finish_step()``, for ``overlap = true``;
- StepsInside: ``fixed_internal_step``, the step (s) its FMU takes inside any doStep, or None
  (orchestrator.master, "Steps inside one call");
- Reports: ``failed``, ``messages`` and ``warnings``, what it logged;
- HasResources: ``resources``, the extracted FMU's resources folder (its field meshes).

An observer has ``on_tick(master, tick)`` and ``close()``, and may say ``every`` (ticks between its
calls: 1), ``idle`` (nothing to do: never called) and ``touches_units`` (False: it reads and writes no
unit between its calls, so the master may give a unit several steps per call across them).
"""

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable


class Slave(Protocol):
    """What the master needs of every unit."""

    def setup(self, start_time: float) -> None: ...
    def get_values(self, vtype: str, refs: list) -> list: ...
    def set_values(self, vtype: str, refs: list, values) -> None: ...
    def do_step(self, t: float, h: float) -> None: ...
    def terminate(self) -> None: ...


@runtime_checkable
class PreparesExchange(Protocol):
    def getter(self, vtype: str, refs: list): ...
    def setter(self, vtype: str, refs: list): ...


@runtime_checkable
class StepsInBackground(Protocol):
    def start_step(self, t: float, h: float) -> None: ...
    def finish_step(self) -> None: ...


@runtime_checkable
class StepsInside(Protocol):
    fixed_internal_step: float | None


@runtime_checkable
class Reports(Protocol):
    failed: bool
    messages: list
    warnings: list


@runtime_checkable
class HasResources(Protocol):
    resources: Path


@dataclass(frozen=True)
class Capabilities:
    """What one slave offers beyond Slave's methods, found once."""

    prepares_exchange: bool
    steps_in_background: bool
    internal_step: float | None
    reports: bool

    @classmethod
    def of(cls, slave) -> "Capabilities":
        step = slave.fixed_internal_step if isinstance(slave, StepsInside) else None
        return cls(isinstance(slave, PreparesExchange), isinstance(slave, StepsInBackground),
                   step if isinstance(step, float) else None, isinstance(slave, Reports))


class Observer(Protocol):
    def on_tick(self, master, tick: int) -> None: ...
    def close(self) -> None: ...


@dataclass(frozen=True)
class Watching:
    """How the master calls one observer, found once: every how many ticks, whether at all, and whether
    it reads or writes units at its calls."""

    every: int
    idle: bool
    touches_units: bool

    @classmethod
    def of(cls, observer) -> "Watching":
        return cls(max(1, int(getattr(observer, "every", 1) or 1)), bool(getattr(observer, "idle", False)),
                   bool(getattr(observer, "touches_units", True)))


def reported(slave) -> tuple[bool, list, list]:
    """(failed, messages, warnings) of a slave that reports them; (False, [], []) of one that does not."""
    if isinstance(slave, Reports):
        return bool(slave.failed), list(slave.messages), list(slave.warnings)
    return False, [], []


def resources_of(slave) -> Path | None:
    return slave.resources if isinstance(slave, HasResources) else None
