"""`norton-cosim live` (orchestrator/live): the WebSocket protocol, the page's commands, the recorded
hand replayed, the device bridge over UDP, Ctrl-C, the loopback only, and the page in a real browser.

Each test starts the live command as a process of its own on the paper's FMUs, talks to it as a page
or a device would, and asserts on what it sent back and on what the run recorded, not on timings."""

import asyncio
import json
import os
import re
import select
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from orchestrator.live.link import DISPLACEMENT, FRAME, MAX_LEAD, POINTS, TRIANGLES
from orchestrator.recorders import read_signals
from orchestrator.run import run_system
from tests.test_concurrent import _alive, _children, crasher  # noqa: F401 (crasher: a fixture)
from tests.test_fmi_versions import _palpation

ROOT = Path(__file__).resolve().parents[1]
ARTIFACTS = ROOT / "results" / "live"  # screenshots and the bridge's round trip, kept by CI
START = (0.035, 0.04)  # the device's operator.start in x-y: over region 0


class Live:
    """`norton-cosim live` in a process of its own; ``port`` (and ``udp``) read from its first line."""

    def __init__(self, system: Path, results: Path, *options):
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        self.results = results
        self.proc = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "live", str(system), "--port", "0",
                                      "--results", str(results), *options], stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env, start_new_session=True)
        line = self._line(120)
        assert line.startswith("live: open http://127.0.0.1:"), line + self.proc.stderr.read()
        self.port = int(line.split("http://127.0.0.1:")[1].split("/")[0])
        self.udp = int(line.split("udp://127.0.0.1:")[1].split()[0]) if "udp://" in line else None

    def _line(self, timeout) -> str:
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout)
        assert ready, "the live command said nothing"
        return self.proc.stdout.readline().strip()

    def wait(self, timeout=120) -> tuple[int, str, str]:
        out, err = self.proc.communicate(timeout=timeout)
        return self.proc.returncode, out, err

    def kill(self):
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.communicate(timeout=30)

    def runs(self) -> list[Path]:
        return sorted(p for p in self.results.iterdir() if p.is_dir())


class Page:
    """What a page sees of the WebSocket: the hello, the geometry, the frames and the latest state."""

    def __init__(self, ws):
        self.ws, self.hello, self.state, self.errors, self.hellos = ws, None, None, [], 0
        self.binary = {}  # (kind, mesh) -> count of values of the last one
        self.frames = 0
        self.frames_of = {}  # mesh -> displacement frames received

    async def until(self, condition, timeout=90.0):
        deadline = time.monotonic() + timeout
        while not condition():
            left = deadline - time.monotonic()
            assert left > 0, f"timed out; last state {self.state}"
            try:
                msg = await self.ws.receive(timeout=min(left, 0.2))
            except asyncio.TimeoutError:  # nothing new (a pause): look at the condition again
                continue
            if msg.type.name == "TEXT":
                data = json.loads(msg.data)
                if data["type"] == "hello":
                    self.hello, self.hellos, self.binary, self.state = data, self.hellos + 1, {}, None
                elif data["type"] == "state":
                    self.state = data
                elif data["type"] == "error":
                    self.errors.append(data["message"])
            elif msg.type.name == "BINARY":
                kind, mesh, count, _ = FRAME.unpack_from(msg.data)
                assert len(msg.data) == FRAME.size + count * (1 if kind == 3 else 4)
                self.binary[(kind, mesh)] = count
                self.frames += kind == DISPLACEMENT
                if kind == DISPLACEMENT:
                    self.frames_of[mesh] = self.frames_of.get(mesh, 0) + 1
            else:
                return False  # closed
        return True

    async def point(self, x, y, z):
        await self.ws.send_str(json.dumps({"type": "pointer", "x": x, "y": y, "z": z}))

    async def say(self, what):
        await self.ws.send_str(json.dumps({"type": what}))

    def force(self) -> float:
        return float(np.linalg.norm(self.state["force"])) if self.state else 0.0


def _talk(port, conversation):
    import aiohttp

    async def main():
        async with aiohttp.ClientSession() as session:
            async with session.ws_connect(f"http://127.0.0.1:{port}/ws") as ws:
                return await conversation(Page(ws))
    return asyncio.run(main())


def _column(folder, name):
    header, data = read_signals(folder / "signals.csv")
    return data[:, header.index(name)]


@pytest.fixture
def live_palpation(paper, tmp_path):
    return _palpation(paper, tmp_path / "system")


def test_a_page_presses_and_slides_pauses_swaps_and_the_run_replays_exactly(live_palpation, tmp_path):
    # --sequential: the device waits for the body, so the replay is exact (on the wall clock, the default, the
    # device's data are as old as the body is late, which no replay without the clock reproduces)
    live = Live(live_palpation, tmp_path / "results", "--stop-time", "120", "--sequential")
    seen = {}

    async def conversation(page):
        await page.until(lambda: page.hello and page.frames > 0)
        meshes = page.hello["meshes"]
        for k, m in enumerate(meshes):  # each surface's points and triangles, once, as the hello says
            assert page.binary[(POINTS, k)] == 3 * m["nodes"] and page.binary[(TRIANGLES, k)] == 3 * m["triangles"]
        assert page.hello["can_swap"]  # Cutting.fmu lies beside FineMesh.fmu
        top = page.hello["bounds"][1][2]
        await page.say("jump")
        await page.point(*START, top - 0.004)  # 4 mm below the surface
        await page.until(lambda: page.state and page.state["contact"] and page.force() > 0.05)
        seen["pressed"] = page.force()
        await page.point(START[0] + 0.02, START[1], top - 0.004)  # slide 2 cm along x
        await page.until(lambda: page.state["tool"][0] > START[0] + 0.015 and page.state["contact"])
        await page.say("pause")
        await page.until(lambda: page.state["paused"])
        held = page.state["time"]
        end = time.monotonic() + 0.5
        await page.until(lambda: time.monotonic() > end and page.state["time"] == held)
        await page.say("resume")
        await page.until(lambda: page.state["time"] > held + 0.1)
        await page.say("swap")
        await page.until(lambda: page.hellos == 2 and page.state is not None)
        seen["errors"] = list(page.errors)
        await page.say("stop")
        return await page.until(lambda: False, timeout=120) is False

    try:
        assert _talk(live.port, conversation)
        code, out, err = live.wait()
    finally:
        live.kill()
    assert code == 0, err
    assert seen["errors"] == ["unknown message type 'jump'; known: pointer, pause, resume, reset, swap, stop"]
    first, second = live.runs()
    force, z, x = (_column(first, f"device.{n}") for n in ("rendered_force[3]", "tool.position[3]", "tool.position[1]"))
    assert force.max() > 0.05 and z.min() < 0.04 - 0.001 and x.max() > START[0] + 0.015
    assert "Cutting.fmu" in (second / "run.toml").read_text() and "Cutting.fmu" not in (first / "run.toml").read_text()
    assert "(swap)" in out
    # the live run again from its recorded hand, without the clock: the same signals
    replay = run_system(first / "replay.toml", out=tmp_path / "replay", progress=False)
    (h1, d1), (h2, d2) = read_signals(first / "signals.csv"), read_signals(replay / "signals.csv")
    assert h1 == h2 and d1.shape == d2.shape
    both = np.isfinite(d1)
    assert np.array_equal(both, np.isfinite(d2)) and np.abs(d1[both] - d2[both]).max() < 1e-12


def test_a_child_following_the_active_region_is_drawn_with_the_region_it_serves(paper, tmp_path):
    from tests.test_mesh_bodies import _slide_system

    system = tmp_path / "follower.toml"
    system.write_text(_slide_system(paper["FineMesh"].parent, follow=True))
    live = Live(system, tmp_path / "results", "--stop-time", "120")
    seen = {}

    async def conversation(page):
        await page.until(lambda: page.hello and page.frames > 0 and page.state)
        (child,) = [k for k, m in enumerate(page.hello["meshes"]) if not m["parent"]]
        top = page.hello["bounds"][1][2]
        await page.point(*START, top - 0.004)
        await page.until(lambda: page.state["active_region"] == 0 and page.state["active_mesh"] == child)
        seen["first"] = page.hello["meshes"][child]["region"]
        meshes = []  # the child's entry of each "meshes" message: a mesh changed within the run
        await page.point(START[0] + 0.03, START[1], top - 0.004)  # across into region 1
        deadline = time.monotonic() + 90
        while not (page.state["active_region"] == 1 and meshes):
            assert time.monotonic() < deadline, page.state
            msg = await page.ws.receive(timeout=30)
            if msg.type.name == "TEXT":
                data = json.loads(msg.data)
                if data["type"] == "meshes":
                    meshes.append(data["meshes"][child])
                elif data["type"] == "state":
                    page.state = data
        seen["then"] = meshes[-1]
        await page.say("stop")
        await page.until(lambda: False, timeout=120)

    try:
        _talk(live.port, conversation)
        code, _, err = live.wait()
    finally:
        live.kill()
    assert code == 0, err
    assert seen["first"] == 0 and seen["then"]["region"] == 1 and seen["then"]["nodes"] > 0


def test_reset_starts_the_run_again_from_the_start_and_a_pause_holds_the_device_on_the_clock(live_palpation, tmp_path):
    live = Live(live_palpation, tmp_path / "results", "--stop-time", "120")  # the device on the wall clock
    PAUSE = 2.0  # s

    async def conversation(page):
        await page.until(lambda: page.hello and page.state and page.state["time"] > 0.3)
        await page.say("pause")
        await page.until(lambda: page.state["paused"])
        end = time.monotonic() + PAUSE
        await page.until(lambda: time.monotonic() > end)
        await page.say("resume")
        await page.until(lambda: not page.state["paused"] and page.state["time"] > 0.6)
        await page.say("reset")
        await page.until(lambda: page.hellos == 2 and page.state is not None)
        restarted = page.state["time"]
        await page.say("stop")
        await page.until(lambda: False, timeout=120)
        return restarted

    try:
        restarted = _talk(live.port, conversation)
        code, _, err = live.wait()
    finally:
        live.kill()
    assert code == 0, err
    first, second = live.runs()
    assert restarted < _column(first, "time")[-1]
    assert _column(second, "time")[0] == 0.0
    # the device stepped on the wall clock, and held still while the session was paused: had its loop run on,
    # the body would have come back from the pause at least 2 s behind it, with data that old (on a busy
    # machine the body is behind the clock anyway: its data were 0.3 s old at p50 and 0.8 s at most here)
    timing = json.loads((first / "timing.json").read_text())
    assert 'execution = "haptic-loop"' in (first / "run.toml").read_text()
    device = timing["real_time"]["on_the_clock"]["device"]
    assert device["steps"] > 0 and device["input_age"]["max"] < PAUSE - 0.5, device["input_age"]
    assert "device" not in timing["real_time"].get("passivity", {}) and timing["real_time"]["passivity"]  # guarded


def test_ctrl_c_stops_the_session_with_its_run_kept_and_the_port_closed(live_palpation, tmp_path):
    live = Live(live_palpation, tmp_path / "results", "--stop-time", "600")
    try:
        _talk(live.port, lambda page: page.until(lambda: page.state and page.state["time"] > 0.2))
        os.killpg(live.proc.pid, signal.SIGINT)  # as Ctrl-C in its terminal
        code, _, err = live.wait()
    finally:
        live.kill()
    assert code == 130 and "interrupted at t = " in err and "Traceback" not in err
    (run,) = live.runs()
    assert len(_column(run, "time")) > 10 and (run / "replay.toml").is_file() and (run / "timing.json").is_file()
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.1", live.port), timeout=2).close()


def test_the_script_drives_while_a_page_watches_and_the_session_ends_at_the_stop_time(live_palpation, tmp_path):
    live = Live(live_palpation, tmp_path / "results", "--operator", "script", "--stop-time", "1.5")
    try:
        code, out, err = live.wait()
    finally:
        live.kill()
    assert code == 0, err
    (run,) = live.runs()
    assert _column(run, "time")[-1] == pytest.approx(1.5) and _column(run, "device.rendered_force[3]").max() > 0.02
    assert "operator = \"script\"" in (run / "run.toml").read_text()


def test_a_page_watches_a_session_whose_coarse_mesh_steps_beside_its_children(paper, tmp_path):
    """overlap = true in a live session: the page gets the parent's field and the active region without
    holding the master up for the coarse step in flight (Master.latest), across the region switch."""
    from tests.test_concurrent import _system
    from tests.test_overlap import OVERLAPPED

    path = _system(paper, "palpation", tmp_path / "system", **OVERLAPPED)
    live = Live(path, tmp_path / "results", "--operator", "script", "--stop-time", "2.5")
    seen = {"regions": set()}

    async def conversation(page):
        while await page.until(lambda: page.state is not None, timeout=120):  # until the session ends
            seen["regions"].add(page.state["active_region"])
            seen["hello"], seen["frames"], page.state = page.hello, page.frames_of, None
        return True

    try:
        _talk(live.port, conversation)
        code, out, err = live.wait()
    finally:
        live.kill()
    assert code == 0, err
    (run,) = live.runs()
    coarse = json.loads((run / "timing.json").read_text())["units"]["coarse"]
    assert coarse["steps"] == 250 and coarse["overlapped_steps"] == 249  # all but the switch's
    parent = next(k for k, m in enumerate(seen["hello"]["meshes"]) if m["parent"])
    assert seen["regions"] >= {0, 1} and seen["frames"].get(parent, 0) > 10


def test_a_port_in_use_and_a_batch_run_of_a_live_operator_are_said(live_palpation, tmp_path, capsys):
    from orchestrator.errors import ScenarioError
    from orchestrator.live.link import Hub
    from orchestrator.live.server import Server

    first = Server(Hub(), 0).start()
    try:
        with pytest.raises(ScenarioError, match=rf"cannot listen on 127.0.0.1:{first.port}: .*in use.*--port"):
            Server(Hub(), first.port).start()
    finally:
        first.stop()
    text = live_palpation.read_text().replace('"operator.preset" = "press-and-slide"', 'operator = "mouse"')
    path = live_palpation.with_name("mouse.toml")
    path.write_text(text.replace("stop_time = 3.0", "stop_time = 0.05"))
    run_system(path, out=tmp_path / "batch", progress=False)
    assert ("unit device: operator = 'mouse', but nothing drives the hand in this run: the tool stays at "
            "operator.target") in capsys.readouterr().err


def test_a_system_without_a_device_to_drive_is_refused(crasher, tmp_path, capsys):
    from orchestrator.cli import main

    path = tmp_path / "no_device.toml"
    path.write_text(f'stop_time = 0.1\n[units.crash]\nfmu = "{crasher}"\nstep = 0.01\nparameters = {{ exit_at = -1.0 }}\n')
    assert main(["live", str(path), "--port", "0"]) == 2
    assert "no unit has the parameters operator and operator.target" in capsys.readouterr().err


def test_an_fmi2_build_is_refused_with_what_to_build(paper2, tmp_path, capsys):
    from orchestrator.cli import main

    path = _palpation(paper2, tmp_path / "fmi2")
    assert main(["live", str(path), "--port", "0"]) == 2
    assert "unit device: a live run reads the FMI 3 build's array ports" in capsys.readouterr().err


def _outside_address() -> str | None:
    """An address of this machine that is not the loopback, if it has one."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.connect(("10.254.254.254", 1))  # no packet is sent: it only picks the outgoing interface
        address = s.getsockname()[0]
    except OSError:
        return None
    finally:
        s.close()
    return None if address.startswith("127.") else address


def test_only_the_loopback_is_served(live_palpation, tmp_path):
    from aiohttp import web
    from aiohttp.test_utils import make_mocked_request

    from orchestrator.live.server import loopback_only

    async def handler(request):
        return web.Response(text="ok")

    async def ask(remote, origin=None):
        headers = {"Origin": origin} if origin else {}
        request = make_mocked_request("GET", "/ws", headers=headers)
        request = request.clone(remote=remote)
        try:
            return (await loopback_only(request, handler)).status
        except web.HTTPForbidden as exc:
            return exc.status

    assert asyncio.run(ask("127.0.0.1")) == 200 and asyncio.run(ask("::1")) == 200
    assert asyncio.run(ask("192.168.1.20")) == 403  # another machine
    assert asyncio.run(ask("127.0.0.1", "http://attacker.example")) == 403  # another site's page, via the browser
    assert asyncio.run(ask("127.0.0.1", "http://localhost:8765")) == 200
    outside = _outside_address()
    live = Live(live_palpation, tmp_path / "results", "--stop-time", "600")
    try:
        socket.create_connection(("127.0.0.1", live.port), timeout=5).close()  # the loopback is served
        if outside is None:
            pytest.skip("this machine has no address but the loopback: cannot try connecting from outside it")
        with pytest.raises(OSError):  # refused: the server listens on 127.0.0.1 alone
            socket.create_connection((outside, live.port), timeout=5).close()
    finally:
        live.kill()


def test_a_device_drives_the_body_through_the_udp_bridge_at_1_khz(live_palpation, tmp_path):
    live = Live(live_palpation, tmp_path / "results", "--operator", "bridge", "--udp-port", "0", "--stop-time", "600")
    figures = tmp_path / "bridge.json"
    try:
        _talk(live.port, lambda page: page.until(lambda: page.state is not None))  # built and stepping
        client = subprocess.run([sys.executable, "-m", "orchestrator.live.client", "--port", str(live.udp),
                                 "--rate", "1000", "--seconds", "10", "--json", str(figures)],
                                capture_output=True, text=True, cwd=ROOT, timeout=120,
                                env=dict(os.environ, PYTHONPATH=str(ROOT)))
        assert client.returncode == 0, client.stdout + client.stderr
        helpers = _children(live.proc.pid)  # the bridge's process (and multiprocessing's resource tracker)
        os.killpg(live.proc.pid, signal.SIGINT)
        code, out, err = live.wait()
    finally:
        live.kill()
    deadline = time.monotonic() + 10  # (the resource tracker ends when it sees its pipe close)
    while _alive(helpers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert helpers and not _alive(helpers), f"left after Ctrl-C: {sorted(_alive(helpers))}"
    got = json.loads(figures.read_text())
    print(client.stdout)
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    (ARTIFACTS / "bridge.json").write_text(json.dumps(got, indent=1))
    assert code == 130, err
    assert got["sent"] > 1000 and got["answered"] > 0.5 * got["sent"]  # one reply per datagram, nearly all
    assert got["contact_replies"] > 0 and got["largest_force"] > 0.05  # it pressed, and felt the body
    # the replies say how old the body's data are; behind the clock the session drops the time lost (the
    # device on the clock waits for a body more than MAX_LEAD behind), so they are not seconds old (the run
    # paced in debt was: 11.7 s behind, while the round trip said 0.17 ms; the device on the clock without
    # the bound rendered data 3.9 s old at p50 in this test)
    age = got["data_age_ms"]  # (on a busy machine, besides the bound, whatever stalls the master or the device)
    assert 0.0 <= age["p50"] <= age["p99"] <= age["max"] and age["p50"] < 5e3 * MAX_LEAD and age["p99"] < 15e3 * MAX_LEAD, age
    (run,) = live.runs()
    assert _column(run, "device.tool.position[3]").min() < 0.04 - 0.001  # the tool followed the device in
    assert "bridge" in (run / "run.toml").read_text()
    # every reply went through the hand's passivity controller, which says what it did as the session ends
    said = re.search(r"the bridge's passivity controller damped (\d+) of (\d+) replies", out)
    assert said and int(said[2]) >= got["answered"] and int(said[1]) <= int(said[2]), out


def test_the_bridge_protocol_round_trips_and_refuses_what_is_not_a_request():
    from orchestrator.live.bridge import REPLY, REQUEST, parse_reply, parse_request, reply, request

    data = request(7, 0.5, (0.01, 0.02, 0.03), (0.1, 0.2, 0.3))
    assert len(data) == REQUEST.size == 64
    assert parse_request(data) == (7, 0.5, [0.01, 0.02, 0.03], [0.1, 0.2, 0.3])
    assert parse_request(data[:-1]) is None and parse_request(b"XXXX" + data[4:]) is None
    assert parse_request(request(1, float("nan"), (0, 0, 0), (0, 0, 0))) is None
    snapshot = {"time": 1.25, "contact": True, "force": [0.0, 0.0, 0.2], "position": [0.03, 0.04, 0.038],
                "tool": {"tool.Z": list(range(9)), "tool.f_eq0": [1, 2, 3], "tool.f_eq1": [4, 5, 6], "tool.t0": [1.2],
                         "tool.H": [0.001], "tool.x": [0.03, 0.04, 0.0385], "tool.normal": [0, 0, 1]}}
    got = parse_reply(reply(7, snapshot))
    assert len(reply(7, snapshot)) == REPLY.size and got["sequence"] == 7 and got["contact"]
    assert got["Z"][2, 1] == 7 and got["f_eq1"] == [4, 5, 6] and got["H"] == 0.001 and got["force"] == [0, 0, 0.2]
    assert np.isnan(got["age"]) and parse_reply(reply(7, snapshot, 0.004))["age"] == 0.004
    before = parse_reply(reply(1, {}))  # no device step yet: NaN, not zeros that look like a body
    assert not before["contact"] and np.isnan(before["force"]).all() and np.isnan(before["Z"]).all()
    assert parse_reply(b"NCR1" + reply(1, {})[4:]) is None  # the protocol before the age: refused


def _browser():
    """(playwright's sync API, Chromium's path), or why not."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        return None, "playwright is not installed (pip install -e '.[test]')"
    for path in ("/usr/bin/chromium", "/usr/bin/chromium-browser"):
        if Path(path).is_file():
            return (sync_playwright, path), None
    return None, "no Chromium on this machine (Debian: apt-get install chromium; .ci/run does)"


def test_the_page_in_chromium_shows_the_body_and_the_force_when_the_mouse_presses(live_palpation, tmp_path):
    found, why = _browser()
    if found is None:
        print(f"skipped: {why}")
        pytest.skip(why)
    sync_playwright, chromium = found
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    live = Live(live_palpation, tmp_path / "results", "--stop-time", "600")
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=chromium, args=["--use-angle=swiftshader",
                                                                        "--enable-unsafe-swiftshader"])
            page = browser.new_page(viewport={"width": 1000, "height": 620})
            page.goto(f"http://127.0.0.1:{live.port}/")
            page.wait_for_function("window.live && window.live.frames > 2", timeout=90_000)
            page.wait_for_timeout(500)
            page.screenshot(path=str(ARTIFACTS / "page-before.png"))
            box = page.locator("#view canvas").bounding_box()
            background = page.evaluate("[0x1e, 0x22, 0x28]")
            body = _pixels(page, box, [(0.5, 0.55)])[0]
            corner = _pixels(page, box, [(0.02, 0.03)])[0]
            # where the body is drawn (the view's centre) it is not the background; a corner is
            assert max(abs(a - b) for a, b in zip(body, background)) > 20, body
            assert max(abs(a - b) for a, b in zip(corner, background)) < 8, corner
            # press: the pointer over the body's middle, the left button held, then a slide
            x, y = box["x"] + 0.45 * box["width"], box["y"] + 0.42 * box["height"]  # the top face's middle
            page.mouse.move(x, y)
            page.mouse.down()
            page.wait_for_function("window.live.state && window.live.state.contact && window.live.maxForce > 0.03",
                                   timeout=60_000)
            for k in range(1, 4):  # (few moves: with software GL each waits for a frame of the page)
                page.mouse.move(x + 30 * k, y)
                page.wait_for_timeout(100)
            page.wait_for_timeout(500)
            page.screenshot(path=str(ARTIFACTS / "page-pressed.png"))
            plot = page.evaluate("""() => {
                const c = document.getElementById('force-plot'), g = c.getContext('2d');
                const d = g.getImageData(0, 0, c.width, c.height / 2 - 3).data;  // above the zero line
                let orange = 0;
                for (let i = 0; i < d.length; i += 4) if (d[i] > 200 && d[i + 1] > 140 && d[i + 1] < 200 && d[i + 2] < 110) orange++;
                return orange; }""")
            fps = page.evaluate("window.live.fps")
            scale = page.evaluate("[window.live.scale, document.getElementById('scale-top').textContent]")
            lit = page.evaluate("[window.live.outlines, window.live.lit, window.live.state.active_region]")
            page.mouse.up()
            said = page.evaluate("[document.getElementById('status').textContent, document.getElementById('run').textContent]")
            # Stop says what it does at once, and afterwards that the session stopped and where its results are,
            # with the buttons off
            page.click("#stop")
            stopping = page.evaluate("document.getElementById('status').textContent")
            page.wait_for_function("document.getElementById('status').textContent.startsWith('stopped')", timeout=60_000)
            sized = page.evaluate("window.live.lastBusy")
            stopped = page.evaluate("""() => [document.getElementById('status').textContent,
                ['pause', 'reset', 'swap', 'stop'].every(id => document.getElementById(id).disabled)]""")
            page.screenshot(path=str(ARTIFACTS / "page-stopped.png"))
            browser.close()
        print(f"page: {fps:.0f} frames per second (headless, software GL)")
        assert plot > 20  # the force plot's |F| line rose above zero
        assert said[0] == "connected" and said[1].startswith("run palpation-"), said
        # one colour scale for every mesh, stated: its top the largest displacement drawn (pressed: above its floor)
        assert scale[0] > 1e-4 and scale[1] == f"{scale[0] * 1e3:.{3 if scale[0] < 1e-3 else 2}f} mm", scale
        assert lit[0] == 2 and lit[1] == [lit[2]], lit  # both regions outlined, the active one lit
        assert stopping.startswith("stopping: writing the run's results"), stopping
        assert sized["what"] == "stop" and sized["written_mb"] > 0, sized  # how much it had written, said
        assert stopped[1] and "its results are in" in stopped[0], stopped
        code, _, err = live.wait()
    finally:
        live.kill()
    assert code == 0, err
    (run,) = live.runs()
    assert _column(run, "device.rendered_force[3]").max() > 0.03


def _pixels(page, box, where) -> list:
    """RGB of the 3-D view's canvas at fractions (fx, fy) of its size (its drawing buffer is kept)."""
    return page.evaluate("""([where]) => {
        const c = document.querySelector('#view canvas');
        const g = document.createElement('canvas'); g.width = c.width; g.height = c.height;
        const x = g.getContext('2d'); x.drawImage(c, 0, 0);
        return where.map(([fx, fy]) => Array.from(x.getImageData(Math.floor(fx * c.width), Math.floor(fy * c.height),
                                                               1, 1).data.slice(0, 3))); }""", [where])
