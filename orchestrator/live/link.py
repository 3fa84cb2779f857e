"""Between a running system and the people (or devices) touching it: the hub both sides share, and the
master's observer that feeds the hand into the device and publishes what the page shows.

Threads: the master runs in the main thread and calls ``LiveLink.on_tick``; the web server runs in a
thread of its own and meets the master only in ``Hub`` (one lock, short holds). The UDP bridge is a
process of its own (orchestrator/live/bridge.py), met through its shared block.
"""

import math
import struct
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import ports
from orchestrator.batches import prepared
from orchestrator.protocols import resources_of

HAND_SPEED = 0.1  # m/s: the hand follows the pointer at most this fast, so a jump of the pointer is no jump
# s: a device on the wall clock runs at most this far ahead of the body; farther, it waits for the body to
# come halfway back and the session drops the time (orchestrator.paced, max_lead): its data are never older
MAX_LEAD = 0.1
FRAME = struct.Struct("<IIId")  # binary message header: kind, mesh index, count, simulated time
POINTS, TRIANGLES, VISIBLE, DISPLACEMENT = 1, 2, 3, 4  # binary message kinds (docs/live.md)


def binary(kind: int, mesh: int, values: np.ndarray, t: float = 0.0) -> bytes:
    """A binary message: the header, then ``values`` (float32, uint32 or uint8, as the kind wants)."""
    return FRAME.pack(kind, mesh, int(values.size), float(t)) + values.tobytes()


@dataclass
class Surface:
    """The outside of one unit's field mesh, as the page draws it: its corner nodes, its triangles
    (indices into those nodes) and, per triangle, the cell it bounds."""

    key: str  # "<unit>.field.u"
    unit: str
    nodes: np.ndarray  # indices of the mesh's nodes on the surface
    points: np.ndarray  # (n, 3) their reference positions, m
    triangles: np.ndarray  # (t, 3) uint32
    cell_of_triangle: np.ndarray
    region_mask: list | None  # the parent's per-cell region bits (meshio cell data), else None
    region: int | None  # a child's region_index (-1: it follows the active region)
    loaded: int | None = None  # the region whose fine mesh this is (a follower's changes with the region)

    @classmethod
    def of(cls, key, unit, mesh, region, loaded=None):
        from orchestrator.fields import boundary_faces

        faces, cells = boundary_faces(mesh)
        if faces.shape[1] == 4:  # a quadrilateral as two triangles
            faces, cells = np.concatenate([faces[:, [0, 1, 2]], faces[:, [0, 2, 3]]]), np.concatenate([cells, cells])
        nodes, local = np.unique(faces, return_inverse=True)
        return cls(key, unit, nodes, np.asarray(mesh.points, dtype=float)[nodes],
                   local.reshape(faces.shape).astype(np.uint32), cells, mesh.cell_data.get("region_mask"), region,
                   region if loaded is None else loaded)

    def outlines(self) -> list[dict]:
        """Each region's outline on this (the parent's) surface, at rest: the edges of its cells' surface
        triangles that only one of them has ({"region": k, "segments": [x0, y0, z0, x1, y1, z1, ...]})."""
        from orchestrator.fields import REGION_BITS, in_region

        if self.region_mask is None:
            return []
        mask = np.concatenate(self.region_mask)
        out = []
        for k in range((mask.shape[1] if mask.ndim > 1 else 1) * REGION_BITS):
            inside = in_region(self.region_mask, k)
            if not inside[self.cell_of_triangle].any():  # no such region, or none of its cells on the surface
                continue
            tris = self.triangles[inside[self.cell_of_triangle]].astype(np.int64)
            edges = np.sort(np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]]), axis=1)
            unique, count = np.unique(edges, axis=0, return_counts=True)
            rim = unique[count == 1]
            out.append({"region": k, "segments": np.round(self.points[rim].reshape(-1), 6).tolist()})
        return out

    def geometry(self, index: int) -> list[bytes]:
        return [binary(POINTS, index, self.points.astype(np.float32).ravel()),
                binary(TRIANGLES, index, self.triangles.ravel())]

    def visible(self, index: int, hidden_cells: np.ndarray | None) -> bytes:
        """Which triangles to draw (one byte each): those whose cell is not hidden."""
        keep = np.ones(len(self.triangles), np.uint8) if hidden_cells is None else (
            ~hidden_cells[self.cell_of_triangle]).astype(np.uint8)
        return binary(VISIBLE, index, keep)


@dataclass
class Hub:
    """What the master's thread and the server's threads share. Writers hold ``lock`` briefly."""

    lock: threading.Lock = field(default_factory=threading.Lock)
    pointer: np.ndarray | None = None  # where the page (or a device) wants the hand, m
    commands: deque = field(default_factory=deque)  # "pause", "resume", "reset", "swap", "stop"
    paused: bool = False
    run: int = 0  # counts the runs of the session: a client that saw another one takes the geometry again
    hello: dict = field(default_factory=dict)  # the run's description for a page (JSON)
    geometry: list = field(default_factory=list)  # binary messages: each surface's points and triangles
    geometry_version: int = 0  # counts changes of ``geometry`` within a run (a follower's new region)
    visible: dict = field(default_factory=dict)  # mesh index -> its VISIBLE message
    frames: dict = field(default_factory=dict)  # mesh index -> its latest DISPLACEMENT message
    state: dict = field(default_factory=dict)  # the latest figures (JSON)
    published: int = 0  # counts publications: a client sends what is newer than what it sent
    watchers: int = 0  # pages connected (the server counts them)
    can_swap: bool = False  # a Cutting (or FineMesh) FMU lies beside a fine unit's: the page's swap works
    busy: dict | None = None  # a reset, swap or stop under way: what, and how much the run has written (JSON)

    def command(self, what: str):
        with self.lock:
            self.commands.append(what)

    def point(self, target):
        target = np.asarray(target, dtype=float).reshape(3)
        if not np.all(np.isfinite(target)):
            return
        with self.lock:
            self.pointer = target


def _ref(system, unit, name):
    v = system.variables[unit].get(name)
    return None if v is None else v.value_reference


def device_unit(system) -> str | None:
    """The unit the hand drives: the one with an operator.target (a tunable parameter; an input would do)."""
    for unit, variables in system.variables.items():
        v = variables.get("operator.target", variables.get("operator.target[1]"))  # (FMI 3, FMI 2)
        if v is not None and v.causality in ("input", "parameter"):
            return unit
    return None


class LiveLink:
    """The master's observer in a live run (every device step): moves the hand towards the pointer at
    no more than HAND_SPEED and sets it as the device's operator.target, writes the hand's path to
    ``operator.csv`` (time, x, y, z at each change: replayed exactly by operator = "script"), takes the
    page's commands, and publishes figures and the bodies' surfaces about ``fps`` times a second of
    wall time."""

    def __init__(self, hub: Hub, desc, system, slaves, pacer, folder: Path, fps=30.0, bridge=None):
        from orchestrator.fields import field_mesh

        self.hub, self.system, self.pacer, self.fps, self.bridge = hub, system, pacer, fps, bridge
        if pacer is not None:  # behind the clock, the session goes on from now: it never races to catch up
            pacer.drop_lost_time = True
        self.folder = Path(folder)
        self.speed = 10 * HAND_SPEED if bridge is not None else HAND_SPEED  # a real device's hand is smooth, faster
        self.device = device_unit(system)
        if self.device is not None and hasattr(slaves[self.device], "max_lead"):  # a device on the wall clock
            slaves[self.device].max_lead = MAX_LEAD  # waits for a body that fell this far behind, drops the time
        self.every = system.ticks[self.device] if self.device else 1
        self.surfaces: list[Surface] = []
        self.resources = {}  # surface index -> its unit's resources (where a follower's meshes are)
        for unit in desc.units:
            if "field.u" not in system.variables[unit]:
                continue
            given = system.parameters.get(unit, desc.units[unit].parameters)
            region = given.get("region_index")
            resources = resources_of(slaves[unit])
            first = {"region_index": 0} if region == -1 else given  # a follower: region 0's mesh until told
            mesh = None if resources is None else field_mesh(resources, "field.u", first)
            if mesh is not None:
                self.resources[len(self.surfaces)] = resources
                self.surfaces.append(Surface.of(f"{unit}.field.u", unit, mesh, region, 0 if region == -1 else None))
        parents = [k for k, s in enumerate(self.surfaces) if s.region_mask is not None]
        self.parent = parents[0] if parents else None
        self.hand = None
        self.csv = open(folder / "operator.csv", "w")
        self.csv.write("time,x,y,z\n")
        self.last_row = None  # (time, hand) of the last row, held until a later one comes (it may be replaced)
        self.next_publish = 0.0
        self.shown = {}  # mesh index -> the hidden-cells key its VISIBLE message was made for
        self.lags_seen = 0
        self.steps_seen, self.wall_seen = None, None
        self.pause_started = None
        self.ended_by = None  # "reset", "swap" or "stop": why the master was asked to stop
        self.master = None

    # --- set-up, once the units are built (the first tick) -------------------------------------
    def _start(self, master):
        self.master = master
        s = self.system
        d = self.device
        slave = master.slaves[d]
        names = ("tool.position", "rendered_force", "tool.velocity")
        self.get_device = prepared(slave, "getter", "Real", [_ref(s, d, n) for n in names])
        tool = [n for n in (ports.tool(q) for q in (ports.Z, ports.F_EQ0, ports.F_EQ1, ports.T0, ports.H, ports.X,
                                                    ports.NORMAL)) if n in s.variables[d]]
        self.tool_sizes = [(n, s.variables[d][n].size) for n in tool]  # (name, entries), as get_tool gives them
        self.get_tool = prepared(slave, "getter", "Real", [_ref(s, d, n) for n in tool])
        self.get_contact = prepared(slave, "getter", "Boolean", [_ref(s, d, "contact")])
        target = [_ref(s, d, "operator.target")]
        self.set_hand = prepared(slave, "setter", "Real", target)
        self.hand = np.asarray(slave.get_values("Real", target), dtype=float)
        self.field_get = {k: prepared(master.slaves[sf.unit], "getter", "Real", [_ref(s, sf.unit, "field.u")])
                          for k, sf in enumerate(self.surfaces)}
        self.removed_get = {k: prepared(master.slaves[sf.unit], "getter", "Real", [_ref(s, sf.unit, "field.removed")])
                            for k, sf in enumerate(self.surfaces) if "field.removed" in s.variables[sf.unit]}
        deciders = [u for u in s.variables if "active_region" in s.variables[u]
                    and s.variables[u]["active_region"].causality == "output"]
        self.deciders = deciders
        self.get_region = (prepared(master.slaves[deciders[0]], "getter", "Integer", [_ref(s, deciders[0], "active_region")])
                           if deciders else None)
        geometry = [m for k, sf in enumerate(self.surfaces) for m in sf.geometry(k)]
        hello = {"type": "hello", "device": d, "hand": self.hand.tolist(), "meshes": self._meshes(),
                 "can_swap": self.hub.can_swap, "run": str(self.folder),
                 "outlines": self.surfaces[self.parent].outlines() if self.parent is not None else [],
                 "fmus": {u: Path(unit.fmu).stem for u, unit in s.description.units.items()},  # what each unit is
                 "bounds": self._bounds(), "steps": {u: float(s.ticks[u] * s.base_tick) for u in s.ticks}}
        with self.hub.lock:
            self.hub.hello, self.hub.geometry, self.hub.busy = hello, geometry, None
            self.hub.visible, self.hub.frames = {}, {}
            self.hub.state = {}  # the last run's figures are not this run's: none until it publishes
            self.hub.run += 1
            self.hub.pointer = None
        self._row(master.time_of(0), self.hand)
        self.steps_seen, self.wall_seen = dict(master.steps), time.perf_counter()

    def _meshes(self) -> list:
        return [{"key": sf.key, "unit": sf.unit, "nodes": len(sf.nodes), "triangles": len(sf.triangles),
                 "parent": k == self.parent, "region": sf.loaded} for k, sf in enumerate(self.surfaces)]

    def _follow_region(self, k: int, region: int):
        """A child following the active region (region_index = -1) serves ``region`` now: its surface is
        that region's fine mesh, and pages take the new geometry."""
        from orchestrator.fields import field_mesh

        sf = self.surfaces[k]
        mesh = field_mesh(self.resources[k], "field.u", {"region_index": region})
        if mesh is None:
            return
        self.surfaces[k] = Surface.of(sf.key, sf.unit, mesh, sf.region, region)
        self.shown.pop(k, None)
        geometry = [m for i, surface in enumerate(self.surfaces) for m in surface.geometry(i)]
        with self.hub.lock:
            self.hub.geometry = geometry
            self.hub.hello = self.hub.hello | {"meshes": self._meshes()}
            self.hub.frames.pop(k, None)
            self.hub.geometry_version += 1

    def _bounds(self) -> list:
        if not self.surfaces:
            return [[0, 0, 0], [0.1, 0.1, 0.1]]
        points = np.concatenate([sf.points for sf in self.surfaces])
        return [points.min(0).tolist(), points.max(0).tolist()]

    # --- every device step -------------------------------------------------------------------------
    def on_tick(self, master, tick):
        if self.device is None:
            return
        if self.master is None:
            self._start(master)
        hub = self.hub
        if hub.commands:  # (a deque's length and an attribute read without the lock: 9 us a step was too much)
            with hub.lock:
                commands = list(hub.commands)
                hub.commands.clear()
            for c in commands:
                self._command(master, c)
        if self.bridge is not None:
            position = self.bridge.hand()
            if position is not None:  # a datagram came: its device's position is where the hand goes, and
                hub.pointer = np.asarray(position)  # the reply to the next one is this step's
                self.bridge.publish(self._device_values(master), self._due(master, master.tick))
        pointer = hub.pointer
        if self.pause_started is not None:
            self._wait_while_paused(master)
        if pointer is not None:
            self._follow(master, tick, pointer)
        now = time.perf_counter()
        if now >= self.next_publish:
            self.next_publish = now + 1.0 / self.fps
            self._publish(master, tick)

    def _hold_device(self, master, held: bool):
        """A device stepping on the wall clock (the haptic loop) pauses with the session."""
        slave = master.slaves[self.device]
        if hasattr(slave, "pause"):
            slave.pause(held)

    def _command(self, master, what):
        if what == "pause" and self.pause_started is None:
            self._hold_device(master, True)
            self.pause_started = time.perf_counter()
            with self.hub.lock:
                self.hub.paused = True
        elif what == "resume":
            self._resume()
        elif what in ("reset", "swap", "stop"):
            self.ended_by = what
            self._resume()
            written = sum(p.stat().st_size for p in self.folder.rglob("*") if p.is_file())
            with self.hub.lock:  # the page says what is being written while the run closes
                self.hub.busy = {"type": "busy", "what": what, "written_mb": round(written / 1e6, 1)}
            master.request_stop()

    def _resume(self):
        if self.pause_started is None:
            return
        paused = time.perf_counter() - self.pause_started
        self.pause_started = None
        if self.master is not None:
            self._hold_device(self.master, False)
        if self.pacer is not None and self.pacer.start is not None:
            self.pacer.start += paused  # the clock stood still meanwhile: no lateness from the pause
        with self.hub.lock:
            self.hub.paused = False

    def _wait_while_paused(self, master):
        self._publish(master, master.tick)
        while self.pause_started is not None and not master.stop_requested:
            time.sleep(0.02)
            with self.hub.lock:
                commands = list(self.hub.commands)
                self.hub.commands.clear()
            for c in commands:
                self._command(master, c)

    def _follow(self, master, tick, pointer):
        h = float(self.every * self.system.base_tick)
        step = pointer - self.hand
        distance = math.sqrt(float(step @ step))
        if distance == 0.0:
            return
        reach = self.speed * h
        hand = pointer.copy() if distance <= reach else self.hand + step * (reach / distance)
        # the hand held until now, then the new one from the next step's end: now is the device's time, which
        # on the wall clock (the haptic loop) is its loop's, ahead of the master's, and its next step takes it
        t = getattr(master.slaves[self.device], "loop_time", None)
        t = master.time_of(tick) if t is None else t
        self._row(t, self.hand)
        self._row(t + h, hand)
        self.hand = hand
        self.set_hand(hand.tolist())

    def _row(self, t, hand):
        last = self.last_row
        if last is not None and t < last[0]:
            return
        if last is not None and t > last[0]:  # (at the same time, the newer hand replaces it: on the wall clock
            self._write_row(*last)  # the master may move the hand twice before the device's next step)
        self.last_row = (t, hand.copy())

    def _write_row(self, t, hand):
        self.csv.write(",".join(repr(float(x)) for x in (t, *hand)) + "\n")

    def _tool(self) -> dict:
        """The device's tool inputs (Z, f_eq0, ...): name -> its values."""
        values, out, pos = self.get_tool(), {}, 0
        for name, size in self.tool_sizes:
            out[name], pos = values[pos: pos + size], pos + size
        return out

    def _device_values(self, master) -> list:
        """What the bridge replies with (bridge.SNAPSHOT numbers), from the device's last step."""
        from orchestrator.live.bridge import snapshot_values

        position_force_velocity = self.get_device()
        return snapshot_values({"time": master.time_of(master.tick), "position": position_force_velocity[0:3],
                                "force": position_force_velocity[3:6], "contact": bool(self.get_contact()[0]),
                                "tool": self._tool()})

    def _due(self, master, tick) -> float:
        """When tick ``tick``'s data were due on the session's clock (time.perf_counter; NaN: no clock)."""
        due = self.pacer.due(master, tick) if self.pacer is not None else None
        return math.nan if due is None else due

    def _region(self, master) -> int:
        """The active region (-1: none, or no unit decides it), as the deciding unit last gave it: a read of
        a unit whose step is in flight (``overlap = true``) does not wait for that step (Master.latest)."""
        if self.get_region is None:
            return -1
        value = master.latest(self.deciders[0], "active_region", self.get_region)
        return -1 if value is None else int(value[0])

    def _publish(self, master, tick):
        s = self.system
        t = master.time_of(tick)
        pfv = self.get_device()
        tool = self._tool()
        region = self._region(master)
        frames, visible = {}, {}
        child = None
        for k, sf in enumerate(self.surfaces):
            if sf.unit not in master.active:
                continue
            if k != self.parent:
                child = k
                if sf.region == -1 and region >= 0 and sf.loaded != region:
                    self._follow_region(k, region)
                    sf = self.surfaces[k]
            if not self.hub.watchers:  # no page to show them to (a device alone): not read
                continue
            u = master.latest(sf.unit, ("field", k), self.field_get[k])
            if u is None:
                continue
            u = np.asarray(u, dtype=float).reshape(-1, 3)
            frames[k] = binary(DISPLACEMENT, k, u[sf.nodes].astype(np.float32).ravel(), t)
        for k, sf in enumerate(self.surfaces):  # what to hide: a child's region in the parent, cut cells
            hidden = None
            if k == self.parent and child is not None and region >= 0:
                from orchestrator.fields import in_region

                hidden = in_region(sf.region_mask, region)
            removed = master.latest(sf.unit, ("removed", k), self.removed_get[k]) if (
                k in self.removed_get and sf.unit in master.active) else None
            if removed is not None:
                cut = np.asarray(removed) != 0
                hidden = cut if hidden is None else hidden | cut
            key = None if hidden is None else hidden.tobytes()
            if self.shown.get(k, b"none") != key:
                self.shown[k] = key
                visible[k] = sf.visible(k, hidden)
        lags = self.pacer.lags if self.pacer is not None else []
        recent = np.asarray(lags[self.lags_seen:], dtype=float) * 1e3
        self.lags_seen = len(lags)
        now = time.perf_counter()
        wall = now - self.wall_seen
        steps = master.steps
        rates = {u: (steps[u] - self.steps_seen.get(u, 0)) / wall if wall > 0 else None for u in steps}
        self.steps_seen, self.wall_seen = dict(steps), now
        state = {"type": "state", "time": t, "tool": pfv[0:3], "force": pfv[3:6], "hand": self.hand.tolist(),
                 "contact": bool(self.get_contact()[0]), "contact_point": tool.get("tool.x", [math.nan] * 3),
                 "normal": tool.get("tool.normal", [0, 0, 1]), "active_region": region, "active_mesh": child,
                 "rates": rates, "nominal": {u: 1.0 / float(s.ticks[u] * s.base_tick) for u in s.ticks},
                 "lateness_ms": ({"p50": float(np.percentile(recent, 50)), "p99": float(np.percentile(recent, 99)),
                                  "max": float(recent.max())} if recent.size else None),
                 "paused": self.pause_started is not None,
                 # how old the body's data shown are: the wall time since their simulated instant was due
                 "age_ms": max(0.0, (now - self._due(master, tick)) * 1e3),
                 "dropped_s": self.pacer.dropped if self.pacer is not None else 0.0}
        state = _finite(state)
        with self.hub.lock:
            self.hub.frames.update(frames)
            for k, message in visible.items():
                self.hub.visible[k] = message
            self.hub.state = state
            self.hub.published += 1

    def close(self):
        if self.last_row is not None:
            self._write_row(*self.last_row)
            self.last_row = None
        self.csv.close()
        if self.master is not None:
            write_replay(self.folder, self.device, self.master.time_of(self.master.tick))


def write_replay(folder: Path, device: str, reached: float) -> Path:
    """replay.toml beside a live run's run.toml: the same system with the device driven by the recorded
    hand (operator = "script", operator.csv = operator.csv) up to where the live run got to, without
    the wall clock. `norton-cosim run replay.toml` gives the live run's signals again."""
    import tomllib

    import tomli_w

    data = tomllib.loads((folder / "run.toml").read_text())
    parameters = data["units"][device].setdefault("parameters", {})
    parameters.pop("operator.target", None)
    parameters.update({"operator": "script", "operator.csv": "operator.csv"})
    data.update(stop_time=reached, real_time=False, execution="sequential")
    path = folder / "replay.toml"
    path.write_text(f"# The live run in {folder.name} again, its hand replayed from operator.csv: "
                    f"`norton-cosim run {path}`.\n" + tomli_w.dumps(data))
    return path


def _finite(x):
    """JSON has no NaN: a number that is not finite becomes null."""
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x
