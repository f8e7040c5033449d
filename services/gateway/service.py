"""The gateway process: FastAPI + uvicorn, one Zenoh session.

    python -m teleolearn.gateway.service [--config FILE] [--set gateway.port=8000] [--lan]

Empty tokens in the config are generated here and the operator and viewer
URLs printed (the supervisor sets them and prints the URLs itself). HTTPS
with ``gateway.certificate``/``gateway.private_key``, and always with
``--lan`` (a certificate is made for the LAN address if none is set; its
fingerprint is printed beside the URL and the QR code).
"""

from __future__ import annotations

import argparse
import asyncio.constants
import contextlib
import logging
import os
import secrets
import signal
import ssl
import sys
from pathlib import Path

import uvicorn

from teleolearn.config import hashed_token
from teleolearn.deploy.certs import fingerprint, gateway_https
from teleolearn.service_main import exit_now, parse

from .app import create_app
from .fastws import FanoutWebSocketProtocol
from .guard import guarded_http
from .lan import lan_address, print_qr


def urls(host: str, port: int, operator_token: str, viewer_token: str, https: bool = False) -> dict[str, str]:
    h = f"[{host}]" if ":" in host else host
    base = f"{'https' if https else 'http'}://{h}:{port}"
    return {"operator": f"{base}/?token={operator_token}", "viewer": f"{base}/?token={viewer_token}",
            "docs": f"{base}/docs", "base": base}


def lan_https(cfg) -> None:
    """LAN mode serves HTTPS: without a configured certificate, one for the LAN address (own CA) in
    ``<data_dir>/gateway-https/``, kept across starts while it names the address."""
    g = cfg.gateway
    if not g.certificate:
        cert, key = gateway_https(Path(cfg.store.data_dir) / "gateway-https", g.host)
        g.certificate, g.private_key = str(cert), str(key)


def _tls_without_session_tickets(config: uvicorn.Config, default) -> ssl.SSLContext:
    """uvicorn's TLS context, sending no TLS 1.3 session tickets. A ticket reaches the client just after the
    handshake, unasked; a client that reads its TLS socket in one thread while it writes in another
    (websockets' sync client, so tools/teleop's; many hand-written ones) then has OpenSSL process the ticket
    under the write, which OpenSSL does not allow: 31 stalled first requests in 1000 connections, none
    without tickets (the package README's "HTTPS"). A ticket only saves a reconnecting client a handshake."""
    context = default()
    context.num_tickets = 0
    return context


def server_config(app, cfg) -> uvicorn.Config:
    """uvicorn as the gateway runs it: guarded HTTP (body limit in the app, head timeout, connection
    limit), HTTPS when a certificate is set, and no uvicorn access log (its lines carry the query,
    tokens included; the app's own access log redacts them)."""
    g = cfg.gateway
    tls = {"ssl_certfile": g.certificate, "ssl_keyfile": g.private_key,
           "ssl_context_factory": _tls_without_session_tickets} if g.certificate else {}
    if tls:
        # The TLS handshake comes before the HTTP protocol sees the connection, and uvicorn passes no handshake
        # timeout: asyncio's default (read at each accept) is set here, else a silent client holds a socket
        # 60 s. uvloop's cannot be set, so HTTPS runs on asyncio's loop (plain HTTP keeps uvloop).
        asyncio.constants.SSL_HANDSHAKE_TIMEOUT = g.header_timeout_s
    return uvicorn.Config(
        app, host=g.host, port=g.port, log_level="warning", access_log=False, loop="asyncio" if tls else "auto",
        http=guarded_http(g.header_timeout_s, g.max_connections), ws=FanoutWebSocketProtocol,
        ws_per_message_deflate=False, ws_max_size=g.max_body_bytes, lifespan="on",
        timeout_graceful_shutdown=1,  # open streams get 1 s: the process is gone within 2 s of a SIGTERM
        **tls)


def main(argv=None) -> None:
    def extra(p: argparse.ArgumentParser) -> None:
        p.add_argument("--lan", action="store_true",
                       help="bind to this machine's LAN address, serve HTTPS, print a QR code")

    cfg, args = parse("gateway", argv, extra)
    # Zenoh delivers on its own threads; a short GIL switch interval keeps a reply or a frame
    # from waiting up to 5 ms (the default) for the event loop thread to let go.
    sys.setswitchinterval(0.0002)
    logging.basicConfig(level=args.log_level.upper(), stream=sys.stderr,
                        format="%(asctime)s gateway %(levelname)s %(name)s: %(message)s")
    g = cfg.gateway
    if args.lan:
        g.host = lan_address()
        lan_https(cfg)
    printed = not (g.operator_token and g.viewer_token)
    g.operator_token = g.operator_token or secrets.token_urlsafe(16)
    g.viewer_token = g.viewer_token or secrets.token_urlsafe(16)
    app = create_app(cfg, instance=args.instance)
    u = urls(g.host, g.port, g.operator_token, g.viewer_token, https=bool(g.certificate))
    if printed or args.lan:
        print(f"gateway on {u['base']}\n  operator: {u['operator']}   (drive the robot)\n"
              f"  viewer:   {u['viewer']}   (watch only)\n  API docs: {u['docs']}", flush=True)
        if g.certificate:
            print(f"  HTTPS certificate SHA-256 {fingerprint(g.certificate)}", flush=True)
        if args.lan:
            print_qr(u["operator"])
    # from here on only the hashes are held (the app hashed them too)
    g.operator_token, g.viewer_token = hashed_token(g.operator_token), hashed_token(g.viewer_token)
    server = _Server(server_config(app, cfg))
    server.run()  # SIGINT/SIGTERM: stop serving, run the lifespan's shutdown (closes Zenoh), exit 0
    exit_now(0 if server.started else 1)  # closed; AnyIO's idle (non-daemon) workers would delay a normal exit


class _Server(uvicorn.Server):
    """uvicorn re-raises the stopping signal after a graceful shutdown (exit status -15); a
    service that stopped cleanly exits 0 instead. A second signal forces the exit."""

    @contextlib.contextmanager
    def capture_signals(self):
        def handle(sig, frame):
            if not self.started:  # still starting (e.g. waiting for the router): nothing to close yet
                logging.shutdown()
                os._exit(0)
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
