"""After a fall the NAO gets up by its own motion under physics, from the front and from the back."""

import math

import numpy as np
import pytest

from teleolearn.config import SimConfig
from teleolearn.sim.dynamic import DynamicFidelity
from teleolearn.sim.walk.getup import FRONT, stall_torques


def shove_over(f: DynamicFidelity, towards: float) -> None:
    """A 0.3 s shove of 60 N towards the robot-frame heading ``towards``; it falls and lies still."""
    th = f.pose[2] + towards
    assert f.push((60.0 * math.cos(th), 60.0 * math.sin(th), 0.0), seconds=0.3)
    f.controller.stand_for(0.5)
    assert f.fallen


def lies_on_front(f: DynamicFidelity) -> bool:
    return float(f.world.data.xmat[f.world.torso][6]) < -0.5  # the torso's forward axis points down


@pytest.mark.parametrize("towards, front", [(0.0, True), (math.pi, False)], ids=["front", "back"])
def test_gets_up_from_a_fall(towards, front):
    f = DynamicFidelity(SimConfig(fidelity="dynamic"), seed=4)
    f.reset((0.5, -0.5, 0.7), (2.0, 0.0))
    shove_over(f, towards)
    assert lies_on_front(f) == front
    seen = []
    assert f.check_fall(on_pose=lambda pose, t: seen.append((f.getting_up, t)))
    assert f.last_recovery == "get_up" and f.falls == 1
    assert not f.fallen and f.world.tilt() < math.radians(10)
    assert 3.0 < f.last_getup_s < 12.0  # a motion of a few seconds, not a teleport
    assert seen and all(up for up, _ in seen) and not f.getting_up  # "getting up" while it runs, then not
    res = f.act((0.25, 0.0, 0.0))  # and it walks on
    assert not res.fell and f.falls == 1


def test_a_fall_during_an_action_is_got_up_from_and_reported():
    f = DynamicFidelity(SimConfig(fidelity="dynamic"), seed=5)
    f.reset((0.0, 0.0, 0.0), (1.0, 0.0))

    def shove(t):
        # short: the fall is detected (and the get-up begins) after the shove is over
        f.world.data.xfrc_applied[f.world.torso, :3] = (-120.0, 0.0, 0.0) if 0.8 < t < 0.9 else 0.0

    res = f.act((0.25, 0.0, 0.0), on_tick=shove)
    f.world.data.xfrc_applied[:] = 0
    assert res.fell and res.recovered == "get_up" and not f.fallen
    assert res.duration > f.last_getup_s > 3.0  # the action's time includes the get-up


def test_the_stall_torque_is_what_lifts_it():
    """With the walk's force ranges (the URDF's effort) the arms cannot push the chest up: the get-up
    uses the motors' stall torque through the gears (data/nao/motors.json)."""
    f = DynamicFidelity(SimConfig(fidelity="dynamic", friction=(1.0, 1.0), slope_deg_max=0.0), seed=6)
    arms = [f.world.actuator_joints.index(n) for n in ("LShoulderPitch", "RShoulderPitch")]
    assert stall_torques(["LShoulderPitch"])[0] == pytest.approx(14.3e-3 * 150.27)
    assert np.all(f.getup.getup_forces[arms, 1] > f.world.model.actuator_forcerange[arms, 1])
    f.reset((0.0, 0.0, 0.0), (1.0, 0.0))
    shove_over(f, 0.0)
    f.getup.getup_forces = f.world.model.actuator_forcerange.copy()
    assert not f.getup.run().stood
    assert len(FRONT) >= 5  # a choreography, not a reset
