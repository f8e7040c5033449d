"""The NAO MJCF against the facts (nao_h25_v5.json), and standing still for 10 s."""

import json
import math

import mujoco
import numpy as np
import pytest

from teleolearn.sim.model.build import FACTS, MIN_MASS
from teleolearn.sim.world import NaoWorld

FACTS_DATA = json.loads(FACTS.read_text())


@pytest.fixture(scope="module")
def world():
    return NaoWorld()


def test_mass_matches_facts(world):
    m = world.model
    expected = sum(max(l["mass"], MIN_MASS) for l in FACTS_DATA["links"].values())
    assert abs(m.body_subtreemass[world.torso] - expected) < 1e-6
    assert abs(m.body_subtreemass[world.torso] - 5.305) < 0.01  # the README's total


def test_joints_limits_actuators(world):
    m = world.model
    assert m.njnt == 27 and m.nq == 33 and m.nv == 32  # 26 hinges + the free joint
    for j in FACTS_DATA["joints"]:
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j["name"])
        assert jid >= 0, j["name"]
        assert m.jnt_range[jid] == pytest.approx([j["lower"], j["upper"]], abs=1e-5)
        assert np.allclose(m.jnt_axis[jid], np.array(j["axis"]) / np.linalg.norm(j["axis"]), atol=1e-5)
        aid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, j["name"])
        if j.get("coupled_to"):
            assert aid < 0  # driven through the equality with LHipYawPitch
        else:
            assert m.actuator_forcerange[aid] == pytest.approx([-j["effort_Nm"], j["effort_Nm"]], abs=1e-5)
            assert m.actuator_ctrlrange[aid] == pytest.approx([j["lower"], j["upper"]], abs=1e-5)
    assert m.nu == 25
    assert m.neq == 1  # HipYawPitch coupling


def test_sensors_and_camera(world):
    m = world.model
    names = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SENSOR, i) for i in range(m.nsensor)}
    assert {"gyro", "accelerometer"} <= names
    assert sum(1 for n in names if "Fsr" in n) == 8
    assert sum(1 for n in names if n.endswith("_pos")) == 26
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "head_camera") >= 0


def test_sole_height(world):
    world.reset((0.0, 0.0, 0.0))
    for side in (0, 1):
        sid = world.sole_sites[side]
        # the sole frame is 45.11 mm below the ankle, the box's underside lies on it
        ankle = world.model.site_bodyid[sid]
        assert world.data.site_xpos[sid][2] == pytest.approx(world.data.xpos[ankle][2] - 0.04511, abs=1e-4)
        assert 0.0 <= world.data.site_xpos[sid][2] < 0.001


def test_stands_10_s():
    w = NaoWorld()
    w.reset((0.3, -0.2, 0.7))
    w.step(50)  # contacts established (0.1 s)
    p0 = np.array(w.torso_pose()[:2])
    w.step(int(10.0 / w.model.opt.timestep))
    drift = np.linalg.norm(np.array(w.torso_pose()[:2]) - p0)
    assert drift < 0.002
    assert math.degrees(w.tilt()) < 0.5
    assert not w.fallen()
    fsr = sum(float(w.sensor(f"{s}Fsr{c}")[0]) for s in "LR" for c in ("FL", "FR", "RL", "RR"))
    assert fsr == pytest.approx(9.81 * 5.307, rel=0.05)  # the FSRs carry the robot's weight


def test_a_diverged_step_is_logged_not_written_beside_the_user(tmp_path, monkeypatch, caplog):
    monkeypatch.chdir(tmp_path)
    w = NaoWorld()
    w.data.qvel[:] = 1e300
    with caplog.at_level("WARNING", logger="teleolearn.sim"):
        w.step(3)
    assert any("MuJoCo:" in r.getMessage() and "QVEL" in r.getMessage() for r in caplog.records)
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
