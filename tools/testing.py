"""Helpers for the gateway's tests and benchmark: free ports, a router, uvicorn in a thread."""

from __future__ import annotations

import asyncio.constants
import sys
import tempfile
import threading
import time
import traceback
import uuid

import uvicorn

from teleolearn.config import BusConfig, Config
from teleolearn.deploy.supervisor import free_port
from teleolearn.gateway.fastws import FanoutWebSocketProtocol


def loopback_config(endpoint: str, namespace: str | None = None) -> Config:
    cfg = Config()
    cfg.bus = BusConfig(namespace=namespace or f"gw{uuid.uuid4().hex[:10]}", connect=[endpoint])
    cfg.gateway.host = "127.0.0.1"
    cfg.gateway.port = free_port()
    cfg.gateway.operator_token = "op-" + uuid.uuid4().hex[:12]
    cfg.gateway.viewer_token = "view-" + uuid.uuid4().hex[:12]
    cfg.store.data_dir = tempfile.mkdtemp(prefix="tl-gateway-")  # the session secret goes there
    return cfg


class ServerThread:
    """uvicorn serving ``app`` on 127.0.0.1:port in a background thread."""

    def __init__(self, app, port: int, host: str = "127.0.0.1", cfg: Config | None = None):
        """With ``cfg``: exactly as the gateway service serves (guards, HTTPS when configured)."""
        # server_config sets asyncio's TLS handshake timeout, which is process-wide: put back at stop, so that a
        # short-lived server with a 1 s head timeout does not leave it to every later server in the process
        self._handshake_timeout = asyncio.constants.SSL_HANDSHAKE_TIMEOUT
        if cfg is not None:
            from teleolearn.gateway.service import server_config

            conf = server_config(app, cfg)
        else:
            conf = uvicorn.Config(app, host=host, port=port, log_level="warning", ws=FanoutWebSocketProtocol,
                                  ws_per_message_deflate=False, lifespan="on")
        self.server = uvicorn.Server(conf)
        self.thread = threading.Thread(target=self.server.run, name="uvicorn", daemon=True)
        scheme = "https" if cfg is not None and cfg.gateway.certificate else "http"
        self.url = f"{scheme}://{conf.host}:{conf.port}"

    def start(self, timeout: float = 10.0) -> "ServerThread":
        self.thread.start()
        end = time.monotonic() + timeout
        while not self.server.started:
            if time.monotonic() > end or not self.thread.is_alive():
                raise RuntimeError("uvicorn did not start")
            time.sleep(0.02)
        return self

    def call(self, fn, *args):
        """Run fn(*args) on the server's event loop and return its result."""
        import concurrent.futures

        fut: concurrent.futures.Future = concurrent.futures.Future()
        gw = self.app_state()
        gw.hub.loop.call_soon_threadsafe(lambda: fut.set_result(fn(*args)))
        return fut.result(timeout=5)

    def app_state(self):
        return self.server.config.app.state.gw

    def diagnose(self) -> str:
        """What a test prints when a request to this server times out: is the thread alive, how many connections
        and tasks it holds, how long its event loop takes to run a no-op, asyncio's TLS handshake timeout, and
        where the server thread is."""
        state = self.server.server_state
        t0 = time.monotonic()
        try:
            self.call(lambda: None)
            lag = f"{1000 * (time.monotonic() - t0):.0f} ms"
        except Exception as e:  # noqa: BLE001 - a diagnosis reports, never raises
            lag = f"no answer ({type(e).__name__})"
        frame = sys._current_frames().get(self.thread.ident)
        stack = "".join(traceback.format_stack(frame)) if frame is not None else "-"
        return (f"server thread alive: {self.thread.is_alive()}; connections: {len(state.connections)}; "
                f"tasks: {len(state.tasks)}; event loop no-op: {lag}; "
                f"TLS handshake timeout: {asyncio.constants.SSL_HANDSHAKE_TIMEOUT} s; the server thread now:\n{stack}")

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=10)
        asyncio.constants.SSL_HANDSHAKE_TIMEOUT = self._handshake_timeout


class StubLearner:
    """A learner for supervision tests and benchmarks: answers ``learner/policy`` with a fixed, sensible policy
    (turn towards the ball, walk when facing it) and acknowledges every ingest, so that the agent proposes
    from the first step. Not the project's learner: nothing is stored or trained."""

    def __init__(self, cfg: Config, version: int = 1):
        from teleolearn import contract as c
        from teleolearn.bus import Bus

        self.version = version
        self.bus = Bus(cfg.bus, "learner", "stub")
        self.bus.serve(self.bus.keys.learner_policy, self.on_policy, c.PolicyQuery)
        self.bus.serve(self.bus.keys.learner_ingest, self.on_ingest, c.IngestRequest)
        self.bus.announce()
        self.ingested = 0

    def on_policy(self, q):
        from teleolearn import contract as c

        rows = []
        for d, a in q.states:  # a = 0.5 is straight ahead, > 0.5 the ball is on the left
            off = a - 0.5
            rows.append([0.2 + 2 * abs(off), 0.3 - off, 0.3 + off])  # costs: lower is better
        return c.PolicyReply(q=rows, version=self.version)

    def on_ingest(self, req):
        from teleolearn import contract as c

        self.ingested += len(req.items)
        return c.IngestReply(acked=list(range(len(req.items))))

    def close(self) -> None:
        self.bus.close()


def tap_overrides(page, n: int, at: float = 0.5) -> dict:
    """Drive a page (Playwright) through ``n`` agent proposals, tapping a move other than the proposed one at
    ``at`` of each override window (the tap is timed in the page, from the proposal's arrival, so that the
    harness's own latency does not move it). Returns, per tap, when it landed in its window and its latency
    (tap to the arbiter's acceptance, seen by the page: the accepted event or the command's reply, whichever
    came first), and how many taps became overrides."""
    tap = """(at) => new Promise((done) => {
        const wait = () => {
            if (phase() !== 'proposal') return requestAnimationFrame(wait);
            const p = tl.proposal, left = at * p.deadline_s * 1000 - (performance.now() - p._at);
            setTimeout(() => {
                const btn = document.getElementById('btn-' + ['walk', 'left', 'right'][(p.action + 1) % 3]);
                const landed = (performance.now() - p._at) / 1000;
                const offered = canDrive(), margin = windowMargin(p.deadline_s * 1000);
                btn.click();
                done({step: p.step, episode_id: p.episode_id, deadline_s: p.deadline_s, landed_s: landed,
                      offered: offered, margin_ms: margin});
            }, Math.max(0, left));
        };
        wait();
    })"""
    out = []
    for _ in range(n):
        prop = page.evaluate(tap, at)
        page.wait_for_function("(p) => tl.walks.some(w => w.episode_id === p.episode_id && w.step === p.step && "
                               "w.done != null)", arg=prop, timeout=60000)
        w = page.evaluate("(p) => tl.walks.find(w => w.episode_id === p.episode_id && w.step === p.step)", prop)
        out.append({"step": prop["step"], "deadline_s": prop["deadline_s"], "landed_s": prop["landed_s"],
                    "offered": prop["offered"], "margin_ms": prop["margin_ms"],
                    "by": w.get("replyBy") or w["by"],
                    "tap_to_accept_ms": (w["accepted"] - w["tapAt"]) if w.get("tapAt") is not None else None})
    lat = sorted(r["tap_to_accept_ms"] for r in out if r["tap_to_accept_ms"] is not None)
    p95 = lat[min(len(lat) - 1, int(round(0.95 * (len(lat) - 1))))] if lat else None
    return {"taps": out, "overrides": sum(1 for r in out if r["by"] == "override"), "tap_to_accept_ms_p95": p95,
            "tap_to_accept_ms_p50": lat[len(lat) // 2] if lat else None}
