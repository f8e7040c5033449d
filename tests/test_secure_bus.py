"""The secure bus on loopback: certificates, mTLS admission, the router's access rules role by role.

The same rules across network namespaces with the real services (and the attacks of issue 12) are in
test_multihost.py.
"""

from __future__ import annotations

import stat
import time
from pathlib import Path

import pytest
import zenoh
from cryptography import x509
from cryptography.x509.oid import NameOID

from support.waiting import raw_client, wait_until
from teleolearn import contract as c
from teleolearn.bus import Bus, QueryFailed, RouterNotTrusted, check_router, open_router
from teleolearn.config import BusConfig
from teleolearn.deploy import acl
from teleolearn.deploy.certs import ROLES, make_all
from teleolearn.deploy.supervisor import free_port

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.timeout(120)


@pytest.fixture(scope="module")
def bus(tmp_path_factory):
    certs = make_all(tmp_path_factory.mktemp("certs"))
    endpoint = f"tls/127.0.0.1:{free_port()}"
    router = open_router([endpoint], str(certs))
    cfg = BusConfig(namespace="sec", connect=[endpoint], certs=str(certs))
    sessions: list[Bus] = []

    def session(role: str) -> Bus:
        b = Bus(cfg, role)
        sessions.append(b)
        return b

    yield {"certs": certs, "endpoint": endpoint, "cfg": cfg, "session": session}
    for b in sessions:
        b.close()
    router.close()


def test_one_certificate_per_role_from_the_projects_ca(bus, tmp_path):
    certs = bus["certs"]
    ca = x509.load_pem_x509_certificate((certs / "ca.pem").read_bytes())
    for role in ROLES:
        cert = x509.load_pem_x509_certificate((certs / f"{role}.pem").read_bytes())
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == role
        cert.verify_directly_issued_by(ca)
        assert stat.S_IMODE((certs / f"{role}.key").stat().st_mode) == 0o600
    assert stat.S_IMODE((certs / "ca.key").stat().st_mode) == 0o600
    # a second run keeps the CA (hosts holding ca.pem stay valid) and re-issues the asked role
    before = (certs / "ca.pem").read_bytes()
    make_all(certs, router_hosts=["10.1.2.3", "router.lab.internal"], roles=("router",))
    assert (certs / "ca.pem").read_bytes() == before
    router = x509.load_pem_x509_certificate((certs / "router.pem").read_bytes())
    names = router.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert "router.lab.internal" in names.get_values_for_type(x509.DNSName)


def test_only_a_certificate_from_our_ca_is_admitted(bus, tmp_path):
    ep, certs = bus["endpoint"], bus["certs"]
    with pytest.raises(zenoh.ZError):  # TLS, no client certificate
        raw_client(ep, {"root_ca_certificate": str(certs / "ca.pem"), "enable_mtls": False})
    other = make_all(tmp_path / "other")  # another CA, even with the right common name
    with pytest.raises(zenoh.ZError):
        raw_client(ep, {"root_ca_certificate": str(certs / "ca.pem"), "enable_mtls": True,
                        "connect_certificate": str(other / "gateway.pem"),
                        "connect_private_key": str(other / "gateway.key")})
    with pytest.raises(zenoh.ZError):  # plain TCP on the TLS port
        raw_client(ep.replace("tls/", "tcp/"), {})
    ok = raw_client(ep, {"root_ca_certificate": str(certs / "ca.pem"), "enable_mtls": True,
                         "connect_certificate": str(certs / "gateway.pem"),
                         "connect_private_key": str(certs / "gateway.key")})
    ok.close()


def test_a_router_not_from_our_ca_is_refused_before_zenoh_connects(bus, tmp_path):
    rogue_certs = make_all(tmp_path / "rogue")
    endpoint = f"tls/127.0.0.1:{free_port()}"
    rogue = open_router([endpoint], str(rogue_certs))
    try:
        cfg = BusConfig(namespace="sec", connect=[endpoint], certs=str(bus["certs"]))
        with pytest.raises(RouterNotTrusted):
            check_router(cfg, "learner")
        with pytest.raises(RouterNotTrusted):
            Bus(cfg, "learner")
    finally:
        rogue.close()
    check_router(bus["cfg"], "learner")  # ours passes


def test_plain_endpoints_are_refused_with_certs_set(bus):
    cfg = BusConfig(namespace="sec", connect=["tcp/127.0.0.1:7447"], certs=str(bus["certs"]))
    with pytest.raises(ValueError, match="tls/"):
        Bus(cfg, "sim")


def echo(tag):
    return lambda msg: c.ErrorReply(error=tag)


# Long (63 lines): one queryable per key and role, then every role against every key: the table, spelled out.
def test_each_role_may_do_only_what_the_table_grants(bus):
    s = bus["session"]
    sim, learner, arbiter, gateway, monitor = (s(r) for r in ("sim", "learner", "arbiter", "gateway", "monitor"))
    k = sim.keys
    for key in (k.sim_act("operator"), k.sim_reset("operator"), k.sim_snapshot("operator")):
        sim.serve(key, echo(f"sim:{key.rsplit('/', 1)[1]}"))
    learner.serve(k.learner_ingest, echo("learner:ingest"))
    arbiter.serve(k.arbiter_cmd, echo("arbiter:cmd"))
    arbiter.serve(k.arbiter_control, echo("arbiter:control"))
    sim.announce()
    learner.announce()

    def answer(who: Bus, key: str, msg: c.Message) -> str | None:
        try:
            who.query(key, msg, timeout=1.5)
        except QueryFailed as e:
            text = str(e)
            return text.split(": ", 1)[1] if "no reply" not in text else None
        return "?"

    act = c.ActRequest(move=(0.25, 0, 0), action=0, tag="x")
    # every queryable is known through the router before a missing reply is read as a denial
    wait_until(lambda: answer(arbiter, k.sim_act("operator"), act) == "sim:act"
               and answer(gateway, k.sim_snapshot("operator"), c.SnapshotRequest()) == "sim:snapshot"
               and answer(arbiter, k.learner_ingest, c.IngestRequest(items=[])) == "learner:ingest", 20.0,
               "the queryables through the router", poll=0.05)
    assert answer(arbiter, k.sim_act("operator"), act) == "sim:act"
    assert answer(arbiter, k.learner_ingest, c.IngestRequest(items=[])) == "learner:ingest"
    assert answer(gateway, k.arbiter_cmd, c.OperatorCommand(episode_id="e", step=0, action=0, operator="o")) \
        == "arbiter:cmd"
    assert answer(gateway, k.sim_snapshot("operator"), c.SnapshotRequest()) == "sim:snapshot"
    # denied: the query never reaches the sim / arbiter (no reply at all)
    assert answer(gateway, k.sim_act("operator"), act) is None
    assert answer(gateway, k.sim_reset("operator"), c.ResetRequest()) is None
    assert answer(monitor, k.arbiter_cmd, c.OperatorCommand(episode_id="e", step=0, action=0, operator="o")) is None
    assert answer(monitor, k.arbiter_control, c.ControlRequest(op="pause")) is None
    assert answer(learner, k.arbiter_control, c.ControlRequest(op="pause")) is None
    assert answer(sim, k.learner_ingest, c.IngestRequest(items=[])) == None  # noqa: E711

    # weights: only the learner's put arrives
    got: list[bytes] = []
    sub = arbiter.session.declare_subscriber(k.learner_weights, lambda sm: got.append(sm.payload.to_bytes()))
    wait_until(lambda: learner.session.put(k.learner_weights, b"probe") or got, 20.0,
               "the subscriber known through the router", poll=0.05)
    for who in (gateway, sim, learner):  # a declared publisher, as the services use (and a bare put)
        who.publisher(k.learner_weights).put(who.service.encode())
        who.session.put(k.learner_weights, who.service.encode())
    wait_until(lambda: got.count(b"learner") >= 2, 20.0, "the learner's two puts")
    time.sleep(0.5)  # what a denied put would take to arrive after them
    assert [g for g in got if g != b"probe"] == [b"learner", b"learner"]
    sub.undeclare()

    # a gateway queryable on ingest is never asked: with the learner gone, ingest gets no answer at all
    rogue = gateway.session.declare_queryable(k.learner_ingest, lambda q: q.reply(q.key_expr, c.encode(
        c.IngestReply(acked=[0]))))
    time.sleep(0.3)
    replies = [r for r in arbiter.session.get(k.learner_ingest, payload=c.encode(c.IngestRequest(items=[])),
                                              timeout=1.5) if r.ok is not None]
    assert [c.decode(r.ok.payload.to_bytes()).type for r in replies] == ["error"]  # the learner's only
    rogue.undeclare()

    # liveliness: a token under another role's key is never seen
    held = [gateway.session.liveliness().declare_token(k.alive(*who)) for who in (("learner", "forged"),
                                                                               ("gateway", "real"))]
    time.sleep(0.5)
    up = monitor.alive(timeout=1.5)
    assert "forged" not in up.get("learner", []) and "real" in up.get("gateway", [])
    for t in held:
        t.undeclare()


def test_the_readme_table_is_the_router_rules():
    readme = (ROOT / "deploy" / "README.md").read_text()
    assert acl.markdown_table() in readme, "deploy/README.md's access table is out of date: python -m teleolearn.deploy.acl"
    rules = acl.access_control()
    assert rules["default_permission"] == "deny"
    assert {s["cert_common_names"][0] for s in rules["subjects"]} == set(acl.GRANTS)


def test_make_up_secure_needs_no_set_up(tmp_path):
    """`make up SECURE=1`: certificates made on first use, the whole stack on mTLS + access rules + HTTPS."""
    import re
    import signal
    import ssl
    import subprocess
    import sys

    import httpx

    data = tmp_path / "data"
    p = subprocess.Popen([sys.executable, "-m", "teleolearn.deploy.supervisor", "--secure", "--data-dir", str(data),
                          "--router", str(free_port()), "--port", str(free_port()), "--namespace", "up" + str(free_port()),
                          "--set", "sim.fidelity=kinematic"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         text=True)
    lines: list[str] = []
    try:
        end = time.monotonic() + 120
        while time.monotonic() < end and not any(line.startswith("Ctrl-C") for line in lines):
            line = p.stdout.readline()
            if not line:
                break
            lines.append(line)
        text = "".join(lines)
        assert "Ctrl-C stops everything" in text, text
        m = re.search(r"operator: (https://\S+)/\?token=(\S+)", text)
        assert m and "HTTPS certificate SHA-256" in text and "bus: TLS with mTLS" in text, text
        ctx = ssl.create_default_context(cafile=str(data / "certs" / "ca.pem"))
        health = httpx.get(m.group(1) + "/api/health", verify=ctx, timeout=10,
                           headers={"Authorization": f"Bearer {m.group(2)}"}).json()
        assert health["all_up"], health
        assert m.group(2) not in (data / "config.json").read_text()
    finally:
        p.send_signal(signal.SIGTERM)
        try:
            p.wait(60)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
