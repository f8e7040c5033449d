"""Getting up after a fall: a keyframed motion under physics, from the front or from the back.

Which side the robot lies on comes from its own IMU (the estimator's torso
pitch). The motion is a list of keyframes: joint targets reached in a given
time, interpolated (half-cosine, so each keyframe starts and ends at rest)
every actuator tick (10 ms) and sent to the position servos; physics and the
robot's senses run as in the walk. The motions:

- from the front: the arms go out sideways along the floor, turn up and
  sweep over the head (unloaded: pushing the chest up from the floor, the
  shoulders saturate even at their stall torque); the straight legs lift the
  hips into a pike; the legs turn out (HipYawPitch, so the trunk folds past
  the hip pitch's 88 deg) and draw in to a four-point stance, soles flat and
  hands on the floor with the centre of mass over the feet; it rises to the
  walk's stand;
- from the back (and from a side): it rolls onto its front, the right knee
  drawn up with the foot flat and pushing the pelvis over, the right arm
  raised across, the head turned; then the front's get-up.

**How the keyframes were made.** We designed them from the NAO's joint
limits and link lengths (the MJCF) and simple statics; the four-point stance
comes from a static search (kinematics only) for symmetric joint angles
with both soles flat, the hands touching the floor and the centre of mass
over the feet. Then we tuned them under physics with the cross-entropy
method over the keyframes' joint targets and durations: the objective is to
end upright (tilt < 15 deg) and still on the soles (for the roll: lying on
the front), from lying states made by real falls (shoves standing and
mid-walk, heading jittered, on the default varied floors). Search seed 0:
the roll searched 8 iterations of 20 candidates on 8 falls; the front 6
iterations of 20 on 6 falls onto the front and 4 onto the back followed by
the roll, each scored at the stall torque and at 80 % of it (a gear
efficiency below 1). ``tools/getup_search.py`` holds the design and the
searches; ``python -m teleolearn_tools.getup_search --side roll`` (then
``--side front``, which starts from the roll's end) regenerates
``data/nao/getup.json``, which records each search's settings.

**Torque.** While it gets up the servos may give their motors' stall
torque through the gears (``data/nao/motors.json``, from the NAO
datasheet): a get-up is a few seconds at full current, as on the robot. The
MJCF's force ranges (the URDF's effort, between the continuous and the stall
torque) stay for walking. With those it does not get up (a test checks it).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Literal

import mujoco
import numpy as np

from teleolearn.sim.world import STAND, NaoWorld

MOTORS = Path(__file__).parent.parent / "data" / "nao" / "motors.json"
KEYFRAMES = Path(__file__).parent.parent / "data" / "nao" / "getup.json"
Side = Literal["front", "back"]
Joints = dict[str, float]

# "S<joint>" sets both sides: the left value, mirrored to the right (roll and yaw axes change sign)
MIRRORED = {"HipRoll", "AnkleRoll", "ShoulderRoll", "ElbowYaw", "ElbowRoll", "WristYaw"}


@dataclass(frozen=True)
class Keyframe:
    seconds: float
    joints: Joints


def expand(joints: Joints) -> Joints:
    """Joint targets by actuator name: "S" keys give both sides; the right hip yaw-pitch has no motor."""
    out: Joints = {}
    for k, v in joints.items():
        if k.startswith("S"):
            base = k[1:]
            out["L" + base] = v
            out["R" + base] = -v if base in MIRRORED else v
        else:
            out[k] = v
    out.pop("RHipYawPitch", None)
    return out


STAND_JOINTS: Joints = {k: v for k, v in STAND["joints"].items()}

def sequence(side: Literal["front", "roll"], path: Path = KEYFRAMES) -> tuple[Keyframe, ...]:
    """The keyframes for ``side`` (seconds, targets in rad; the joints not named keep their target)."""
    table = json.loads(path.read_text()) if path.exists() else {}
    return tuple(Keyframe(float(k["seconds"]), dict(k["joints"])) for k in table.get(side, []))


FRONT = sequence("front")
ROLL = sequence("roll")  # from the back onto the front
BACK = ROLL + FRONT

FRONT_PITCH_RAD = 0.6  # the torso pitched forward beyond this: lying on the front
STILL_RAD_S, STILL_MAX_S = 0.5, 2.0  # the fall is over when the gyro reads less than this (or after that long)
RISE_S = 1.0  # the last keyframe to the walk engine's stand
HOLD_S = 0.8  # then standing still, before it counts as up


def stall_torques(joints: list[str], path: Path = MOTORS) -> np.ndarray:
    """Each actuator's stall torque at the joint (N·m): the motor's stall torque times its gear ratio."""
    facts = json.loads(path.read_text())
    motors, joint_motor = facts["motors"], facts["joints"]
    out = []
    for name in joints:
        base = name[1:] if name[:1] in "LR" and name[1:] in joint_motor else name
        motor, ratio = joint_motor[base]
        out.append(motors[motor]["stall_mNm"] / 1000.0 * ratio)
    return np.array(out)


@dataclass
class GetUpResult:
    side: Side
    seconds: float  # sim seconds from lying to standing still (the hold included)
    stood: bool  # standing on its soles, upright, at the end


class GetUp:
    """Plays the get-up for the side the robot lies on, once the fall is over. ``tick`` runs one actuator
    period (physics + senses); ``pitch`` and ``rate`` are the IMU's torso pitch and gyro, as the robot reads them."""

    def __init__(self, world: NaoWorld, tick: Callable[[], None], pitch: Callable[[], float],
                 rate: Callable[[], tuple[float, float, float]], actuator_dt: float, strength: float = 1.0):
        self.world, self.tick, self.pitch, self.rate, self.dt = world, tick, pitch, rate, actuator_dt
        names = world.actuator_joints
        self.index = {n: i for i, n in enumerate(names)}
        self.walk_forces = world.model.actuator_forcerange.copy()
        self.getup_forces = np.stack([-stall_torques(names), stall_torques(names)], axis=1) * strength
        self.stand = np.array([STAND_JOINTS[n] for n in names])
        self.sequences: dict[Side, tuple[Keyframe, ...]] = {"front": FRONT, "back": BACK}

    def side(self) -> Side:
        """Lying on the front when the torso pitches well forward (the IMU's estimate); on the back or on a
        side otherwise: the back's motion first rolls the robot onto its front."""
        return "front" if self.pitch() > FRONT_PITCH_RAD else "back"

    def run(self, on_tick: Callable[[float], None] | None = None) -> GetUpResult:
        w = self.world
        m, t0 = w.model, w.time
        unstable = int(w.data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number)
        q = self._lie_still(w.data.ctrl.copy(), on_tick, t0)
        side = self.side()
        m.actuator_forcerange[:] = self.getup_forces
        try:
            for kf in self.sequences[side]:
                q = self._move(q, self._targets(q, kf.joints), kf.seconds, on_tick, t0)
            self._move(q, self.stand, RISE_S, on_tick, t0)
            m.actuator_forcerange[:] = self.walk_forces
            self._move(self.stand, self.stand, HOLD_S, on_tick, t0)
        finally:
            m.actuator_forcerange[:] = self.walk_forces
        # MuJoCo resets a diverged simulation (its time goes back): never count that as standing up
        diverged = w.time < t0 or int(w.data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number) > unstable
        stood = not diverged and not w.fallen() and w.tilt() < math.radians(15.0)
        return GetUpResult(side=side, seconds=w.time - t0 if not diverged else 0.0, stood=stood)

    def _lie_still(self, q: np.ndarray, on_tick, t0: float) -> np.ndarray:
        """Wait (targets held) until the fall is over: the gyro below ``STILL_RAD_S`` for 0.2 s, at most 2 s."""
        still, n = 0, round(STILL_MAX_S / self.dt)
        for _ in range(n):
            if still >= round(0.2 / self.dt):
                break
            self._move(q, q, self.dt, on_tick, t0)
            still = still + 1 if float(np.linalg.norm(self.rate())) < STILL_RAD_S else 0
        return q

    def _targets(self, q: np.ndarray, joints: Joints) -> np.ndarray:
        out = q.copy()
        for name, v in expand(joints).items():
            out[self.index[name]] = v
        lo, hi = self.world.model.actuator_ctrlrange.T
        return np.clip(out, lo, hi)

    def _move(self, q0: np.ndarray, q1: np.ndarray, seconds: float, on_tick, t0: float) -> np.ndarray:
        ctrl = self.world.data.ctrl
        n = max(1, round(seconds / self.dt))
        for i in range(1, n + 1):
            s = 0.5 - 0.5 * math.cos(math.pi * i / n)
            ctrl[:] = q0 + (q1 - q0) * s
            if on_tick is not None:
                on_tick(self.world.time - t0)
            self.tick()
        return q1
