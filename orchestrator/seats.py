"""Where ``norton-cosim check --behaviour`` seats a unit in the paper's palpation system, and the region
port's rules, read while that system runs (docs/ports.md, "Checking a unit").

A unit with the region port's consumer side (it takes ``region.Z``) sits where the paper's first fine mesh
does, serving region 0, and a unit with its provider side (it takes ``region.f``) where the coarse mesh
does; the default build's units fill the other seats and the default build's device presses 4 mm from
0.5 mm above the seat's part of the body (region 0; for a coarse mesh checked on the tool port, a spot that
no region covers, so that it renders the contact). Whatever port is checked, the unit then has every partner its other ports need, as in a run.

The region port's rules are read by an observer of that run (``RegionWatch``) at every step of the port's
provider, since a region's impedance is too wide to record: ``region.Z`` finite and symmetric positive
definite over its live DOFs, changing (with ``region.S``) only with ``region.version``, and the energy
at the port (the work of the mean port force on the port's displacement over each interval, exact for the
trapezoidal step the contract asks of a provider). In the middle of the run the observer also steps the
checked unit twice from one saved state and compares its outputs, then puts it back (save and restore).
"""

import numpy as np

import ports
from orchestrator.findings import ENERGY, FAIL, PASS, SKIP, Finding, energy_finding

DUT = "unit"  # the checked unit's name in the system it runs in
PARTNERS = ("CoarseMesh", "FineMesh")  # the default build's FMUs the body is made of
OVER_REGION_0 = [0.035, 0.04, 0.0405]  # m: 0.5 mm above the paper's block (top at 0.04), over region 0 only
OVER_NO_REGION = [0.09, 0.04, 0.0405]  # m: the same over a brick no region covers (regions span x 0.02-0.08)


def unit_entry(fmu, step: float, parameters=None, **more) -> dict:
    """A unit's table of a system description: its FMU, step, parameters (when any) and ``more``."""
    return {"fmu": str(fmu), "step": step} | ({"parameters": dict(parameters)} if parameters else {}) | more


def seat_of(variables: dict, port: str, role: str) -> str:
    """The seat of a unit whose variables (name -> causality) these are, checked on ``port`` as ``role``:
    a unit with a region port sits as that side's unit of the palpation system, a device as its device,
    a body with a tool port alone ("alone": pressed by the device with nothing else)."""
    if ports.region(ports.Z) in variables and variables[ports.region(ports.Z)] == "input":
        return "fine0"
    if ports.region(ports.F) in variables and variables[ports.region(ports.F)] == "input":
        return "coarse"
    if port == "tool" and role == "consumer":
        return "device"
    return "alone"


def palpation(seat: str, fmu, partners, seconds: float, parameters: dict, device: dict | None = None,
              signals=()) -> str:
    """The paper's palpation system (two regions, the coarse mesh rendering where neither is active) with
    ``fmu`` (its ``parameters`` given) in ``seat`` under the name DUT, the default build's units in the
    others; ``device``: the device's parameters; ``signals``: recorded besides the unit's tool port."""
    from pathlib import Path

    import tomli_w

    names = {"coarse": "coarse", "fine0": "fine0", "fine1": "fine1", "device": "device"}
    names[seat] = DUT
    coarse, fine = (Path(partners) / f"{name}.fmu" for name in PARTNERS)
    device_fmu = Path(partners) / "HapticDevice.fmu"

    def unit(name, path, step, given=None, **more):
        return unit_entry(fmu, step, parameters, **more) if names[name] == DUT else unit_entry(path, step, given, **more)

    c, d = names["coarse"], names["device"]
    units = {c: unit("coarse", coarse, 0.01)}
    for k in (0, 1):
        units[names[f"fine{k}"]] = unit(f"fine{k}", fine, 0.001, {"region_index": k},
                                        active_when=f"{c}.active_region == {k}")
    units[d] = unit("device", device_fmu, 0.00025, device)
    connections = []
    for k in (0, 1):
        f = names[f"fine{k}"]
        connections += [{"ports": [f"{c}.region", f"{f}.region"]}, {"ports": [f"{f}.tool", f"{d}.tool"]},
                        {"ports": [f"{c}.handover", f"{f}.handover"]}, {"ports": [f"{f}.release", f"{c}.release"]},
                        {"signal": [f"{c}.active_region", f"{f}.active_region"]}]
    connections.append({"ports": [f"{c}.tool", f"{d}.tool"], "active_when": f"{c}.active_region == -1"})
    recorded = list(dict.fromkeys([*signals, f"{c}.active_region"]))
    return tomli_w.dumps({"stop_time": seconds, "output_interval": 0.001, "visual_interval": 1.0, "units": units,
                          "connections": connections, "record": {"signals": recorded, "fields": []}})


class RegionWatch:
    """The run's observer for the region port's rules (see the module's text): ``provider`` and ``consumer``
    the port's two units, ``checked`` the one held to the rules (for a consumer, its energy counts its tool
    port too). Called at each of the consumer's steps."""

    def __init__(self, system, slaves, provider: str, consumer: str, checked: str, stop: float):
        self.system, self.slaves, self.checked = system, slaves, checked
        self.provider, self.consumer = slaves[provider], slaves[consumer]
        self.every = system.ticks[consumer]
        self.coarse_every = system.ticks[provider]
        self.consumer_name, self.provider_name = consumer, provider
        self.probe_at = int(round(0.5 * stop / system.base_tick / system.ticks[checked])) * system.ticks[checked]
        self.q = ports.region
        has = system.variables[provider]
        self.live = self.q(ports.N) in has
        self.has_s = self.q(ports.S) in has
        self.rows = 0
        self.not_finite = self.not_spd = self.silent = self.changes = 0
        self.work = self.tool_work = 0.0
        self.low = self.top = 0.0
        self.when_low = 0.0  # s: when the energy taken in was least
        self._last = None  # (u, Z, S, version) at the last provider step
        self.probe = None  # the save-and-restore finding's (same, detail), once probed

    def on_tick(self, master, T):
        if self.consumer_name in master.active:
            self._tool(master)
        if not T % self.coarse_every:
            self._region(master, T)
        if T == self.probe_at and self.probe is None:
            self.probe = self._probe(master, T)

    def _tool(self, master):
        """The work of the device on the consumer over its last step, from its tool port (tool.f on tool.v)."""
        if self.checked != self.consumer_name:
            return
        t = ports.tool
        names = [t(ports.F), t(ports.V)]
        if not all(n in self.system.variables[self.consumer_name] for n in names):
            return
        got = self.consumer.get(names)
        h = self.every * self.system.base_tick
        self.tool_work += h * float(np.asarray(got[names[0]], float).ravel() @ np.asarray(got[names[1]], float).ravel())

    def _region(self, master, T):
        q = self.q
        names = [q(ports.Z), q(ports.VERSION), q(ports.U), q(ports.F)] + ([q(ports.N)] if self.live else []) + (
            [q(ports.S)] if self.has_s else [])
        got = self.provider.get(names)
        u = np.asarray(got[q(ports.U)], float).ravel()
        n = int(np.asarray(got[q(ports.N)]).ravel()[0]) if self.live else u.size
        width = int(round(np.sqrt(np.asarray(got[q(ports.Z)]).size)))
        Z = np.asarray(got[q(ports.Z)], float).reshape(width, width)[:n, :n]
        S = np.asarray(got[q(ports.S)], float).reshape(width, width)[:n, :n] if self.has_s else None
        f = np.asarray(got[q(ports.F)], float).ravel()[:n]
        u, version = u[:n], int(np.asarray(got[q(ports.VERSION)]).ravel()[0])
        self.rows += 1
        if not (np.all(np.isfinite(Z)) and np.all(np.isfinite(u)) and np.all(np.isfinite(f))):
            self.not_finite += 1
            self._last = None
            return
        if n and np.trace(Z) != 0:  # (all zeros: the region is not served now)
            scale = np.abs(Z).max()
            if np.abs(Z - Z.T).max() > 1e-9 * scale or not np.linalg.eigvalsh(0.5 * (Z + Z.T))[0] > 1e-12 * scale:
                self.not_spd += 1
        if self._last is not None and self._last[0].size == u.size:
            last_u, last_Z, last_S, last_version = self._last
            moved = last_Z.shape == Z.shape and not np.array_equal(last_Z, Z)
            moved = moved or (S is not None and last_S is not None and last_S.shape == S.shape
                              and not np.array_equal(last_S, S))
            self.changes += moved
            self.silent += moved and version == last_version
            self.work += float(f @ (u - last_u))  # the mean force of the interval on its displacement
        taken = self.work if self.checked == self.provider_name else self.tool_work - self.work
        if taken < self.low:
            self.low, self.when_low = taken, master.time_of(T)
        self.top = max(self.top, taken)
        self._last = (u, Z, S, version)

    def _probe(self, master, T):
        """The checked unit stepped twice from one saved state, then put back: (same outputs, detail)."""
        slave = self.slaves[self.checked]
        names = [n for n, v in self.system.variables[self.checked].items()
                 if v.causality == "output" and v.type == "Real" and n.startswith(("region.", "tool."))]
        h = self.system.ticks[self.checked] * self.system.base_tick
        try:
            state = slave.save()
        except Exception as exc:  # (a unit that does not offer its state is not checked here)
            return None, f"the unit cannot save its state ({type(exc).__name__}: {exc})"
        runs = []
        for _ in range(2):
            slave.restore(state)
            slave.do_step(master.time_of(T), h)
            got = slave.get(names)
            runs.append([np.asarray(got[n], dtype=float) for n in names])
        slave.restore(state)
        same = all(np.array_equal(a, b, equal_nan=True) for a, b in zip(*runs))
        return same, f"at t = {master.time_of(T):g} s, {len(names)} port outputs compared"

    def close(self):
        pass

    def findings(self) -> list[Finding]:
        """The region port's findings for the checked unit's side."""
        provider = self.checked == self.provider_name
        out = [Finding("finite outputs", FAIL if self.not_finite else PASS,
                       f"region.Z, region.u or region.f not finite at {self.not_finite} of {self.rows} of the provider's "
                       "steps" if self.not_finite else f"region.Z, region.u and region.f finite at all {self.rows} steps")]
        if provider:
            out.append(Finding("Z symmetric positive definite", FAIL if self.not_spd else PASS,
                               f"region.Z is not symmetric positive definite over the live DOFs at {self.not_spd} of "
                               f"{self.rows} steps: the provider seen from the port must be a damper "
                               "(docs/ports.md, 'A provider's duties')" if self.not_spd else f"at all {self.rows} steps"))
            out.append(Finding("the version rule", FAIL if self.silent else PASS,
                               f"region.Z or region.S changed without region.version changing {self.silent} times: a "
                               "consumer takes them only with a new version (docs/ports.md, 'The version rule')"
                               if self.silent else f"region.Z and region.S changed only with region.version "
                               f"({self.changes} changes)"))
        whose = "the provider" if provider else "the consumer (through its region and tool ports)"
        if self.top <= 0.0 and self.low == 0.0:
            out.append(Finding(ENERGY, SKIP, "no energy crossed the region port: was the region touched?"))
        else:
            out.append(energy_finding(self.low, self.top, self.when_low, whose))
        if self.probe is None:
            out.append(Finding("save and restore", SKIP, "the run ended before the middle of its time"))
        elif self.probe[0] is None:
            out.append(Finding("save and restore", SKIP, self.probe[1]))
        else:
            out.append(Finding("save and restore", PASS if self.probe[0] else FAIL,
                               f"the same step from one saved state gives the same outputs ({self.probe[1]})"
                               if self.probe[0] else "the same step from one saved state gave different outputs: its "
                               f"state is not all saved ({self.probe[1]})"))
        return out
