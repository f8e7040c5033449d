"""The gateway process: FastAPI + uvicorn, one Zenoh session.

    python -m teleolearn.gateway.service [--config FILE] [--set gateway.port=8000] [--lan]

Empty tokens in the config are generated here and the operator and viewer
URLs printed (the supervisor sets them and prints the URLs itself).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import secrets
import signal
import sys

import uvicorn

from teleolearn.service_main import parse

from .app import create_app
from .fastws import FanoutWebSocketProtocol
from .lan import lan_address, print_qr


def urls(host: str, port: int, operator_token: str, viewer_token: str) -> dict[str, str]:
    h = f"[{host}]" if ":" in host else host
    base = f"http://{h}:{port}"
    return {"operator": f"{base}/?token={operator_token}", "viewer": f"{base}/?token={viewer_token}",
            "docs": f"{base}/docs"}


def main(argv=None) -> None:
    def extra(p: argparse.ArgumentParser) -> None:
        p.add_argument("--lan", action="store_true", help="bind to this machine's LAN address and print a QR code")

    cfg, args = parse("gateway", argv, extra)
    # Zenoh delivers on its own threads; a short GIL switch interval keeps a reply or a frame
    # from waiting up to 5 ms (the default) for the event loop thread to let go.
    sys.setswitchinterval(0.0002)
    logging.basicConfig(level=args.log_level.upper(), stream=sys.stderr,
                        format="%(asctime)s gateway %(levelname)s %(name)s: %(message)s")
    g = cfg.gateway
    if args.lan:
        g.host = lan_address()
    printed = not (g.operator_token and g.viewer_token)
    g.operator_token = g.operator_token or secrets.token_urlsafe(16)
    g.viewer_token = g.viewer_token or secrets.token_urlsafe(16)
    app = create_app(cfg, instance=args.instance)
    if printed or args.lan:
        u = urls(g.host, g.port, g.operator_token, g.viewer_token)
        print(f"gateway on http://{g.host}:{g.port}\n  operator: {u['operator']}   (drive the robot)\n"
              f"  viewer:   {u['viewer']}   (watch only)\n  API docs: {u['docs']}", flush=True)
        if args.lan:
            print_qr(u["operator"])
    server = _Server(uvicorn.Config(
        app, host=g.host, port=g.port, log_level="warning", ws=FanoutWebSocketProtocol, ws_per_message_deflate=False,
        timeout_graceful_shutdown=3, lifespan="on"))
    server.run()  # SIGINT/SIGTERM: stop serving, run the lifespan's shutdown (closes Zenoh), exit 0
    sys.exit(0 if server.started else 1)


class _Server(uvicorn.Server):
    """uvicorn re-raises the stopping signal after a graceful shutdown (exit status -15); a
    service that stopped cleanly exits 0 instead. A second signal forces the exit."""

    @contextlib.contextmanager
    def capture_signals(self):
        def handle(sig, frame):
            if self.should_exit:
                self.force_exit = True
            self.should_exit = True

        previous = {s: signal.signal(s, handle) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield
        finally:
            for s, h in previous.items():
                signal.signal(s, h)


if __name__ == "__main__":
    main()
