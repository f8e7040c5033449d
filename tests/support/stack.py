"""Start a real stack for a test: a Zenoh router in this process, services as subprocesses.

Each stack has its own loopback port, namespace and data folder, so tests
never see each other or a running `make up`.
"""

from __future__ import annotations

import json
import threading
import uuid
from pathlib import Path

from support.waiting import wait_until
from teleolearn import config as config_mod
from teleolearn import contract as c
from teleolearn.bus import Bus, open_router
from teleolearn.deploy.supervisor import Supervisor, free_port
from teleolearn_tools.teleop.scripted import ScriptedOperator, ZenohTransport, drive

# The example learner in C (examples/c_learner), built by make test before the tests run.
C_LEARNER = str(Path(__file__).resolve().parents[2] / "examples" / "c_learner" / "build" / "bc_learner")


def rss_bytes(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    return 0


class Stack:
    def __init__(self, data_dir: Path, sets: list[str] = (), services=("sim", "learner", "arbiter"),
                 modules: dict[str, str] | None = None, profile: str = "default"):
        port = free_port()
        self.cfg = config_mod.load(profile, sets=[
            "sim.fidelity=kinematic", "sim.pace=fast", "arbiter.wait_for_evaluation=true",
            f"gateway.port={free_port()}", f"gateway.operator_token=op-{uuid.uuid4().hex[:12]}",
            f"gateway.viewer_token=view-{uuid.uuid4().hex[:12]}", *sets,
        ])
        self.cfg.bus.namespace = "t" + uuid.uuid4().hex[:10]
        self.cfg.bus.connect = [f"tcp/127.0.0.1:{port}"]

        self.router = open_router(self.cfg.bus.connect)
        self.sup = Supervisor(self.cfg, data_dir, services, start_router=False, modules=modules, quiet=True)
        self.data_dir = Path(data_dir)
        self.bus: Bus | None = None
        self.events: list[c.Message] = []
        self.operator_stop = threading.Event()
        self.operator_threads: list[threading.Thread] = []

    def __enter__(self) -> "Stack":
        try:
            self.sup.start(timeout=60)
            self.bus = Bus(self.cfg.bus, "test")
            self.bus.subscribe(self.bus.keys.arbiter_events, self.events.append)
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self.stop_operator()
        if self.bus:
            self.bus.close()
        self.sup.stop()
        self.router.close()

    # ---- helpers -----------------------------------------------------------
    def control(self, op: str, **kw) -> c.ControlReply:
        return self.bus.query(self.bus.keys.arbiter_control, c.ControlRequest(op=op, **kw), c.ControlReply)

    def history(self, what: str, **kw) -> list[dict]:
        reply = self.bus.query(self.bus.keys.arbiter_history, c.HistoryQuery(what=what, **kw), c.HistoryReply)
        assert reply.ok, reply.error
        return reply.rows

    def start_operator(self, profile: str = "expert", robot: str = "operator") -> None:
        """A scripted operator for ``robot`` (several may run, one per robot of a fleet)."""
        op = ScriptedOperator(profile, len(self.cfg.task.actions))
        transport = ZenohTransport(self.bus, robot)
        th = threading.Thread(target=drive, args=(op, transport, self.operator_stop, f"scripted-{robot}"), daemon=True)
        self.operator_threads.append(th)
        th.start()

    def stop_operator(self) -> None:
        self.operator_stop.set()
        for th in self.operator_threads:
            th.join(10)
        self.operator_threads, self.operator_stop = [], threading.Event()

    def wait(self, predicate, timeout: float, what: str, poll: float = 0.2):
        return wait_until(predicate, timeout, what, poll)

    def status(self) -> c.Status:
        return self.control("status").status

    def rss(self) -> dict[str, int]:
        """Resident memory (bytes) of every service process that is running now."""
        out = {}
        for name, ch in self.sup.children.items():
            if ch.alive():
                out[name] = rss_bytes(ch.proc.pid)
        return out

    def sim_log(self, robot: str = "operator") -> list[dict]:
        path = self.data_dir / f"sim-{robot}.log"
        return [json.loads(line) for line in path.read_text().splitlines() if line.strip()] if path.exists() else []
