"""Start the router and the four services on one machine, watch them, stop them cleanly.

    python -m teleolearn.deploy.supervisor [--profile P] [--config F] [--set k=v ...] [--lan]
        [--port 8000] [--router 7447] [--namespace NS] [--data-dir DIR] [--fresh]

Waits until every service has announced itself with its liveliness token,
says whether it resumes the stored run or starts a new one, prints the URL
to open, restarts a service that dies (and says so), and on
Ctrl-C or SIGTERM stops every process it started. The same class starts the
stack for the end-to-end tests (with the router in the test's own process).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import logging
import os
import secrets
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from teleolearn import config as config_mod
from teleolearn.bus import Bus, QueryFailed
from teleolearn.config import Config
from teleolearn.contract import Keys
from teleolearn.learners import LEARNERS
from teleolearn.service_main import SUPERVISOR_ENV

log = logging.getLogger("teleolearn.supervisor")

SERVICES = ("sim", "learner", "arbiter", "gateway")
MAX_RESTARTS = 5  # within RESTART_WINDOW_S; beyond that a service is left down (no crash loop)
RESTART_WINDOW_S = 60.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def endpoint_port(endpoint: str) -> tuple[str, int]:
    host, port = endpoint.split("/", 1)[1].rsplit(":", 1)
    return host.strip("[]"), int(port)


def wait_for_port(host: str, port: int, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            with socket.create_connection((host, port), timeout=0.2):
                return True
        except OSError:
            time.sleep(0.05)
    return False


def has_module(name: str) -> bool:
    try:
        return importlib.util.find_spec(name) is not None
    except ModuleNotFoundError:
        return False


class Child:
    """One supervised process."""

    def __init__(self, name: str, argv: list[str], log_path: Path, env: dict | None = None):
        self.name, self.argv, self.log_path, self.env = name, argv, log_path, env
        self.proc: subprocess.Popen | None = None
        self.restarts: list[float] = []
        self.given_up = False

    def start(self) -> None:
        logf = open(self.log_path, "ab")
        # Own session: Ctrl-C reaches the supervisor only, which stops children in order.
        # ... and it stops when the supervisor is gone (service_main.stop_with_supervisor)
        env = dict(os.environ if self.env is None else self.env, **{SUPERVISOR_ENV: str(os.getpid())})
        self.proc = subprocess.Popen(self.argv, stdout=logf, stderr=subprocess.STDOUT, start_new_session=True, env=env)
        logf.close()

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self, timeout: float = 10.0) -> None:
        if not self.alive():
            return
        self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            log.warning("%s did not stop in %.0f s; killing it", self.name, timeout)
            self.proc.kill()
            self.proc.wait()

    def kill9(self) -> None:
        if self.alive():
            self.proc.kill()
            self.proc.wait()


class Supervisor:
    def __init__(self, cfg: Config, data_dir: Path, services=SERVICES, start_router: bool = True,
                 modules: dict[str, str] | None = None, quiet: bool = False):
        self.cfg = cfg
        self.data_dir = Path(data_dir)
        self.data_dir.mkdir(parents=True, exist_ok=True)
        cfg.store.data_dir = str(self.data_dir)
        self.services = [s for s in services if s != "gateway" or has_module("teleolearn.gateway.service")]
        self.missing = [s for s in services if s not in self.services]
        self.modules = {s: f"teleolearn.{s}.service" for s in SERVICES} | (modules or {})
        self.start_router = start_router
        self.children: dict[str, Child] = {}
        self.stopping = threading.Event()
        self.quiet = quiet
        self.config_file = self.data_dir / "config.json"
        write_private(self.config_file, json.dumps(cfg.to_dict(), indent=1))  # tokens only as hashes

    def say(self, text: str) -> None:
        if not self.quiet:
            print(text, flush=True)

    def child(self, name: str, argv: list[str]) -> Child:
        ch = Child(name, argv, self.data_dir / f"{name}.log")
        self.children[name] = ch
        return ch

    def service_argv(self, name: str) -> list[str]:
        """A module name runs with -m; a path to a .py file (e.g. examples/numpy_learner.py) runs as a script;
        a path to an executable (e.g. examples/c_learner/build/bc_learner) runs as it is."""
        target = self.modules[name]
        if target.endswith(".py"):
            head = [sys.executable, target]
        elif os.sep in target and os.access(target, os.X_OK):
            head = [target]
        else:
            head = [sys.executable, "-m", target]
        return head + ["--config", str(self.config_file), "--instance", f"{name}-{os.getpid()}"]

    def start(self, timeout: float = 60.0) -> None:
        if self.start_router:
            host, port = endpoint_port(self.cfg.bus.connect[0])
            r = self.child("router", [sys.executable, "-m", "teleolearn.deploy.router", "--listen", self.cfg.bus.connect[0],
                                      "--config", str(self.config_file)])
            r.start()
            if not wait_for_port(host, port, 15.0):
                raise RuntimeError(f"the Zenoh router did not open {self.cfg.bus.connect[0]} (see {r.log_path})")
        for name in self.services:
            self.child(name, self.service_argv(name)).start()
        self.wait_alive(self.services, timeout)

    def wait_alive(self, names, timeout: float) -> None:
        bus = Bus(self.cfg.bus, "monitor")
        try:
            end = time.monotonic() + timeout
            while True:
                up = bus.alive(timeout=1.0)
                missing = [n for n in names if not up.get(n)]
                if not missing:
                    return
                dead = [n for n in missing if not self.children[n].alive()]
                if dead or time.monotonic() > end:
                    logs = "; ".join(f"{n}: {self.children[n].log_path}" for n in missing)
                    raise RuntimeError(f"{', '.join(missing)} did not come up ({'exited' if dead else 'timeout'}); logs: {logs}")
                time.sleep(0.2)
        finally:
            bus.close()

    def wait_gone(self, names, timeout: float) -> None:
        """Until no liveliness token of these services is left (a killed session's go within the lease)."""
        bus = Bus(self.cfg.bus, "monitor")
        try:
            end = time.monotonic() + timeout
            while any(bus.alive(timeout=1.0).get(n) for n in names):
                if time.monotonic() > end:
                    raise RuntimeError(f"{', '.join(names)} still announced {timeout:.0f} s after being stopped")
                time.sleep(0.1)
        finally:
            bus.close()

    def restart(self, name: str, timeout: float = 60.0) -> None:
        """kill -9 a service and start it again; returns once the new one is up (not the old one's token)."""
        self.children[name].kill9()
        self.wait_gone([name], timeout)
        self.children[name].start()
        self.wait_alive([name], timeout)

    def watch(self) -> None:
        """Restart what dies, until stop(); a service that keeps dying is left down, said loudly."""
        while not self.stopping.wait(0.5):
            for name, ch in self.children.items():
                if ch.alive() or ch.given_up or self.stopping.is_set():
                    continue
                code = ch.proc.returncode if ch.proc else None
                now = time.monotonic()
                ch.restarts = [t for t in ch.restarts if now - t < RESTART_WINDOW_S] + [now]
                if len(ch.restarts) > MAX_RESTARTS:
                    ch.given_up = True
                    self.say(f"!! {name} died {MAX_RESTARTS} times in {RESTART_WINDOW_S:.0f} s; leaving it down "
                             f"(log: {ch.log_path})")
                    continue
                self.say(f"!! {name} exited with code {code}; restarting it (log: {ch.log_path})")
                ch.start()

    def stop(self) -> None:
        self.stopping.set()
        for name in reversed(list(self.children)):
            if name != "router":
                self.children[name].stop()
        if "router" in self.children:
            self.children["router"].stop()


def write_private(path: Path, text: str) -> None:
    """Write a file only its owner reads, atomically."""
    tmp = path.with_name(f".{path.name}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.chmod(tmp, 0o600)  # an older file of the same name may have had looser bits
    os.replace(tmp, path)


def make_secure(cfg: Config, data_dir: Path) -> None:
    """One machine, secure: TLS + mTLS + access control on loopback, HTTPS on the gateway, with certificates
    made in ``<data_dir>/certs`` on first use (deploy/configs/one-machine-secure.toml says the same)."""
    from teleolearn.deploy.certs import gateway_https, make_all

    certs = Path(cfg.bus.certs or data_dir / "certs")
    if not (certs / "router.pem").exists():
        make_all(certs)
    cfg.bus.certs = str(certs)
    cfg.bus.connect = [e.replace("tcp/", "tls/", 1) for e in cfg.bus.connect]
    if not cfg.gateway.certificate:
        cert, key = gateway_https(certs, cfg.gateway.host)
        cfg.gateway.certificate, cfg.gateway.private_key = str(cert), str(key)


def lan_address() -> str:
    """The address other machines on the LAN reach this one at (no packet is sent)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.connect(("192.0.2.1", 9))  # TEST-NET-1: connect() on UDP only picks the route
            return s.getsockname()[0]
        except OSError:
            return "127.0.0.1"


def describe_run(cfg: Config, since: float, timeout: float = 15.0) -> str:
    """What the arbiter did with the stored run, in one line, from its status and its history.

    ``since``: when this start began (a run started before it was resumed; one ended after it was kept).
    """
    from teleolearn import contract as c

    # The arbiter's status is on arbiter/control, which only the gateway's role may ask on a secured bus; the
    # supervisor holds every role's key on its one machine (DATA/certs), so it asks as the gateway.
    bus = Bus(cfg.bus, "gateway")
    try:
        end = time.monotonic() + timeout
        while True:
            st = bus.query(bus.keys.arbiter_control, c.ControlRequest(op="status"), c.ControlReply, timeout=5.0).status
            if st.run_id or time.monotonic() > end:
                break
            time.sleep(0.1)
        if not st.run_id:
            return "no run yet (start one from the page)"

        def history(what: str, **kw) -> list[dict]:
            reply = bus.query(bus.keys.arbiter_history, c.HistoryQuery(what=what, limit=100000, **kw),
                              c.HistoryReply, timeout=5.0)
            return reply.rows if reply.ok else []
        runs = {r["run_id"]: r for r in history("runs")}
        mine = runs.get(st.run_id, {})
        if mine.get("started", since) < since:
            return f"resuming run {st.run_id} after episode {st.episodes_done} (profile {st.profile})"
        line = f"started a new run {st.run_id} (profile {st.profile})"
        for r in runs.values():
            if r["run_id"] != st.run_id and (r.get("ended") or 0) >= since:
                done = sum(1 for e in history("episodes", run_id=r["run_id"]) if e.get("ended"))
                line += f"; run {r['run_id']} ({done} episodes, profile {r.get('profile') or '?'}) is kept"
        return line
    except QueryFailed as e:
        return f"the arbiter did not say which run it runs ({e})"
    finally:
        bus.close()


def router_endpoint(text: str) -> str:
    """``7510`` or ``host:7510`` or a Zenoh endpoint ``tcp/host:7510``."""
    text = text.strip()
    if text.isdigit():
        text = f"tcp/127.0.0.1:{text}"
    elif "/" not in text:
        text = f"tcp/{text}"
    try:
        endpoint_port(text)
    except ValueError:
        raise ValueError(f"router {text!r} is not of the form PORT, HOST:PORT or tcp/HOST:PORT") from None
    return text


def config_from(args: argparse.Namespace) -> Config:
    """The settings of this start: profile, file, --set, then the short flags (they win)."""
    cfg = config_mod.from_args(args, "teleolearn-up")
    if args.port is not None:
        if not 0 < args.port < 65536:
            raise ValueError(f"port {args.port} is not between 1 and 65535")
        cfg.gateway.port = args.port
    if args.router:
        cfg.bus.connect = [router_endpoint(args.router)]
    if args.namespace:
        Keys(args.namespace)  # raises on a namespace that is not one key chunk
        cfg.bus.namespace = args.namespace
    if args.fresh:
        cfg.arbiter.fresh = True  # the arbiter ends the stored run (kept) and starts a new one
    if args.robots is not None:
        if not 1 <= args.robots <= 16:
            raise ValueError(f"robots {args.robots} is not between 1 and 16")
        if args.robots > 1:
            cfg.fleet.robots = tuple(f"r{i}" for i in range(1, args.robots + 1))
            cfg.fleet.eval_robots = tuple(f"{r}-eval" for r in cfg.fleet.robots)
    cfg.sim.pace = cfg.sim.pace if any(s.startswith("sim.pace") for s in args.set) else "realtime"
    if not any(s.startswith("arbiter.autostart") for s in args.set):
        cfg.arbiter.autostart = True
    cfg.gateway.operator_token = cfg.gateway.operator_token or secrets.token_urlsafe(16)
    cfg.gateway.viewer_token = cfg.gateway.viewer_token or secrets.token_urlsafe(16)
    if args.lan:
        cfg.gateway.host = lan_address()
    data_dir = Path(args.data_dir or cfg.store.data_dir)
    if args.secure:
        make_secure(cfg, data_dir)
    elif args.lan and not cfg.gateway.certificate:  # LAN mode is HTTPS: a certificate for the LAN address
        from teleolearn.deploy.certs import gateway_https

        cert, key = gateway_https(data_dir / "gateway-https", cfg.gateway.host)
        cfg.gateway.certificate, cfg.gateway.private_key = str(cert), str(key)
    return cfg


def arguments() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="teleolearn-up", description="start teleolearn on this machine")
    config_mod.add_arguments(parser)
    parser.add_argument("--lan", action="store_true", help="open the gateway (only it) to the LAN, over HTTPS")
    parser.add_argument("--secure", action="store_true",
                        help="TLS with mTLS and access control on the bus, HTTPS on the gateway (certificates made once)")
    parser.add_argument("--data-dir", default=None, help="default: the config's store.data_dir")
    parser.add_argument("--port", type=int, default=None, help="the web page's port (gateway.port)")
    parser.add_argument("--router", default=None, help="the Zenoh router: PORT, HOST:PORT or tcp/HOST:PORT")
    parser.add_argument("--namespace", default=None, help="key namespace (bus.namespace): several stacks on one router")
    parser.add_argument("--fresh", action="store_true", help="start a new run (the stored one is kept)")
    parser.add_argument("--robots", type=int, default=None,
                        help="a fleet of N robots (r1..rN, each with its eval robot) teaching one learner")
    parser.add_argument("--learner", default="nfq", metavar="NAME",
                        help=f"which learner process runs: {', '.join(LEARNERS)}, or a path to a .py learner or an executable")
    return parser


def learner_module(name: str) -> str:
    """A zoo learner's name (teleolearn.learners.LEARNERS), or a path to a learner script of your own."""
    if name in LEARNERS:
        return LEARNERS[name]
    path = Path(name)
    if path.is_file() and (name.endswith(".py") or os.access(path, os.X_OK)):
        return str(path.resolve())
    raise ValueError(f"unknown learner {name!r}: choose one of {', '.join(LEARNERS)} or give a path to a .py file "
                     "or an executable")


def shown(token: str) -> str:
    return "<your token>" if token.startswith("sha256:") else token  # one configured as its hash is not known here


def banner(cfg: Config, base: str | None) -> list[str]:
    lines = [f"teleolearn is up (profile {cfg.profile}, sim fidelity {cfg.sim.fidelity}, pace {cfg.sim.pace}, "
             f"namespace {cfg.bus.namespace}, router {cfg.bus.connect[0]})"]
    if base is None:
        lines.append("  the gateway (web page and REST API) is not there yet: this build has no teleolearn.gateway.service.")
        lines.append(f"  Services speak Zenoh at {cfg.bus.connect[0]} (namespace {cfg.bus.namespace}); see docs/contract.md.")
        return lines
    if len(cfg.fleet.robots) > 1:
        lines.append(f"  a fleet of {len(cfg.fleet.robots)} robots ({', '.join(cfg.fleet.robots)}) teaching one learner: "
                     "add &robot=<name> to a URL to pick one")
    lines.append(f"  operator: {base}/?token={shown(cfg.gateway.operator_token)}   (drive the robot)")
    lines.append(f"  viewer:   {base}/?token={shown(cfg.gateway.viewer_token)}   (watch only)")
    lines.append(f"  API docs: {base}/docs")
    if cfg.gateway.certificate:
        from teleolearn.deploy.certs import fingerprint

        lines.append(f"  HTTPS certificate SHA-256 {fingerprint(cfg.gateway.certificate)}")
    if cfg.bus.certs:
        lines.append(f"  bus: TLS with mTLS, access control by role (certificates in {cfg.bus.certs})")
    return lines


def main(argv: list[str] | None = None) -> None:
    args = arguments().parse_args(argv)
    try:
        cfg = config_from(args)
        learner = learner_module(args.learner)
    except (ValueError, OSError) as e:
        print(f"teleolearn-up: bad setting: {e}", file=sys.stderr, flush=True)
        sys.exit(2)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s supervisor %(levelname)s: %(message)s")
    data_dir = Path(args.data_dir or cfg.store.data_dir)
    since = time.time()
    sup = Supervisor(cfg, data_dir, modules={"learner": learner})
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    print(f"starting teleolearn: router {cfg.bus.connect[0]}, services {', '.join(sup.services)} "
          f"(logs in {sup.data_dir}/)", flush=True)
    try:
        sup.start()
    except RuntimeError as e:
        print(f"!! {e}", flush=True)
        sup.stop()
        sys.exit(1)
    if "arbiter" in sup.services:
        print(describe_run(cfg, since), flush=True)
    scheme = "https" if cfg.gateway.certificate else "http"
    base = f"{scheme}://{cfg.gateway.host}:{cfg.gateway.port}" if "gateway" in sup.services else None
    print("\n" + "\n".join(banner(cfg, base)))
    if base and args.lan and has_module("teleolearn.gateway.lan"):
        from teleolearn.gateway.lan import print_qr

        print_qr(f"{base}/?token={shown(cfg.gateway.operator_token)}")
    print("Ctrl-C stops everything.", flush=True)
    watcher = threading.Thread(target=sup.watch, daemon=True)
    watcher.start()
    stop.wait()
    print("\nstopping...", flush=True)
    sup.stop()
    print("stopped: nothing left running.", flush=True)


if __name__ == "__main__":
    main()
