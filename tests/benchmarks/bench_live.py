"""The live session's figures (issue 22): the device bridge's round trip, the page's update rate, and the
frame rate of the page in headless Chromium.

Run:  .venv/bin/python tests/benchmarks/bench_live.py [--out results/benchmarks/live.md]
(needs the FMUs: `make fmus`; Chromium at /usr/bin/chromium for the page's row)

On models/systems/palpation.toml, each row a `norton-cosim live` process of its own (one BLAS thread):
- bridge: the reference client (orchestrator/live/client.py) at 1 kHz for 10 s, pressing 6 mm down:
  round trip p50 / p99 / max, datagrams answered, the age of the body's data in the replies, the time the
  session dropped, and the device lateness the run recorded meanwhile; with the device on the wall clock
  (the default) and with `--sequential` (the device stepped by the master, its lateness the master's lag);
- page updates: a WebSocket client counts the state messages and bytes it gets in 10 s (the server
  publishes at --fps 30);
- browser: the page's own frames per second (requestAnimationFrame) in headless Chromium with software
  GL (SwiftShader), the run stepping and the run paused (then the simulation takes no CPU).
"""

import argparse
import json
import os
import platform
import signal
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from tests.test_live import Live, _talk  # noqa: E402

SYSTEM = ROOT / "models" / "systems" / "palpation.toml"
os.environ.update(OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")  # (the live processes too)
ENV = dict(os.environ, PYTHONPATH=str(ROOT))


def stop(live) -> dict:
    os.killpg(live.proc.pid, signal.SIGINT)
    live.wait()
    (run,) = live.runs()
    return json.loads((run / "timing.json").read_text())


def lag_of(timing: dict) -> str:
    """The device's lateness: its loop's on the wall clock, else the master's lag (it steps with the master)."""
    clock = timing["real_time"].get("on_the_clock", {})
    late = clock["device"]["lateness"] if "device" in clock else timing["real_time"]["master_lag"]
    return f"{1e3 * late['p50']:.2f} / {1e3 * late['p99.9']:.1f} / {1e3 * late['max']:.1f} ms"


def age_of(bridge: dict) -> str:
    age = bridge["data_age_ms"]
    return f"{age['p50']:.1f} / {age['p99']:.1f} / {age['max']:.1f} ms"


def baseline_rows(work: Path, seconds=10.0) -> tuple[dict, dict]:
    """The master's lag in `norton-cosim run --real-time`, and in `live --operator script` with no page."""
    subprocess.run([sys.executable, "-m", "orchestrator.cli", "run", str(SYSTEM), "--real-time", "--stop-time",
                    str(seconds), "--out", str(work / "batch")], check=True, cwd=ROOT, env=ENV, capture_output=True)
    subprocess.run([sys.executable, "-m", "orchestrator.cli", "live", str(SYSTEM), "--operator", "script", "--port", "0",
                    "--stop-time", str(seconds), "--results", str(work / "script")], check=True, cwd=ROOT, env=ENV,
                   capture_output=True)
    (script,) = (work / "script").iterdir()
    return (json.loads((work / "batch" / "timing.json").read_text()), json.loads((script / "timing.json").read_text()))


def bridge_row(work: Path, *options) -> dict:
    live = Live(SYSTEM, work / ("bridge" + "".join(options)), "--operator", "bridge", "--udp-port", "0", "--stop-time",
                "600", *options)
    try:
        _talk(live.port, lambda page: page.until(lambda: page.state is not None))
        out = work / ("bridge" + "".join(options) + ".json")
        subprocess.run([sys.executable, "-m", "orchestrator.live.client", "--port", str(live.udp), "--rate", "1000",
                        "--seconds", "10", "--json", str(out)], check=True, cwd=ROOT, env=ENV, capture_output=True)
        timing = stop(live)
    finally:
        live.kill()
    return json.loads(out.read_text()) | {"timing": timing}


def updates_row(work: Path, seconds=10.0) -> dict:
    live = Live(SYSTEM, work / "updates", "--stop-time", "600")
    counts = {"states": 0, "bytes": 0}

    async def conversation(page):
        await page.until(lambda: page.state is not None)
        ws, end = page.ws, time.monotonic() + seconds
        while time.monotonic() < end:
            msg = await ws.receive(timeout=5)
            counts["bytes"] += len(msg.data)
            counts["states"] += msg.type.name == "TEXT" and json.loads(msg.data)["type"] == "state"
        return counts

    try:
        _talk(live.port, conversation)
        stop(live)
    finally:
        live.kill()
    return {"states_per_s": counts["states"] / seconds, "kB_per_s": counts["bytes"] / seconds / 1e3}


def browser_row(work: Path) -> dict | None:
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        return None
    if not Path("/usr/bin/chromium").is_file():
        return None
    live = Live(SYSTEM, work / "browser", "--stop-time", "600")
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path="/usr/bin/chromium",
                                        args=["--use-angle=swiftshader", "--enable-unsafe-swiftshader"])
            page = browser.new_page(viewport={"width": 1000, "height": 620})
            page.goto(f"http://127.0.0.1:{live.port}/")
            page.wait_for_function("window.live && window.live.frames > 2", timeout=90_000)
            page.wait_for_timeout(3000)
            running = page.evaluate("window.live.fps")
            page.click("#pause")
            page.wait_for_function("window.live.state && window.live.state.paused", timeout=30_000)
            page.wait_for_timeout(3000)
            paused = page.evaluate("window.live.fps")
            browser.close()
        stop(live)
    finally:
        live.kill()
    return {"running_fps": running, "paused_fps": paused}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "benchmarks" / "live.md")
    args = parser.parse_args()
    work = ROOT / "results" / "bench-live" / datetime.now().strftime("%Y%m%d-%H%M%S")
    work.mkdir(parents=True)
    started = datetime.now(timezone.utc)
    batch, script = baseline_rows(work)
    bridge, sequential = bridge_row(work), bridge_row(work, "--sequential")
    updates, page = updates_row(work), browser_row(work)
    trip, trip_s = bridge["round_trip_ms"], sequential["round_trip_ms"]
    lines = [
        "# The live session: device bridge, page updates, page frame rate",
        "",
        f"{started:%Y-%m-%d %H:%M} UTC, {platform.node()} ({os.cpu_count()} cores, Python {platform.python_version()}); "
        "`.venv/bin/python tests/benchmarks/bench_live.py`, one sitting. models/systems/palpation.toml, "
        "`norton-cosim live`: the device on the wall clock (the default: the haptic loop, at most 0.1 s ahead of "
        "the body), or `--sequential` (every unit in one process, the master paced to the clock).",
        "",
        "| measured | device on the wall clock | `--sequential` |",
        "|---|---:|---:|",
        f"| bridge: datagrams answered at 1 kHz for 10 s | {bridge['answered']} of {bridge['sent']} | "
        f"{sequential['answered']} of {sequential['sent']} |",
        f"| bridge: round trip p50 / p99 / max | {trip['p50']:.2f} / {trip['p99']:.2f} / {trip['max']:.1f} ms | "
        f"{trip_s['p50']:.2f} / {trip_s['p99']:.2f} / {trip_s['max']:.1f} ms |",
        f"| bridge: the body's data in the replies, age p50 / p99 / max | {age_of(bridge)} | {age_of(sequential)} |",
        f"| bridge: time the session dropped behind the clock | {bridge['timing']['real_time']['dropped_seconds']:.2f} s | "
        f"{sequential['timing']['real_time']['dropped_seconds']:.2f} s |",
        f"| bridge: replies in contact, largest force | {bridge['contact_replies']}, {bridge['largest_force']:.3f} N | "
        f"{sequential['contact_replies']}, {sequential['largest_force']:.3f} N |",
        f"| device lateness meanwhile p50 / p99.9 / max | {lag_of(bridge['timing'])} | {lag_of(sequential['timing'])} |",
        f"| the same in `live --operator script`, 10 s, no page | {lag_of(script)} | - |",
        f"| the same in `norton-cosim run --real-time` (sequential), 10 s, no live session | - | {lag_of(batch)} |",
        f"| page updates (state messages) per second, `--fps 30` | {updates['states_per_s']:.1f} | - |",
        f"| WebSocket traffic to one page | {updates['kB_per_s']:.0f} kB/s | - |",
    ]
    if page:
        lines += [f"| page drawings per second (on a change only), headless Chromium, software GL: run stepping | "
                  f"{page['running_fps']:.0f} | - |",
                  f"| the same, run paused (nothing changes) | {page['paused_fps']:.0f} | - |"]
    else:
        lines += ["| page frames per second | not measured: no playwright or Chromium | - |"]
    lines += ["", "The round trip is the bridge process's: it answers each datagram at once from the last device step "
              "the master published (it never waits for a step), so it measures the loopback and that process, not "
              "the simulation. The same day with the bridge in a thread of the master's process (commit a120421) "
              "the round trip was 0.70 / 3.43 / 6.3 ms and the master fell behind, 66 / 171 / 172 ms (p50 / p99.9 / "
              "max), against 0.29 / 35 / 38 ms without the bridge: the datagrams' wake-ups took its interpreter lock. "
              "The page's frame rate here is software rendering on a shared 2-core machine without a GPU; "
              "a desktop browser renders the paper's body on its GPU.", ""]
    args.out.write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
