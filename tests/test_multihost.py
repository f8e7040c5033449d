"""Several machines, secured: the router, sim, learner, arbiter and gateway each in its own network
namespace, started with the commands deploy/README.md documents (its ``ns-test`` blocks, parsed here),
taught over HTTPS by a scripted operator on the lab network, attacked with a bare Zenoh client, and cut
off link by link.

The test adds to the README's commands only what makes it fast (a kinematic sim at fast pace) and its
own addresses. Root is needed (CI and this machine run as root): without it the test fails, it does
not skip.
"""

from __future__ import annotations

import json
import math
import re
import shlex
import shutil
import sqlite3
import ssl
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import pytest
import zenoh

from support.netlab import NetLab
from support.waiting import raw_client, wait_until
from teleolearn import contract as c
from teleolearn.bus import Bus, QueryFailed
from teleolearn.config import BusConfig
from teleolearn.deploy.certs import make_all
from teleolearn_tools.teleop.http_transport import HttpTransport
from teleolearn_tools.teleop.scripted import ScriptedOperator, drive

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "deploy" / "README.md"
pytestmark = pytest.mark.timeout(300)

# which network namespace each program runs in (one per service), and which README host folder
PROGRAM_NS = {"teleolearn-router": "router", "teleolearn-learner": "learner", "teleolearn-sim": "sim",
              "teleolearn-arbiter": "arbiter", "teleolearn-gateway": "gateway"}
HOST_ROLES = {"learner-box": ("router", "learner"), "sim-box": ("sim", "arbiter"), "gateway-box": ("gateway",)}
FAST = {"teleolearn-sim": ["--set", "sim.fidelity=kinematic", "--set", "sim.pace=fast"]}
EXAMPLE_ROUTER, EXAMPLE_GATEWAY = "10.0.0.5", "10.0.0.7"


def readme_blocks() -> dict[str, list[list[str]]]:
    text = README.read_text()
    blocks = re.findall(r"<!-- ns-test: (\S+) -->\s*```sh\n(.*?)```", text, re.S)
    return {host: [shlex.split(line) for line in body.splitlines() if line.strip()] for host, body in blocks}


class Lab:
    """The running lab: folders per host, the namespaces, the test's own bus clients."""

    def __init__(self, tmp: Path):
        self.tmp = tmp
        self.net = NetLab(list(PROGRAM_NS.values()))
        self.blocks = readme_blocks()
        assert set(self.blocks) == {"ca", *HOST_ROLES}, f"deploy/README.md's ns-test blocks: {sorted(self.blocks)}"
        self.router_ep = f"tls/{self.net.addr['router']}:7447"
        self.sessions: list = []
        self.operator_stop = threading.Event()
        self.operator_thread: threading.Thread | None = None

    def subst(self, argv: list[str]) -> list[str]:
        return [a.replace(EXAMPLE_ROUTER, self.net.addr["router"]).replace(EXAMPLE_GATEWAY, self.net.addr["gateway"])
                for a in argv]

    def start(self) -> None:
        # 1. certificates on the CA's machine (this one)
        ca = self.tmp / "ca"
        ca.mkdir()
        for argv in self.blocks["ca"]:
            argv = self.subst(argv)
            subprocess.run([str(Path(sys.executable).parent / argv[0]), *argv[1:]], cwd=ca, check=True,
                           capture_output=True)
        self.ca = ca / "certs"
        # 2. each host gets ca.pem and its own pairs only; 3. its lab.toml with the router's address
        lab_toml = (ROOT / "deploy" / "configs" / "lab.toml").read_text()
        assert f"tls/{EXAMPLE_ROUTER}:7447" in lab_toml
        for host, roles in HOST_ROLES.items():
            d = self.tmp / host / "certs"
            d.mkdir(parents=True)
            for name in ["ca.pem", *(f"{r}.{ext}" for r in roles for ext in ("pem", "key"))]:
                shutil.copy2(self.ca / name, d / name)
            (self.tmp / host / "lab.toml").write_text(lab_toml.replace(EXAMPLE_ROUTER, self.net.addr["router"]))
        # 4. each README line in its service's namespace, from its host's folder
        for host in HOST_ROLES:
            for argv in self.blocks[host]:
                argv = self.subst(argv) + FAST.get(argv[0], [])
                ns = PROGRAM_NS[argv[0]]
                self.net.popen(ns, argv, self.tmp / host, ns)
        self.monitor = self.bus("monitor")
        self.wait(lambda: all(self.monitor.alive(1.0).get(s) for s in ("sim", "learner", "arbiter", "gateway")),
                  90, "every service's liveliness token across the lab")
        out = self.tmp / "gateway-box" / "gateway.out"
        m = self.wait(lambda: re.search(r"operator: (https://\S+)/\?token=(\S+)", out.read_text()), 30,
                      "the gateway's printed URL")
        self.base, self.token = m.group(1), m.group(2)
        self.viewer_token = re.search(r"viewer: +https://\S+/\?token=(\S+)", out.read_text()).group(1)
        self.tls = ssl.create_default_context(cafile=str(self.ca / "ca.pem"))
        self.http = httpx.Client(base_url=self.base, verify=self.tls, timeout=10,
                                 headers={"Authorization": f"Bearer {self.token}", "X-Client-Id": "test"})

    def bus(self, role: str, certs: Path | None = None) -> Bus:
        b = Bus(BusConfig(namespace="lab", connect=[self.router_ep], certs=str(certs or self.ca),
                          query_timeout_s=3.0), role)
        self.sessions.append(b)
        return b

    def wait(self, predicate, timeout: float, what: str, poll: float = 0.2):
        return wait_until(predicate, timeout, what, poll)

    def status(self) -> dict:
        return self.http.get("/api/state").json()["status"]

    def history(self, what: str) -> list[dict]:
        reply = self.monitor.query(self.monitor.keys.arbiter_history, c.HistoryQuery(what=what), c.HistoryReply)
        assert reply.ok, reply.error
        return reply.rows

    def start_operator(self) -> None:
        transport = HttpTransport(self.base, self.token, name="lab-operator", ssl_context=self.tls)
        self.operator_thread = threading.Thread(target=drive, args=(ScriptedOperator("expert"), transport,
                                                                     self.operator_stop), daemon=True)
        self.operator_thread.start()

    def sim_log(self) -> list[dict]:
        path = self.tmp / "sim-box" / "data" / "sim-operator.log"
        return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]

    def learner_rows(self, where: str = "", args=()) -> list[tuple]:
        db = sqlite3.connect(self.tmp / "learner-box" / "data" / "learner.sqlite")
        try:
            return db.execute("SELECT run_id, episode_id, step, a FROM transitions " + where, args).fetchall()
        finally:
            db.close()

    def close(self) -> None:
        self.operator_stop.set()
        if self.operator_thread:
            self.operator_thread.join(10)
        for b in self.sessions:
            b.close()
        self.net.close()


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    t0 = time.monotonic()
    lab = Lab(tmp_path_factory.mktemp("lab"))
    try:
        lab.start()
        lab.start_operator()
        lab.wait(lambda: len([e for e in lab.history("episodes") if e.get("ended")]) >= 1, 120,
                 "a first episode taught over HTTPS across the lab")
        print(f"\nlab up and one episode taught in {time.monotonic() - t0:.1f} s")
        yield lab
    finally:
        lab.close()
        print(f"lab total {time.monotonic() - t0:.1f} s")


def test_a_client_without_our_certificate_cannot_connect(lab, tmp_path):
    ca = str(lab.ca / "ca.pem")
    with pytest.raises(zenoh.ZError):
        raw_client(lab.router_ep, {"root_ca_certificate": ca})
    other = make_all(tmp_path / "other-ca")
    with pytest.raises(zenoh.ZError):
        raw_client(lab.router_ep, {"root_ca_certificate": ca, "enable_mtls": True,
                                   "connect_certificate": str(other / "arbiter.pem"),
                                   "connect_private_key": str(other / "arbiter.key")})
    with pytest.raises(zenoh.ZError):
        raw_client(lab.router_ep.replace("tls/", "tcp/"), {})
    # the gateway: HTTPS only, and a token needed
    with pytest.raises(httpx.HTTPError):
        httpx.get(lab.base.replace("https://", "http://") + "/healthz", timeout=5)
    assert httpx.get(lab.base + "/api/state", verify=lab.tls, timeout=5).status_code == 401


def weights_message(version: int) -> c.Weights:
    n = 5 * 4 + 4 + 4 + 1  # one tiny layer: any valid network will do
    return c.Weights(version=version, layers=[5, 4, 1], activations=["sigmoid", "linear"], n_actions=3,
                     data=struct.pack(f"<{n}d", *([0.0] * n)), learner="attacker")


def test_the_gateways_certificate_cannot_drive_the_sim_publish_weights_answer_ingest_or_forge_health(lab):
    attacker = lab.bus("gateway", certs=lab.tmp / "gateway-box" / "certs")  # the gateway box's own key
    k = attacker.keys
    poses: list[tuple] = []
    seen = lab.bus("monitor")
    seen.subscribe(k.sim_state("operator"), lambda st: poses.append(tuple(st.pose)), c.State)
    steps_before = len(lab.sim_log())

    def no_reply(key: str, msg: c.Message) -> bool:
        try:
            attacker.query(key, msg, timeout=2.0)
        except QueryFailed as e:
            return "no reply" in str(e)
        return False

    # drive or move the robot behind the arbiter's back; reset it far away
    assert no_reply(k.sim_act("operator"), c.ActRequest(move=(1.0, 0.0, 0.0), action=0, tag="attack/0"))
    assert no_reply(k.sim_reset("operator"), c.ResetRequest(pose=(9.0, 9.0, 0.0), ball=(9.5, 9.0)))
    assert no_reply(k.sim_act("eval"), c.ActRequest(move=(1.0, 0.0, 0.0), action=0, tag="attack/1"))
    # take over the agent: weights with the largest version the contract allows
    version_before = lab.status()["weights_version"]
    pub = attacker.publisher(k.learner_weights)
    for _ in range(3):
        attacker.publish(pub, weights_message(c.MAX_VERSION))
    # poison or drop data: a fake one-step run, and a rogue ingest queryable that acks everything
    fake = c.IngestRequest(items=[
        c.Transition(run_id="attack", episode_id="attack-ep", step=0, s=(0.5, 0.5), a=0, s2=(0.1, 0.5), cost=0.0,
                     terminal=True, decided_by="operator", pose=(0, 0, 0), pose2=(0, 0, 0)),
        c.EpisodeEnd(run_id="attack", episode_id="attack-ep", episode=1, steps=1, reached_goal=True, cost=0.0,
                     mti=0.0, operator_steps=1, agent_steps=0, override_steps=0)])
    assert no_reply(k.learner_ingest, fake)
    rogue = attacker.serve(k.learner_ingest, lambda req: c.IngestReply(acked=list(range(len(req.items)))),
                           c.IngestRequest)
    # fake health: a learner token from the gateway's session
    forged = attacker.session.liveliness().declare_token(k.alive("learner", "forged"))
    # the arbiter's keys are the gateway's to use, but no other role's: not the sim's, not a monitor's
    sim_key = lab.bus("sim", certs=lab.tmp / "sim-box" / "certs")
    assert not _answers(sim_key, k.arbiter_history, c.HistoryQuery(what="runs"))
    assert not _answers(seen, k.arbiter_control, c.ControlRequest(op="pause"))
    assert not _answers(seen, k.arbiter_cmd, c.OperatorCommand(episode_id="e", step=0, action=0, operator="x"))

    # teaching goes on; then nothing of the attacks shows
    lab.wait(lambda: len(lab.sim_log()) >= steps_before + 10, 90, "ten more steps taught")
    assert all(e["tag"].split("/")[0] != "attack" for e in lab.sim_log())
    assert all(abs(p[0]) < 8 and abs(p[1]) < 8 for p in poses), "the robot was moved by the attacker"
    assert poses, "the monitor saw the robot's states"
    version_after = lab.status()["weights_version"]
    assert version_after is not None and version_after < c.MAX_VERSION and (version_before is None
                                                                        or version_after >= version_before)
    assert not lab.learner_rows("WHERE run_id=?", ("attack",))
    health = lab.http.get("/api/health").json()["services"]
    assert "forged" not in health["learner"]["instances"] and health["learner"]["up"]
    assert "forged" not in seen.alive(1.5).get("learner", [])
    print(f"\nattacks with the gateway's key: weights version {version_before} -> {version_after} (2^62 dropped), "
          f"{len(lab.sim_log()) - steps_before} steps taught meanwhile, no 'attack' step in the sim log, "
          f"robot never moved by the attacker ({len(poses)} states seen), no fake run stored, "
          f"learner instances {health['learner']['instances']} (no 'forged')")
    forged.undeclare()
    rogue.undeclare()


def _answers(bus: Bus, key: str, msg: c.Message) -> bool:
    try:
        bus.query(key, msg, timeout=2.0)
    except QueryFailed as e:
        return "no reply" not in str(e)
    return True


def test_no_token_is_written_in_plain_text(lab):
    """Every file of every host but the terminal capture (where the gateway prints the URLs, by design)."""
    for path in lab.tmp.rglob("*"):
        if path.is_file() and path.suffix != ".out":
            data = path.read_bytes()
            assert lab.token.encode() not in data and lab.viewer_token.encode() not in data, path


def _back_after(lab: Lab, bus: Bus, key: str, msg: c.Message, timeout: float = 20.0) -> float:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if _answers(bus, key, msg):
            return time.monotonic() - t0
        time.sleep(0.02)
    raise AssertionError(f"{key} did not answer within {timeout:.0f} s of the link's return")


def test_partitions_heal_within_2_s_and_the_arbiter_pauses_meanwhile(lab):
    probe = lab.bus("gateway", certs=lab.tmp / "gateway-box" / "certs")  # the gateway role may read both
    k = probe.keys
    figures = {}
    for host, down_s, key, msg in (
        ("sim", 5.0, k.sim_snapshot("operator"), c.SnapshotRequest()),
        ("sim", 15.0, k.sim_snapshot("operator"), c.SnapshotRequest()),
        ("learner", 5.0, k.learner_weights, c.WeightsQuery()),
    ):
        steps = len(lab.sim_log())
        lab.net.cut(host)
        t_cut = time.monotonic()
        during = []
        while time.monotonic() - t_cut < down_s:
            time.sleep(0.5)
            if host == "sim":
                during.append(lab.status() | {"t": round(time.monotonic() - t_cut, 2)})
        lab.net.restore(host)
        back = _back_after(lab, probe, key, msg)
        resumed = lab.wait(lambda: len(lab.sim_log()) > steps + 1 and time.monotonic(), 60,
                           f"teaching to resume after the {host} link's return") - t_cut - down_s
        figures[f"{host} {down_s:.0f} s"] = {"back_s": round(back, 2), "steps_resumed_s": round(resumed, 2)}
        if host == "sim":
            # The arbiter takes no step without its sim. Its step may change once early in the cut (a reply that
            # beat the cut ends a step, the operator's next command opens one, whose act then waits), and the
            # gateway's status, polled every 2 s, may say so a poll late (a make test at load 4-6 saw steps 11 and
            # 12 after the first second). From 3.5 s its step stays where it was (waiting on the act in flight,
            # which times out after 60 s, or holding with no sim token); what it said is recorded.
            late = [s for s in during if s["t"] >= 3.5]
            assert len(late) >= 2, during
            figures[f"{host} {down_s:.0f} s"]["arbiter_during"] = sorted(
                {f"hold={s.get('hold') or '-'} walking={s.get('walking')} "
                 f"sim_token={'sim' in (s.get('services_up') or [])}" for s in late})
            said = [(s["t"], (s.get("episode_id") or "")[:8], s.get("step"), s.get("walking"), s.get("hold")) for s in during]
            assert len({(s.get("episode_id"), s.get("step")) for s in late}) == 1, said
            # ... or it is between episodes: the next episode's sim reset is the query waiting (no episode yet)
            assert all(s.get("hold") or s.get("walking") or s.get("episode_id") is None for s in late), said
        assert back < 2.0, figures
    print("\npartition recovery:", json.dumps(figures))
    (lab.tmp / "partitions.json").write_text(json.dumps(figures))


def test_nothing_lost_or_duplicated_across_the_lab(lab):
    lab.operator_stop.set()
    lab.operator_thread.join(15)
    r = lab.http.post("/api/episode/pause", headers={"X-Client-Id": "test"})
    assert r.status_code in (200, 409, 423), r.text
    lab.wait(lambda: lab.status().get("outbox_pending") == 0 and not lab.status().get("walking"), 60,
             "the outbox to drain")

    def executed_and_stored():
        executed = {}
        for entry in lab.sim_log():
            ep, step = entry["tag"].rsplit("/", 1)
            assert (ep, int(step)) not in executed, f"the sim executed {(ep, step)} twice"
            executed[(ep, int(step))] = entry["action"]
        rows = lab.learner_rows()
        return executed, {(r[1], r[2]): r[3] for r in rows}, len(rows)

    try:
        lab.wait(lambda: (lambda e, s, n: e == s)(*executed_and_stored()), 20, "the store to catch up")
    except TimeoutError:
        pass
    executed, stored, n = executed_and_stored()
    assert n == len(stored), "duplicate transitions in the learner's store"
    assert stored == executed
    assert n >= 20 and math.isfinite(n)
    print(f"\n{n} steps: sim log = learner store (rogue ingest queryable, 3 partitions)")
