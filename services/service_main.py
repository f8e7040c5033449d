"""The one way every service process starts and stops.

``run_service(name, serve)`` parses the common flags (profile, config file,
``--set`` overrides, instance, log level), opens the Zenoh session, calls
``serve(cfg, bus, stop)`` in a worker thread and closes everything on
SIGTERM or SIGINT (within 2 s, also while the router is unreachable).
``serve`` announces its liveliness token when it is ready, and returns soon
after ``stop`` is set. A process started by the supervisor also stops when the
supervisor is gone.
"""

from __future__ import annotations

import argparse
import ctypes
import ctypes.util
import logging
import os
import signal
import sys
import threading
from typing import Callable

from teleolearn import config as config_mod
from teleolearn.bus import Bus, Stopped
from teleolearn.config import Config

log = logging.getLogger("teleolearn.service")
STOP_GRACE_S = 1.2  # how long a stopping service may take to close its stores and session
Serve = Callable[[Config, Bus, threading.Event], None]
SUPERVISOR_ENV = "TELEOLEARN_SUPERVISOR"  # the supervisor's pid, in the environment of what it starts


def bound_malloc() -> None:
    """glibc: two arenas, and buffers over 128 KiB always mmapped (returned to the system when freed).

    Zenoh hands every payload to Python on one of its own threads; with glibc's defaults each
    thread gets an arena and the mmap threshold rises after the first large free, so a burst of
    large (e.g. hostile, refused) messages leaves the memory they passed through fragmented and
    resident: measured +260 % after 10 000 fuzzed messages, +60 % with these two settings.
    """
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        libc.mallopt(-8, 2)  # M_ARENA_MAX
        libc.mallopt(-3, 128 * 1024)  # M_MMAP_THRESHOLD (fixing it also stops the dynamic raise)
    except (OSError, AttributeError):  # not glibc
        pass


def stop_with_supervisor(stop: threading.Event, poll_s: float = 0.5) -> None:
    """Set ``stop`` once the supervisor that started this process is gone (killed, even with -9).

    Its children run in their own session (Ctrl-C reaches the supervisor, which stops them in order), so
    nothing else would stop them: a bench or test killed by a timeout left whole stacks running, their
    ports held and their reconnect loops spinning, for an hour until found."""
    try:
        pid = int(os.environ.get(SUPERVISOR_ENV, ""))
    except ValueError:
        return  # not started by a supervisor

    def watch() -> None:
        while not stop.wait(poll_s):
            if os.getppid() != pid:
                log.warning("the supervisor (pid %d) is gone: stopping", pid)
                stop.set()

    threading.Thread(target=watch, name="supervisor-watch", daemon=True).start()


def parse(name: str, argv: list[str] | None, extra: Callable[[argparse.ArgumentParser], None] | None = None):
    bound_malloc()
    parser = argparse.ArgumentParser(prog=f"teleolearn-{name}", description=f"teleolearn {name} service")
    config_mod.add_arguments(parser)
    parser.add_argument("--instance", default=None, help="liveliness instance id (default: random)")
    parser.add_argument("--log-level", default="INFO")
    if extra:
        extra(parser)
    args = parser.parse_args(argv)
    return config_mod.from_args(args, parser.prog), args


def run_service(name: str, serve: Serve, argv: list[str] | None = None) -> None:
    """Run ``serve`` until SIGTERM or SIGINT; the process exits within STOP_GRACE_S of the signal.

    ``serve`` runs in a worker thread: the main thread only waits for the signal, so a worker
    blocked in a Zenoh call (opening a session while no router is reachable, a long query)
    never keeps the process up. A worker that has not finished STOP_GRACE_S after the signal
    is left behind (the stores are crash-safe: this is no worse than a kill -9).
    """
    cfg, args = parse(name, argv)
    logging.basicConfig(
        level=args.log_level.upper(), stream=sys.stderr,
        format=f"%(asctime)s {name} %(levelname)s %(name)s: %(message)s",
    )
    # Zenoh hands messages over on its own threads: a short GIL switch interval keeps a reply from
    # waiting up to 5 ms (Python's default) for another of this process's threads to let go.
    sys.setswitchinterval(0.0002)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    stop_with_supervisor(stop)
    failed = threading.Event()

    def work() -> None:
        try:
            bus = Bus(cfg.bus, name, args.instance, stop=stop)
        except Stopped:
            return
        try:
            serve(cfg, bus, stop)
        except BaseException:
            if stop.is_set():  # e.g. a wait given up because of the stop
                log.info("%s stopped", name, exc_info=log.isEnabledFor(logging.DEBUG))
            else:
                failed.set()
                log.exception("%s failed", name)
        finally:
            stop.set()
            bus.close()

    worker = threading.Thread(target=work, name=f"{name}-serve", daemon=True)
    worker.start()
    stop.wait()  # interruptible: the signal handler runs here
    worker.join(STOP_GRACE_S)
    if worker.is_alive():
        log.warning("%s did not finish within %.1f s of the stop; exiting anyway", name, STOP_GRACE_S)
    exit_now(1 if failed.is_set() else 0)


def exit_now(code: int) -> None:
    """Exit without the interpreter's teardown, which joins lingering threads (a Zenoh callback,
    a worker blocked in zenoh.open) and can take seconds; what needed closing is closed."""
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
