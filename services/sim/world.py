"""The MuJoCo world: the NAO on a floor with the ball; ground-truth measurements.

Knows physics and geometry, not walking: reset to a standing pose at a world
pose, step, measure the robot frame (between the soles, mean foot yaw —
NAOqi's FRAME_ROBOT), torso tilt, contacts, and whether the robot has fallen.
"""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path

import mujoco
import numpy as np

MODEL_DIR = Path(__file__).parent / "model"
SCENE = MODEL_DIR / "scene.xml"
STAND = json.loads((MODEL_DIR / "stand.json").read_text())

FALL_TILT_RAD = math.radians(40.0)  # torso tilt beyond this is a fall
SENSORS_OFF = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)

log = logging.getLogger("teleolearn.sim")
# Without a handler MuJoCo appends its warnings (e.g. a diverged step, which the walk already treats as a
# fall) to MUJOCO_LOG.TXT in whatever directory the process was started from: the sim's log is the place.
mujoco.set_mju_user_warning(lambda msg: log.warning("MuJoCo: %s", msg))


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


class NaoWorld:
    def __init__(self, timestep: float | None = None, friction: float = 1.0, ball_radius: float = 0.05, scene: Path = SCENE):
        self.model = mujoco.MjModel.from_xml_path(str(scene))
        if timestep:
            self.model.opt.timestep = timestep
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "stand")
        self.sole_sites = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, n) for n in ("l_sole", "r_sole")]
        self.torso = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "torso")
        self.floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
        self.ball_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "ball")
        self.ball_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "ball")
        self.ball_mocap = int(m.body_mocapid[self.ball_body])
        soles = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n) for n in ("l_sole", "r_sole")}
        robot_geoms = [g for g in range(m.ngeom) if m.geom_contype[g] == 2]
        self.soles = np.array(sorted(soles))
        self.body_geoms = np.array(sorted(set(robot_geoms) - soles))  # touching the floor = fallen
        self._body_mask = np.zeros(m.ngeom, dtype=bool)
        self._body_mask[self.body_geoms] = True
        self.actuator_joints = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, m.actuator_trnid[a, 0]) for a in range(m.nu)]
        self.set_friction(friction)
        self.set_slope(0.0, 0.0)
        self.set_ball_radius(ball_radius)
        self._ball = (1.0, 0.0)
        self.reset((0.0, 0.0, 0.0), self._ball)

    # ------------------------------------------------------------ set-up
    def set_friction(self, mu: float) -> None:
        self.model.geom_friction[self.floor, 0] = mu
        self.model.geom_friction[self.soles, 0] = mu

    def set_ball_radius(self, r: float) -> None:
        self.model.geom_size[self.ball_geom, 0] = r
        self.ball_radius = r

    def set_ball(self, ball: tuple[float, float]) -> None:
        self._ball = (float(ball[0]), float(ball[1]))
        z = self.floor_height(*self._ball) + self.ball_radius
        self.data.mocap_pos[self.ball_mocap] = (self._ball[0], self._ball[1], z)

    def set_slope(self, slope: float, downhill: float, pivot: tuple[float, float] = (0.0, 0.0)) -> None:
        """Tilt the floor by ``slope`` (rad) so that it falls towards the world heading ``downhill``,
        through ``pivot`` (x, y) at height 0."""
        axis = (-math.sin(downhill), math.cos(downhill))  # horizontal, perpendicular to the fall line
        h = slope / 2
        self.slope_quat = np.array([math.cos(h), axis[0] * math.sin(h), axis[1] * math.sin(h), 0.0])
        self.model.geom_quat[self.floor] = self.slope_quat
        self.model.geom_pos[self.floor] = (pivot[0], pivot[1], 0.0)
        self.slope = (float(slope), float(downhill))

    def floor_height(self, x: float, y: float) -> float:
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, self.model.geom_quat[self.floor])
        nx, ny, nz = R[2], R[5], R[8]  # the floor's normal
        px, py, pz = self.model.geom_pos[self.floor]
        return float(pz - (nx * (x - px) + ny * (y - py)) / nz)

    def reset(self, pose: tuple[float, float, float], ball: tuple[float, float] | None = None) -> None:
        """Standing (the walk engine's stand) with the robot frame at ``pose``, at rest, soles flat
        on the floor (on a slope the whole robot leans with it, as a NAO put down there does)."""
        mujoco.mj_resetDataKeyframe(self.model, self.data, self.key)
        x, y, th = pose
        c, s = math.cos(th), math.sin(th)
        px, py, pz = STAND["torso_pos"]
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, self.slope_quat)
        offset = R.reshape(3, 3) @ np.array([c * px - s * py, s * px + c * py, pz])
        self.data.qpos[0:3] = np.array([x, y, self.floor_height(x, y)]) + offset
        yaw = np.array([math.cos(th / 2), 0, 0, math.sin(th / 2)])
        self.data.qpos[3:7] = quat_mul(self.slope_quat, quat_mul(yaw, np.array(STAND["torso_quat"])))
        self.data.qvel[:] = 0
        if ball is not None:
            self.set_ball(ball)
        mujoco.mj_forward(self.model, self.data)

    # ------------------------------------------------------------ stepping
    def step(self, n: int = 1) -> None:
        """``n`` physics steps, the sensors computed in the last one only: what is read after the call is the
        same (MuJoCo computes them from the state a step starts from, and they do not act on the dynamics), and
        the accelerometer's pass over the bodies costs 7 % of a step."""
        m, d = self.model, self.data
        if n > 1:
            m.opt.disableflags |= SENSORS_OFF
            try:
                mujoco.mj_step(m, d, nstep=n - 1)
            finally:
                m.opt.disableflags &= ~SENSORS_OFF
        mujoco.mj_step(m, d)

    @property
    def time(self) -> float:
        return float(self.data.time)

    # ------------------------------------------------------------ measurements
    def foot(self, side: int) -> tuple[float, float, float]:
        """Planar pose (x, y, yaw) of a sole frame: 0 left, 1 right."""
        sid = self.sole_sites[side]
        R = self.data.site_xmat[sid]
        p = self.data.site_xpos[sid]
        return float(p[0]), float(p[1]), math.atan2(R[3], R[0])

    def pose(self) -> tuple[float, float, float]:
        """The robot frame: between the soles, mean foot yaw (ground truth)."""
        l, r = self.foot(0), self.foot(1)
        th = math.atan2(math.sin(l[2]) + math.sin(r[2]), math.cos(l[2]) + math.cos(r[2]))
        return ((l[0] + r[0]) / 2, (l[1] + r[1]) / 2, th)

    def torso_pose(self) -> tuple[float, float, float]:
        R = self.data.xmat[self.torso]
        p = self.data.xpos[self.torso]
        return float(p[0]), float(p[1]), math.atan2(R[3], R[0])

    def tilt(self) -> float:
        """Angle (rad) between the torso's z axis and the vertical."""
        return math.acos(max(-1.0, min(1.0, float(self.data.xmat[self.torso][8]))))

    def body_on_floor(self) -> bool:
        """Anything but a sole touches the floor."""
        n = self.data.ncon
        if n == 0:
            return False
        return bool(self._body_mask[self.data.contact.geom[:n]].any())

    def fallen(self) -> bool:
        return self.tilt() > FALL_TILT_RAD or self.body_on_floor()

    @property
    def ball(self) -> tuple[float, float]:
        return self._ball

    def sensor(self, name: str) -> np.ndarray:
        return self.data.sensor(name).data.copy()

    def com(self) -> np.ndarray:
        return self.data.subtree_com[self.torso].copy()
