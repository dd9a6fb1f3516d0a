"""The live operator page: a sink like the CSV and rerun writers, served to browsers.

:class:`OperatorPage` gets every row of the run (``on_tick``, from the loop's thread) and sends a
few of its columns to each open tab over a WebSocket; the tabs' commands go to the loop only
through :class:`~smajoint_mj.experiments.operator.OperatorCommands`. The page never touches the
plant. FastAPI and uvicorn (the ``serve`` extra) are imported only here, so a command without
``--serve`` never imports them.

Several tabs may watch; one controls at a time: the first to press "Take control". It hands
control over by pressing "Release control" or by closing its tab; then any tab may take it.
"""
from __future__ import annotations

import asyncio
import itertools
import json
import math
import socket
import threading
import time
from importlib.resources import files

import uvicorn
from fastapi import FastAPI, WebSocket, WebSocketDisconnect
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles

from smajoint_mj.experiments.operator import CommandRefused, OperatorCommands

STATIC = files("smajoint_mj.io.serve") / "static"
# The columns a tab gets (those a row has): the angle and reference, the duties, the shadow's
# prediction and residual, the wire temperatures where the plant knows them.
PAGE_COLUMNS = ("theta_deg", "theta_ref_deg", "duty_left", "duty_right", "theta_shadow_deg", "residual_deg",
                "temp_left_c", "temp_right_c")
HISTORY = 1000  # rows a tab that opens late gets first (10 s at the 10 ms period)
QUEUE_ROWS = 2000  # rows queued for one slow tab before the oldest are dropped (and counted)


class OperatorPage:
    """The page's server (uvicorn in a thread of its own) and the run's sink."""

    def __init__(self, sock: socket.socket, commands: OperatorCommands, run_info: dict,
                 pace: bool = True) -> None:
        self.sock = sock
        self.host, self.port = sock.getsockname()[:2]
        self.commands = commands
        self.run_info = run_info
        self.pace = pace  # hold the rows to the wall clock: a simulated run goes at the joint's speed
        self.controller_tab: str | None = None
        self._tabs: dict[str, asyncio.Queue] = {}
        self._history: list[dict] = []
        self._ids = itertools.count(1)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._t0_wall: float | None = None
        self.app = self._make_app()
        config = uvicorn.Config(self.app, log_level="warning", lifespan="off", ws_ping_interval=None,
                                timeout_graceful_shutdown=1)
        self.server = uvicorn.Server(config)
        self._thread = threading.Thread(target=self._serve, name="operator-page", daemon=True)

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/"

    # ---- the server's thread ---------------------------------------------------------------
    def _serve(self) -> None:
        self.server.run(sockets=[self.sock])

    def start(self, timeout_s: float = 30.0) -> None:
        self._thread.start()
        deadline = time.monotonic() + timeout_s
        while not self.server.started:
            if not self._thread.is_alive() or time.monotonic() > deadline:
                raise OSError(f"the operator page did not start on {self.url}")
            time.sleep(0.01)

    def close(self, flush_s: float = 2.0) -> None:
        """Stop serving, once every tab has been sent what it was due (at most ``flush_s``)."""
        deadline = time.monotonic() + flush_s
        while any(q.qsize() for q in list(self._tabs.values())) and time.monotonic() < deadline:
            time.sleep(0.01)
        self.server.should_exit = True
        self._thread.join(timeout=5)

    def _make_app(self) -> FastAPI:
        app = FastAPI(title="smajoint operator page", docs_url=None, redoc_url=None, openapi_url=None)
        app.mount("/static", StaticFiles(directory=str(STATIC)), name="static")

        @app.get("/")
        def index():
            return FileResponse(str(STATIC / "index.html"))

        @app.websocket("/ws")
        async def ws(websocket: WebSocket):
            await self._tab(websocket)

        return app

    async def _tab(self, websocket: WebSocket) -> None:
        await websocket.accept()
        self._loop = asyncio.get_running_loop()
        tab = f"tab {next(self._ids)} ({websocket.client.host}:{websocket.client.port})" if websocket.client \
            else f"tab {next(self._ids)}"
        queue: asyncio.Queue = asyncio.Queue()
        await websocket.send_text(json.dumps(self._hello(tab)))
        for row in list(self._history):  # what came before the tab opened (not timed by the page)
            queue.put_nowait({**row, "history": True})
        self._tabs[tab] = queue
        sender = asyncio.create_task(self._send(websocket, queue))
        try:
            while True:
                msg = json.loads(await websocket.receive_text())
                reply = self._command(tab, msg)
                if reply is not None:
                    await websocket.send_text(json.dumps(reply))
        except (WebSocketDisconnect, RuntimeError, ValueError):
            pass
        finally:
            sender.cancel()
            self._tabs.pop(tab, None)
            if self.controller_tab == tab:  # a closed tab hands control back; the run goes on
                self.controller_tab = None
                self.commands.note("release", tab, "the controlling tab closed")
                self._broadcast({"type": "control", "holder": None})

    async def _send(self, websocket: WebSocket, queue: asyncio.Queue) -> None:
        try:
            while True:
                msg = await queue.get()
                await websocket.send_text(json.dumps(msg))
        except Exception:  # the tab went away: its reader ends the tab
            pass

    def _hello(self, tab: str) -> dict:
        c = self.commands.controls
        return {"type": "hello", "tab": tab, "holder": self.controller_tab, "run": self.run_info,
                "setpoint": c.setpoint, "bounds": c.bounds(), "server_ms": time.time() * 1000}

    def _command(self, tab: str, msg: dict) -> dict | None:
        kind = msg.get("type")
        if kind == "ping":  # the tab's clock against ours
            return {"type": "pong", "t0": msg.get("t0"), "server_ms": time.time() * 1000}
        if kind == "take":
            if self.controller_tab not in (None, tab):
                return {"type": "refused", "action": "take", "message": "another tab controls this run"}
            self.controller_tab = tab
            self.commands.note("take", tab, "applied")
            self._broadcast({"type": "control", "holder": tab})
            return None
        if kind == "release":
            if self.controller_tab == tab:
                self.controller_tab = None
                self.commands.note("release", tab, "applied")
                self._broadcast({"type": "control", "holder": None})
            return None
        if kind not in ("stop", "setpoint", "gains"):
            return {"type": "refused", "action": str(kind), "message": f"unknown command '{kind}'"}
        if self.controller_tab != tab:
            self.commands.note(kind, tab, "refused: this tab does not control the run")
            return {"type": "refused", "action": kind, "message": "this tab watches only: take control first"}
        try:
            self.commands.submit(kind, msg.get("value"), who=tab)
        except CommandRefused as err:
            return {"type": "refused", "action": kind, "message": str(err)}
        return {"type": "ack", "action": kind, "value": msg.get("value"), "server_ms": time.time() * 1000}

    def _broadcast(self, msg: dict) -> None:
        """To every tab (in the server's thread)."""
        if msg.get("type") == "row":
            self._history.append(msg)
            del self._history[:-HISTORY]
        for queue in self._tabs.values():
            if queue.qsize() >= QUEUE_ROWS:  # a tab that cannot keep up loses its oldest rows
                queue.get_nowait()
            queue.put_nowait(msg)

    def _post(self, msg: dict) -> None:
        """From any thread: hand ``msg`` to the server's thread."""
        loop = self._loop
        if loop is None:  # no tab has opened yet: keep the history only
            self._history.append(msg)
            del self._history[:-HISTORY]
            return
        try:
            loop.call_soon_threadsafe(self._broadcast, msg)
        except RuntimeError:  # the server has stopped
            pass

    # ---- the sink, in the loop's thread ---------------------------------------------------
    def on_tick(self, k: int, row: dict) -> None:
        t = float(row["time_s"])
        if self.pace:
            now = time.monotonic()
            if self._t0_wall is None:
                self._t0_wall = now - t
            ahead = self._t0_wall + t - now
            if ahead > 0:
                time.sleep(ahead)
        msg = {"type": "row", "seq": k, "t": t, "wall_ms": time.time() * 1000}
        for name in PAGE_COLUMNS:
            v = row.get(name)
            if v is not None and math.isfinite(v):
                msg[name] = float(v)
        self._post(msg)

    def alarm(self, alarm) -> None:
        """The shadow twin's alarm (its callback, in the loop's thread)."""
        self._post({"type": "alarm", "t": alarm.t_s, "line": alarm.line()})

    def finish(self, run) -> None:
        """The run has ended and the plant is closed (both duties 0)."""
        rec = run.recording
        self._post({"type": "end", "wall_ms": time.time() * 1000, "stopped_by": rec.stopped_by,
                    "error": rec.error, "interrupted": rec.interrupted})
