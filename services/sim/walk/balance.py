"""Standing balance: the torso's tilt and rate, as the robot senses them (IMU), bend the ankles against them.

An ankle strategy on top of the joint targets: a torso pitching forward
pitches the ankles to press the toes down (the centre of pressure moves
towards the toes), a roll to one side rolls the ankles against it. The tilt
is the estimator's (gyro integrated, accelerometer-corrected), relative to
the tilt at which the robot last stood still; the rate is the gyro's
sample. Gains (``WalkParams.ankle_*``) are rad of ankle offset per rad (or
rad/s) of torso tilt (rate); measured on shoves in ``bench/bench_sim.py``.
It engages when the torso tilts or turns beyond a trigger (a shove), and
then stays on while the robot stands; settling after a walk never reaches
the trigger, so the walk's outcome is what the kinematic fit measured.
"""

from __future__ import annotations

import numpy as np

from teleolearn.sim.walk.estimator import PoseEstimator
from teleolearn.sim.walk.params import WalkParams


class AnkleBalance:
    def __init__(self, estimator: PoseEstimator, actuator_joints: list[str], p: WalkParams):
        self.est = estimator
        self.pitch_idx = np.array([actuator_joints.index(n) for n in ("LAnklePitch", "RAnklePitch")])
        self.roll_idx = np.array([actuator_joints.index(n) for n in ("LAnkleRoll", "RAnkleRoll")])
        self.k = (p.ankle_pitch_kp, p.ankle_pitch_kd, p.ankle_roll_kp, p.ankle_roll_kd)
        self.ref = (0.0, 0.0)
        # it engages only when shoved: a settle after a walk stays as the kinematic fit measured it
        self.trigger_rad, self.trigger_rate = p.ankle_trigger_rad, p.ankle_trigger_rad_s

    @property
    def enabled(self) -> bool:
        return any(k != 0.0 for k in self.k)

    def still(self) -> None:
        """The robot stands still now: its tilt is the reference (the stand's own lean, a slope)."""
        self.ref = self.est.pitch_roll()

    def disturbed(self) -> bool:
        """The torso tilts or turns beyond what standing still and settling after a walk do."""
        pitch, roll = self.est.pitch_roll()
        wx, wy, _ = self.est.rate
        return (abs(pitch - self.ref[0]) > self.trigger_rad or abs(roll - self.ref[1]) > self.trigger_rad
                or wx * wx + wy * wy > self.trigger_rate ** 2)

    def apply(self, ctrl: np.ndarray, roll: bool = True) -> None:
        """Add the ankle offsets to ``ctrl`` (in place), from the IMU now (pitch only unless ``roll``)."""
        kp_p, kd_p, kp_r, kd_r = self.k
        pitch, r = self.est.pitch_roll()
        wx, wy, _ = self.est.rate
        ctrl[self.pitch_idx] += kp_p * (pitch - self.ref[0]) + kd_p * wy
        if roll:
            ctrl[self.roll_idx] += kp_r * (r - self.ref[1]) + kd_r * wx
