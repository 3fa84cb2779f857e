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

A unit marked ``overlap = true`` (one, the slowest) steps while the faster units step its next interval:
at its tick the master sets its inputs and, when its Integer output ``overlap.wait`` reads 0, starts its
step and goes on; at its next tick it waits for that step to end, moves what the step gave (one of its
steps late, which a consumer of a pipelined Norton port makes exact: docs/design.md), and starts the next.
When ``overlap.wait`` reads 1 (a region switch, the coarse mesh rendering the tool) the step is taken
in order as above. Observers' reads of the unit during its step wait for it (``when_settled``).

Steps inside one call: a unit whose FMU declares a fixed internal step equal to its step in the
description (FMI 3 ``fixedInternalStepSize``, with variable communication steps) takes, in a run to a
stop time, the steps between two points where anything it reads can change or anything of it is read
in one doStep: the span is the greatest common divisor of the steps of the units it is linked to, of
the units that decide activation and of the observers' intervals (an observer that reads or writes no
unit, like a progress bar, says so with ``touches_units = False``; one without ``every``, like the
real-time pacer, makes the span one tick: no such run takes several steps at once). What it reads is
held over the span and nobody reads it within, so the results are those of its steps one by one.
The device of the paper's demo then costs one call per fine step instead of four.

``algorithm = "jacobi"`` in a description drops phase 1: every unit steps on the values moved at the
last tick, as fixed-step masters such as libcosim do. That is only for comparisons: a Norton port's
provider then corrects with the consumer's force of one step before (docs/design.md, "Three levels, one order of exchange").
"""

import math
import time

import numpy as np

import ports
from orchestrator.batches import Batch, batches_of, condition_token, prepared
from orchestrator.errors import SimulationError
from orchestrator.protocols import Capabilities, Watching
from orchestrator.system import ResolvedSystem, elements


class Master:
    """Steps ``slaves`` (unit name -> a Slave, orchestrator.protocols) as ``system`` says; observers
    (orchestrator.protocols.Observer) get ``on_tick(master, T)``."""

    def __init__(self, system: ResolvedSystem, slaves: dict, observers=()):
        self.system, self.slaves, self.observers = system, slaves, list(observers)
        self.ticks = system.ticks
        self.units = [u for u in system.step_order() if u in slaves]  # fastest first
        self.batches = batches_of(system)
        for b in self.batches:
            self._prepare_moves(b)
        self.into = {u: [b for b in self.batches if b.target == u] for u in slaves}
        self.tick = 0
        self.active = frozenset(slaves)
        # per conditioned unit: ((deciding unit, value reference), the Condition that activates it); and per
        # deciding unit the references its conditions read, in one call
        self._activation = [(u, (c.unit, system.variables[c.unit][c.variable].value_reference), c)
                            for u, c in ((u, system.description.units[u].active_when) for u in slaves) if c is not None]
        # a conditioned connection's token joins the active set like a unit while its condition holds
        self._activation += list({condition_token(c): (condition_token(c), (c.unit, system.variables[c.unit][
            c.variable].value_reference), c) for c in (c.condition for c in system.description.connections)
            if c is not None}.values())
        self._condition_refs = {}
        for _, (unit, ref), _ in self._activation:
            refs = self._condition_refs.setdefault(unit, [])
            if ref not in refs:
                refs.append(ref)
        self._deciders = set(self._condition_refs)
        self._last_read = {}  # (deciding unit, value reference) -> the value read at the last evaluation
        self._tally = {u: [0, 0.0, 0] for u in slaves}  # per unit: steps, wall time inside them, calls (timing.json)
        # hot-path constants: float times (a unit's step exact), and per pattern of ticks the batches to move
        self._start, self._base = float(system.description.start_time), float(system.base_tick)
        self._h = {u: float(self.ticks[u] * system.base_tick) for u in slaves}
        self._plans = {}
        self._jacobi = system.description.algorithm == "jacobi"
        self._gates = {}  # (unit, value reference) -> a gate's value read since the unit last changed
        period = math.lcm(*self.ticks.values()) if self.ticks else 1  # the pattern of ticks repeats with it
        self._period = period if period <= 100_000 else None
        # observers with an ``every`` (ticks) are called only then; an ``idle`` one (nothing to record) never
        # what each slave offers beyond Slave's methods, and how each observer is called: found once here
        # (orchestrator.protocols)
        self.capabilities = {u: Capabilities.of(s) for u, s in slaves.items()}
        self._watching = [(Watching.of(o), o) for o in self.observers]
        self._observers = [(w.every, o) for w, o in self._watching if not w.idle]
        # units whose FMU takes its steps inside one call (module docstring, "Steps inside one call")
        self._inside = {u for u in self.units if self._steps_inside(u)}
        self._fusing = False  # in a run that may give them several steps per call (run)
        self._spans = {}  # active set -> unit -> its steps' span in ticks, where it takes several per call
        self._cycle_sets = {False: {}, True: {}}  # by _fusing: active set -> the plan of each phase of the tick cycle
        self._cycles = self._cycle_sets[False]
        self._overlap = self._overlapped(system, slaves)  # (unit, its overlap.wait getter) or None
        if self._overlap is not None:
            self._inside.discard(self._overlap[0])
        self.in_flight = None  # (unit, tick its step started, the batches its outputs move in, whether it decides)
        self._later = []  # observers' reads of the unit in flight: fn(slave), called when its step has ended
        self._latest = {}  # key -> the value ``latest`` last read
        self._asked = set()  # the keys whose read waits for the step in flight
        self.overlapped_steps = 0  # the overlapped unit's steps that ran while the faster units stepped
        self.stop_requested = False
        self.initialized = False

    def _overlapped(self, system, slaves):
        names = [u for u in slaves if system.description.units[u].overlap]
        if not names:
            return None
        u = names[0]
        slave = slaves[u]
        if not self.capabilities[u].steps_in_background:
            raise SimulationError(f"unit {u}: overlap = true, but its slave cannot step in the background (it "
                                  "runs in a worker process of its own: orchestrator/workers.py)")
        return u, prepared(slave, "getter", "Integer", [system.variables[u][ports.OVERLAP_WAIT].value_reference])

    def _steps_inside(self, u) -> bool:
        step = self.capabilities[u].internal_step
        return (step is not None and not self._jacobi and u not in self._deciders
                and abs(step - self._h[u]) <= 1e-9 * self._h[u])

    def _span(self, u) -> int:
        """``u``'s ticks per call in the current active set (module docstring): its own step's, or the
        greatest common divisor of what it meets, where that is a multiple of it."""
        spans = self._spans.get(self.active)
        if spans is None:
            spans = self._spans[self.active] = {}
            linked = {}
            for b in self.batches:
                if self._serves(b) and b.source in self.active and b.target in self.active:
                    linked.setdefault(b.source, set()).add(b.target)
                    linked.setdefault(b.target, set()).add(b.source)
            meets = [w.every for w, _ in self._watching if w.touches_units and not w.idle]
            meets += [self.ticks[d] for d in self._deciders]
            for v in self._inside & self.active:
                span = math.gcd(*meets, *(self.ticks[w] for w in linked.get(v, ()) if w != v))
                if span > self.ticks[v] and span % self.ticks[v] == 0:
                    spans[v] = span
        return spans.get(u, self.ticks[u])

    def when_settled(self, unit: str, read):
        """``read(slave)`` of ``unit`` now, or, while its step is in flight, when that step has ended (in
        the order asked): what it reads is then what it would have been right after the step."""
        if self.in_flight is not None and self.in_flight[0] == unit:
            self._later.append(read)
        else:
            read(self.slaves[unit])

    def latest(self, unit: str, key, read):
        """``read()`` of ``unit`` without waiting for it (the live page, which must not hold the master up):
        its value now, or, while the unit's step is in flight, the value of the last read of ``key`` (None
        before any), read again when that step has ended."""
        if key not in self._asked:
            self._asked.add(key)

            def take(_slave):
                self._asked.discard(key)
                self._latest[key] = read()
            self.when_settled(unit, take)
        return self._latest.get(key)

    def settle(self):
        """Wait for the overlapped unit's step in flight, if any, and do what its end does: the active set
        checked (the step must not have changed it: its overlap.wait read 0), its outputs moved, the
        observers' reads of it made."""
        if self.in_flight is None:
            return
        u, started, batches, decides = self.in_flight
        self.in_flight = None
        slave, tally = self.slaves[u], self._tally[u]
        t0 = time.perf_counter()
        slave.finish_step()
        tally[1] += time.perf_counter() - t0
        self._gates_stale(u)
        later, self._later = self._later, []
        for read in later:
            read(slave)
        if decides:
            before = self.active
            newly = self._evaluate_activation()
            if self.active != before or newly:
                raise SimulationError(f"unit {u}: its step ending at t = {self.time_of(started):g} s changed the "
                                      "active units, though its overlap.wait read 0 before it (its faster units "
                                      "have already stepped on): its FMU must report 1 for such a step")
        for b in batches:
            self._move(b)

    @property
    def steps(self) -> dict:
        """Unit name -> steps taken."""
        return {u: n for u, (n, _, _) in self._tally.items()}

    @property
    def calls(self) -> dict:
        """Unit name -> doStep calls made (fewer than its steps where it takes several per call)."""
        return {u: calls for u, (_, _, calls) in self._tally.items()}

    @property
    def step_seconds(self) -> dict:
        """Unit name -> wall time inside its steps, timed by the master around each FMI call alone."""
        return {u: seconds for u, (_, seconds, _) in self._tally.items()}

    def time_of(self, tick: int) -> float:
        return self._start + tick * self._base

    def _plan(self, T: int) -> tuple:
        """What tick T does with the current active set, computed once per phase of the tick cycle:
        (per ending unit in step order: (name, batches pulled into it, its slave, its step in ticks,
        its step in s, its tally of steps and seconds), batches moved after the tick, whether a unit
        that decides activation stepped, the ending units)."""
        if self._period:  # a list per active set, indexed by phase (_advance reads it inline)
            cycle = self._cycles.setdefault(self.active, [None] * self._period)
            plan = cycle[T % self._period]
            if plan is None:
                plan = cycle[T % self._period] = self._new_plan(self._ending(T))
            return plan
        # rates whose cycle is too long to keep a plan per phase: one per pattern of ending units
        ending = self._ending(T)
        plan = self._plans.get((ending, self.active, self._fusing))
        if plan is None:
            plan = self._plans[(ending, self.active, self._fusing)] = self._new_plan(ending)
        return plan

    def _ending(self, T: int) -> tuple:
        """The active units whose step (or call, "Steps inside one call") ends at tick T, in step order."""
        span = self._span if self._fusing else self.ticks.__getitem__
        return tuple(u for u in self.units if u in self.active and T % span(u) == 0)

    def _new_plan(self, ending: tuple) -> tuple:
        stepped, steps, pulled = set(), [], set()
        for u in ending:
            pulls = [] if self._jacobi else [b for b in self.into[u] if b.source in stepped and self._serves(b)]
            span = self._span(u) if self._fusing else self.ticks[u]
            steps.append((u, pulls, self.slaves[u], span, span * self._base, self._tally[u], span // self.ticks[u]))
            stepped.add(u)
            pulled.update(id(b) for b in pulls)
        # a batch pulled into a unit that stepped after its source holds still, unless an output
        # of it depends directly on inputs (moved after the tick)
        after = [b for b in self.batches if self._moves_after(b, stepped)
                 and not (id(b) in pulled and not self._feeds_through(b))]
        return steps, after, bool(self._deciders.intersection(ending)), ending

    def _feeds_through(self, b: Batch) -> bool:
        """Whether an output of ``b`` depends directly on an input of its source."""
        declared = self.system.dependencies.get(b.source, {})
        return any(declared.get(name) for name in b.names)

    def _moves_after(self, b: Batch, stepped) -> bool:
        """Whether ``b`` moves after a tick in which ``stepped`` stepped (phase 3)."""
        return (b.target in self.active and b.source in stepped and b.source in self.active and self._serves(b)
                and (self._jacobi or not self._pulled_before_step(b)))

    def _serves(self, b: Batch) -> bool:
        """Whether ``b``'s connection condition, if it has one, holds (its token is in the active set)."""
        return b.token is None or b.token in self.active

    # --- moving values ---------------------------------------------------------------------------
    def _prepare_moves(self, b: Batch):
        """The batch's getters and setters, prepared once (all links; the ungated ones; the gate)."""
        source, target = self.slaves[b.source], self.slaves[b.target]
        b.get_all = prepared(source, "getter", b.vtype, b.out_refs)
        b.set_all = prepared(target, "setter", b.vtype, b.in_refs)
        b.get_gate = prepared(source, "getter", "Integer", [b.gate]) if b.gate is not None else None
        out_refs, in_refs, _ = b.ungated
        b.get_ungated = prepared(source, "getter", b.vtype, out_refs) if out_refs else None
        b.set_ungated = prepared(target, "setter", b.vtype, in_refs) if out_refs else None

    def _move(self, b: Batch, force=False):
        get, set_, names = b.get_all, b.set_all, b.names
        if b.gate is not None:
            key = (b.source, b.gate)
            version = self._gates.get(key)
            if version is None:
                version = self._gates[key] = b.get_gate()[0]
            if version == b.moved_at and not force:
                if b.get_ungated is None:
                    return
                get, set_, names = b.get_ungated, b.set_ungated, b.ungated[2]
            else:
                b.moved_at = version
                if b.self_gated:  # the gate's value is the batch's one value
                    set_([version])
                    self._gates_stale(b.target)
                    return
        values = get()
        if b.vtype == "Real" and not math.isfinite(sum(values)):
            bad = np.flatnonzero(~np.isfinite(np.asarray(values, dtype=float)))
            if bad.size:
                variables = self.system.variables[b.source]
                entries = [e for n in names for e in elements(variables[n])] if variables else list(names)
                raise SimulationError(f"unit {b.source}: output {entries[bad[0]]} is {values[bad[0]]} "
                                      f"at t = {self.time_of(self.tick):g} s")
        set_(values)
        self._gates_stale(b.target)

    def _gates_stale(self, unit):
        """Forget the gate values read from ``unit``: it stepped or took inputs, so they may change."""
        if self._gates:
            for key in [k for k in self._gates if k[0] == unit]:
                del self._gates[key]

    def _pulled_before_step(self, b: Batch) -> bool:
        """A slower target whose step is a multiple of the source's gets these values right before
        its own step (phase 1), so moving them at every one of the source's points is wasted work."""
        ks, kt = self.ticks[b.source], self.ticks[b.target]
        return kt > ks and kt % ks == 0

    def _evaluate_activation(self):
        """The active set from the deciding units' Integers, each unit's read in one call (two regions'
        conditions on one variable of the coarse mesh: one FMI call per coarse step, not two)."""
        read = {}
        for unit, refs in self._condition_refs.items():
            read.update(((unit, r), int(x)) for r, x in zip(refs, self.slaves[unit].get_values("Integer", refs)))
        active = set(self.slaves).difference(u for u, _, _ in self._activation)  # (tokens are not slaves)
        active.update(u for u, key, condition in self._activation if condition.holds(read[key]))
        newly = active - self.active
        # a unit active before and after whose condition's variable changed (``!= -1``: a child following
        # the active region, which now serves another) starts afresh as a newly active one does: every
        # input moves into it now, so it takes over exactly as a unit of that region alone would
        last, self._last_read = self._last_read, read
        newly |= {u for u, key, _ in self._activation if u in active and key in last and last[key] != read[key]}
        self.active = frozenset(active)
        return newly

    # --- running -----------------------------------------------------------------------------------
    def initialize(self, on_setup=None):
        """Set every unit up (where our units build their matrices and factors) and move the first values.
        ``on_setup(unit, index, count)`` is called before each unit's set-up (a progress display: on a large
        body one unit's takes a minute)."""
        start = self.system.description.start_time
        for i, u in enumerate(self.units):
            if on_setup is not None:
                on_setup(u, i, len(self.units))
            self.slaves[u].setup(start)
        self.active = frozenset()
        self._evaluate_activation()
        for b in self.batches:
            if b.source in self.active and b.target in self.active and self._serves(b):
                self._move(b, force=True)
        for _, o in self._observers:
            o.on_tick(self, 0)
        self.initialized = True

    def step_tick(self, clock=time.perf_counter):
        """Advance one base tick."""
        self._advance(self.tick + 1, clock)

    def request_stop(self):
        """Stop ``run`` before its next tick (safe from a signal handler)."""
        self.stop_requested = True

    def run(self, stop_time: float | None = None, should_stop=None):
        """Run to ``stop_time`` (default the description's), or until ``should_stop()`` turns true or
        ``request_stop()`` is called."""
        stop = self.system.description.stop_time if stop_time is None else stop_time
        end = self.system.tick_of(stop - self.system.description.start_time)
        if not self.initialized:
            self.initialize()
        # several steps per call only from and to a point where every unit's step ends: each call then
        # ends by the stop (a run stopped before it brings them to the tick it stopped at: _catch_up)
        period = self._period
        self._fusing = bool(self._inside) and period is not None and self.tick % period == 0 and end % period == 0
        self._cycles = self._cycle_sets[self._fusing]
        try:
            self._advance(end, should_stop=should_stop, stoppable=True)
            if self._fusing:
                self._catch_up()
        finally:
            self._fusing, self._cycles = False, self._cycle_sets[False]
        self.settle()
        self.stop_requested = False  # a request stops one run

    def _catch_up(self):
        """After a run stopped between two calls of a unit that takes several steps per call: its steps
        from its last call to the master's tick, in one call (nothing it reads has changed since)."""
        T = self.tick
        for u in self._inside & self.active:
            span, k = self._span(u), self.ticks[u]
            last, due = T - T % span, T - T % k
            if due > last:
                self.slaves[u].do_step(self._start + last * self._base, (due - last) * self._base)
                self._tally[u][0] += (due - last) // k
                self._tally[u][2] += 1
                self._gates_stale(u)

    def _advance(self, end: int, clock=time.perf_counter, should_stop=None, stoppable=False):
        """Tick after tick up to tick ``end`` (``stoppable``: before each, unless a stop was requested or
        ``should_stop()`` is true). One loop, with what every tick reads held in locals: on a trivial
        unit the master's own share of a tick (outside the timed step) fell from 0.50 to 0.34 us."""
        cycles, period, start, base = self._cycles, self._period, self._start, self._base
        gates, observers, move, overlap = self._gates, self._observers, self._move, self._overlap
        T, cycle = self.tick, None  # the active set's plans by phase: it changes only where a unit decides
        while T < end:
            if stoppable and (self.stop_requested or (should_stop is not None and should_stop())):
                break
            T += 1
            self.tick = T
            if gates:
                gates.clear()
            if cycle is None:
                cycle = cycles.get(self.active)
            plan = cycle[T % period] if cycle is not None else None
            unit_steps, after, decides, ending = plan if plan is not None else self._plan(T)
            for u, pulls, slave, ticks, h, tally, n in unit_steps:
                if overlap is not None and u == overlap[0]:
                    self.settle()
                    for b in pulls:
                        move(b)
                    if not overlap[1]()[0]:  # its step may run while the faster units step on
                        t0 = clock()
                        slave.start_step(start + (T - ticks) * base, h)
                        tally[1] += clock() - t0
                        tally[0] += n
                        tally[2] += 1
                        self.overlapped_steps += 1
                        self._gates_stale(u)
                        held = [b for b in after if b.source == u]
                        after = [b for b in after if b.source != u]
                        self.in_flight = (u, T, held, decides and u in self._deciders)
                        decides = decides and any(d in self._deciders for d in ending if d != u)
                        continue
                else:
                    for b in pulls:
                        move(b)
                t0 = clock()  # timed here, not by a wrapper around each slave: a call per step costs
                slave.do_step(start + (T - ticks) * base, h)
                tally[1] += clock() - t0
                tally[0] += n
                tally[2] += 1
                if gates:  # (the check inline: a call per step costs, as on a trivial unit)
                    self._gates_stale(u)
            if not decides:
                for b in after:
                    move(b)
            else:
                before = self.active
                newly = self._evaluate_activation()
                if self.active == before and not newly:
                    for b in after:
                        move(b)
                else:  # a switch (rare): judged afresh against the new active set
                    cycle = None
                    served = [b for b in self.batches if self._serves(b)]
                    fresh = [b for b in served if b.target in newly or b.token in newly]
                    for b in fresh:  # first everything into a unit that serves again, then what it provides:
                        if b.source in self.active:  # its outputs are read with its new inputs, and the
                            move(b, force=True)  # units it serves start the next tick on its data
                    provided = [b for b in served if b.source in newly and b not in fresh and b.target in self.active]
                    for b in provided:
                        move(b, force=True)
                    for b in served:
                        if b not in fresh and b not in provided and self._moves_after(b, ending):
                            move(b)
            for every, o in observers:
                if not T % every:
                    o.on_tick(self, T)

    def terminate(self):
        problems = []
        if self.in_flight is not None:  # a run stopped by an error elsewhere: its last step ends first
            unit = self.in_flight[0]
            try:
                self.settle()
            except Exception as exc:
                problems.append(f"unit {unit}: its last step failed: {exc}")
                self.in_flight, self._later = None, []
                self._asked.clear()
        for u, s in self.slaves.items():
            try:
                s.terminate()
            except Exception as exc:  # gather them all: one unit failing to stop must not hide another
                problems.append(f"unit {u}: terminate failed: {exc}")
        if problems:
            raise SimulationError("; ".join(problems))

