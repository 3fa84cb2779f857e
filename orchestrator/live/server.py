"""The live page's web server: aiohttp in a thread of its own, on the loopback only.

GET / is the page, /static/ its scripts (three.js vendored from the npm registry), /ws the WebSocket
that carries the run to the page and the pointer back (the messages are in docs/live.md).
"""

import asyncio
import json
import threading
from pathlib import Path
from urllib.parse import urlparse

from aiohttp import WSMsgType, web

from orchestrator.errors import ScenarioError

STATIC = Path(__file__).resolve().parent / "static"
LOOPBACK = ("127.0.0.1", "::1")
LOCAL_NAMES = ("127.0.0.1", "localhost", "::1")
COMMANDS = ("pause", "resume", "reset", "swap", "stop")


@web.middleware
async def loopback_only(request, handler):
    """Refuse anything not from this machine's loopback, and a page of another site (its Origin) that
    would reach the server through the user's browser."""
    if request.remote not in LOOPBACK:
        raise web.HTTPForbidden(text="norton-cosim live answers the loopback only\n")
    origin = request.headers.get("Origin")
    if origin and urlparse(origin).hostname not in LOCAL_NAMES:
        raise web.HTTPForbidden(text=f"norton-cosim live refuses pages from {origin}\n")
    return await handler(request)


def message_problem(data) -> str | None:
    """What is wrong with a message from a page, or None."""
    if not isinstance(data, dict) or "type" not in data:
        return "a message is a JSON object with a type"
    if data["type"] == "pointer":
        try:
            values = [float(data[k]) for k in ("x", "y", "z")]
        except (KeyError, TypeError, ValueError):
            return "a pointer message has numbers x, y, z (m)"
        if not all(abs(v) < 1e3 for v in values):
            return "a pointer message's x, y, z are metres, finite"
        return None
    if data["type"] not in COMMANDS:
        return f"unknown message type {data['type']!r}; known: pointer, {', '.join(COMMANDS)}"
    return None


class Server:
    """Serves ``hub`` to pages at ``fps`` updates a second on 127.0.0.1:``port`` (0: any free port)."""

    def __init__(self, hub, port: int = 8765, fps: float = 30.0):
        self.hub, self.requested, self.fps = hub, port, fps
        self.port = None
        self._loop = self._stop = self._thread = None
        self._ready = threading.Event()
        self._error = None

    def app(self) -> web.Application:
        app = web.Application(middlewares=[loopback_only])
        app.router.add_get("/", self._index)
        app.router.add_get("/ws", self._socket)
        app.router.add_get("/favicon.ico", self._no_icon)
        app.router.add_static("/static", STATIC)
        return app

    def start(self) -> "Server":
        self._thread = threading.Thread(target=self._serve, name="live-server", daemon=True)
        self._thread.start()
        self._ready.wait(30)
        if self._error is not None:
            why = getattr(self._error, "strerror", None) or self._error
            raise ScenarioError(f"the live page cannot listen on 127.0.0.1:{self.requested}: {why} (another port: --port)")
        return self

    def _serve(self):
        self._loop = asyncio.new_event_loop()
        try:
            self._loop.run_until_complete(self._main())
        except Exception as exc:  # (reported by start)
            self._error = exc
            self._ready.set()
        finally:
            self._loop.close()

    async def _main(self):
        self._stop = asyncio.Event()
        runner = web.AppRunner(self.app(), access_log=None)
        await runner.setup()
        site = web.TCPSite(runner, "127.0.0.1", self.requested)
        await site.start()
        self.port = site._server.sockets[0].getsockname()[1]
        self._ready.set()
        await self._stop.wait()
        await runner.cleanup()

    def stop(self):
        if self._loop is not None and self._stop is not None and self._loop.is_running():
            self._loop.call_soon_threadsafe(self._stop.set)
        if self._thread is not None:
            self._thread.join(10)

    async def _no_icon(self, request):
        return web.Response(status=204)

    async def _index(self, request):
        return web.FileResponse(STATIC / "index.html")

    async def _socket(self, request):
        ws = web.WebSocketResponse(max_msg_size=1 << 16)
        await ws.prepare(request)
        self.hub.watchers += 1  # (only this thread writes it)
        reader = asyncio.ensure_future(self._read(ws))
        hub, sent_run, sent_published, sent, sent_geometry, sent_busy = self.hub, 0, 0, {}, 0, None
        try:
            while not ws.closed and not reader.done():
                with hub.lock:
                    run, hello, geometry, version = hub.run, hub.hello, list(hub.geometry), hub.geometry_version
                    published, state, busy = hub.published, hub.state, hub.busy
                    frames, visible, paused = dict(hub.frames), dict(hub.visible), hub.paused
                if busy is not None and busy is not sent_busy:  # a reset, swap or stop: what is written
                    await ws.send_str(json.dumps(busy))
                    sent_busy = busy
                if run != sent_run and hello:
                    await ws.send_str(json.dumps(hello))
                    for message in geometry:
                        await ws.send_bytes(message)
                    sent_run, sent_published, sent, sent_geometry = run, 0, {}, version
                elif version != sent_geometry:  # a mesh changed (a follower's region): its new geometry
                    await ws.send_str(json.dumps({"type": "meshes", "meshes": hello["meshes"]}))
                    for message in geometry:
                        await ws.send_bytes(message)
                    sent, sent_geometry = {}, version
                if sent_run == run and published != sent_published:
                    messages = {("visible", k): m for k, m in visible.items()} | {("frame", k): m for k, m in frames.items()}
                    for key, message in messages.items():
                        if sent.get(key) is not message:  # (kept, not its id: a new one may take a freed id)
                            await ws.send_bytes(message)
                    sent = messages
                    if state:  # (none yet in a new run)
                        await ws.send_str(json.dumps(state | {"paused": paused}))
                    sent_published = published
                await asyncio.sleep(1.0 / self.fps)
        except (ConnectionResetError, asyncio.CancelledError):
            pass
        finally:
            reader.cancel()
            self.hub.watchers -= 1
        return ws

    async def _read(self, ws):
        async for msg in ws:
            if msg.type != WSMsgType.TEXT:
                continue
            try:
                data = json.loads(msg.data)
            except ValueError:
                data = None
            problem = message_problem(data)
            if problem:
                await ws.send_str(json.dumps({"type": "error", "message": problem}))
            elif data["type"] == "pointer":
                self.hub.point([float(data[k]) for k in ("x", "y", "z")])
            else:
                self.hub.command(data["type"])
