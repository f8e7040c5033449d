"""The dynamic fidelity: the NAO walks the thesis's actions, ends where told, and its falls are not hidden."""

import math

import pytest

from teleolearn.config import SimConfig
from teleolearn.sim.dynamic import DynamicFidelity
from teleolearn.sim.fidelity import make_fidelity
from teleolearn.task import apply_move, wrap_angle

ACTIONS = [(0.25, 0.0, 0.0), (0.1, 0.1, math.pi / 6), (0.1, -0.1, -math.pi / 6)]


@pytest.fixture(scope="module")
def fid():
    cfg = SimConfig(fidelity="dynamic")
    f = make_fidelity(cfg, seed=1)
    assert isinstance(f, DynamicFidelity) and f.physics and f.name == "dynamic"
    return f


def test_protocol(fid):
    for name in ("reset", "act", "close"):
        assert callable(getattr(fid, name))
    for name in ("pose", "ball", "falls"):
        assert hasattr(type(fid), name)
    assert fid.falls == 0


@pytest.mark.parametrize("move", ACTIONS, ids=["walk", "left", "right"])
def test_walks_the_thesis_actions(fid, move):
    start = (0.4, -0.3, 1.0)
    fid.reset(start, (2.0, 1.0))
    assert fid.pose[:2] == pytest.approx(start[:2], abs=2e-3)
    assert fid.pose[2] == pytest.approx(start[2], abs=5e-3)  # on a slope the soles' projected heading differs a little
    seen = []
    res = fid.act(move, lambda pose, t: seen.append((pose, t)))
    assert not res.fell and res.recovered == ""
    target = apply_move(start, move)
    err = math.hypot(res.pose[0] - target[0], res.pose[1] - target[1])
    assert err < 0.03 * math.hypot(move[0], move[1])  # target 2 %; the test allows 3 %
    assert abs(math.degrees(wrap_angle(res.pose[2] - target[2]))) < 2.0
    assert res.duration <= 4.0
    # display-rate poses while walking (10 Hz), moving towards the target
    assert len(seen) >= int(res.duration * 10) - 5
    assert all(0 < t <= res.duration for _, t in seen)
    assert fid.ball == (2.0, 1.0)
    assert fid.falls == 0


def test_push_over_between_actions_detected_counted_recovered():
    # the person-stands-it-up option (the robot's own get-up: test_sim_getup.py)
    f = DynamicFidelity(SimConfig(fidelity="dynamic", recovery="reset_in_place"), seed=2)
    f.reset((1.0, 2.0, -0.5), (0.0, 0.0))
    assert not f.fallen
    assert f.push((0.0, 60.0, 0.0), seconds=0.3)  # shoved sideways: it falls
    assert f.fallen and f.world.tilt() > math.radians(40)
    where = f.world.torso_pose()
    assert f.check_fall()
    assert f.falls == 1 and f.last_recovery == "reset_in_place"
    assert not f.fallen
    # recovered where it lay, same heading
    assert math.hypot(f.pose[0] - where[0], f.pose[1] - where[1]) < 0.05
    assert abs(wrap_angle(f.pose[2] - where[2])) < 0.05
    res = f.act((0.25, 0.0, 0.0))  # the episode can go on
    assert not res.fell and f.falls == 1


def test_fall_while_walking_is_reported():
    f = DynamicFidelity(SimConfig(fidelity="dynamic", recovery="reset_in_place"), seed=3)
    f.reset((0.0, 0.0, 0.0), (1.0, 0.0))

    def shove(t):
        f.world.data.xfrc_applied[f.world.torso, :3] = (0.0, -60.0, 0.0) if 0.8 < t < 1.2 else 0.0

    res = f.act((0.25, 0.0, 0.0), on_tick=shove)
    f.world.data.xfrc_applied[:] = 0
    assert res.fell and res.recovered == "reset_in_place"
    assert f.falls == 1 and not f.fallen
    res = f.act((0.1, 0.1, math.pi / 6))
    assert not res.fell and f.falls == 1
