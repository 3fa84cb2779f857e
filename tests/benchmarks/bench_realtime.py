"""End to end through FMI: real time on the paper's configuration, where the time goes, and the alternatives.

Run:  .venv/bin/python tests/benchmarks/bench_realtime.py        (about 9 minutes)
Prints tables and writes results/benchmarks/performance.md. Not a test: timings depend on the machine,
so compare ratios measured in one run. BLAS runs on one thread (the targets are for one core); each
timed run is repeated and the fastest kept, as the shared machine's load varies between runs.

Sections:
- realtime: models/systems/palpation.toml (paper's body, press-and-slide across two regions, coarse
  100 Hz, fine 1 kHz) with the device at 1, 4 and 8 kHz: set-up and stepping loop apart, real-time
  factors, achieved rates, the master's longest ticks (the region switch), the loop again with the fine
  meshes' products in single precision; one more run of each instrumented by layer (Layers: model code,
  FMU facades, FMI calls, master and recorders, per unit and per kind of call; FMI calls per fine tick
  and their cost), the tool port's calls repeated alone (warm); and, with py-spy installed (the bench
  extra), the 1 kHz run sampled:
  the share of its samples inside the units' code (models/), the facades (fmus/, pythonfmu's Python),
  FMI calls (ctypes and pythonfmu's C++) and the master with its recorders.
- monolithic: the same scenario against the body at fine resolution everywhere (10 x 8 x 4 Hex32,
  one system stepped at 1 ms), and against the monolithic body with the same mesh (both regions
  refined), unit level: cost per simulated second (the co-simulation in double and in single
  precision) and the rendered-force difference.
- overhead: a trivial FMU (y = k u) for 20000 steps: our master, a bare fmpy loop, libcosimpy.
- scaling: cost per fine step against the fine mesh's size (subdivision 2, 4, 6) and the parent's
  (5 x 4 x 2, 10 x 8 x 2, 15 x 12 x 3 bricks), and the device's step, unit level.
- cache: the device step warm, and after the fine step's dense products (which pass through the L2
  cache every step), unit level.
"""

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections import Counter
from contextlib import contextmanager
from pathlib import Path

for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):  # one core: BLAS too
    os.environ.setdefault(_name, "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from models.body import SOFT_TISSUE  # noqa: E402
from models.bodyconfig import BodyConfig  # noqa: E402
from models.fe import Dirichlet, box_mesh, mass, stiffness  # noqa: E402
from models.newmark import Newmark  # noqa: E402
from models.units.coarse import CoarseUnit  # noqa: E402
from models.units.contact import ToolPort, ToolSurface  # noqa: E402
from models.units.device import DeviceUnit  # noqa: E402
from models.units.fine import FineUnit  # noqa: E402
from reference.body import ReferenceBody, covering  # noqa: E402
from tests.benchmarks.bench_fe import machine  # noqa: E402
from tests.chains import TOOL_KEYS, hand_region_data  # noqa: E402
from tests.layered import DAMPED  # noqa: E402

H_FINE, H_COARSE = 1e-3, 1e-2
PALPATION = ROOT / "models" / "systems" / "palpation.toml"
FMU_METHOD = "splu-or-inverse"  # what the FMUs factor with (fmus/facade.py: FMU_FACTORIZATION)


# --- realtime: the palpation system through FMI -------------------------------------------------------
def ensure_fmus():
    build = ROOT / "fmus" / "build"
    if not all((build / f"{n}.fmu").is_file() for n in ("CoarseMesh", "FineMesh", "HapticDevice")):
        from fmus.build import build_all, load_config

        build_all(load_config(None), build)


def palpation_text(device_hz: float, precision: str = "double") -> str:
    text = PALPATION.read_text().replace('"../../fmus/build/', f'"{ROOT / "fmus" / "build"}/')
    text = re.sub(r"parameters = \{ region_index = (\d) \}", rf'parameters = {{ region_index = \1, precision = "{precision}" }}',
                  text)
    return text.replace("step = 0.00025\n", f"step = {1.0 / device_hz:g}\n")


REPEATS = 2  # timed runs of each configuration; the fastest is kept


@contextmanager
def timed_ticks(longer_than: float = 0.0):
    """Within it, each tick of any Master is timed (tick_timer.TickTimer, given to it last): yields the
    list it fills with (seconds, simulated time at the tick's end) of the ticks longer than
    ``longer_than`` s (a long run keeps only the few long ones: a list of every tick grew by 120 MB over
    10^6 ticks, and the garbage collector's passes over it showed as 20 ms ticks)."""
    from orchestrator import master
    from tests.benchmarks.tick_timer import timed_masters

    with timed_masters(master.Master, longer_than) as ticks:
        yield ticks


def fmi_run(device_hz: float, folder: Path, precision: str = "double") -> dict:
    """timing.json of the fastest of REPEATS runs of the palpation system (the fine meshes' products in
    ``precision``), with its longest ticks: "longest", [(seconds, simulated time at the tick's end)],
    the longest first (timed_ticks)."""
    from orchestrator.run import run_system

    path = folder / f"palpation_{device_hz:g}_{precision}.toml"
    path.write_text(palpation_text(device_hz, precision))
    assert f'precision = "{precision}"' in path.read_text()
    runs = []
    for k in range(REPEATS):
        with timed_ticks() as ticks:
            out = run_system(path, out=folder / f"run_{device_hz:g}_{precision}_{k}", progress=False)
        timing = json.loads((out / "timing.json").read_text())
        timing["longest"] = sorted(ticks, reverse=True)[:3]
        runs.append(timing)
    return min(runs, key=lambda t: t["loop_seconds"])


SAMPLED = """
import sys
sys.path.insert(0, {root!r})
from orchestrator.run import run_system
run_system({path!r}, out={out!r}, progress=False)
"""


def sampled_shares(device_hz: float, folder: Path):
    """Shares of the stepping loop's samples (py-spy, 500 Hz) by where the code runs, or None without
    py-spy. A sample counts for the units when any frame of its stack is in models/."""
    spy = shutil.which("py-spy") or (Path(sys.executable).parent / "py-spy")
    if not Path(spy).exists():
        return None
    path = folder / f"sampled_{device_hz:g}.toml"
    path.write_text(palpation_text(device_hz))
    script = folder / "sampled.py"
    script.write_text(SAMPLED.format(root=str(ROOT), path=str(path), out=str(folder / f"sampled_run_{device_hz:g}")))
    raw = folder / "samples.txt"
    subprocess.run([str(spy), "record", "-r", "500", "-f", "raw", "-o", str(raw), "--", sys.executable, str(script)],
                   check=True, capture_output=True)
    shares, total = Counter(), 0
    for line in raw.read_text().splitlines():
        stack, count = line.rsplit(" ", 1)
        frames = stack.split(";")
        if not any("Master._advance" in f for f in frames):
            continue  # set-up, termination, plots
        total += int(count)
        shares[_where(frames)] += int(count)
    return {k: v / total for k, v in shares.items()}


def _where(frames) -> str:
    if any(" (models/" in f for f in frames):
        return "units"
    if any(re.search(r" \((fmus/|pythonfmu/|\w+_fmu\.py)", f) for f in frames):
        return "facades"
    if "(orchestrator/fmi/" in frames[-1]:
        return "FMI calls"
    return "master and recorders"


FACADE_CALLS = ("do_step", "get_real", "set_real", "get_integer", "set_integer", "get_boolean", "set_boolean",  # FMI 2
                "get_float64", "set_float64", "get_int64", "set_int64")  # FMI 3 (Boolean: the same names)


class Layers:
    """Wall time of one run of the palpation system through FMI by layer, measured inside the process:
    per unit, the model code (models/: the unit's own methods, outermost call only), the FMU facade's
    Python around it (fmus/), the FMI calls themselves (ctypes and pythonfmu's C++: orchestrator.fmi's
    call minus the facade's), each split by the kind of call (a step, or a get/set: outputs computed when
    read, like the tool port's free step, are model code within a get). The master and its recorders
    are the loop minus all the FMI calls. Each wrapper costs about a microsecond per call, counted in the
    layer above it, so the outer layers come out somewhat high."""

    def __init__(self):
        self.time = Counter()  # (unit, layer, kind) -> s
        self.calls = Counter()  # (unit, kind) -> FMI calls made
        self.current = None  # the unit whose FMI call is under way (bench_ledger attributes its kernels so)

    def _timed(self, fn, key, clock=time.perf_counter):
        def timed(*args):
            t0 = clock()
            try:
                return fn(*args)
            finally:
                self.time[key] += clock() - t0
        return timed

    def install(self):
        """Wrap orchestrator.fmi's calls now and, once the master has initialized (the units built),
        each facade and unit found in the process. Returns the undo."""
        import gc

        from orchestrator import fmi, master

        raw, initialize = fmi.FmuSlave._raw_call, master.Master.initialize
        makers = {(cls, name): getattr(cls, name) for cls, name in ((fmi.Fmi2Slave, "_fmi2_do_step"),
                                                                     (fmi.Fmi3Slave, "_fmi3_do_step"))}
        layers = self

        def raw_call(slave, what, fn, *args):
            t0, before, layers.current = time.perf_counter(), layers.current, slave.name
            try:
                return raw(slave, what, fn, *args)
            finally:
                layers.current = before
                layers.time[(slave.name, "call", "exchange")] += time.perf_counter() - t0
                layers.calls[(slave.name, "exchange")] += 1

        def timed_steps(make_step):
            return lambda slave, fn, component: fmi_do_step(make_step, slave, fn, component)

        def fmi_do_step(make_step, slave, fn, component):  # an FmuSlave made from now on steps through it
            step = make_step(slave, fn, component)

            def do_step(t, h):
                t0, before, layers.current = time.perf_counter(), layers.current, slave.name
                try:
                    return step(t, h)
                finally:
                    layers.current = before
                    layers.time[(slave.name, "call", "step")] += time.perf_counter() - t0
                    layers.calls[(slave.name, "step")] += 1
            return do_step

        def initialized(m, *args, **kwargs):
            initialize(m, *args, **kwargs)
            names = set(m.slaves)
            from pythonfmu import Fmi2Slave
            from pythonfmu3 import Fmi3Slave

            for o in gc.get_objects():
                if isinstance(o, (Fmi2Slave, Fmi3Slave)) and o.instance_name in names and hasattr(o, "unit"):
                    layers._wrap(o)

        fmi.FmuSlave._raw_call, master.Master.initialize = raw_call, initialized
        for (cls, name), make in makers.items():
            setattr(cls, name, timed_steps(make))

        def undo():
            fmi.FmuSlave._raw_call, master.Master.initialize = raw, initialize
            for (cls, name), make in makers.items():
                setattr(cls, name, make)
        return undo

    def _wrap(self, facade):
        name, context, depth, wrapped = facade.instance_name, ["step"], [0], [None]
        for call in (c for c in FACADE_CALLS if hasattr(facade, c)):
            fn, kind = getattr(facade, call), "step" if call == "do_step" else "exchange"

            def entered(*args, fn=fn, kind=kind, key=(name, "facade", kind)):
                context[0] = kind
                if facade.unit is not wrapped[0]:  # a child following the active region makes a new unit
                    wrapped[0] = facade.unit
                    self._wrap_unit(name, facade.unit, context, depth)
                return self._timed(fn, key)(*args)
            setattr(facade, call, entered)

    def _wrap_unit(self, name, unit, context, depth):
        if unit is None:
            return
        for attr in dir(type(unit)):
            fn = getattr(unit, attr, None)
            if attr.startswith("_") or not callable(fn) or isinstance(getattr(type(unit), attr, None), property):
                continue

            def model(*args, fn=fn, **kwargs):
                if depth[0]:
                    return fn(*args, **kwargs)
                depth[0] += 1
                t0 = time.perf_counter()
                try:
                    return fn(*args, **kwargs)
                finally:
                    depth[0] -= 1
                    self.time[(name, "model", context[0])] += time.perf_counter() - t0
            setattr(unit, attr, model)

    def rows(self, loop: float, groups: dict) -> tuple[list, dict]:
        """Table rows per unit group and the totals by layer: model, facade, FMI calls, master."""
        t, totals, rows = self.time, Counter(), []
        for group, members in groups.items():
            cell = Counter()
            for u in members:
                for kind in ("step", "exchange"):
                    cell["calls", kind] += self.calls[(u, kind)]
                    model = t[(u, "model", kind)]
                    facade = t[(u, "facade", kind)] - model
                    cell["model", kind] += model
                    cell["facade", kind] += facade
                    cell["call", kind] += t[(u, "call", kind)] - t[(u, "facade", kind)]
            rows.append((group, cell))
            totals.update({layer: cell[layer, "step"] + cell[layer, "exchange"] for layer in ("model", "facade", "call")})
            totals["facade exchange"] += cell["facade", "exchange"]
        totals["master"] = loop - sum(t[k] for k in t if k[1] == "call")
        return rows, totals


def layered_run(device_hz: float, folder: Path) -> tuple[Layers, dict]:
    """One instrumented run of the palpation system (Layers) and its timing.json."""
    from orchestrator.run import run_system

    path = folder / f"layers_{device_hz:g}.toml"
    path.write_text(palpation_text(device_hz))
    layers = Layers()
    undo = layers.install()
    try:
        out = run_system(path, out=folder / f"layers_run_{device_hz:g}", progress=False)
    finally:
        undo()
    return layers, json.loads((out / "timing.json").read_text())


def unit_run(device_hz: float, seconds: float = 3.0, method=FMU_METHOD, config=BodyConfig(), device=None,
             untimed=0, precision="double", **operator):
    """A scenario with the units called directly (default the palpation: press-and-slide 3 cm):
    (wall seconds per unit, rendered force z per fine step, total wall seconds, the units). The first
    ``untimed`` coarse intervals (building and factoring the child) are left out of the per-unit times."""
    layers = config.layers()
    width = config.port_width(layers)
    coarse = CoarseUnit(layers, SOFT_TISSUE, DAMPED, H_COARSE, width, method=method).prepare()  # as the FMUs do
    fines = [FineUnit(layers, SOFT_TISSUE, DAMPED, H_FINE, r, width, method=method, precision=precision).prepare()
             for r in range(len(layers.regions))]
    sub = int(round(device_hz * H_FINE))
    device = device or DeviceUnit(H_FINE / sub, **({"preset": "press-and-slide", "slide": 0.03} | operator))
    spent, forces = {"coarse": 0.0, "fine": 0.0, "device": 0.0}, []
    start = time.perf_counter()
    coarse.start()
    active, m = coarse.active, int(round(H_COARSE / H_FINE))
    for n in range(int(round(seconds / H_COARSE))):
        if n == untimed:
            spent = dict.fromkeys(spent, 0.0)
        fine = fines[coarse.active]
        t0 = time.perf_counter()
        hand_region_data(coarse, fine)
        if coarse.active != active:
            fine.take_over(*coarse.hand_over(), device.force, device.x)
            active = coarse.active
        spent["fine"] += time.perf_counter() - t0
        for k in range(m):
            t = (n * m + k) * H_FINE
            t0 = time.perf_counter()
            port = fine.tool_outputs(device.x, t)
            t1 = time.perf_counter()
            device.set_tool(**{key: port[key] for key in TOOL_KEYS})
            for j in range(sub):
                device.step(t + j * device.h)
            t2 = time.perf_counter()
            fine.step(t, device.x, device.force)
            t3 = time.perf_counter()
            spent["fine"] += (t1 - t0) + (t3 - t2)
            spent["device"] += t2 - t1
            forces.append(device.rendered_force[2])
        t0 = time.perf_counter()
        coarse.step(fine.region_force(), device.x, fine.release(), device.force)
        spent["coarse"] += time.perf_counter() - t0
    return spent, np.array(forces), time.perf_counter() - start, (coarse, fines, device)


def realtime_section(rates, folder):
    lines = ["## Real time: the paper's configuration through FMI", "",
             "`models/systems/palpation.toml`: 40 Hex20 parent bricks (coarse, 100 Hz), two overlapping regions",
             "of 32 Hex32 (fine, 1 kHz, one active at a time), press-and-slide over 3 s with one region switch;",
             "signals recorded at 200 Hz, the coarse field at 20 Hz. Each unit on one core in one process.", "",
             "Set-up: opening the FMUs and initialization, where the units assemble and factor everything;",
             "the stepping loop after it is what must keep up with the clock (the real-time pacer starts its",
             "clock there too). Single precision: the loop with the fine meshes' dense products in float32",
             "(their parameter `precision = \"single\"`; models/fe/solvers.py, PRECISIONS). Longest ticks: the",
             "master's three longest ticks (one tick = one device step) and when they ended (the region",
             "switch happens at 2.14 s).", "",
             "| device | set-up (s) | loop (s) | real-time factor: loop (whole run) | achieved rate coarse / fine / "
             "device (Hz) | loop real-time factor, single precision | longest ticks: ms (at s) |",
             "|---:|---:|---:|---:|---|---:|---|"]
    breakdown = ["", "Where the loop's time goes, measured inside the process by layer (one more run of each, "
                 "instrumented: bench_realtime.Layers). Model code: the units' own methods (models/); FMU facade: "
                 "the FMU's Python around them (fmus/); FMI calls: ctypes and pythonfmu's C++ (a call through "
                 "orchestrator.fmi less the facade's part); each split into steps / gets and sets (a get that "
                 "runs the tool port's free step counts that step as model code). Seconds of wall time:", "",
                 "| device | unit | model code: steps / gets+sets | FMU facade: steps / gets+sets | "
                 "FMI calls: steps / gets+sets |", "|---:|---|---:|---:|---:|"]
    calls = ["", "FMI calls per fine tick (one tick of the fine mesh, 1 ms) in the same runs, and what each "
             "costs outside model code (FMI call and facade; a step's or get's model code left out):", "",
             "| device | unit | gets+sets per fine tick | us each | steps per fine tick | us each |",
             "|---:|---|---:|---:|---:|---:|"]
    summary = ["", "The same runs by layer; 'exchange' = what moving values between the units costs outside model code "
               "(the FMI calls, the facades' gets and sets, the master and its recorders):", "",
               "| device | loop (instrumented / not) | model code | FMU facades | FMI calls | master and recorders | "
               "exchange share | share of all but model code |", "|---:|---:|---:|---:|---:|---:|---:|---:|"]
    results = {}
    for hz in rates:
        timing = fmi_run(hz, folder)
        single = fmi_run(hz, folder, "single")
        layers, layered = layered_run(hz, folder)
        units = timing["units"]
        wall = timing["loop_seconds"]  # the shares below are of the stepping loop
        rate = {u: units[u]["steps"] / wall for u in units}
        fine_steps = sum(units[u]["steps"] for u in units if u.startswith("fine"))
        lines.append(f"| {hz / 1e3:g} kHz | {timing['setup_seconds']:.2f} | {wall:.2f} | "
                     f"{timing['loop_real_time_factor']:.2f} ({timing['real_time_factor']:.2f}) | "
                     f"{rate['coarse']:.0f} / {fine_steps / wall:.0f} / {rate['device']:.0f} | "
                     f"{single['loop_real_time_factor']:.2f} | "
                     + ", ".join(f"{1e3 * dt:.1f} ({at:.3f})" for dt, at in timing["longest"]) + " |")
        groups = {"coarse": ["coarse"], "fine": [u for u in units if u.startswith("fine")], "device": ["device"]}
        loop = layered["loop_seconds"]
        rows, totals = layers.rows(loop, groups)
        ticks = sum(layered["units"][u]["steps"] for u in groups["fine"])
        for name, cell in rows:
            each = {kind: 1e6 * (cell["facade", kind] + cell["call", kind]) / max(cell["calls", kind], 1)
                    for kind in ("exchange", "step")}
            calls.append(f"| {hz / 1e3:g} kHz | {name} | {cell['calls', 'exchange'] / ticks:.2f} | {each['exchange']:.1f} | "
                         f"{cell['calls', 'step'] / ticks:.2f} | {each['step']:.1f} |")
            breakdown.append(f"| {hz / 1e3:g} kHz | {name} | " + " | ".join(
                f"{cell[layer, 'step']:.3f} / {cell[layer, 'exchange']:.3f}" for layer in ("model", "facade", "call")) + " |")
        exchange = totals["call"] + totals["facade exchange"] + totals["master"]
        summary.append(f"| {hz / 1e3:g} kHz | {loop:.2f} / {wall:.2f} | {totals['model']:.2f} | {totals['facade']:.2f} | "
                       f"{totals['call']:.2f} | {totals['master']:.2f} | {exchange / loop:.0%} | "
                       f"{1 - totals['model'] / loop:.0%} |")
        results[hz] = dict(timing=timing, layers=totals)
    sampled = sampled_shares(rates[0], folder)
    if sampled:
        keys = ("units", "facades", "FMI calls", "master and recorders")
        summary += ["", f"Sampled (py-spy, 500 Hz) over the stepping loop at {rates[0] / 1e3:g} kHz: share of the samples "
                    "whose stack is in", "", "| " + " | ".join(keys) + " | everything but the units |",
                    "|" + "---:|" * (len(keys) + 1),
                    "| " + " | ".join(f"{sampled.get(k, 0.0):.0%}" for k in keys) + f" | {1 - sampled.get('units', 0.0):.0%} |"]
    warm = ["", "The tool port's calls of a fine tick repeated alone (warm; the master's prepared getters and "
            "setters, after 5 ticks), us per call:", "", "| call | values | us |", "|---|---:|---:|"]
    warm += [f"| {what} | {n} | {us:.1f} |" for what, n, us in repeated_calls(folder)]
    return lines + breakdown + calls + warm + summary, results


# --- monolithic: fine everywhere and the same mesh as one system --------------------------------------
class FineEverywhere:
    """The whole block in Hex32 at the fine size (10 x 8 x 4), bottom fixed, under the tool: one system."""

    def __init__(self, h=H_FINE, method=None):
        mesh = box_mesh("Hex32", 10, 8, 4, size=(0.10, 0.08, 0.04))
        K, M = stiffness(mesh, SOFT_TISSUE), mass(mesh, SOFT_TISSUE)
        bottom = mesh.face_set(lambda x: np.isclose(x[:, 2], 0.0))
        self.stepper = Newmark(M, DAMPED.matrix(M, K), K, h, bc=Dirichlet.faces(mesh, bottom), method=method,
                               rayleigh=(DAMPED.alpha, DAMPED.beta))  # as the co-simulation's units
        fixed = mesh.face_nodes(bottom)
        free = np.setdiff1d(np.arange(mesh.n_nodes), fixed)
        import scipy.sparse as sp

        self.tool = ToolPort(sp.identity(mesh.n_dofs, format="csr"),
                             ToolSurface(mesh, mesh.boundary_faces(), free, fixed))
        self.h, self.dofs, self._no_load = h, self.stepper.bc.free.size, np.zeros(mesh.n_dofs)

    def tool_outputs(self, position, t):
        return self.tool.outputs(self.stepper, position, t, self.h, lambda: self._no_load)

    def step(self, t, position, force):
        self.tool_outputs(position, t)
        self.tool.complete(force)


def body_run(body, seconds=3.0):
    device = DeviceUnit(H_FINE, preset="press-and-slide", slide=0.03)
    forces = []
    t0 = time.perf_counter()
    for k in range(int(round(seconds / H_FINE))):
        t = k * H_FINE
        port = body.tool_outputs(device.x, t)
        device.set_tool(**{key: port[key] for key in TOOL_KEYS})
        device.step(t)
        body.step(t, device.x, device.force)
        forces.append(device.rendered_force[2])
    return time.perf_counter() - t0, np.array(forces)


def monolithic_section(seconds=3.0, rounds=3):
    """Each round runs every body once, one after the other, and each speed-up is the median of the
    rounds' ratios: the large bodies' steps read tens of MB from memory, whose speed on this shared
    host varied 1.9x between runs (6.3-11.8 s per simulated s), while the co-simulation's fit in
    the cache varied 5%; a ratio of runs minutes apart measured the host as much as the method."""
    def cosimulation(precision="double"):
        _, forces, wall, _ = unit_run(1000.0, seconds, method=None, precision=precision)
        return wall, forces

    layers = covering(BodyConfig()).layers()
    same = ReferenceBody(layers, SOFT_TISSUE, DAMPED, H_FINE)
    everywhere = FineEverywhere()
    bodies = {"double": cosimulation, "single": lambda: cosimulation("single"),
              "same": lambda: body_run(ReferenceBody(layers, SOFT_TISSUE, DAMPED, H_FINE), seconds),
              "everywhere": lambda: body_run(FineEverywhere(), seconds)}
    runs = {name: [] for name in bodies}  # name -> [(wall, forces)] per round, each on fresh bodies
    for _ in range(rounds):
        for name, run in bodies.items():
            runs[name].append(run())
    walls = {name: np.array([wall for wall, _ in r]) for name, r in runs.items()}
    forces = {name: r[0][1] for name, r in runs.items()}
    f_e = forces["everywhere"]
    pressing = f_e > 0.005

    def diff(f, ref):
        return np.sqrt(np.mean((f[pressing] - ref[pressing]) ** 2)) / np.sqrt(np.mean(ref[pressing] ** 2)), \
            np.abs(f[pressing] - ref[pressing]).max() / np.abs(ref[pressing]).max()

    def speedup(name, of):
        ratios = walls[name] / walls[of]
        return f"{np.median(ratios):.1f}x ({ratios.min():.1f}-{ratios.max():.1f})"

    rows = [("double", "co-simulation (coarse 100 Hz + fine 1 kHz, Norton port)"),
            ("single", "the same, the fine mesh's dense products in single precision"),
            ("same", f"monolithic, same mesh (both regions refined, {same.stepper.bc.free.size} DOFs)"),
            ("everywhere", f"fine everywhere (10 x 8 x 4 Hex32, {everywhere.dofs} DOFs)")]
    lines = ["## Against monolithic bodies, stepped at the fine step (unit level, device 1 kHz)", "",
             f"Press-and-slide over {seconds:g} s; rendered force compared while pressing (> 5 mN), against the",
             "fine-everywhere body and against the monolithic body of the same mesh. Factorization: the",
             "default (the dense inverse on small dense blocks, cholespy elsewhere); Newmark's Rayleigh form",
             f"for every body. {rounds} rounds, each running the four bodies one after the other: wall time and",
             "speed-up are the medians of the rounds (the speed-up's range in brackets).", "",
             "| body | wall per simulated s: median (range) | speedup of the co-simulation: double | single | "
             "RMS / max diff. to fine everywhere | RMS / max diff. to same mesh |", "|---|---:|---:|---:|---:|---:|"]
    for name, label in rows:
        e_rms, e_max = diff(forces[name], f_e)
        s_rms, s_max = diff(forces[name], forces["same"])
        w = walls[name] / seconds
        lines.append(f"| {label} | {np.median(w):.2f} s ({w.min():.2f}-{w.max():.2f}) | {speedup(name, 'double')} | "
                     f"{speedup(name, 'single')} | {e_rms:.1%} / {e_max:.1%} | {s_rms:.1%} / {s_max:.1%} |")
    f_c, f_1 = forces["double"], forces["single"]
    lines += ["", f"Single against double precision, rendered force: max difference "
              f"{np.abs(f_1 - f_c).max() / np.abs(f_c).max():.1e} of its peak."]
    return lines


# --- overhead: a trivial FMU ------------------------------------------------------------------------------
def build_trivial(folder) -> Path:
    """Build before any FMU runs in this process: a loaded pythonfmu FMU puts its own copy of pythonfmu
    (without the builder's binaries) first on sys.path."""
    from pythonfmu.builder import FmuBuilder

    return Path(FmuBuilder.build_FMU(ROOT / "tests" / "fmu_sources" / "gain2.py", dest=folder))


OVERHEAD_REPEATS = 7  # loops of 30-200 ms: one slow run in three was common on this shared host


def overhead_section(folder, fmu, steps=20000, h=1e-3):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from orchestrator.run import run_system

    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    stop = steps * h

    def bare(pair):
        slaves = []
        for name in ("a", "b")[: 1 + pair]:
            s = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)),
                          modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
            s.instantiate()
            s.setupExperiment(startTime=0.0)
            s.enterInitializationMode()
            s.exitInitializationMode()
            slaves.append(s)
        t0 = time.perf_counter()
        for n in range(steps):
            for s in slaves:
                s.doStep(n * h, h)
            if pair:
                slaves[1].setReal([vr["u"]], slaves[0].getReal([vr["y"]]))
        wall = time.perf_counter() - t0
        for s in slaves:
            s.terminate()
            s.freeInstance()
        return wall

    def ours(pair):
        text = f"stop_time = {stop}\n[units.a]\nfmu = \"{fmu}\"\nstep = {h}\nparameters = {{ u = 1.0 }}\n"
        if pair:
            text += f"[units.b]\nfmu = \"{fmu}\"\nstep = {h}\n[[connections]]\nsignal = [\"a.y\", \"b.u\"]\n"
        path = folder / f"trivial_{pair}.toml"
        path.write_text(text)
        out = run_system(path, out=Path(tempfile.mkdtemp(dir=folder)) / "run", progress=False)
        timing = json.loads((out / "timing.json").read_text())
        return timing["loop_seconds"]  # as the bare loop: after instantiation and initialization

    def libcosim(pair):
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
        from libcosimpy.CosimSlave import CosimLocalSlave

        log_output_level(CosimLogLevel.WARNING)

        execution = CosimExecution.from_step_size(step_size=int(h * 1e9))
        index = [execution.add_local_slave(CosimLocalSlave(fmu_path=str(fmu), instance_name=name))
                 for name in ("a", "b")[: 1 + pair]]
        if pair:
            execution.connect_real_variables(index[0], vr["y"], index[1], vr["u"])
        t0 = time.perf_counter()
        execution.simulate_until(target_time=int(round(stop * 1e9)))
        return time.perf_counter() - t0

    lines = [f"## Master overhead on a trivial FMU (pythonfmu, y = k u), {steps} steps of {h * 1e3:g} ms", "",
             "One unit alone, and two with one value moved per step (a.y -> b.u). Wall time of the stepping loop;",
             f"ours is `run_system`'s stepping loop (no signals recorded). Fastest of {OVERHEAD_REPEATS} alternated runs (libcosimpy:",
             f"of {REPEATS}).", "",
             "| system | bare fmpy loop | norton-cosim master | libcosimpy | ours / bare | libcosimpy / bare |",
             "|---|---:|---:|---:|---:|---:|"]
    for pair in (0, 1):
        b, o = (min(x) for x in zip(*((bare(pair), ours(pair)) for _ in range(OVERHEAD_REPEATS))))  # alternated, fastest kept
        try:
            lc = min(libcosim(pair) for _ in range(REPEATS))
        except Exception as exc:  # report, do not hide: the table says why
            lc, note = None, f" (libcosimpy failed: {exc})"
        else:
            note = ""
        label = "two units, one link" if pair else "one unit"
        lines.append(f"| {label}{note} | {b:.3f} s | {o:.3f} s | {'-' if lc is None else f'{lc:.3f} s'} | "
                     f"{o / b:.2f} | {'-' if lc is None else f'{lc / b:.2f}'} |")
    return lines


# --- scaling ---------------------------------------------------------------------------------------------
def per_step_costs(config: BodyConfig, steps=100):
    """(fine DOFs, parent DOFs, ms per fine step, ms per coarse step, ms per device step) pressing in
    region 0, after a first interval (which builds and factors the child)."""
    layers = config.layers()
    x0 = layers.parent.nodes[layers.regions[0].parent_nodes].mean(axis=0)
    device = DeviceUnit(H_FINE, preset="press", start=(x0[0], x0[1], config.size[2] + 0.003))
    m = int(round(H_COARSE / H_FINE))
    spent, _, _, (coarse, fines, _) = unit_run(1000.0, (steps + m) * H_FINE, method=None, config=config,
                                               device=device, untimed=1)
    n_fine, n_coarse = steps, steps // m
    return (fines[0].consumer.stepper.bc.free.size, coarse.port.stepper.bc.free.size, 1e3 * spent["fine"] / n_fine,
            1e3 * spent["coarse"] / n_coarse, 1e3 * spent["device"] / n_fine)


def scaling_section():
    lines = ["## Scaling (unit level, pressing in region 0, 100 fine steps after a first interval, default "
             "factorization)", "",
             "| parent bricks | subdivision | fine DOFs | parent DOFs | ms per fine step | ms per coarse step | "
             "ms per device step |", "|---|---:|---:|---:|---:|---:|---:|"]
    configs = [((5, 4, 2), (0.10, 0.08, 0.04), s) for s in (2, 4, 6)]  # even: parent nodes are fine nodes
    configs += [((10, 8, 2), (0.20, 0.16, 0.04), 2), ((15, 12, 3), (0.30, 0.24, 0.06), 2)]
    for divisions, size, sub in configs:
        config = BodyConfig(divisions=divisions, size=size, subdivision=sub)
        fine_dofs, parent_dofs, per_fine, per_coarse, per_device = per_step_costs(config)
        lines.append(f"| {' x '.join(map(str, divisions))} | {sub} | {fine_dofs} | {parent_dofs} | {per_fine:.3f} | "
                     f"{per_coarse:.3f} | {per_device:.4f} |")
    return lines


def cache_costs(precision: str, steps=3000) -> tuple:
    """(storage MB, us per device step: alone, with new port data each step, the same after the fine
    step's two dense products (their own time taken off), us of the products alone), unit level."""
    _, _, _, (coarse, fines, device) = unit_run(1000.0, 1.5, precision=precision)  # pressed, sliding
    fine = fines[coarse.active]
    stepper, port = fine.consumer.stepper, fine.tool_outputs(device.x, fine.time)
    tool = {key: port[key] for key in TOOL_KEYS}
    x = np.random.default_rng(0).standard_normal(stepper.n_dofs)
    t, h = device.time, 1e-6  # tiny steps: the device stays where it is
    products = lambda: stepper._factor.solve(stepper._K(x))  # noqa: E731 (the fine step's two dense products)

    def per_step(work):
        best = None
        for _ in range(REPEATS + 1):
            t0 = time.perf_counter()
            for k in range(steps):
                work(t + k * h)
            best = min(best or 1e9, (time.perf_counter() - t0) / steps)
        return 1e6 * best

    warm = per_step(lambda tk: device.step(tk, h))
    with_port = per_step(lambda tk: (device.set_tool(**tool), device.step(tk, h)))
    both = per_step(lambda tk: (products(), device.set_tool(**tool), device.step(tk, h)))
    alone = per_step(lambda tk: products())
    size = (8 if precision == "double" else 4) * 2 * stepper.n_dofs ** 2 / 2**20
    return size, warm, with_port, both - alone, alone


def cache_section():
    lines = ["## The cache (unit level)", "",
             "The fine step's two dense products (stiffness and inverse of the 585-DOF child; full storage, the",
             "lower half read) pass through the core's 2 MB L2 cache every step, and the device's step after",
             f"them runs cold. Microseconds per device step, fastest of {REPEATS + 1} rounds of 3000:", "",
             "| fine products | storage (MB) | device step alone | with new port data each step | the same after the "
             "fine step's products (their time taken off) | the products alone |", "|---|---:|---:|---:|---:|---:|"]
    for precision in ("double", "single"):
        size, warm, with_port, cold, alone = cache_costs(precision)
        lines.append(f"| {precision} | {size:.1f} | {warm:.1f} | {with_port:.1f} | {cold:.1f} | {alone:.1f} |")
    return lines


def repeated_calls(folder: Path, calls=5000) -> list:
    """The FMI gets and sets of the tool port (the values a fine tick moves between the fine mesh and
    the device), each repeated alone, warm: [(what, values, us per call)], fastest of REPEATS + 1
    rounds. Through the master's own prepared getters and setters, after a few ticks of the palpation."""
    from orchestrator.master import Master
    from orchestrator.opening import open_system

    path = folder / "calls.toml"
    path.write_text(palpation_text(1000.0))
    _, system, slaves = open_system(path)
    out = []
    try:
        m = Master(system, slaves)
        m.initialize()
        for _ in range(5):
            m.step_tick()
        for b in m.batches:
            if {b.source, b.target} != {"fine0", "device"}:
                continue
            if b.self_gated:  # the port's version alone: read once per tick, moved when it changed
                moves = [("the version", 1, b.get_gate, b.set_all)]
            else:  # all the batch's values when the version changed, else the ungated ones
                moves = [(f"{len(b.out_refs)} {b.vtype} values", len(b.out_refs), b.get_all, b.set_all)]
                if b.gate is not None and b.get_ungated is not None:
                    moves.append((f"{len(b.ungated[0])} of them (the version unchanged)", len(b.ungated[0]),
                                  b.get_ungated, b.set_ungated))
            for what, n, get, set_ in moves:
                values = get()
                for kind, call in (("get", get), ("set", set_ and (lambda set_=set_, v=values: set_(v)))):
                    if call is None:
                        continue
                    best = min(_per_call(call, calls) for _ in range(REPEATS + 1))
                    out.append((f"{kind} {b.source if kind == 'get' else b.target}: {what}", n, 1e6 * best))
    finally:
        for s in slaves.values():
            s.terminate()
    return out


def _per_call(call, n) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        call()
    return (time.perf_counter() - t0) / n


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sections", default="realtime,monolithic,overhead,scaling,cache")
    parser.add_argument("--rates", default="1000,4000,8000", help="device rates of the real-time runs, Hz")
    parser.add_argument("--out", type=Path, default=Path("results/benchmarks/performance.md"))
    args = parser.parse_args()
    sections = args.sections.split(",")
    ensure_fmus()
    folder = Path(tempfile.mkdtemp(prefix="norton_bench_"))
    trivial = build_trivial(folder)
    lines = ["# Performance benchmark", "", f"Machine: {machine()}.",
             f"Command: `.venv/bin/python tests/benchmarks/bench_realtime.py --sections {args.sections} "
             f"--rates {args.rates}`.", ""]
    args.out.parent.mkdir(parents=True, exist_ok=True)

    def emit(section):  # each table is printed and kept as soon as it is measured
        lines.extend(section + [""])
        print("\n".join(section) + "\n", flush=True)
        args.out.write_text("\n".join(lines) + "\n")

    try:
        if "realtime" in sections:
            emit(realtime_section([float(r) for r in args.rates.split(",")], folder)[0])
        if "monolithic" in sections:
            emit(monolithic_section())
        if "overhead" in sections:
            emit(overhead_section(folder, trivial))
        if "scaling" in sections:
            emit(scaling_section())
        if "cache" in sections:
            emit(cache_section())
    finally:
        shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    main()
