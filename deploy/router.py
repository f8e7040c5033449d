"""A Zenoh router as a Python process (no separate binary needed).

    python -m teleolearn.deploy.router --listen tcp/127.0.0.1:7447

Multicast scouting is off; it listens only where told (loopback by default).
"""

from __future__ import annotations

import argparse
import logging
import signal
import threading

from teleolearn.bus import open_router


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="teleolearn-router")
    parser.add_argument("--listen", action="append", default=[], help="endpoint, e.g. tcp/127.0.0.1:7447 (repeatable)")
    args = parser.parse_args(argv)
    listen = args.listen or ["tcp/127.0.0.1:7447"]
    logging.basicConfig(level=logging.INFO, format="%(asctime)s router %(levelname)s: %(message)s")
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    session = open_router(listen)
    logging.info("zenoh router listening on %s", ", ".join(listen))
    try:
        stop.wait()
    finally:
        session.close()


if __name__ == "__main__":
    main()
