"""The robot's own pose estimate, from what a NAO has: joint encoders, the torso IMU and the foot FSRs.

- **IMU orientation** (every tick, 100 Hz like the NAO's DCM cycle): the
  gyro's rate is integrated into the torso's orientation; the accelerometer
  pulls roll and pitch towards its gravity direction (a complementary filter
  with ``tilt_time_constant_s``: the walk's sway accelerations average out,
  the gyro's drift in tilt does not build up). Yaw is the gyro's alone.
- **Support phase** (every tick): the four FSRs of each foot sum to its
  load; the support foot changes when the other foot carries
  ``support_share`` of the load (both feet are then on the floor).
- **Leg odometry** (at each support change, and when the pose is asked
  for): the support foot is assumed not to slip. Forward kinematics of the
  measured joint angles (placo/pinocchio on the same URDF as the IK) give
  both soles in the torso frame; rotated into the world by the IMU's
  orientation, the new support sole is placed from the old one. The robot
  frame is between the soles, mean sole yaw (NAOqi's FRAME_ROBOT).

What it cannot see: a support foot sliding (translation) — that is the
estimator's drift; a foot turning on the floor is seen by the gyro.
Sensor imperfections are modelled with ``EstimatorParams`` (encoder
quantisation, gyro noise and residual bias); MuJoCo's own sensors are exact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import placo

from teleolearn.sim.walk.engine import POSTURE, URDF, mid_frame, planar, to_planar
from teleolearn.sim.world import NaoWorld

LEG_JOINTS = [f"{s}{j}" for s in "LR" for j in ("HipYawPitch", "HipRoll", "HipPitch", "KneePitch", "AnklePitch", "AnkleRoll")]
GRAVITY = 9.81


@dataclass
class EstimatorParams:
    dt: float = 0.01  # one update per control tick (the NAO's 10 ms DCM cycle)
    tilt_time_constant_s: float = 1.0  # accelerometer -> roll/pitch correction
    support_share: float = 0.6  # a foot becomes the support when it carries this share of the FSR load
    # Sensor imperfections (assumed, not measured on a robot): the NAO's joint encoders have
    # 12 bits per turn; the gyro's white noise per 100 Hz sample, and its bias left after the
    # at-rest calibration (drawn per robot at each reset).
    encoder_bits: int = 12
    gyro_noise_sd: float = 0.003  # rad/s
    gyro_bias_sd: float = 0.0005  # rad/s
    accel_noise_sd: float = 0.05  # m/s^2


def quat_to_matrix(q: tuple[float, float, float, float]) -> np.ndarray:
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quat(R: np.ndarray) -> tuple[float, float, float, float]:
    w = math.sqrt(max(0.0, 1.0 + R[0, 0] + R[1, 1] + R[2, 2])) / 2
    x = math.copysign(math.sqrt(max(0.0, 1.0 + R[0, 0] - R[1, 1] - R[2, 2])) / 2, R[2, 1] - R[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1.0 - R[0, 0] + R[1, 1] - R[2, 2])) / 2, R[0, 2] - R[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1.0 - R[0, 0] - R[1, 1] + R[2, 2])) / 2, R[1, 0] - R[0, 1])
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return (w / n, x / n, y / n, z / n)


def rotz(th: float) -> np.ndarray:
    c, s = math.cos(th), math.sin(th)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class PoseEstimator:
    def __init__(self, world: NaoWorld, params: EstimatorParams | None = None, seed: int = 0):
        self.world = world
        self.p = params or EstimatorParams()
        self.rng = np.random.default_rng(seed)
        m = world.model
        adr = lambda name: int(m.sensor_adr[m.sensor(name).id])  # noqa: E731
        self.gyro = adr("gyro")
        self.accel = adr("accelerometer")
        fsr = [[adr(f"{s}Fsr{c}") for c in ("FL", "FR", "RL", "RR")] for s in "LR"]
        assert all(f == list(range(f[0], f[0] + 4)) for f in fsr)  # contiguous: read as slices
        self.fsr = [(f[0], f[0] + 4) for f in fsr]
        # where each foot's four FSRs sit in its sole frame (the NAO's spec: the model's sites), (2, 4, 4)
        # homogeneous, in ``fsr`` order
        soles = [m.site(f"{s}_sole").id for s in "lr"]
        self.fsr_at = np.array([[[*(m.site_pos[m.site(f"{s}Fsr{c}").id] - m.site_pos[soles[k]])[:2], 0.0, 1.0]
                                 for c in ("FL", "FR", "RL", "RR")] for k, s in enumerate("LR")])
        self.enc = np.array([adr(f"{j}_pos") for j in LEG_JOINTS])
        self.resolution = 2 * math.pi / 2 ** self.p.encoder_bits
        self.kin = placo.RobotWrapper(str(URDF))
        for name, v in POSTURE.items():  # the arms as the walk holds them (the CoM: capture.py)
            self.kin.set_joint(name, v)
        self.kp = 1.0 / self.p.tilt_time_constant_s  # Mahony gain: tilt errors decay with ~tau
        self.q = (1.0, 0.0, 0.0, 0.0)  # world <- torso
        self.bias = (0.0, 0.0, 0.0)  # gyro bias (rad/s)
        self.rate = (0.0, 0.0, 0.0)
        self.accel_read = (0.0, 0.0, GRAVITY)  # the accelerometer's last sample (torso frame), as read
        self._block: list[list[float]] = []
        self._k = 0
        self.support = 0  # 0 left, 1 right
        self.p_support = np.zeros(3)  # the support sole's world position
        self.switches = 0

    # ------------------------------------------------------------ sensing
    def _soles_in_torso(self) -> tuple[np.ndarray, np.ndarray]:
        """Both soles in the torso frame, from the encoders (quantised)."""
        kin = self.kin
        for name, q in zip(LEG_JOINTS, self.measured_legs()):
            kin.set_joint(name, q)
        kin.update_kinematics()
        return kin.get_T_a_b("trunk", "left_foot"), kin.get_T_a_b("trunk", "right_foot")

    def measured_legs(self) -> list[float]:
        """The leg joints' angles as the encoders read them (quantised), in ``LEG_JOINTS`` order."""
        res = self.resolution  # Python floats: rounding numpy scalars was most of the legs' forward kinematics
        return [round(v / res) * res for v in self.world.data.sensordata[self.enc].tolist()]

    def loads(self) -> tuple[float, float]:
        """Each foot's load (N): the sum of its four FSRs."""
        sd = self.world.data.sensordata
        (l0, l1), (r0, r1) = self.fsr
        return sum(sd[l0:l1].tolist()), sum(sd[r0:r1].tolist())

    def _noise(self) -> list[float]:
        """Six sensor noise samples (gyro xyz, accelerometer xyz), drawn in blocks (a draw per tick is slow)."""
        if self._k >= len(self._block):
            sd = np.array([self.p.gyro_noise_sd] * 3 + [self.p.accel_noise_sd] * 3)
            self._block = (self.rng.standard_normal((1000, 6)) * sd).tolist()
            self._k = 0
        self._k += 1
        return self._block[self._k - 1]

    # ------------------------------------------------------------ state
    def reset(self, pose: tuple[float, float, float]) -> None:
        """The robot is told where it stands (both soles flat on the floor)."""
        TL, TR = self._soles_in_torso()
        R_wt = TL[:3, :3].T  # torso in the left sole's frame: left sole flat, yaw 0 for now
        yaw_mid = to_planar(mid_frame(self._flat(R_wt, TL, np.zeros(3)), self._flat(R_wt, TR, R_wt @ (TR[:3, 3] - TL[:3, 3]))))
        R_wt = rotz(pose[2] - yaw_mid[2]) @ R_wt
        self.q = matrix_to_quat(R_wt)
        self.support = 0
        self.p_support = np.zeros(3)
        x, y, _ = self.pose()
        self.p_support = np.array([pose[0] - x, pose[1] - y, 0.0])
        self.bias = tuple(self.rng.normal(0.0, self.p.gyro_bias_sd, 3).tolist()) if self.p.gyro_bias_sd > 0 else (0.0, 0.0, 0.0)
        self.rate = (0.0, 0.0, 0.0)  # put down at rest: no gyro sample yet (not the last one before a fall)
        self.switches = 0

    @staticmethod
    def _flat(R_wt: np.ndarray, T_tf: np.ndarray, p_w: np.ndarray) -> np.ndarray:
        R = R_wt @ T_tf[:3, :3]
        return planar(float(p_w[0]), float(p_w[1]), math.atan2(R[1, 0], R[0, 0]))

    def update(self) -> None:
        """One tick: integrate the IMU, follow the support foot."""
        self._integrate_imu()
        left, right = self.loads()
        total = left + right
        if total > 0.2 * GRAVITY:  # some weight on the feet (not flying, not lying)
            other = right if self.support == 0 else left
            if other > self.p.support_share * total:
                self._switch_support()

    def _integrate_imu(self) -> None:
        sd, dt = self.world.data.sensordata, self.p.dt
        gx, gy, gz = sd[self.gyro:self.gyro + 3].tolist()
        ax, ay, az = sd[self.accel:self.accel + 3].tolist()
        nz = self._noise()
        bx, by, bz = self.bias
        gx, gy, gz = gx + bx + nz[0], gy + by + nz[1], gz + bz + nz[2]
        self.rate = (gx, gy, gz)  # the gyro's sample, as the robot reads it
        ax, ay, az = ax + nz[3], ay + nz[4], az + nz[5]
        self.accel_read = (ax, ay, az)
        w, x, y, z = self.q
        n = math.sqrt(ax * ax + ay * ay + az * az)
        # trust the accelerometer only near 1 g and while the torso turns slowly (not while falling)
        if 0.8 * GRAVITY < n < 1.2 * GRAVITY and gx * gx + gy * gy < 1.0:
            ax, ay, az = ax / n, ay / n, az / n
            # the world's up in the torso frame, as the filter believes it
            vx, vy, vz = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
            k = self.kp
            gx += k * (ay * vz - az * vy)
            gy += k * (az * vx - ax * vz)
            gz += k * (ax * vy - ay * vx)
        h = dt / 2
        w, x, y, z = (w - h * (x * gx + y * gy + z * gz), x + h * (w * gx + y * gz - z * gy),
                      y + h * (w * gy - x * gz + z * gx), z + h * (w * gz + x * gy - y * gx))
        n = math.sqrt(w * w + x * x + y * y + z * z)
        self.q = (w / n, x / n, y / n, z / n)

    def _switch_support(self) -> None:
        T = self._soles_in_torso()
        R_wt = quat_to_matrix(self.q)
        new = 1 - self.support
        self.p_support = self.p_support + R_wt @ (T[new][:3, 3] - T[self.support][:3, 3])
        self.p_support[2] = 0.0  # the floor
        self.support = new
        self.switches += 1

    # ------------------------------------------------------------ estimates
    def soles(self) -> tuple[np.ndarray, np.ndarray]:
        """Both soles' planar poses in the world (4x4), as the robot believes."""
        T = self._soles_in_torso()
        R_wt = quat_to_matrix(self.q)
        base = T[self.support][:3, 3]
        return tuple(self._flat(R_wt, T[s], self.p_support + R_wt @ (T[s][:3, 3] - base)) for s in (0, 1))

    def pose(self) -> tuple[float, float, float]:
        """The robot frame (between the soles, mean sole yaw), as the robot believes."""
        return to_planar(mid_frame(*self.soles()))

    def pitch_roll(self) -> tuple[float, float]:
        """Torso pitch (forward positive) and roll (rad), from the IMU filter."""
        w, x, y, z = self.q
        return (math.asin(max(-1.0, min(1.0, -2 * (x * z - w * y)))),
                math.atan2(2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))

    def tilt(self) -> float:
        """Torso tilt from the vertical (rad), from the IMU filter."""
        w, x, y, _ = self.q
        return math.acos(max(-1.0, min(1.0, 1 - 2 * (x * x + y * y))))
