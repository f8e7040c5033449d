"""A Zenoh router as a Python process (no separate binary needed).

    teleolearn-router --listen tcp/127.0.0.1:7447
    teleolearn-router --config lab.toml --listen tls/0.0.0.0:7447

Multicast scouting is off; it listens only where told (loopback by default).
With a config whose ``bus.certs`` is set it speaks TLS with mTLS only (its
certificate: ``router.pem``) and applies ``deploy/acl.py``: default deny,
one rule set per role (the certificate's common name).
"""

from __future__ import annotations

import argparse
import logging
import signal
import threading

from teleolearn import config as config_mod
from teleolearn.bus import open_router
from teleolearn.service_main import stop_with_supervisor


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="teleolearn-router")
    parser.add_argument("--listen", action="append", default=[],
                        help="endpoint, e.g. tcp/127.0.0.1:7447 (repeatable; default: the config's bus.listen)")
    config_mod.add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        cfg = config_mod.from_args(args)
    except (ValueError, OSError) as e:
        parser.error(str(e))
    listen = args.listen or cfg.bus.listen or ["tcp/127.0.0.1:7447"]
    logging.basicConfig(level=logging.INFO, format="%(asctime)s router %(levelname)s: %(message)s")
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    stop_with_supervisor(stop)
    try:
        session = open_router(listen, cfg.bus.certs)
    except (ValueError, OSError) as e:
        parser.exit(2, f"teleolearn-router: {e}\n")
    logging.info("zenoh router listening on %s%s", ", ".join(listen),
                 f" (mTLS, access control: deploy/acl.py, certificates in {cfg.bus.certs})" if cfg.bus.certs else "")
    try:
        stop.wait()
    finally:
        session.close()


if __name__ == "__main__":
    main()
