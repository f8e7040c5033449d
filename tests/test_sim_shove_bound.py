"""What the soles alone can hold against a shove (``capture.held_without_a_step_n``), and why 20 N from every
direction mid-walk is beyond the NAO: pushed towards the foot carrying it, no foot can step out.

The bound is the linear inverted pendulum's, with the centre of pressure at the soles' edge. Shoving a
robot that only has its ankles shows how close the bound is: it stays up just below it and falls just above
it. Mid-walk, pushed towards the support foot, the bound is below 20 N. The robot holds most of it there,
and falls at 20 N.
"""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from teleolearn.config import SimConfig
from teleolearn.sim.dynamic import DynamicFidelity
from teleolearn.sim.walk.capture import distance_to_edge, held_without_a_step_n, hull
from teleolearn.sim.walk.params import WalkParams

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import bench_sim  # noqa: E402

FLAT = SimConfig(fidelity="dynamic", friction=(1.0, 1.0), slope_deg_max=0.0)
ANKLES_ALONE = WalkParams(capture_trigger_m=0.0)


def test_the_distance_to_the_edge_along_a_heading():
    square = hull(np.array([[-0.1, -0.1], [0.1, -0.1], [0.1, 0.1], [-0.1, 0.1]]))
    assert distance_to_edge(square, np.zeros(2), np.array([1.0, 0.0])) == pytest.approx(0.1)
    assert distance_to_edge(square, np.array([0.05, 0.0]), np.array([-1.0, 0.0])) == pytest.approx(0.15)
    u = np.array([1.0, 1.0]) / math.sqrt(2)
    assert distance_to_edge(square, np.zeros(2), u) == pytest.approx(0.1 * math.sqrt(2))
    assert distance_to_edge(square, np.array([0.2, 0.0]), np.array([1.0, 0.0])) == 0.0  # outside


def test_the_pendulums_bound_grows_with_the_margin_and_falls_with_the_push_height():
    square = hull(np.array([[-0.1, -0.1], [0.1, -0.1], [0.1, 0.1], [-0.1, 0.1]]))
    x = np.array([1.0, 0.0])
    f = held_without_a_step_n(np.zeros(2), square, x, 5.0, 0.26, 0.35, 0.2)
    w = math.sqrt(9.81 / 0.26)
    assert f == pytest.approx(5.0 * 9.81 * 0.1 / 0.35 * math.exp(w * 0.2) / math.expm1(w * 0.2))
    assert held_without_a_step_n(np.array([-0.05, 0.0]), square, x, 5.0, 0.26, 0.35, 0.2) == pytest.approx(1.5 * f)
    assert held_without_a_step_n(np.zeros(2), square, x, 5.0, 0.26, 0.70, 0.2) == pytest.approx(f / 2)
    # a push held for ever is held only by gravity's moment: m g d / h_F
    assert held_without_a_step_n(np.zeros(2), square, x, 5.0, 0.26, 0.35, 60.0) == pytest.approx(5.0 * 9.81 * 0.1 / 0.35)


@pytest.fixture(scope="module")
def held():
    return bench_sim.held_without_a_step(DynamicFidelity(FLAT, seed=1))


@pytest.mark.parametrize("heading", [90, 180])
def test_the_ankles_alone_stand_just_below_the_bound_and_fall_just_above_it(held, heading):
    bound = held["n"]["standing"][str(heading)]
    f = DynamicFidelity(FLAT, seed=1, params=ANKLES_ALONE)
    assert bench_sim.survives_shove(f, "standing", math.radians(heading), 0.85 * bound)
    assert not bench_sim.survives_shove(f, "standing", math.radians(heading), 1.1 * bound)


def test_mid_walk_pushed_towards_the_support_foot_20_n_is_beyond_the_bound(held):
    assert held["carrying"]["walking"] == [1]  # the right foot carries it at the bench's onset ...
    bound = held["n"]["walking"]["270"]  # ... and the push is to its right
    assert bound < 20.0
    f = DynamicFidelity(FLAT, seed=1)
    assert bench_sim.survives_shove(f, "walking", math.radians(270), 0.85 * bound)
    assert not bench_sim.survives_shove(f, "walking", math.radians(270), 20.0)
