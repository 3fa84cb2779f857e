"""A reference client of the device bridge (orchestrator/live/bridge.py, docs/live.md): what a real
device's servo loop does, in Python. Run as a program it stands in for a device: at ``--rate`` Hz for
``--seconds`` it sends a position that goes down into the body from above it and comes back up, and
prints the round trip (p50 / p99 / max), the age of the body's data in the replies (p50 / p99 / max:
how far the simulation was behind the clock), how many replies came, and the largest force.

    python -m orchestrator.live.client --port 8766 --rate 1000 --seconds 10 [--json out.json]
"""

import argparse
import json
import math
import socket
import sys
import time

import numpy as np

from orchestrator.live.bridge import REPLY, parse_reply, request


class BridgeClient:
    """One exchange per device step: ``exchange(t, position, velocity)`` -> the reply (a dict), or None
    when none came within ``timeout`` seconds."""

    def __init__(self, port: int, host: str = "127.0.0.1", timeout: float = 0.05):
        self.address = (host, port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.settimeout(timeout)
        self.sequence = 0

    def exchange(self, t: float, position, velocity=(0.0, 0.0, 0.0)):
        self.sequence += 1
        self.sock.sendto(request(self.sequence, t, position, velocity), self.address)
        while True:  # a late reply to an earlier datagram is dropped: only this one's counts
            try:
                data = self.sock.recv(REPLY.size + 16)
            except socket.timeout:
                return None
            got = parse_reply(data)
            if got is not None and got["sequence"] == self.sequence & 0xFFFFFFFF:
                return got

    def close(self):
        self.sock.close()


def press(start, depth: float, seconds: float):
    """A position: down ``depth`` from ``start`` over the first 40% of ``seconds``, held, back up at the end."""
    def at(t):
        s = min(t / (0.4 * seconds), 1.0, max((seconds - t) / (0.2 * seconds), 0.0))
        return [start[0], start[1], start[2] - depth * 0.5 * (1 - math.cos(math.pi * s))]
    return at


def drive(port, rate=1000.0, seconds=10.0, start=(0.035, 0.04, 0.043), depth=0.006) -> dict:
    """Stand in for a device for ``seconds``; returns the figures (round trip in ms, replies, forces)."""
    client = BridgeClient(port)
    path = press(start, depth, seconds)
    period, t0 = 1.0 / rate, time.perf_counter()
    trips, ages, forces, contact, sent, answered = [], [], [], 0, 0, 0
    k = 0
    while True:
        due = t0 + k * period
        now = time.perf_counter()
        if now < due:
            time.sleep(due - now)
        t = time.perf_counter() - t0
        if t >= seconds:
            break
        sent += 1
        before = time.perf_counter()
        got = client.exchange(t, path(t))
        if got is not None:
            answered += 1
            trips.append((time.perf_counter() - before) * 1e3)
            if math.isfinite(got["age"]):
                ages.append(got["age"] * 1e3)
            f = np.asarray(got["force"], dtype=float)
            if np.all(np.isfinite(f)):
                forces.append(float(np.linalg.norm(f)))
            contact += bool(got["contact"])
        k += 1
    client.close()
    return {"sent": sent, "answered": answered, "contact_replies": contact, "round_trip_ms": _spread(trips),
            "data_age_ms": _spread(ages),
            "largest_force": max(forces) if forces else None, "rate_hz": rate, "seconds": seconds}


def _spread(x) -> dict:
    x = np.asarray(x) if len(x) else np.array([np.nan])
    return {"p50": float(np.percentile(x, 50)), "p99": float(np.percentile(x, 99)), "max": float(np.max(x))}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--port", type=int, default=8766)
    parser.add_argument("--rate", type=float, default=1000.0, help="datagrams per second")
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--depth", type=float, default=0.006, help="how far down the position goes, m")
    parser.add_argument("--json", help="write the figures to this file too")
    args = parser.parse_args(argv)
    figures = drive(args.port, args.rate, args.seconds, depth=args.depth)
    trip, age = figures["round_trip_ms"], figures["data_age_ms"]
    print(f"{figures['answered']} of {figures['sent']} datagrams answered; round trip p50 {trip['p50']:.3f} ms, "
          f"p99 {trip['p99']:.3f} ms, max {trip['max']:.3f} ms; the body's data {age['p50']:.1f} ms old at p50, "
          f"{age['p99']:.1f} ms at p99, {age['max']:.1f} ms at most; {figures['contact_replies']} replies in "
          f"contact, largest force {figures['largest_force']} N")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(figures, f, indent=1)
    return 0 if figures["answered"] else 1


if __name__ == "__main__":
    sys.exit(main())
