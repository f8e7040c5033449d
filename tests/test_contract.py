import math

import msgpack
import pytest

from teleolearn import contract as c


def state(**kw):
    base = dict(robot="operator", seq=1, t=0.0, pose=(0.0, 0.0, 0.0), ball=(1.0, 0.0), distance=1.0, angle=0.0,
                fidelity="kinematic", physics=False)
    return c.State(**(base | kw))


def test_round_trip_every_message_kind():
    s = state()
    msgs = [
        s, c.ActRequest(move=(0.25, 0, 0), action=0, tag="e/0"), c.ResetRequest(), c.SnapshotRequest(),
        c.OperatorCommand(episode_id="e", step=3, action=1), c.CommandReply(accepted=False, reason="x"),
        c.ControlRequest(op="set_schedule", schedule=c.Schedule(mode="ramp")), c.HistoryQuery(what="runs"),
        c.Turn(run_id="r", episode_id="e", episode=1, step=0, who="operator", state=s),
        c.Transition(run_id="r", episode_id="e", step=0, s=(0.2, 0.5), a=0, s2=(0.15, 0.5), cost=0.1, terminal=False,
                     decided_by="operator", pose=(0, 0, 0), pose2=(0.25, 0, 0)),
        c.Weights(version=1, layers=[5, 1], activations=["linear"], n_actions=3, data=b"\x00" * 48),
        c.PolicyQuery(states=[(0.1, 0.2)]),
    ]
    for m in msgs:
        back = c.decode(c.encode(m))
        assert type(back) is type(m) and back == m


def test_ingest_request_keeps_item_types():
    t = c.Transition(run_id="r", episode_id="e", step=0, s=(0.2, 0.5), a=0, s2=(0.15, 0.5), cost=0.1,
                     terminal=False, decided_by="agent", pose=(0, 0, 0), pose2=(0.25, 0, 0))
    e = c.EpisodeEnd(run_id="r", episode_id="e", episode=1, steps=1, reached_goal=False, cost=0.1, mti=1.0,
                     operator_steps=0, agent_steps=1, override_steps=0)
    back = c.decode(c.encode(c.IngestRequest(items=[t, e])), c.IngestRequest)
    assert [type(i) for i in back.items] == [c.Transition, c.EpisodeEnd]


@pytest.mark.parametrize("payload, why", [
    (b"\xc1garbage", "not msgpack"),
    (msgpack.packb([1, 2, 3]), "map"),
    (msgpack.packb({"v": 2, "type": "state"}), "version"),
    (msgpack.packb({"v": 1, "type": "nope"}), "unknown message type"),
    (msgpack.packb({"v": 1, "type": "command", "episode_id": "e", "step": -1, "action": 0}), "step"),
    (msgpack.packb({"v": 1, "type": "command", "episode_id": "e", "step": 1, "action": "walk"}), "action"),
])
def test_malformed_payloads_raise_contract_error(payload, why):
    with pytest.raises(c.ContractError, match=why):
        c.decode(payload)


def test_nan_and_infinity_are_rejected():
    for bad in (math.nan, math.inf):
        d = state().model_dump() | {"distance": bad}
        with pytest.raises(c.ContractError, match="finite"):
            c.decode(msgpack.packb(d))


def test_expected_type_is_enforced():
    with pytest.raises(c.ContractError, match="expected command"):
        c.decode(c.encode(state()), c.OperatorCommand)


def test_keys_live_under_the_namespace():
    k = c.Keys("lab1")
    for key in (k.sim_state("operator"), k.arbiter_cmd, k.learner_weights, k.alive("sim", "x")):
        assert key.startswith("tl/lab1/")
    with pytest.raises(ValueError):
        c.Keys("a/b")
