"""Gateway REST and WebSocket API against a stand-in backbone (tests/support/fake_backbone.py).

Every endpoint, bad inputs, tokens, the 409 rule, the one-operator control
seat, the stream's snapshot / resume / bounded queues. The end-to-end tests
against the real services are in test_gateway_e2e.py.
"""

from __future__ import annotations

import asyncio
import json
import threading
import time
import warnings

import pytest

warnings.filterwarnings("ignore", message=".*httpx.*")
from fastapi.testclient import TestClient  # noqa: E402

from support.fake_backbone import FakeBackbone  # noqa: E402
from support.waiting import wait_until  # noqa: E402
from teleolearn.arbiter import core  # noqa: E402
from teleolearn.bus import Bus, open_router  # noqa: E402
from teleolearn.deploy.supervisor import free_port  # noqa: E402
from teleolearn.gateway.app import create_app  # noqa: E402
from teleolearn.gateway.hub import RESYNC, Client, Hub  # noqa: E402
from teleolearn.gateway.seat import Seat, SeatTaken  # noqa: E402
from teleolearn_tools.testing import loopback_config  # noqa: E402

pytestmark = pytest.mark.timeout(60)


@pytest.fixture(scope="module")
def served():
    """One gateway and one stand-in backbone for the module (a gateway's start costs a second)."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    router = open_router([ep])
    cfg = loopback_config(ep)
    fake = FakeBackbone(cfg)
    app = create_app(cfg, status_poll_s=0.5)
    with TestClient(app) as client:
        deadline = time.monotonic() + 10
        while not app.state.gw.backend.alive_now("arbiter") and time.monotonic() < deadline:
            time.sleep(0.05)
        yield {"cfg": cfg, "fake": fake, "client": client, "app": app}
    fake.close()
    router.close()


@pytest.fixture
def stack(served):
    """The module's gateway and backbone as every test finds them: the fake's knobs at their defaults, the
    operator's schedule, nobody in the seat; whatever a test changes is put back after it."""
    fake, gw = served["fake"], served["app"].state.gw

    def defaults():
        wait_for(lambda: not fake.walking, 5.0)
        fake.walk_s, fake.paused, fake.schedule = 0.0, False, core.Schedule("operator")
        if gw.seat.holder is not None:
            gw.seat.release(gw.seat.holder.client_id)

    defaults()
    yield served
    defaults()


def op(stack, cid="alice", name=None):
    return {"Authorization": f"Bearer {stack['cfg'].gateway.operator_token}", "X-Client-Id": cid,
            "X-Operator": name or cid}


def viewer(stack):
    return {"Authorization": f"Bearer {stack['cfg'].gateway.viewer_token}", "X-Client-Id": "watcher"}


def fresh_episode(stack, cid="alice"):
    cl = stack["client"]
    fake = stack["fake"]
    path = "/api/episode/reset" if fake.episode_id else "/api/episode/start"
    r = cl.post(path, headers=op(stack, cid))
    assert r.status_code == 200, r.text
    wait_for(lambda: fake.episode_id and stack["app"].state.gw.backend.current().get("episode_id") == fake.episode_id)
    return fake.episode_id


def wait_for(pred, timeout=5.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.01)
    raise AssertionError("condition not met in time")


# ---- tokens -----------------------------------------------------------------

def test_tokens(stack):
    cl, cfg = stack["client"], stack["cfg"]
    r = cl.get("/api/state")
    assert r.status_code == 401 and "token" in r.json()["detail"]
    assert r.headers.get("www-authenticate") == "Bearer"
    assert cl.get("/api/state", headers={"Authorization": "Bearer nope"}).status_code == 401
    assert cl.get(f"/api/state?token={cfg.gateway.viewer_token}").status_code == 200
    assert cl.get("/api/state", headers={"X-Token": cfg.gateway.operator_token}).status_code == 200
    assert cl.get("/api/info", headers=viewer(stack)).json()["role"] == "viewer"
    assert cl.get("/api/info", headers=op(stack)).json()["role"] == "operator"
    # a viewer reads but never drives
    for method, path, body in [("post", "/api/command", {"step": 0, "action": 0}), ("post", "/api/episode/start", None),
                               ("put", "/api/schedule", {"mode": "operator"}), ("post", "/api/seat", None)]:
        r = getattr(cl, method)(path, headers=viewer(stack), **({"json": body} if body else {}))
        assert r.status_code == 403, (path, r.text)
        assert "viewer" in r.json()["detail"]


def test_config_needs_distinct_tokens(stack):
    cfg = loopback_config("tcp/127.0.0.1:1")
    cfg.gateway.viewer_token = cfg.gateway.operator_token
    with pytest.raises(ValueError):
        create_app(cfg)
    cfg.gateway.operator_token = ""
    with pytest.raises(ValueError):
        create_app(cfg)


# ---- commands and the 409 rule ------------------------------------------------

def test_command_accepted_then_stale_step_409(stack):
    cl = stack["client"]
    ep = fresh_episode(stack)
    r = cl.post("/api/command", headers=op(stack), json={"step": 0, "action": "walk", "episode_id": ep})
    assert r.status_code == 200, r.text
    assert r.json() == {"accepted": True, "episode_id": ep, "step": 0, "action": 0, "action_name": "walk",
                        "decided_by": "operator"}
    assert stack["fake"].commands[-1].operator == "alice"
    r = cl.post("/api/command", headers=op(stack), json={"step": 0, "action": "walk", "episode_id": ep})
    assert r.status_code == 409
    assert "step 0" in r.json()["detail"] and r.json()["accepted"] is False
    # the episode id defaults to the current one; an action by index
    wait_for(lambda: stack["app"].state.gw.backend.current()["step"] == 1)
    r = cl.post("/api/command", headers=op(stack), json={"step": 1, "action": 2})
    assert r.status_code == 200 and r.json()["action_name"] == "right"


def test_command_for_another_episode_409(stack):
    cl = stack["client"]
    fresh_episode(stack)
    r = cl.post("/api/command", headers=op(stack), json={"step": 0, "action": 1, "episode_id": "not-this-one"})
    assert r.status_code == 409 and "episode" in r.json()["detail"]


def test_command_while_walking_409(stack):
    cl = stack["client"]
    ep = fresh_episode(stack)
    stack["fake"].walk_s = 0.5  # the stack fixture puts it back
    assert cl.post("/api/command", headers=op(stack), json={"step": 0, "action": 0, "episode_id": ep}).status_code == 200
    r = cl.post("/api/command", headers=op(stack), json={"step": 1, "action": 0, "episode_id": ep})
    assert r.status_code == 409 and "walking" in r.json()["detail"]
    # walking states reach the stream cache
    wait_for(lambda: (stack["app"].state.gw.backend.state or {}).get("walking") is True, 2.0)


def test_command_while_paused_409(stack):
    cl = stack["client"]
    ep = fresh_episode(stack)
    assert cl.post("/api/episode/pause", headers=op(stack)).json()["status"]["paused"] is True
    r = cl.post("/api/command", headers=op(stack), json={"step": 0, "action": 0, "episode_id": ep})
    assert r.status_code == 409 and "paused" in r.json()["detail"]
    assert cl.post("/api/episode/resume", headers=op(stack)).json()["status"]["paused"] is False
    assert cl.post("/api/command", headers=op(stack), json={"step": 0, "action": 0, "episode_id": ep}).status_code == 200


@pytest.mark.parametrize("body,needle", [
    ({"action": 0}, "step"),
    ({"step": -1, "action": 0}, "step"),
    ({"step": "zero", "action": 0}, "step"),
    ({"step": 0}, "action"),
    ({"step": 0, "action": "jump"}, "unknown action"),
    ({"step": 0, "action": 7}, "out of range"),
    ({"step": 0, "action": -1}, "out of range"),
    ({"step": 0, "action": 0, "colour": "red"}, "colour"),
    ({"step": 0, "action": 0, "operator": ""}, "operator"),
    ([1, 2], "body"),
])
def test_command_bad_body_422(stack, body, needle):
    r = stack["client"].post("/api/command", headers=op(stack), json=body)
    assert r.status_code == 422, r.text
    assert needle in r.json()["detail"], r.json()


def test_command_not_json_422(stack):
    h = dict(op(stack), **{"Content-Type": "application/json"})
    r = stack["client"].post("/api/command", headers=h, content=b"{not json")
    assert r.status_code == 422 and "JSON" in r.json()["detail"]


# ---- the control seat ---------------------------------------------------------

def test_one_operator_holds_control(stack):
    cl = stack["client"]
    ep = fresh_episode(stack, "alice")
    r = cl.post("/api/command", headers=op(stack, "bob", "Bob"), json={"step": 0, "action": 0, "episode_id": ep})
    assert r.status_code == 423
    assert r.json()["holder"] == "alice" and "alice" in r.json()["detail"]
    for path in ("/api/episode/pause", "/api/episode/reset"):
        assert cl.post(path, headers=op(stack, "bob")).status_code == 423
    assert cl.put("/api/schedule", headers=op(stack, "bob"), json={"mode": "ramp"}).status_code == 423
    assert cl.post("/api/seat", headers=op(stack, "bob")).status_code == 423
    # everyone sees who has it
    seen = cl.get("/api/seat", headers=viewer(stack)).json()
    assert seen["held"] and seen["holder"] == "alice" and not seen["yours"]
    assert cl.get("/api/seat", headers=op(stack, "alice")).json()["yours"] is True
    # bob cannot release alice's seat; alice can
    assert cl.delete("/api/seat", headers=op(stack, "bob")).json()["held"] is True
    assert cl.delete("/api/seat", headers=op(stack, "alice")).json()["held"] is False
    r = cl.post("/api/seat", headers=op(stack, "bob"), json={"name": "Bob B."})
    assert r.status_code == 200 and r.json()["yours"] and r.json()["holder"] == "Bob B."
    assert cl.post("/api/command", headers=op(stack, "bob"), json={"step": 0, "action": 0, "episode_id": ep}).status_code == 200
    assert cl.post("/api/episode/pause", headers=op(stack, "alice")).status_code == 423
    cl.delete("/api/seat", headers=op(stack, "bob"))


def test_a_renewal_never_takes_back_a_seat_given_back(stack):
    """The page renews its hold every 20 s; one that lands after "Give control back" must not take it again
    (it did: the next operator's page then found the seat held by a closed page, its buttons disabled)."""
    cl = stack["client"]
    assert cl.post("/api/seat", headers=op(stack, "alice"), json={"name": "Alice"}).json()["yours"]
    assert cl.post("/api/seat", headers=op(stack, "alice"), json={"renew": True}).json()["yours"]  # renews a hold
    assert cl.delete("/api/seat", headers=op(stack, "alice")).json()["held"] is False
    r = cl.post("/api/seat", headers=op(stack, "alice"), json={"name": "Alice", "renew": True})
    assert r.status_code == 200 and r.json()["held"] is False  # the late renewal leaves the seat free
    assert cl.post("/api/seat", headers=op(stack, "bob"), json={"name": "Bob"}).json()["yours"]
    assert cl.post("/api/seat", headers=op(stack, "alice"), json={"renew": True}).json()["holder"] == "Bob"
    cl.delete("/api/seat", headers=op(stack, "bob"))


def test_seat_lease_and_streams():
    now = [1000.0]
    seat = Seat(lease_s=10, idle_s=300, clock=lambda: now[0])
    seat.acquire("a", "A")
    with pytest.raises(SeatTaken):
        seat.acquire("b", "B")
    now[0] += 11
    assert seat.describe()["held"] is False  # lease over: free
    seat.acquire("a", "A")
    seat.stream_opened("a")
    now[0] += 100
    with pytest.raises(SeatTaken):  # an open stream keeps the seat
        seat.acquire("b", "B")
    seat.stream_closed("a")
    now[0] += 5
    with pytest.raises(SeatTaken):  # room to reconnect
        seat.acquire("b", "B")
    now[0] += 6
    assert seat.acquire("b", "B").client_id == "b"
    seat.stream_opened("b")
    now[0] += 301  # an open but idle stream keeps the seat only so long
    assert seat.acquire("a", "A").client_id == "a"


# ---- episodes, schedule, history, health, weights, docs -------------------------

def test_episode_control(stack):
    cl = stack["client"]
    fresh_episode(stack)
    r = cl.post("/api/episode/start", headers=op(stack))  # during an episode: it just goes on, as the arbiter's
    assert r.status_code == 200 and r.json()["status"]["running"] is True
    for opn in ("pause", "resume", "reset"):
        r = cl.post(f"/api/episode/{opn}", headers=op(stack))
        assert r.status_code == 200 and r.json()["ok"], r.text
    r = cl.post("/api/episode/explode", headers=op(stack))
    assert r.status_code == 422 and "op" in r.json()["detail"]


def test_schedule(stack):
    cl = stack["client"]
    assert cl.get("/api/schedule", headers=viewer(stack)).json()["mode"] in ("operator", "gated", "ramp", "agent")
    r = cl.put("/api/schedule", headers=op(stack), json={"mode": "ramp", "ramp_episodes": 10})
    assert r.status_code == 200 and r.json()["mode"] == "ramp" and r.json()["ramp_episodes"] == 10
    assert cl.get("/api/schedule", headers=viewer(stack)).json()["mode"] == "ramp"
    for bad in ({"mode": "random"}, {"mode": "ramp", "ramp_episodes": 0}, {"mode": "gated", "agent_share": 2},
                {"mode": "gated", "speed": 1}, {}):
        r = cl.put("/api/schedule", headers=op(stack), json=bad)
        assert r.status_code == 422, (bad, r.text)
    cl.put("/api/schedule", headers=op(stack), json={"mode": "operator"})


def test_history(stack):
    cl = stack["client"]
    fake = stack["fake"]
    ep = fresh_episode(stack)
    cl.post("/api/command", headers=op(stack), json={"step": 0, "action": 0, "episode_id": ep})
    wait_for(lambda: len([s for s in fake.steps if s["episode_id"] == ep]) == 1)
    runs = cl.get("/api/runs", headers=viewer(stack)).json()
    assert runs["count"] >= 1 and runs["rows"][0]["run_id"] == fake.run_id
    assert cl.get("/api/episodes", headers=viewer(stack)).status_code == 200
    assert cl.get(f"/api/runs/{fake.run_id}/episodes", headers=viewer(stack)).status_code == 200
    assert cl.get(f"/api/runs/{fake.run_id}/evaluations", headers=viewer(stack)).status_code == 200
    assert cl.get("/api/evaluations", headers=viewer(stack)).json() == {"rows": [], "count": 0}
    steps = cl.get(f"/api/episodes/{ep}/steps", headers=viewer(stack)).json()
    assert steps["count"] == 1 and steps["rows"][0]["decided_by"] == "operator"
    r = cl.get("/api/runs/nope/episodes", headers=viewer(stack))
    assert r.status_code == 404 and "unknown run" in r.json()["detail"]
    assert cl.get("/api/runs?limit=0", headers=viewer(stack)).status_code == 422
    assert cl.get("/api/runs?limit=lots", headers=viewer(stack)).status_code == 422


def test_state_health_weights_info(stack):
    cl = stack["client"]
    ep = fresh_episode(stack)
    st = cl.get("/api/state", headers=viewer(stack)).json()
    assert st["current"]["episode_id"] == ep and st["current"]["step"] == 0 and st["current"]["who"] == "operator"
    assert st["state"]["robot"] == "operator" and st["arbiter_reachable"] is True and st["walking"] is False
    h = cl.get("/api/health", headers=viewer(stack)).json()
    assert h["services"]["arbiter"]["up"] and h["services"]["sim"]["up"] and h["services"]["gateway"]["up"]
    assert h["services"]["learner"] == {"up": False, "instances": [], "problem": ""} and h["all_up"] is False
    r = cl.get("/api/weights", headers=viewer(stack))
    assert r.status_code == 503 and "learner" in r.json()["detail"]
    info = cl.get("/api/info", headers=viewer(stack)).json()
    assert [a["name"] for a in info["actions"]] == ["walk", "left", "right"]
    assert info["goal_distance_m"] == 0.5


def test_weights_from_learner(stack):
    """Weights published by a learner show up (version only, never the raw floats)."""
    from teleolearn import contract as c

    cfg = stack["cfg"]
    bus = Bus(cfg.bus, "learner", "t")
    try:
        bus.announce()
        pub = bus.publisher(bus.keys.learner_weights)
        w = c.Weights(version=7, layers=[5, 2, 1], activations=["sigmoid", "linear"], n_actions=3,
                      data=bytes(8 * (5 * 2 + 2 + 2 + 1)))
        backend = stack["app"].state.gw.backend

        def seen():
            bus.publish(pub, w)
            return (backend.weights or {}).get("version") == 7
        wait_for(seen)
        r = stack["client"].get("/api/weights", headers=viewer(stack)).json()
        assert r["version"] == 7 and r["layers"] == [5, 2, 1] and "data" not in r
        assert stack["client"].get("/api/health", headers=viewer(stack)).json()["weights_version"] == 7
    finally:
        bus.close()


def test_a_failing_learner_shows_in_health_and_a_forged_version_is_ignored(stack):
    from teleolearn import contract as c

    cfg, backend = stack["cfg"], stack["app"].state.gw.backend
    bus = Bus(cfg.bus, "learner", "t2")
    try:
        bus.announce()
        status = bus.publisher(bus.keys.learner_status)
        failing = c.LearnerStatus(training="failing", failed_cycles=3, consecutive_failures=3,
                                  last_error="IndexError: index 3 is out of bounds")

        def shown():
            bus.publish(status, failing)
            h = stack["client"].get("/api/health", headers=viewer(stack)).json()
            return "IndexError" in h["services"]["learner"]["problem"] and h["learner"]["failed_cycles"] == 3
        wait_for(shown)
        weights = bus.publisher(bus.keys.learner_weights)
        data = bytes(8 * (5 * 2 + 2 + 2 + 1))
        w = c.Weights(version=20, layers=[5, 2, 1], activations=["sigmoid", "linear"], n_actions=3, data=data)
        wait_for(lambda: bus.publish(weights, w) or (backend.weights or {}).get("version") == 20)
        bus.publish(weights, w.model_copy(update={"version": c.MAX_VERSION}))
        wait_for(lambda: bus.publish(weights, w.model_copy(update={"version": 21})) or
                 (backend.weights or {}).get("version") == 21)
        assert backend.weights["version"] == 21  # the forged version was not adopted, the next real one was
    finally:
        bus.close()


def test_docs_and_page(stack):
    cl = stack["client"]
    docs = cl.get("/docs")
    assert docs.status_code == 200 and "/static/docs/swagger-ui-bundle.js" in docs.text  # served here, not a CDN
    assert "cdn" not in docs.text.lower() and "https://" not in docs.text
    js = cl.get("/static/docs/swagger-ui-bundle.js")
    assert js.status_code == 200 and len(js.content) > 500_000
    assert cl.get("/static/docs/swagger-ui.css").status_code == 200
    spec = cl.get("/openapi.json").json()
    for path in ("/api/command", "/api/state", "/api/episode/{op}", "/api/schedule", "/api/runs", "/api/episodes",
                 "/api/evaluations", "/api/health", "/api/weights", "/api/seat"):
        assert path in spec["paths"], path
    assert "409" in spec["paths"]["/api/command"]["post"]["responses"]
    page = cl.get("/")
    assert page.status_code == 200 and "teleolearn" in page.text and 'data-action="walk"' in page.text
    assert cl.get("/static/app.js").status_code == 200
    assert cl.get("/healthz").json() == {"ok": True}


# ---- the stream ------------------------------------------------------------------

def frames(ws, n, kinds=None, timeout=5.0):
    out = []
    end = time.monotonic() + timeout
    while len(out) < n and time.monotonic() < end:
        f = json.loads(ws.receive_text())
        if kinds is None or f["kind"] in kinds:
            out.append(f)
    return out


def frames_until(ws, done, timeout=5.0):
    """State and event frames up to (and with) the first one ``done`` accepts."""
    out = []
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        f = json.loads(ws.receive_text())
        if f["kind"] in ("state", "event"):
            out.append(f)
            if done(f):
                return out
    raise AssertionError(f"not seen in {timeout} s; got {[(f['kind'], f['data'].get('type')) for f in out]}")


def test_stream_needs_token(stack):
    from starlette.websockets import WebSocketDisconnect

    with stack["client"].websocket_connect("/ws?token=wrong") as ws:
        with pytest.raises(WebSocketDisconnect) as e:
            ws.receive_text()
        assert e.value.code == 4401


def test_stream_snapshot_events_and_resume(stack):
    cl, cfg = stack["client"], stack["cfg"]
    ep = fresh_episode(stack)
    with cl.websocket_connect(f"/ws?token={cfg.gateway.viewer_token}&client_id=w1") as ws:
        hello, snap = frames(ws, 2)
        assert hello["kind"] == "hello" and hello["data"]["resumed"] is False and hello["data"]["role"] == "viewer"
        assert snap["kind"] == "snapshot" and snap["data"]["current"]["episode_id"] == ep
        assert snap["data"]["state"]["robot"] == "operator" and snap["data"]["health"]["arbiter"]["up"]
        boot = hello["data"]["boot"]
        cl.post("/api/command", headers=op(stack), json={"step": 0, "action": 0, "episode_id": ep})
        # the sim's state and the arbiter's events come from two publishers: no order between them
        seen = set()
        got = frames_until(ws, lambda f: seen.add(f["kind"] if f["kind"] == "state" else (f["data"].get("type"),
                                                                                          f["data"].get("step")))
                           or {"state", ("turn", 1)} <= seen)
        events = [(f["data"].get("type"), f["data"].get("step")) for f in got if f["kind"] == "event"]
        # walking from the moment it is accepted: the accept comes before the step's own events
        assert events.index(("accepted", 0)) < events.index(("step", 0)) < events.index(("turn", 1)), events
        last = got[-1]["seq"]
        ws.send_text("ping")
        assert frames(ws, 1, kinds={"pong"})
    # while away: one more step
    cl.post("/api/command", headers=op(stack), json={"step": 1, "action": 1, "episode_id": ep})
    wait_for(lambda: stack["app"].state.gw.backend.current()["step"] == 2)
    with cl.websocket_connect(f"/ws?token={cfg.gateway.viewer_token}&since={last}&boot={boot}") as ws:
        hello = frames(ws, 1)[0]
        assert hello["data"]["resumed"] is True and hello["data"]["replayed"] >= 3
        missed = frames(ws, hello["data"]["replayed"])
        assert [f["seq"] for f in missed] == list(range(last + 1, last + 1 + len(missed)))
        assert any(f["data"].get("type") == "step" and f["data"]["step"] == 1 for f in missed)
    # another gateway process (boot) or frames no longer held: a fresh snapshot instead
    with cl.websocket_connect(f"/ws?token={cfg.gateway.viewer_token}&since={last}&boot=other") as ws:
        hello, snap = frames(ws, 2)
        assert hello["data"]["resumed"] is False and snap["kind"] == "snapshot"


def test_hub_bounded_queue_resyncs_slow_client():
    async def run():
        hub = Hub(queue_size=4, ring_size=8)
        hub.bind(asyncio.get_running_loop())
        slow, fast = Client(4), Client(4)
        hub.attach(slow, None, None)
        hub.attach(fast, None, None)
        for i in range(10):
            hub.emit("state", {"i": i})
            while not fast.queue.empty():  # the fast client keeps up
                fast.queue.get_nowait()
        assert slow.queue.qsize() <= 4 and slow.resyncs >= 1 and slow.dropped > 0
        items = [slow.queue.get_nowait() for _ in range(slow.queue.qsize())]
        assert RESYNC in items
        assert fast.dropped == 0
        # resume from the ring, or not when too old / another boot
        c3 = Client(4)
        ok, replay = hub.attach(c3, 7, hub.boot)
        assert ok and [json.loads(t)["seq"] for t in replay] == [8, 9, 10]
        assert hub.attach(Client(4), 1, hub.boot) == (False, [])
        assert hub.attach(Client(4), 7, "another") == (False, [])
        assert hub.attach(Client(4), 10, hub.boot) == (True, [])
        assert hub.attach(Client(4), 99, hub.boot) == (False, [])

    asyncio.run(run())


def test_arbiter_gone_503():
    """With nobody serving the arbiter's keys the gateway answers 503 quickly, never hangs."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    router = open_router([ep])
    try:
        cfg = loopback_config(ep)
        app = create_app(cfg)
        app_ = app
        with TestClient(app_) as cl:
            h = {"Authorization": f"Bearer {cfg.gateway.operator_token}"}
            t0 = time.monotonic()
            r = cl.post("/api/command", headers=h, json={"step": 0, "action": 0})
            assert r.status_code == 503 and "arbiter" in r.json()["detail"]
            assert cl.get("/api/schedule", headers=h).status_code == 503
            st = cl.get("/api/state", headers=h).json()
            assert st["arbiter_reachable"] is False and st["state"] is None
            assert time.monotonic() - t0 < 8
    finally:
        router.close()


# ---- LAN mode ----------------------------------------------------------------------

def test_lan_address_and_qr():
    import ipaddress

    from teleolearn.gateway.lan import lan_address, qr_text

    addr = lan_address()
    ipaddress.IPv4Address(addr)  # an address, loopback only when there is no route at all
    art = qr_text(f"http://{addr}:8000/?token=abc").splitlines()
    assert len(art) >= 12 and len({len(line) for line in art}) == 1  # a square of half-block rows
    assert set("".join(art)) <= set(" █▀▄")


# ---- fan-out through uvicorn: the shared-frame fast path and a reader that stalls ----------

def test_fast_fanout_and_a_stalled_reader_does_not_hold_back_the_others():
    import base64
    import os
    import socket

    from websockets.sync.client import connect

    from teleolearn_tools.testing import ServerThread

    ep = f"tcp/127.0.0.1:{free_port()}"
    router = open_router([ep])
    cfg = loopback_config(ep)
    srv = ServerThread(create_app(cfg), cfg.gateway.port).start()
    try:
        gw = srv.app_state()
        url = f"ws://127.0.0.1:{cfg.gateway.port}/ws?token={cfg.gateway.viewer_token}"
        # a reader that never reads: handshake by hand, then nothing
        stalled = socket.socket()
        stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        stalled.connect(("127.0.0.1", cfg.gateway.port))
        key = base64.b64encode(os.urandom(16)).decode()
        stalled.sendall((f"GET /ws?token={cfg.gateway.viewer_token} HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\n"
                         f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n").encode())
        with connect(url, max_size=None, max_queue=None) as ws:
            assert json.loads(ws.recv(5))["kind"] == "hello"
            assert json.loads(ws.recv(5))["kind"] == "snapshot"
            wait_for(lambda: len(gw.hub.clients) == 2 and all(c.fast for c in gw.hub.clients))
            blob = "x" * 40000
            n = 150  # ~6 MB: far more than the stalled reader's socket buffers and HIGH_WATER
            got = []

            def read():
                while len(got) < n:
                    f = json.loads(ws.recv(10))
                    if f["kind"] == "bench":
                        got.append(f["data"]["i"])
            reader = threading.Thread(target=read, daemon=True)
            reader.start()
            for i in range(n):
                srv.call(gw.hub.emit, "bench", {"i": i, "pad": blob})
                time.sleep(0.002)
            reader.join(20)
            assert got == list(range(n))  # the live reader gets every frame, in order
            slow = [c for c in gw.hub.clients if c.resyncs > 0]
            assert len(slow) == 1 and slow[0].dropped > 0 and not slow[0].fast
            # its transport buffer stays bounded: HIGH_WATER plus at most one frame and a snapshot
            from teleolearn.gateway.fastws import HIGH_WATER
            assert slow[0].raw.backlog() <= HIGH_WATER + 2 * 41000
    finally:
        stalled.close()
        srv.stop()
        router.close()


def test_stream_ignores_junk_from_clients(stack):
    cfg = stack["cfg"]
    with stack["client"].websocket_connect(f"/ws?token={cfg.gateway.viewer_token}") as ws:
        frames(ws, 2)
        ws.send_bytes(b"\x00\xff")
        ws.send_text("{not json")
        ws.send_text("ping")
        assert frames(ws, 1, kinds={"pong"})


# ---- what the agent thinks, pictures, taking control over, the deadman's token -------

def test_policy_map_from_any_learner(stack):
    """The policy map asks learner/policy (no weights needed): greedy action and value per (distance, angle)."""
    from teleolearn import contract as c

    cl, cfg = stack["client"], stack["cfg"]
    assert cl.get("/api/policy", headers=viewer(stack)).status_code == 503  # no learner yet
    bus = Bus(cfg.bus, "learner", "policy-test")
    shape = {"bad": False}
    try:
        def answer(q: c.PolicyQuery) -> c.PolicyReply:
            # walk is best far away, left when the ball is on the left, right when it is on the right
            rows = [[0.5 - s[0], 0.6 - s[1], s[1] - 0.4] for s in q.states]
            return c.PolicyReply(q=rows[:-1] if shape["bad"] else rows, version=4)
        bus.serve(bus.keys.learner_policy, answer, c.PolicyQuery)
        bus.announce()
        r = reached(lambda: cl.get("/api/policy?n_distance=5&n_angle=8", headers=viewer(stack)), "the learner's policy")
        assert r.status_code == 200, r.text
        m = r.json()
        assert m["version"] == 4 and len(m["distances_m"]) == 5 and len(m["angles_deg"]) == 8
        assert m["distances_m"][0] == 0.5 and m["angles_deg"][0] == -157.5 and m["action_names"][0] == "walk"
        assert len(m["greedy"]) == 5 and len(m["greedy"][0]) == 8 and len(m["q"][0][0]) == 3
        for i, d in enumerate(m["distances_m"]):
            for j, a in enumerate(m["angles_deg"]):
                q = m["q"][i][j]
                assert m["greedy"][i][j] == q.index(min(q)) and m["value"][i][j] == min(q)
        far_ahead = m["greedy"][-1][4]  # 4.5 m, +22.5 degrees: feature d = 0.9, a = 0.56
        assert far_ahead == 0
        shape["bad"] = True
        r = cl.get("/api/policy?n_distance=5&n_angle=8", headers=viewer(stack))
        assert r.status_code == 502 and "Q-values" in r.json()["detail"]
        assert cl.get("/api/policy?n_distance=1", headers=viewer(stack)).status_code == 422
    finally:
        bus.close()


def reached(request, what: str):
    """The first answer that is not 503: a queryable just declared reaches the gateway once the router has
    passed its declaration on (on a loaded machine that takes a while; until then the gateway rightly says 503)."""
    return wait_until(lambda: (r := request()).status_code != 503 and r, 10.0, f"{what} through the router", poll=0.05)


def test_render_is_the_sims_picture(stack):
    from teleolearn import contract as c

    cl, cfg = stack["client"], stack["cfg"]
    bus = Bus(cfg.bus, "sim", "render-test")
    asked = []
    try:
        def answer(q: c.RenderRequest) -> c.RenderReply:
            asked.append((q.camera, q.width, q.height, q.live))
            return c.RenderReply(camera=q.camera, width=q.width, height=q.height, image=b"\x89PNG-fake", t=12.5,
                                 physics=True, fidelity="dynamic")
        bus.serve(bus.keys.sim_render("operator"), answer, c.RenderRequest)
        r = reached(lambda: cl.get("/api/render/follow?width=200&height=150&live=1", headers=viewer(stack)), "the sim's render")
        assert r.status_code == 200 and r.headers["content-type"] == "image/png" and r.content == b"\x89PNG-fake"
        assert r.headers["x-sim-time"] == "12.500" and r.headers["x-physics"] == "1"
        assert asked[-1] == ("follow", 200, 150, True)
        assert cl.get("/api/render/head", headers=viewer(stack)).status_code == 200 and asked[-1][::3] == ("head", False)
        assert cl.get("/api/render/sideways", headers=viewer(stack)).status_code == 422
        assert cl.get("/api/render/top?width=5000", headers=viewer(stack)).status_code == 422
        assert cl.get("/api/render/top").status_code == 401
    finally:
        bus.close()


def test_taking_control_over_from_another_operator(stack):
    cl = stack["client"]
    ep = fresh_episode(stack, "alice")
    assert cl.post("/api/seat", headers=op(stack, "bob"), json={"name": "Bob"}).status_code == 423
    r = cl.post("/api/seat", headers=op(stack, "bob"), json={"name": "Bob", "take_over": True})
    assert r.status_code == 200 and r.json()["yours"] and r.json()["holder"] == "Bob"
    r = cl.post("/api/command", headers=op(stack, "alice"), json={"step": 0, "action": 0, "episode_id": ep})
    assert r.status_code == 423 and r.json()["holder"] == "Bob"
    assert cl.post("/api/seat", headers=viewer(stack), json={"take_over": True}).status_code == 403
    cl.delete("/api/seat", headers=op(stack, "bob"))


def test_deadman_token_while_the_seat_holders_page_is_connected(stack):
    """alive/operator/<client id> exists exactly while the seat holder has a stream open."""
    cl, cfg = stack["client"], stack["cfg"]
    bus = Bus(cfg.bus, "test", "deadman")

    def operators():
        return sorted(bus.alive(timeout=1.0).get("operator", []))
    try:
        fresh_episode(stack, "carol")
        cl.delete("/api/seat", headers=op(stack, "carol"))
        assert operators() == []
        with cl.websocket_connect(f"/ws?token={cfg.gateway.operator_token}&client_id=carol/1") as ws:
            frames(ws, 2)
            assert operators() == []  # connected, but not holding the seat
            assert cl.post("/api/seat", headers=op(stack, "carol/1")).status_code == 200
            wait_for(lambda: operators() == ["carol_1"], timeout=10)
            # another operator takes over: the token follows the seat (dave has no page open: none)
            cl.post("/api/seat", headers=op(stack, "dave"), json={"take_over": True})
            wait_for(lambda: operators() == [], timeout=10)
            cl.post("/api/seat", headers=op(stack, "carol/1"), json={"take_over": True})
            wait_for(lambda: operators() == ["carol_1"], timeout=10)
        wait_for(lambda: operators() == [], timeout=10)  # the page went away
        cl.delete("/api/seat", headers=op(stack, "carol/1"))
    finally:
        bus.close()


def test_stop_and_new_run(stack):
    cl = stack["client"]
    fresh_episode(stack, "erin")
    t0 = time.monotonic()
    r = cl.post("/api/stop", headers=op(stack, "erin"))
    assert r.status_code == 200 and r.json()["status"]["paused"] is True, r.text
    assert time.monotonic() - t0 < 2.0
    assert cl.post("/api/stop", headers=viewer(stack)).status_code == 403
    assert cl.post("/api/stop", headers=op(stack, "frank")).status_code == 423  # erin holds the seat
    assert cl.post("/api/episode/resume", headers=op(stack, "erin")).json()["status"]["paused"] is False
    r = cl.post("/api/runs", headers=op(stack, "erin"))
    assert r.status_code == 200 and r.json()["status"]["run_id"], r.text
    cl.delete("/api/seat", headers=op(stack, "erin"))
