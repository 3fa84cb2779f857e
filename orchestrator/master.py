"""The generic multi-rate master: integer ticks, fast-first stepping, values moved in dependency order.

Written by hand: no co-simulation library offers the order the Norton port needs. At each tick T:

1. the active units whose step ends at T step, fastest first; before its step a unit receives the
   outputs of the units that have just reached T before it (a slower unit steps [T - H, T] only after
   every faster unit has finished that interval). Units of equal rate step in the description's order,
   except that a port's consumer steps before its provider, and a later one reads an earlier one's new
   outputs (Gauss-Seidel);
2. the activation conditions are evaluated;
3. the outputs of the units that stepped are moved to the active units, in the order of the declared
   direct-feedthrough dependencies (coarse outputs, then fine inputs, then fine outputs, then device
   inputs); a unit that has just become active receives all its inputs.

Between its communication points a faster unit keeps reading a slower unit's outputs as they were at
the slower unit's last communication point. The master knows slaves, links and ticks, nothing else.

``algorithm = "jacobi"`` in a description drops phase 1: every unit steps on the values moved at the
last tick, as fixed-step masters such as libcosim do. That is only for comparisons: a Norton port's
provider then corrects with the consumer's force of one step before (see README, "Other masters").
"""

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from orchestrator.errors import SimulationError
from orchestrator.system import ResolvedSystem


class Slave(Protocol):
    """What the master needs of a unit (orchestrator.fmi.FmuSlave implements it for FMUs)."""

    def setup(self, start_time: float) -> None: ...
    def get_values(self, vtype: str, refs: list) -> list: ...
    def set_values(self, vtype: str, refs: list, values) -> None: ...
    def do_step(self, t: float, h: float) -> None: ...
    def terminate(self) -> None: ...


@dataclass
class Batch:
    """Links from one source to one target, of one type, moved with one get and one set."""

    source: str
    target: str
    vtype: str
    out_refs: list
    in_refs: list
    names: list  # output names, for error messages
    gate: int | None = None  # value reference of the Integer that must change for the batch to move
    moved_at: object = None  # the gate's value when the batch last moved


def batches_of(system: ResolvedSystem) -> list[Batch]:
    out = []
    for link in system.links:
        gate = link.gate.value_reference if link.gate is not None else None
        key = (link.source, link.target, link.output.type)
        if out and (out[-1].source, out[-1].target, out[-1].vtype) == key and out[-1].gate == gate:
            b = out[-1]
        else:
            b = Batch(*key, [], [], [], gate)
            out.append(b)
        b.out_refs.append(link.output.value_reference)
        b.in_refs.append(link.input.value_reference)
        b.names.append(link.output.name)
    return out


class Master:
    """Steps ``slaves`` (unit name -> Slave) as ``system`` says; observers get ``on_tick(master, T)``."""

    def __init__(self, system: ResolvedSystem, slaves: dict, observers=()):
        self.system, self.slaves, self.observers = system, slaves, list(observers)
        self.ticks = system.ticks
        self.units = [u for u in system.step_order() if u in slaves]  # fastest first
        self.batches = batches_of(system)
        self.into = {u: [b for b in self.batches if b.target == u] for u in slaves}
        self.tick = 0
        self.active = frozenset(slaves)
        self._conditions = [system.description.units[u].active_when for u in slaves
                            if system.description.units[u].active_when is not None]
        self._deciders = {c.unit for c in self._conditions}
        self.steps = {u: 0 for u in slaves}
        # hot-path constants: float times (a unit's step exact), and per pattern of ticks the batches to move
        self._start, self._base = float(system.description.start_time), float(system.base_tick)
        self._h = {u: float(self.ticks[u] * system.base_tick) for u in slaves}
        self._plans = {}
        self._jacobi = system.description.algorithm == "jacobi"

    def time_of(self, tick: int) -> float:
        return self._start + tick * self._base

    def _plan(self, ending: tuple) -> tuple:
        """(batches pulled into each ending unit, batches moved after the tick) for units ``ending``
        stepping with the current active set, in dependency order; computed once per pattern."""
        key = (ending, self.active)
        plan = self._plans.get(key)
        if plan is None:
            stepped, pulls = set(), {}
            for u in ending:
                pulls[u] = [] if self._jacobi else [b for b in self.into[u] if b.source in stepped]
                stepped.add(u)
            plan = self._plans[key] = (pulls, [b for b in self.batches if self._moves_after(b, stepped)])
        return plan

    def _moves_after(self, b: Batch, stepped) -> bool:
        """Whether ``b`` moves after a tick in which ``stepped`` stepped (phase 3)."""
        return (b.target in self.active and b.source in stepped and b.source in self.active
                and (self._jacobi or not self._pulled_before_step(b)))

    # --- moving values ---------------------------------------------------------------------------
    def _move(self, b: Batch, force=False):
        if b.gate is not None:
            version = self.slaves[b.source].get_values("Integer", [b.gate])[0]
            if version == b.moved_at and not force:
                return
            b.moved_at = version
        values = self.slaves[b.source].get_values(b.vtype, b.out_refs)
        if b.vtype == "Real":
            bad = np.flatnonzero(~np.isfinite(np.asarray(values, dtype=float)))
            if bad.size:
                raise SimulationError(f"unit {b.source}: output {b.names[bad[0]]} is {values[bad[0]]} "
                                      f"at t = {self.time_of(self.tick):g} s")
        self.slaves[b.target].set_values(b.vtype, b.in_refs, values)

    def _pulled_before_step(self, b: Batch) -> bool:
        """A slower target whose step is a multiple of the source's gets these values right before
        its own step (phase 1), so moving them at every one of the source's points is wasted work."""
        ks, kt = self.ticks[b.source], self.ticks[b.target]
        return kt > ks and kt % ks == 0

    def _evaluate_activation(self):
        active = set()
        for u in self.slaves:
            cond = self.system.description.units[u].active_when
            if cond is None:
                active.add(u)
                continue
            ref = self.system.variables[cond.unit][cond.variable].value_reference
            if int(self.slaves[cond.unit].get_values("Integer", [ref])[0]) == cond.value:
                active.add(u)
        newly = active - self.active
        self.active = frozenset(active)
        return newly

    # --- running -----------------------------------------------------------------------------------
    def initialize(self):
        start = self.system.description.start_time
        for u in self.units:
            self.slaves[u].setup(start)
        self.active = frozenset()
        self._evaluate_activation()
        for b in self.batches:
            if b.source in self.active and b.target in self.active:
                self._move(b, force=True)
        for o in self.observers:
            o.on_tick(self, 0)

    def step_tick(self):
        """Advance one base tick."""
        T = self.tick + 1
        self.tick = T
        ending = tuple(u for u in self.units if u in self.active and T % self.ticks[u] == 0)
        pulls, after = self._plan(ending)
        for u in ending:
            for b in pulls[u]:
                self._move(b)
            self.slaves[u].do_step(self.time_of(T - self.ticks[u]), self._h[u])
            self.steps[u] += 1
        before = self.active
        newly = self._evaluate_activation() if self._deciders.intersection(ending) else set()
        if self.active == before:
            for b in after:
                self._move(b)
        else:  # a switch (rare): judged afresh against the new active set
            for b in self.batches:
                if b.target in newly:
                    self._move(b, force=True)
                elif self._moves_after(b, ending):
                    self._move(b)
        for o in self.observers:
            o.on_tick(self, T)

    def run(self, stop_time: float | None = None, should_stop=None):
        """Run to ``stop_time`` (default the description's), or until ``should_stop()`` turns true."""
        stop = self.system.description.stop_time if stop_time is None else stop_time
        end = self.system.tick_of(stop - self.system.description.start_time)
        if self.tick == 0:
            self.initialize()
        while self.tick < end and not (should_stop and should_stop()):
            self.step_tick()

    def terminate(self):
        problems = []
        for u, s in self.slaves.items():
            try:
                s.terminate()
            except Exception as exc:  # gather them all: one unit failing to stop must not hide another
                problems.append(f"unit {u}: terminate failed: {exc}")
        if problems:
            raise SimulationError("; ".join(problems))

