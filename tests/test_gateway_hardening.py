"""The gateway against a hostile network: HTTPS, tokens only as hashes, the URL token traded for a cookie,
a body limit, a header timeout, a connection limit, an access log without tokens.

The server runs exactly as the gateway service runs it (``server_config``), against the stand-in
backbone (tests/support/fake_backbone.py) on loopback.
"""

from __future__ import annotations

import contextlib
import json
import logging
import socket
import ssl
import threading
import time

import httpx
import pytest
from websockets.sync.client import connect as ws_connect

from support.fake_backbone import FakeBackbone
from teleolearn import config as config_mod
from teleolearn.bus import open_router
from teleolearn.deploy.certs import fingerprint, make_all
from teleolearn.deploy.supervisor import Supervisor, free_port
from teleolearn.gateway.app import create_app
from teleolearn.gateway.auth import Sessions
from teleolearn.gateway.service import lan_https, urls
from teleolearn_tools.testing import ServerThread, loopback_config

pytestmark = pytest.mark.timeout(90)


def ca_context(gw) -> ssl.SSLContext:
    return ssl.create_default_context(cafile=str(gw["certs"] / "ca.pem"))


@contextlib.contextmanager
def wss(gw, path: str, **kw):
    """A WebSocket to the module's gateway; a handshake that times out says what the server was doing. It did,
    1 run in 62 under load, before the gateway stopped sending TLS session tickets: the server idle, the client
    stalled (websockets' sync client reads in a thread while it writes the upgrade, and a ticket processed
    under that write stalls OpenSSL: test_a_client_reading_in_one_thread_while_it_writes_in_another_...)."""
    try:
        ws = ws_connect(gw["url"].replace("https", "wss") + path, ssl=ca_context(gw), open_timeout=10, **kw)
    except TimeoutError as e:
        raise AssertionError(f"WebSocket handshake timed out ({e}); {gw['server'].diagnose()}") from e
    with ws:
        yield ws


@pytest.fixture(scope="module")
def gw(tmp_path_factory):
    certs = make_all(tmp_path_factory.mktemp("certs"), gateway_hosts=["127.0.0.1"])
    ep = f"tcp/127.0.0.1:{free_port()}"
    router = open_router([ep])
    cfg = loopback_config(ep)
    g = cfg.gateway
    g.certificate, g.private_key = str(certs / "gateway.pem"), str(certs / "gateway.key")
    # the default head timeout (10 s): a 1 s one cut this module's own TLS handshakes on a loaded machine
    # (an access-log test's WebSocket, at load 8); the head-timeout test runs a gateway of its own
    g.max_body_bytes, g.max_connections = 65536, 24
    tokens = {"operator": g.operator_token, "viewer": g.viewer_token}
    # the gateway is given only the hashes, as every written config holds them
    g.operator_token, g.viewer_token = (config_mod.hashed_token(t) for t in tokens.values())
    fake = FakeBackbone(cfg)
    server = ServerThread(create_app(cfg, status_poll_s=0.5), g.port, cfg=cfg).start()
    client = httpx.Client(base_url=server.url, verify=ssl.create_default_context(cafile=str(certs / "ca.pem")), timeout=10)
    yield {"cfg": cfg, "tokens": tokens, "url": server.url, "client": client, "certs": certs, "server": server}
    client.close()
    server.stop()
    fake.close()
    router.close()


def test_https_with_the_projects_ca_and_no_plain_http(gw):
    assert gw["url"].startswith("https://")
    r = gw["client"].get("/api/info", headers={"Authorization": f"Bearer {gw['tokens']['viewer']}"})
    assert r.status_code == 200 and r.json()["role"] == "viewer"
    with pytest.raises(httpx.ConnectError):  # another trust store (the system's) does not know our CA
        httpx.get(gw["url"] + "/healthz", timeout=5)
    port = gw["cfg"].gateway.port
    with socket.create_connection(("127.0.0.1", port), timeout=5) as s:  # plain HTTP on the HTTPS port
        s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
        s.settimeout(5)
        assert not s.recv(4096).startswith(b"HTTP/1.1 200")


def test_tokens_are_held_and_written_only_as_hashes(gw, tmp_path):
    tokens = gw["tokens"]
    state = gw["server"].app_state()
    assert state.operator_token.startswith("sha256:") and tokens["operator"] not in state.operator_token
    # the supervisor's config file (what every service reads, and the arbiter stores in its runs table)
    cfg = config_mod.load(sets=[f"gateway.operator_token={tokens['operator']}",
                                f"gateway.viewer_token={tokens['viewer']}"])
    cfg.bus.connect = [f"tcp/127.0.0.1:{free_port()}"]
    sup = Supervisor(cfg, tmp_path, services=(), start_router=False, quiet=True)
    text = sup.config_file.read_text()
    assert tokens["operator"] not in text and tokens["viewer"] not in text
    assert json.loads(text)["gateway"]["operator_token"] == config_mod.hashed_token(tokens["operator"])
    assert sup.config_file.stat().st_mode & 0o077 == 0
    assert tokens["operator"] not in json.dumps(cfg.to_dict())


def test_url_token_is_exchanged_for_an_httponly_samesite_cookie(gw):
    cl = httpx.Client(base_url=gw["url"], verify=ca_context(gw), timeout=10)
    r = cl.get(f"/?token={gw['tokens']['operator']}")
    assert r.status_code == 303 and r.headers["location"] == "/"
    cookie = r.headers["set-cookie"].lower()
    assert "httponly" in cookie and "samesite=strict" in cookie and "secure" in cookie
    assert gw["tokens"]["operator"].lower() not in cookie
    assert r.headers["referrer-policy"] == "no-referrer"
    page = cl.get("/")  # the address without the token, the session in the cookie
    assert page.status_code == 200 and "<html" in page.text.lower()
    assert cl.get("/api/info").json()["role"] == "operator"
    sid = cl.cookies.get("tl_session")
    with wss(gw, "/ws?client_id=c1", additional_headers={"Cookie": f"tl_session={sid}"}) as ws:
        assert json.loads(ws.recv(timeout=10))["data"]["role"] == "operator"
    # the cookie is signed, not stored: a restarted gateway (same data folder) still honours it;
    # a tampered one (the viewer's cookie relabelled operator) is refused
    hashes = {"operator": gw["cfg"].gateway.operator_token, "viewer": gw["cfg"].gateway.viewer_token}
    assert Sessions.for_config(gw["cfg"], hashes).role(sid) == "operator"
    viewer_sid = Sessions.for_config(gw["cfg"], hashes).open("viewer")
    assert Sessions.for_config(gw["cfg"], hashes).role("operator." + viewer_sid.split(".", 1)[1]) is None
    # a wrong token: back to the bare page, no session
    bad = httpx.Client(base_url=gw["url"], verify=ca_context(gw), timeout=10)
    r = bad.get("/?token=not-the-token")
    assert r.status_code == 303 and "set-cookie" not in r.headers
    assert bad.get("/api/info").status_code == 401
    bad.cookies.set("tl_session", "forged")
    assert bad.get("/api/info").status_code == 401


def test_body_over_64_kib_is_refused_before_it_is_read(gw):
    headers = {"Authorization": f"Bearer {gw['tokens']['operator']}", "X-Client-Id": "big"}
    t0 = time.monotonic()
    r = gw["client"].post("/api/command", headers=headers, content=b"x" * (100 << 20))
    assert r.status_code == 413
    # declared length only (nothing sent yet): the answer comes without reading a byte
    port = gw["cfg"].gateway.port
    ctx = ca_context(gw)
    with ctx.wrap_socket(socket.create_connection(("127.0.0.1", port), timeout=5), server_hostname="127.0.0.1") as s:
        t1 = time.monotonic()
        s.sendall(b"POST /api/command HTTP/1.1\r\nHost: x\r\nContent-Length: 104857600\r\n\r\n")
        assert s.recv(4096).startswith(b"HTTP/1.1 413")
        assert time.monotonic() - t1 < 2.0
    # chunked, no length: cut once past the limit
    def chunks():
        for _ in range(64):
            yield b"y" * 4096
    r = gw["client"].post("/api/command", headers=headers, content=chunks())
    assert r.status_code == 413
    # under the limit it is read and judged as usual
    r = gw["client"].post("/api/command", headers=headers, json={"step": 0, "action": 9})
    assert r.status_code in (409, 422, 423)
    assert time.monotonic() - t0 < 30


def test_a_partial_header_is_dropped_after_the_header_timeout(gw):
    cfg = loopback_config(gw["cfg"].bus.connect[0], namespace=gw["cfg"].bus.namespace)
    cfg.gateway.certificate, cfg.gateway.private_key = gw["cfg"].gateway.certificate, gw["cfg"].gateway.private_key
    timeout = cfg.gateway.header_timeout_s = 1.0
    server = ServerThread(create_app(cfg, status_poll_s=0.5), cfg.gateway.port, cfg=cfg).start()
    port = cfg.gateway.port
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=10) as s:  # not even the TLS handshake
            t0 = time.monotonic()
            s.settimeout(timeout + 10)
            assert s.recv(4096) == b""
            assert time.monotonic() - t0 < timeout + 5
        ctx = ca_context(gw)
        with ctx.wrap_socket(socket.create_connection(("127.0.0.1", port), timeout=10),
                             server_hostname="127.0.0.1") as s:
            s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\nX-Slow: ")
            t0 = time.monotonic()
            s.settimeout(timeout + 10)
            assert s.recv(4096) == b""  # closed, no answer
            assert timeout * 0.8 <= time.monotonic() - t0 < timeout + 5
        # a complete request on a fresh connection still works
        assert httpx.get(server.url + "/healthz", verify=ctx, timeout=10).status_code == 200
    finally:
        server.stop()


def test_a_slow_tls_client_is_served_after_a_short_head_timeout_gateway_ran(gw):
    """asyncio's TLS handshake timeout is one per process: another gateway's 1 s must not stay with this one (10 s)."""
    cfg = loopback_config(gw["cfg"].bus.connect[0], namespace=gw["cfg"].bus.namespace)
    cfg.gateway.certificate, cfg.gateway.private_key = gw["cfg"].gateway.certificate, gw["cfg"].gateway.private_key
    cfg.gateway.header_timeout_s = 1.0
    ServerThread(create_app(cfg, status_poll_s=0.5), cfg.gateway.port, cfg=cfg).start().stop()
    raw = socket.create_connection(("127.0.0.1", gw["cfg"].gateway.port), timeout=10)
    time.sleep(2.0)  # the TCP connection open, no ClientHello yet: beyond 1 s, within 10 s
    with ca_context(gw).wrap_socket(raw, server_hostname="127.0.0.1") as s:
        s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
        assert s.recv(4096).startswith(b"HTTP/1.1 200")


def test_a_client_reading_in_one_thread_while_it_writes_in_another_is_answered(gw):
    """As websockets' sync client does: a thread blocked in recv, then the request sent on the same TLS socket.
    A TLS 1.3 session ticket arriving under that write stalled 3 % of such connections; the gateway sends none."""
    ctx = ca_context(gw)
    for i in range(200):
        raw = socket.create_connection(("127.0.0.1", gw["cfg"].gateway.port), timeout=10)
        raw.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        with ctx.wrap_socket(raw, server_hostname="127.0.0.1") as s:
            assert s.version() == "TLSv1.3"
            s.settimeout(None)
            answer: list[bytes] = []
            reader = threading.Thread(target=lambda: answer.append(s.recv(4096)), daemon=True)
            reader.start()
            s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
            reader.join(10)
            assert answer and answer[0].startswith(b"HTTP/1.1 200"), f"connection {i}: no answer in 10 s"
            assert not s.session.has_ticket


def test_connections_beyond_the_limit_get_503(gw):
    port, limit = gw["cfg"].gateway.port, gw["cfg"].gateway.max_connections
    held = []
    ctx = ca_context(gw)
    try:
        for _ in range(limit + 3):
            held.append(ctx.wrap_socket(socket.create_connection(("127.0.0.1", port), timeout=5),
                                        server_hostname="127.0.0.1"))
        refused = 0
        for s in held:
            s.settimeout(0.5)
            try:
                refused += s.recv(4096).startswith(b"HTTP/1.1 503")
            except (TimeoutError, ssl.SSLError):
                pass
        assert refused >= 3
    finally:
        for s in held:
            s.close()
    time.sleep(0.2)
    assert gw["client"].get("/healthz").status_code == 200  # the slots come back


def test_access_log_never_contains_a_token(gw, caplog):
    tokens = gw["tokens"]
    with caplog.at_level(logging.INFO, logger="teleolearn.gateway.access"):
        cl = gw["client"]
        cl.get(f"/api/state?token={tokens['viewer']}")
        cl.get(f"/?token={tokens['operator']}")
        cl.get("/api/state", headers={"Authorization": f"Bearer {tokens['operator']}"})
        cl.get(f"/api/state?x=1&token={tokens['operator']}&y=2")
        with wss(gw, f"/ws?token={tokens['viewer']}&client_id=l") as ws:
            ws.recv(timeout=10)
        assert "server thread alive: True" in gw["server"].diagnose()  # the diagnosis itself works
        deadline = time.monotonic() + 5
        while sum("/ws" in r.getMessage() for r in caplog.records) < 1 and time.monotonic() < deadline:
            time.sleep(0.05)
    lines = [r.getMessage() for r in caplog.records if r.name == "teleolearn.gateway.access"]
    assert len(lines) >= 5, lines
    assert any("/api/state?x=1&token=<redacted>&y=2" in line for line in lines), lines
    assert any("/ws?token=<redacted>" in line for line in lines), lines
    for line in lines:
        assert tokens["operator"] not in line and tokens["viewer"] not in line


def test_lan_mode_serves_https_and_prints_the_fingerprint(tmp_path):
    cfg = config_mod.load(sets=[f"store.data_dir={tmp_path}", "gateway.host=127.0.0.1"])
    lan_https(cfg)
    fp = fingerprint(cfg.gateway.certificate)
    assert len(fp.split(":")) == 32
    again = config_mod.load(sets=[f"store.data_dir={tmp_path}", "gateway.host=127.0.0.1"])
    lan_https(again)  # kept across starts: the fingerprint the user accepted stays
    assert fingerprint(again.gateway.certificate) == fp
    assert urls("127.0.0.1", 8443, "o", "v", https=True)["operator"] == "https://127.0.0.1:8443/?token=o"


def test_plain_http_has_the_same_guards(gw):
    """Without a certificate the gateway runs on uvloop: the head timeout and the connection limit still hold."""
    ep = gw["cfg"].bus.connect[0]
    cfg = loopback_config(ep, namespace=gw["cfg"].bus.namespace)
    cfg.gateway.header_timeout_s, cfg.gateway.max_connections = 1.0, 8
    server = ServerThread(create_app(cfg, status_poll_s=0.5), cfg.gateway.port, cfg=cfg).start()
    try:
        port = cfg.gateway.port
        with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
            s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\nX-Slow: ")
            t0 = time.monotonic()
            s.settimeout(15)
            assert s.recv(4096) == b"" and time.monotonic() - t0 < 6
        held = [socket.create_connection(("127.0.0.1", port), timeout=5) for _ in range(11)]
        refused = 0
        for s in held:
            s.settimeout(0.5)
            try:
                refused += s.recv(4096).startswith(b"HTTP/1.1 503")
            except TimeoutError:
                pass
        for s in held:
            s.close()
        assert refused >= 3
        r = httpx.post(server.url + "/api/command", content=b"x" * (1 << 20), timeout=10,
                       headers={"Authorization": f"Bearer {cfg.gateway.operator_token}"})
        assert r.status_code == 413
    finally:
        server.stop()
