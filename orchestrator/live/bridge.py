"""The device bridge: one UDP datagram each way per device step, on the loopback (docs/live.md).

In: the device's time, position and velocity. Out, at once, from the simulation's latest device step:
the force to render, the simulated tool, and the body's local Norton model at the contact point (Z,
f_eq0, f_eq1 over [t0, t0 + H], the contact point and normal), so that the device's own servo loop
can render at 4-8 kHz between datagrams, and the age of those data (the wall time since their
simulated instant was due on the session's clock: a body behind the clock shows it here). Little-endian, fixed sizes, a magic word and a sequence number.

The UDP end runs in a process of its own: in a thread beside the master, the thousand wake-ups a
second took the master's interpreter lock often enough that the master fell behind the clock (2 s at
worst in 10 s, against 40 ms without the bridge; results/benchmarks/live.md). It meets the master in a
shared block with three seqlock rows (orchestrator.paced.Slots): the hand (written by the bridge at
each datagram), the device's latest step (written by the master when a datagram has come since) and
what the hand's passivity controller did (written by the bridge: docs/live.md, "Passivity at the hand").
"""

import math
import multiprocessing
import os
import signal
import socket
import struct
import time
from multiprocessing import shared_memory

import numpy as np

import ports
from orchestrator.errors import ScenarioError

REQUEST = struct.Struct("<4sId3d3d")  # magic, sequence, device time (s), position (m), velocity (m/s)
REQUEST_MAGIC = b"NCB1"
# magic, the sequence answered, simulated time (s), contact (0 or 1), force to render (N), simulated tool
# position (m), Z (3 x 3 row-major, N s/m), f_eq0, f_eq1 (N), t0, H (s), contact point (m), outward normal,
# the data's age (s; NaN before the first step)
REPLY = struct.Struct("<4sId d 3d 3d 9d 3d 3d d d 3d 3d d")
REPLY_MAGIC = b"NCR2"  # (NCR1: without the age)
SNAPSHOT = 31  # the reply's numbers after the sequence
HAND, DEVICE, GUARD = 0, 1, 2  # the shared block's rows: [sequence, x, y, z], the SNAPSHOT numbers, and what
# the hand's passivity controller did (orchestrator.passivity.HandPassivity.report)
FORCE = slice(2, 5)  # where the force to render sits among the SNAPSHOT numbers
NAN3 = [math.nan] * 3
# the tool port's quantities a reply carries, in its order, each with what stands for it before a step (named
# once here: a reply is made at each datagram)
REPLY_TOOL = tuple((ports.tool(q), [math.nan] * n) for q, n in (
    (ports.Z, 9), (ports.F_EQ0, 3), (ports.F_EQ1, 3), (ports.T0, 1), (ports.H, 1), (ports.X, 3), (ports.NORMAL, 3)))


def request(sequence: int, t: float, position, velocity) -> bytes:
    return REQUEST.pack(REQUEST_MAGIC, sequence & 0xFFFFFFFF, t, *position, *velocity)


def parse_request(data: bytes):
    """(sequence, time, position, velocity), or None for anything else."""
    if len(data) != REQUEST.size:
        return None
    magic, seq, t, *rest = REQUEST.unpack(data)
    if magic != REQUEST_MAGIC or not np.all(np.isfinite([t, *rest])):
        return None
    return seq, t, rest[0:3], rest[3:6]


def snapshot_values(snapshot: dict) -> list:
    """The reply's SNAPSHOT numbers from a device step's snapshot (LiveLink), NaN for what it lacks."""
    tool = snapshot.get("tool", {})
    values = [snapshot.get("time", math.nan), 1.0 if snapshot.get("contact") else 0.0]
    values += list(snapshot.get("force", NAN3)) + list(snapshot.get("position", NAN3))
    for name, missing in REPLY_TOOL:  # (in the reply's order; t0 and H: the first of their values)
        got = tool.get(name, missing)
        values += [got[0]] if len(missing) == 1 else list(got)
    return [float(x) for x in values]


def reply(sequence: int, snapshot: dict, age: float = math.nan) -> bytes:
    """The reply to ``sequence`` from a device step's snapshot, its data ``age`` s old; NaN before the first."""
    return REPLY.pack(REPLY_MAGIC, sequence & 0xFFFFFFFF, *snapshot_values(snapshot), age)


def parse_reply(data: bytes) -> dict | None:
    if len(data) != REPLY.size:
        return None
    magic, seq, t, contact, *v = REPLY.unpack(data)
    if magic != REPLY_MAGIC:
        return None
    return {"sequence": seq, "time": t, "contact": contact > 0.5, "force": v[0:3], "tool": v[3:6],
            "Z": np.reshape(v[6:15], (3, 3)), ports.F_EQ0: v[15:18], ports.F_EQ1: v[18:21], "t0": v[21], "H": v[22],
            "contact_point": v[23:26], "normal": v[26:29], "age": v[29]}


class Bridge:
    """The master's end: starts the UDP process, and gives the master the hand (``hand()``, None when
    no datagram came since it last asked) and takes its device steps (``publish``)."""

    def __init__(self, port: int = 8766):
        from orchestrator.paced import Slots

        sizes = [4, SNAPSHOT, 4]
        self._shm = shared_memory.SharedMemory(create=True, size=Slots.nbytes(sizes))
        self.slots = Slots(sizes, self._shm.buf)
        self.slots.array[:] = 0.0
        self.slots.write(DEVICE, math.nan, snapshot_values({}))
        self.slots.write(GUARD, 0.0, [0.0] * 4)
        self._seen = self.slots.rows[HAND][0]
        context = multiprocessing.get_context("spawn")
        here, there = context.Pipe()
        self.process = context.Process(target=_serve, args=(there, self._shm.name, sizes, port, os.getpid()),
                                       name="live-bridge", daemon=True)
        self.process.start()
        there.close()
        ok = here.poll(60)
        answer = here.recv() if ok else ("error", "the bridge process did not start")
        here.close()
        if answer[0] != "ok":
            self.stop()
            raise ScenarioError(f"the device bridge cannot listen on udp://127.0.0.1:{port}: {answer[1]}")
        self.port = answer[1]

    def hand(self):
        """The device's position of the newest datagram, once: None when none came since the last call."""
        row = self.slots.rows[HAND]
        if row[0] == self._seen:  # (one float read per device step when nothing came)
            return None
        seq, _, values = self.slots.read(HAND)
        self._seen = seq
        return values[1:4]

    def publish(self, values, due: float = math.nan):
        """The device's latest step (SNAPSHOT numbers), whose simulated instant was due at wall time ``due``
        (time.perf_counter, one clock for every process of the machine)."""
        self.slots.write(DEVICE, due, values)

    def guard_report(self) -> dict:
        """What the hand's passivity controller did so far."""
        _, _, values = self.slots.read(GUARD)
        replies, damped, saturated, taken = values
        return {"replies": int(replies), "damped": int(damped), "saturated": int(saturated), "taken_J": float(taken)}

    def stop(self):
        if self.process.is_alive():
            self.process.terminate()
        self.process.join(5)
        if self.process.is_alive():
            self.process.kill()
            self.process.join(5)
        self.slots = None
        self._shm.close()
        self._shm.unlink()


def _serve(conn, name: str, sizes: list, port: int, parent: int):
    """The bridge process: answer each datagram from the DEVICE row, put its position in the HAND row; the
    force to render through the hand's passivity controller."""
    from orchestrator.paced import Slots
    from orchestrator.passivity import HandPassivity
    from orchestrator.workers import die_with_parent

    die_with_parent(parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the master's to handle
    shm = shared_memory.SharedMemory(name=name)
    slots = Slots(sizes, shm.buf)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind(("127.0.0.1", port))
    except OSError as exc:
        conn.send(("error", exc.strerror or str(exc)))
        return
    conn.send(("ok", sock.getsockname()[1]))
    conn.close()
    hand = HandPassivity()
    while True:
        data, address = sock.recvfrom(2048)
        parsed = parse_request(data) if address[0] == "127.0.0.1" else None
        if parsed is None:
            continue
        seq, t, position, velocity = parsed
        slots.write(HAND, 0.0, [float(seq), *position])
        _, due, values = slots.read(DEVICE)  # the device's step the previous datagram asked for
        age = time.perf_counter() - due  # (NaN before the first)
        values[FORCE] = hand.force(t, position, velocity, values[FORCE], values[0])
        slots.write(GUARD, 0.0, hand.report())
        try:
            sock.sendto(REPLY.pack(REPLY_MAGIC, seq, *values.tolist(), age), address)
        except OSError:
            pass
