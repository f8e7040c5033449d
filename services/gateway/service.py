"""The gateway process: FastAPI + uvicorn, one Zenoh session.

    python -m teleolearn.gateway.service [--config FILE] [--set gateway.port=8000] [--lan]

Empty tokens in the config are generated here and the operator and viewer
URLs printed (the supervisor sets them and prints the URLs itself).
"""

from __future__ import annotations

import argparse
import logging
import secrets
import sys

import uvicorn

from teleolearn.service_main import parse

from .app import create_app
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
    server = uvicorn.Server(uvicorn.Config(
        app, host=g.host, port=g.port, log_level="warning", ws_per_message_deflate=False,
        timeout_graceful_shutdown=3, lifespan="on"))
    server.run()  # handles SIGINT/SIGTERM: stops serving, runs the lifespan's shutdown (closes Zenoh)
    sys.exit(0 if server.started else 1)


if __name__ == "__main__":
    main()
