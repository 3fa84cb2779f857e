"""The device bridge: one UDP datagram each way per device step, on the loopback (docs/live.md).

In: the device's time, position and velocity. Out, at once, from the simulation's latest device step:
the force to render, the simulated tool, and the body's local Norton model at the contact point (Z,
f_eq0, f_eq1 over [t0, t0 + H], the contact point and normal), so that the device's own servo loop
can render at 4-8 kHz between datagrams. Little-endian, fixed sizes, a magic word and a sequence number.
"""

import socket
import struct
import threading

import numpy as np

REQUEST = struct.Struct("<4sId3d3d")  # magic, sequence, device time (s), position (m), velocity (m/s)
REQUEST_MAGIC = b"NCB1"
# magic, the sequence answered, simulated time (s), contact (0 or 1), force to render (N), simulated tool
# position (m), Z (3 x 3 row-major, N s/m), f_eq0, f_eq1 (N), t0, H (s), contact point (m), outward normal
REPLY = struct.Struct("<4sId d 3d 3d 9d 3d 3d d d 3d 3d")
REPLY_MAGIC = b"NCR1"
TOOL_FIELDS = ("tool.Z", "tool.f_eq0", "tool.f_eq1", "tool.t0", "tool.H", "tool.x", "tool.normal")
NAN3 = [float("nan")] * 3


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


def reply(sequence: int, snapshot: dict) -> bytes:
    """The reply to ``sequence`` from the device's latest snapshot (LiveLink), NaN before the first."""
    tool = snapshot.get("tool", {})
    z = tool.get("tool.Z", [float("nan")] * 9)
    values = ([snapshot.get("time", float("nan")), 1.0 if snapshot.get("contact") else 0.0]
              + list(snapshot.get("force", NAN3)) + list(snapshot.get("position", NAN3)) + list(z)
              + list(tool.get("tool.f_eq0", NAN3)) + list(tool.get("tool.f_eq1", NAN3))
              + [tool.get("tool.t0", [float("nan")])[0], tool.get("tool.H", [float("nan")])[0]]
              + list(tool.get("tool.x", NAN3)) + list(tool.get("tool.normal", NAN3)))
    return REPLY.pack(REPLY_MAGIC, sequence & 0xFFFFFFFF, *values)


def parse_reply(data: bytes) -> dict | None:
    if len(data) != REPLY.size:
        return None
    magic, seq, t, contact, *v = REPLY.unpack(data)
    if magic != REPLY_MAGIC:
        return None
    return {"sequence": seq, "time": t, "contact": contact > 0.5, "force": v[0:3], "tool": v[3:6],
            "Z": np.reshape(v[6:15], (3, 3)), "f_eq0": v[15:18], "f_eq1": v[18:21], "t0": v[21], "H": v[22],
            "contact_point": v[23:26], "normal": v[26:29]}


class Bridge:
    """The UDP end in the simulation: a thread answering each datagram at once with the latest device
    step, and putting the device's position where the hand goes (hub.point)."""

    def __init__(self, hub, port: int = 8766):
        self.hub = hub
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.received = self.refused = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="live-bridge", daemon=True)

    def start(self) -> "Bridge":
        self._thread.start()
        return self

    def _serve(self):
        while not self._stop.is_set():
            try:
                data, address = self.sock.recvfrom(2048)
            except socket.timeout:
                continue
            except OSError:
                break
            parsed = parse_request(data) if address[0] == "127.0.0.1" else None
            if parsed is None:
                self.refused += 1
                continue
            self.received += 1
            seq, _, position, _ = parsed
            self.hub.point(position)
            with self.hub.lock:
                snapshot = self.hub.device  # the last device step's that the previous datagram asked for
            self.hub.device_wanted = True
            try:
                self.sock.sendto(reply(seq, snapshot), address)
            except OSError:
                pass

    def stop(self):
        self._stop.set()
        self._thread.join(5)
        self.sock.close()
