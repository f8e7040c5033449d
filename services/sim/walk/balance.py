"""IMU balance feedback: the torso's angular velocity (gyro, low-pass filtered) bends the ankles against it.

An ankle strategy on top of the pattern generator's plan: a torso pitching
forward (positive gyro y) pitches the ankles to push the toes down, a roll
to one side rolls the ankles against it. Gains are in rad of ankle offset per
rad/s of torso rate; ``WalkParams.gyro_*`` (0 disables).
"""

from __future__ import annotations

import numpy as np

from teleolearn.sim.world import NaoWorld


class GyroBalance:
    def __init__(self, world: NaoWorld, k_pitch: float, k_roll: float, cutoff_hz: float = 10.0,
                 kp_pitch: float = 0.0, kp_roll: float = 0.0):
        self.world = world
        names = world.actuator_joints
        self.pitch = np.array([names.index(n) for n in ("LAnklePitch", "RAnklePitch")])
        self.roll = np.array([names.index(n) for n in ("LAnkleRoll", "RAnkleRoll")])
        self.k_pitch, self.k_roll = k_pitch, k_roll
        self.kp_pitch, self.kp_roll = kp_pitch, kp_roll  # per rad of torso tilt (pitch, roll)
        self.adr = world.model.sensor_adr[world.model.sensor("gyro").id]
        self.alpha = 1.0
        self.cutoff = cutoff_hz
        self.rate = np.zeros(3)

    @property
    def enabled(self) -> bool:
        return any(k != 0.0 for k in (self.k_pitch, self.k_roll, self.kp_pitch, self.kp_roll))

    def reset(self) -> None:
        self.rate[:] = 0.0

    def apply(self, ctrl: np.ndarray, dt: float) -> None:
        """Add the ankle offsets to ``ctrl`` (in place), from the gyro now."""
        a = min(1.0, 2 * np.pi * self.cutoff * dt)
        self.rate += a * (self.world.data.sensordata[self.adr:self.adr + 3] - self.rate)
        R = self.world.data.xmat[self.world.torso]
        pitch, roll = float(np.arcsin(np.clip(-R[6], -1, 1))), float(np.arctan2(R[7], R[8]))
        ctrl[self.pitch] += self.k_pitch * self.rate[1] + self.kp_pitch * pitch
        ctrl[self.roll] += self.k_roll * self.rate[0] + self.kp_roll * roll
