"""make up's supervisor: starts the router and services, restarts what dies, stops everything."""

import threading
import time

from teleolearn import config
from teleolearn.deploy.supervisor import Supervisor, free_port


def test_supervisor_restarts_a_dead_service_and_stops_everything(tmp_path, capsys):
    cfg = config.load(sets=["sim.fidelity=kinematic"])
    cfg.bus.namespace = "sup"
    cfg.bus.connect = [f"tcp/127.0.0.1:{free_port()}"]
    sup = Supervisor(cfg, tmp_path, services=("sim", "learner"))  # its own router process
    sup.start(timeout=60)
    watcher = threading.Thread(target=sup.watch, daemon=True)
    watcher.start()
    try:
        sim = sup.children["sim"]
        first = sim.proc.pid
        sim.kill9()
        deadline = time.monotonic() + 20
        while not (sim.alive() and sim.proc.pid != first) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert sim.alive() and sim.proc.pid != first
        sup.wait_alive(["sim"], 30)  # announced itself again
        assert "sim exited with code -9; restarting it" in capsys.readouterr().out
    finally:
        sup.stop()
        watcher.join(5)
    assert all(not ch.alive() for ch in sup.children.values())
