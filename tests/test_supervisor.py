"""make up's supervisor: starts the router and services, restarts what dies, stops everything."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

import pytest

from support.stack import C_LEARNER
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


@pytest.mark.parametrize("learner", ["teleolearn.learner.service", C_LEARNER], ids=["python", "c"])
def test_what_a_killed_supervisor_started_stops_too(tmp_path, learner):
    """A bench or a test killed by a timeout (kill -9: no finally, no handler) takes its stack with it, the
    example learner in C included (built by make test)."""
    port = free_port()
    host = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import json, time
        from teleolearn import config
        from teleolearn.deploy.supervisor import Supervisor
        cfg = config.load(sets=["sim.fidelity=kinematic"])
        cfg.bus.namespace, cfg.bus.connect = "orphans", ["tcp/127.0.0.1:{port}"]
        sup = Supervisor(cfg, {str(tmp_path)!r}, services=("sim", "learner"), quiet=True,
                         modules={{"learner": {learner!r}}})
        sup.start(timeout=60)
        print(json.dumps([ch.proc.pid for ch in sup.children.values()]), flush=True)
        time.sleep(600)
    """)], stdout=subprocess.PIPE, text=True)
    try:
        pids = json.loads(host.stdout.readline())
    finally:
        host.kill()
        host.wait()
    assert len(pids) == 3  # the router, the sim, the learner

    def running(pid: int) -> bool:
        try:
            with open(f"/proc/{pid}/stat") as f:
                return f.read().rsplit(")", 1)[1].split()[0] != "Z"
        except FileNotFoundError:
            return False

    deadline = time.monotonic() + 20  # a poll (0.5 s) and a clean stop (about 1 s); generous under load
    while any(running(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    left = [p for p in pids if running(p)]
    for p in left:
        os.kill(p, signal.SIGKILL)
    assert not left, f"still running after their supervisor was killed: {left}"


# ---- make up's set-up UX: which run, short flags, bad settings -------------------

def _start(tmp_path, profile="default", fresh=False):
    from teleolearn.deploy.supervisor import describe_run

    cfg = config.load(profile, sets=["sim.fidelity=kinematic", "arbiter.autostart=true"])
    cfg.arbiter.fresh = fresh
    cfg.bus.namespace = "sup"
    cfg.bus.connect = [f"tcp/127.0.0.1:{free_port()}"]
    since = time.time()
    sup = Supervisor(cfg, tmp_path, services=("arbiter",), quiet=True)  # its own router; no sim: runs, no steps
    sup.start(timeout=60)
    try:
        return describe_run(cfg, since)
    finally:
        sup.stop()


def test_the_console_says_which_run_it_resumes_or_starts_and_keeps_the_old(tmp_path):
    first = _start(tmp_path)
    assert first.startswith("started a new run ") and first.endswith("(profile default)"), first
    run = first.split()[4]
    assert _start(tmp_path) == f"resuming run {run} after episode 0 (profile default)"
    fresh = _start(tmp_path, fresh=True)  # make up FRESH=1
    assert fresh.startswith("started a new run ") and f"; run {run} (0 episodes, profile default) is kept" in fresh
    other = _start(tmp_path, profile="thesis")  # another profile never resumes silently
    assert other.startswith("started a new run ") and "(profile thesis)" in other and "profile default) is kept" in other


def test_short_flags_and_bad_settings(tmp_path):
    import subprocess
    import sys

    from teleolearn.deploy.supervisor import arguments, config_from, router_endpoint

    cfg = config_from(arguments().parse_args(["--port", "8123", "--router", "7510", "--namespace", "mine"]))
    assert (cfg.gateway.port, cfg.bus.connect, cfg.bus.namespace) == (8123, ["tcp/127.0.0.1:7510"], "mine")
    assert cfg.sim.pace == "realtime" and cfg.arbiter.autostart
    assert router_endpoint("10.0.0.2:7447") == "tcp/10.0.0.2:7447"
    assert router_endpoint("tls/[::1]:7447") == "tls/[::1]:7447"
    for argv, said in ((["--set", "nope.x=1"], "unknown setting nope"),
                       (["--set", "bus.connect=7"], "bus.connect"),
                       (["--router", "host:port"], "is not of the form"),
                       (["--namespace", "a/b"], "one non-empty key chunk"),
                       (["--port", "70000"], "between 1 and 65535")):
        p = subprocess.run([sys.executable, "-m", "teleolearn.deploy.supervisor", "--data-dir", str(tmp_path), *argv],
                           capture_output=True, text=True, timeout=60)
        assert p.returncode == 2, (argv, p.stderr)
        lines = p.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("teleolearn-up: bad setting:") and said in lines[0], p.stderr
        assert not p.stdout and not list(tmp_path.iterdir())  # nothing started, nothing written
