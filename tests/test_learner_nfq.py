"""The learner's pieces: the Q-network's members and confidence, a training cycle's settings, the gate's rollouts."""

import math

import numpy as np
import pytest

from teleolearn import contract as c
from teleolearn.config import EvalConfig, LearnerConfig, SimConfig, TaskConfig
from teleolearn.learner import gate, nfq
from teleolearn.qnet import QNetwork
from teleolearn.rprop import MLP
from teleolearn.sim.fidelity import KinematicFidelity
from teleolearn.task import Task, apply_move, evaluation_spots, relative
from teleolearn_tools.experiment import generalisation
from teleolearn_tools.teleop.scripted import ScriptedOperator

TASK = Task(TaskConfig())


def net(seed):
    return MLP([5, 8, 1], ["sigmoid", "linear"], seed=seed)


class RulePolicy(QNetwork):
    """The expert operator's rule as a Q-network (cost 0 for its action, 1 for the others)."""

    def q(self, states):
        s = np.asarray(states, float).reshape(-1, 2)
        op = ScriptedOperator("expert")
        act = [op.decide(d * 5.0, a * 2 * math.pi - math.pi) for d, a in s]
        return 1.0 - np.eye(3)[act]


class AlwaysLeft(QNetwork):
    def q(self, states):
        return np.tile([1.0, 0.0, 1.0], (len(np.asarray(states).reshape(-1, 2)), 1))


def test_members_travel_in_one_weights_message_and_q_is_their_mean():
    q = QNetwork([net(1), net(2), net(3)], TASK, output_scale=2.0, version=7)
    msg = c.decode(c.encode(q.to_message(trained_on=5)))
    assert msg.members == 3 and len(msg.data) == 3 * 8 * q.net.n_weights
    back = QNetwork.from_message(msg, TASK)
    S = np.random.default_rng(0).uniform(0, 1, (50, 2))
    assert np.allclose(back.q(S), q.q(S)) and back.version == 7
    assert np.allclose(q.q(S), np.mean([QNetwork(m, TASK, 2.0).q(S) for m in q.nets], axis=0))
    single = QNetwork(net(4), TASK)
    assert QNetwork.from_message(single.to_message(), TASK).to_message().members == 1
    bad = msg.model_copy(update={"members": 2})
    with pytest.raises(ValueError):
        QNetwork.from_message(bad, TASK)


def test_confidence_is_the_share_of_members_voting_for_an_action():
    q = QNetwork([net(s) for s in range(5)], TASK)
    S = np.random.default_rng(1).uniform(0, 1, (40, 2))
    conf = q.confidence(S)
    assert conf.shape == (40, 3) and np.allclose(conf.sum(axis=1), 1.0)
    votes = np.argmin(q.member_q(S), axis=2)
    assert np.allclose(conf[:, 0], (votes == 0).mean(axis=0))
    one = QNetwork(net(0), TASK)
    assert np.array_equal(one.confidence(S), np.eye(3)[np.argmin(one.q(S), axis=1)])


def test_rollouts_match_the_evaluation_loop_step_by_step():
    """The gate's lockstep trials take the same steps as one trial at a time on a noise-free motion model."""
    cfg = TaskConfig()
    model = [(np.asarray(m, float), np.zeros((3, 3))) for m in cfg.actions]
    spots = evaluation_spots(EvalConfig())
    poses, balls = np.array([p for p, _ in spots]), np.array([b for _, b in spots])
    q = RulePolicy(net(0), TASK)
    ok, steps = gate.rollouts(q, poses, balls, cfg, 5.0, model, np.random.default_rng(0))
    for (pose, ball), s_ok, s_n in zip(spots, ok, steps):
        cost, n, success = 0.0, 0, False
        while cost < 5.0 - 1e-9:
            d, a = relative(pose, ball)
            pose = apply_move(pose, cfg.actions[int(np.argmin(q.q([TASK.features(d, a)])[0]))])
            n += 1
            d, a = relative(pose, ball)
            cost += TASK.cost(d, a)
            if TASK.in_goal(d, a):
                success = True
                break
        assert (s_ok, s_n) == (success, n)
    assert ok.all()


def test_motion_model_is_the_fitted_one():
    fid = KinematicFidelity(SimConfig())
    model = gate.motion_model(TaskConfig())
    if fid.fit:
        for move, (mean, cov) in zip(TaskConfig().actions, model):
            a = fid.fit[tuple(round(v, 4) for v in move)]
            assert np.allclose(mean, a["mean"][:3]) and np.allclose(cov, np.asarray(a["cov"])[:3, :3])


def test_gate_keeps_the_acting_policy_when_the_candidate_does_worse():
    cfg = LearnerConfig(gate_starts=30)
    good, bad = RulePolicy(net(0), TASK, version=3), AlwaysLeft(net(1), TASK)
    acting, st = nfq._promote(bad, good, cfg, TASK, cycle=4)
    assert st["promoted"] is False and st["gate_acting"] > 0.9 > st["gate_candidate"]
    assert acting.nets == good.nets
    acting, st = nfq._promote(good, bad, cfg, TASK, cycle=4)
    assert st["promoted"] is True and acting is good
    off, st = nfq._promote(bad, good, LearnerConfig(gate_starts=0), TASK, cycle=4)
    assert off is bad and st == {}


def samples_from_expert(n_episodes=3, seed=0):
    rng = np.random.default_rng(seed)
    sim = KinematicFidelity(SimConfig(), seed=seed)
    op = ScriptedOperator("expert")
    rows = []
    for _ in range(n_episodes):
        pose, ball = TASK.random_start(rng)
        sim.reset(pose, ball)
        for _ in range(60):
            d, a = relative(sim.pose, sim.ball)
            act = op.decide(d, a)
            sim.act(TASK.cfg.actions[act])
            d2, a2 = relative(sim.pose, sim.ball)
            rows.append((*TASK.features(d, a), act, *TASK.features(d2, a2), TASK.cost(d2, a2), TASK.in_goal(d2, a2), 1))
            if TASK.in_goal(d2, a2):
                break
    arr = np.array(rows, float)
    return nfq.Samples(arr[:, 0:2], arr[:, 2].astype(int), arr[:, 3:5], arr[:, 5], arr[:, 6] > 0.5, arr[:, 7] > 0.5)


def test_cycle_settings_shape_the_result():
    smp = samples_from_expert()
    base = LearnerConfig(epochs=60, ensemble=1, gate_starts=0)
    q1, st1 = nfq.train_cycle(smp, None, base, TASK, 0)
    assert len(q1.nets) == 1 and q1.version == 1 and st1["members"] == 1
    ens = LearnerConfig(epochs=60, ensemble=3, ensemble_budget=0, dtype="float32", weight_decay=1e-4)
    q3, st3 = nfq.train_cycle(smp, None, ens, TASK, 0)
    assert len(q3.nets) == 3 and q3.net.dtype == np.float32
    assert len({m.weights.tobytes() for m in q3.nets}) == 3  # different initialisations
    q3b, _ = nfq.train_cycle(smp, q3, LearnerConfig(epochs=60, ensemble=3, ensemble_budget=0, average_cycles=2,
                                                  gate_starts=0), TASK, 1)  # the gate would judge the candidate
    assert len(q3b.nets) == 6 and len(q3b.newest.nets) == 3 and q3b.version == 2  # acting: two cycles' members
    held = LearnerConfig(epochs=200, heldout=0.3)
    _, sth = nfq.train_cycle(smp, None, held, TASK, 0)
    assert sth["kept_epoch"] <= sth["epochs"]


def test_margin_raises_the_other_actions_targets():
    smp = samples_from_expert(1)
    q_next = np.zeros((len(smp), 3))
    _, y0 = nfq.make_patterns(smp, q_next, TASK.cfg, LearnerConfig(hint_to_goal=0))
    _, y1 = nfq.make_patterns(smp, q_next, TASK.cfg, LearnerConfig(hint_to_goal=0, margin=0.5))
    n = len(smp)
    chosen = y0[:n, 0]
    assert np.array_equal(y0[:n], y1[:n])
    assert np.all(y1[n:, 0] >= np.tile(chosen, 2) + 0.5 - 1e-12) and np.all(y1[n:] >= y0[n:])


def test_random_start_set_is_fixed_and_covers_the_range():
    a = generalisation.random_start_set(TaskConfig())
    assert a == generalisation.random_start_set(TaskConfig()) and len(a) == 100
    d = [relative(p, b)[0] for p, b in a]
    bearings = [relative(p, b)[1] for p, b in a]
    assert 0.5 <= min(d) and max(d) <= 4.5 and max(d) - min(d) > 3.5
    assert min(bearings) < -2.5 and max(bearings) > 2.5 and len({round(p[2], 6) for p, _ in a}) == 100
    spots = evaluation_spots(EvalConfig())
    assert not any(np.allclose(relative(p, b), relative(sp, sb)) for p, b in a for sp, sb in spots)
    assert generalisation.episodes_to_random_success([0.5, 1.0, 0.98, 0.99, 1.0]) == 4
    assert generalisation.episodes_to_random_success([1.0, 0.5]) is None
