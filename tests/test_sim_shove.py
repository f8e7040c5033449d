"""Shoves: 0.2 s pushes at the torso, standing and mid-walk. Capture steps (walk/capture.py) and the ankle
strategy (walk/balance.py) keep the robot up where the walk alone falls.

The issue's target, 20 N from every direction standing and mid-walk, is not met. Mid-walk, pushed towards the
foot carrying the robot, no controller can meet it (test_sim_shove_bound.py). bench/bench_sim.py measures the
force up to which every shove is survived, per direction (`push_survived_n`). These tests hold what is
measured, on the bench's robot (seed 1, flat floor).
"""

import math

import pytest

from teleolearn.config import SimConfig
from teleolearn.sim.dynamic import DynamicFidelity
from teleolearn.sim.walk.params import WalkParams

FLAT = SimConfig(fidelity="dynamic", friction=(1.0, 1.0), slope_deg_max=0.0)
NO_CAPTURE_STEPS = WalkParams(capture_trigger_m=0.0)
NO_BALANCE = WalkParams(capture_trigger_m=0.0, ankle_pitch_kp=0.0, ankle_pitch_kd=0.0, ankle_roll_kp=0.0)
NO_ARMS_NOR_ANKLE_ROLL = WalkParams(capture_arm_out_rad=0.0, ankle_roll_kp=0.0)


def shove(f: DynamicFidelity, heading_deg: float, newtons: float, walking: bool = False) -> bool:
    """True if the robot is still up after a 0.2 s shove (heading in the robot frame, 0 = forwards)."""
    f.reset((0.0, 0.0, 0.0), (2.0, 0.0))
    a = math.radians(heading_deg)
    force = (newtons * math.cos(a), newtons * math.sin(a), 0.0)
    if not walking:
        return not f.push(force, 0.2)
    w = f.world

    def on_tick(t):
        w.data.xfrc_applied[w.torso, :3] = force if 1.0 <= t < 1.2 else 0.0

    res = f.act((0.25, 0.0, 0.0), on_tick=on_tick)
    w.data.xfrc_applied[w.torso, :3] = 0.0
    return not res.fell and not f.controller.stand_for(1.0)


@pytest.mark.parametrize("heading", [0, 90, 180, 270])
def test_standing_survives_19_n_from_four_directions(heading):
    assert shove(DynamicFidelity(FLAT, seed=1), heading, 19.0)


@pytest.mark.parametrize("heading", [0, 90, 180, 270])
def test_mid_walk_survives_14_n_from_four_directions(heading):
    assert shove(DynamicFidelity(FLAT, seed=1), heading, 14.0, walking=True)


def test_mid_walk_weak_shoves_backwards_are_survived():
    # one robot after another, 1-6 N: two of them fell at 5 N when, after a wide first step, the second was
    # taken by the foot carrying the robot (the DCM was on its side); the foot whose step catches the DCM steps
    for seed in (2, 3):
        f = DynamicFidelity(FLAT, seed=seed)
        for tenths in range(10, 61, 5):
            assert shove(f, 180, tenths / 10, walking=True), (seed, tenths / 10)


def test_capture_steps_catch_a_shove_the_walk_alone_does_not():
    f = DynamicFidelity(FLAT, seed=1)
    assert shove(f, 180, 10.0, walking=True)  # pushed backwards mid-walk at 10 N: it steps back
    assert f.controller.recoveries >= 1
    assert not shove(DynamicFidelity(FLAT, seed=1, params=NO_CAPTURE_STEPS), 180, 10.0, walking=True)


def test_standing_capture_step_catches_what_the_ankles_do_not():
    assert shove(DynamicFidelity(FLAT, seed=1), 180, 12.0)  # pushed backwards standing at 12 N
    assert not shove(DynamicFidelity(FLAT, seed=1, params=NO_CAPTURE_STEPS), 180, 12.0)


def test_a_swing_foot_the_fsrs_feel_on_the_floor_has_landed():
    # pushed back and to its left mid-walk at 14 N: the stepping foot meets the floor early; ending the swing
    # there keeps it down, the swing's arc to the end lifts the loaded foot again
    assert shove(DynamicFidelity(FLAT, seed=1), 135, 14.0, walking=True)
    assert not shove(DynamicFidelity(FLAT, seed=1, params=WalkParams(capture_touch_n=math.inf)), 135, 14.0, walking=True)


def test_mid_walk_pushed_forwards_at_20_n_the_push_read_from_the_accelerometer_keeps_it_up():
    # the DCM's departure alone sees this shove 0.3 s in, when the walk has turned the DCM back: the step then
    # goes the wrong way. Read against what the feet's centre of pressure explains, it is seen within 60 ms.
    f = DynamicFidelity(FLAT, seed=1)
    assert shove(f, 0, 20.0, walking=True) and f.controller.recoveries >= 1
    assert not shove(DynamicFidelity(FLAT, seed=1, params=WalkParams(capture_push_m_s2=0.0)), 0, 20.0, walking=True)


def test_standing_pushed_forwards_at_20_n_it_stays_up():
    assert shove(DynamicFidelity(FLAT, seed=1), 0, 20.0)


@pytest.mark.parametrize("heading", [90, 270])
def test_standing_pushed_sideways_at_20_n_the_arms_and_the_ankle_roll_keep_it_up(heading):
    robots = (1, 2, 3)  # their sensor noise differs: without the arms one of them stood pushed to its left
    assert all(shove(DynamicFidelity(FLAT, seed=s), heading, 20.0) for s in robots)
    fell = sum(not shove(DynamicFidelity(FLAT, seed=s, params=NO_ARMS_NOR_ANKLE_ROLL), heading, 20.0) for s in robots)
    assert fell >= 2


def test_the_ankle_strategy_survives_a_shove_the_stiff_stand_does_not():
    assert shove(DynamicFidelity(FLAT, seed=1, params=NO_CAPTURE_STEPS), 0, 18.0)  # pushed forwards: the ankles
    assert not shove(DynamicFidelity(FLAT, seed=1, params=NO_BALANCE), 0, 18.0)


def test_an_unshoved_walk_takes_no_capture_step():
    f = DynamicFidelity(SimConfig(fidelity="dynamic"), seed=2)  # a drawn floor: friction and slope
    for move in [(0.25, 0.0, 0.0), (0.1, 0.1, 0.5236), (0.1, -0.1, -0.5236)]:
        assert not f.act(move).fell
    assert f.controller.recoveries == 0  # the walk is the one the kinematic fit measured


def test_a_hard_shove_is_a_fall_counted():
    f = DynamicFidelity(FLAT, seed=1)
    assert not shove(f, 180, 40.0)
    assert f.fallen and f.check_fall() and f.falls == 1
