"""Capture steps: when a shove sends the DCM where the plan does not expect it, step to where it goes.

The robot's state as it senses it (``sense``): the CoM relative to the
support sole, from the joint encoders (forward kinematics) rotated by the
IMU's orientation, in the sole's ground frame G (origin under the ankle, x
along the sole, z up); its velocity from the gyro (a stiff robot pushed off
its plan tips as one body about the sole's edge) plus the CoM's velocity the
legs command relative to the sole; the DCM (divergent component of motion)
ξ = c + ċ/ω with ω = sqrt(g / z).

A recovery (``CaptureStep.run``) takes over from the walk: the legs are
commanded from a linear inverted pendulum started at the sensed state, whose
ZMP is chosen by DCM feedback and kept in the support polygon (the sole's
edge towards the DCM while one foot carries the robot, both soles' hull
after the step); the swing foot (the one in the air, or the unloaded one)
lands where the DCM will be at touch-down, within the leg's reach and never
across the other foot; the trunk keeps the tilt it had when the recovery
began, so the commanded body matches the tipped one and the support sole
comes back flat on the floor. Once the DCM is inside the feet it is brought
to rest over their middle; a step that could not catch it (reach) is
followed by another, by the foot whose step leaves the DCM inside the
feet. The walk then plans again from the new stance (``controller.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from teleolearn.sim.walk.engine import WalkEngine, planar
from teleolearn.sim.walk.estimator import LEG_JOINTS, PoseEstimator, quat_to_matrix
from teleolearn.sim.walk.params import WalkParams

GRAVITY = 9.81
# the sole (MJCF): 0.16 x 0.088 m, from 6 cm behind the ankle to 10 cm in front, in the sole frame
SOLE_X = (-0.06, 0.10)
SOLE_Y = 0.044


def rotz2(th: float) -> np.ndarray:
    c, s = math.cos(th), math.sin(th)
    return np.array([[c, -s], [s, c]])


def sole_corners(T: np.ndarray, margin: float) -> np.ndarray:
    """The sole's corners (4 x 2) in the frame ``T`` (a planar 4x4 sole pose) is given in."""
    x0, x1, y = SOLE_X[0] + margin, SOLE_X[1] - margin, SOLE_Y - margin
    local = np.array([[x0, -y], [x1, -y], [x1, y], [x0, y]])
    return local @ T[:2, :2].T + T[:2, 3]


def hull(points: np.ndarray) -> np.ndarray:
    """Convex hull (counter-clockwise) of 2-D points (monotone chain)."""
    pts = sorted(map(tuple, points))

    def half(seq):
        out: list[tuple[float, float]] = []
        for p in seq:
            while len(out) >= 2 and ((out[-1][0] - out[-2][0]) * (p[1] - out[-2][1])
                                     - (out[-1][1] - out[-2][1]) * (p[0] - out[-2][0])) <= 0:
                out.pop()
            out.append(p)
        return out[:-1]

    return np.array(half(pts) + half(reversed(pts)))


def clamp_to_polygon(p: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """The point of the convex polygon (counter-clockwise) nearest to ``p``."""
    n = len(poly)
    inside = all((poly[(i + 1) % n] - poly[i])[0] * (p - poly[i])[1]
                 - (poly[(i + 1) % n] - poly[i])[1] * (p - poly[i])[0] >= 0 for i in range(n))
    if inside:
        return p
    best, dist = p, math.inf
    for i in range(n):
        a, b = poly[i], poly[(i + 1) % n]
        ab = b - a
        t = max(0.0, min(1.0, float((p - a) @ ab / (ab @ ab))))
        q = a + t * ab
        d = float((p - q) @ (p - q))
        if d < dist:
            best, dist = q, d
    return best


@dataclass
class Sensed:
    """The robot as it senses itself, in the support sole's ground frame G (origin at the sole frame,
    z up, x along the sole's heading)."""
    com: np.ndarray  # (3,) the CoM
    vel: np.ndarray  # (3,) its velocity
    soles: tuple[np.ndarray, np.ndarray]  # both soles' 4x4 poses (tilted as they are)
    trunk: np.ndarray  # 4x4: the torso's pose
    omega: float
    legs: np.ndarray  # (3,) the CoM from the support sole in the torso frame (the joints' part of the motion)

    @property
    def dcm(self) -> np.ndarray:
        return self.com[:2] + self.vel[:2] / self.omega

    def floor_z(self, support: int) -> float:
        """The floor's height: the support sole's lowest corner."""
        T = self.soles[support]
        x0, x1, y = SOLE_X[0], SOLE_X[1], SOLE_Y
        return min(float((T @ np.array([x, yy, 0.0, 1.0]))[2]) for x in (x0, x1) for yy in (-y, y))


def sense(est: PoseEstimator, support: int, v_legs: np.ndarray | None = None, prev: "Sensed | None" = None,
          dt: float = 0.0) -> Sensed:
    """The CoM, its velocity, the soles and the torso in the support sole's ground frame, from the
    encoders and the IMU. The CoM's velocity is the torso's rotation (gyro) carrying it plus the joints'
    motion moving it relative to the sole: from ``prev`` (sensed ``dt`` earlier on the same support) by
    the encoders, else ``v_legs`` (G axes: what the legs were commanded)."""
    T = est._soles_in_torso()
    com_t = est.kin.com_world()  # the estimator's kinematic model is rooted at the trunk
    R_wt = quat_to_matrix(est.q)
    Rs = R_wt @ T[support][:3, :3]
    yaw = math.atan2(Rs[1, 0], Rs[0, 0])
    c, s = math.cos(-yaw), math.sin(-yaw)
    R_gt = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ R_wt
    T_gt = np.eye(4)
    T_gt[:3, :3] = R_gt
    T_gt[:3, 3] = -R_gt @ T[support][:3, 3]
    legs = com_t - T[support][:3, 3]
    rel = R_gt @ legs
    if prev is not None and dt > 0:
        v_legs = R_gt @ (legs - prev.legs) / dt
    vel = np.cross(R_gt @ np.array(est.rate), rel) + (v_legs if v_legs is not None else 0.0)
    soles = (T_gt @ T[0], T_gt @ T[1])
    return Sensed(rel, vel, soles, T_gt, math.sqrt(GRAVITY / max(0.15, float(rel[2]))), legs)


def level(T: np.ndarray, z: float = 0.0) -> np.ndarray:
    """A sole pose put flat at height ``z``, its heading and position kept."""
    out = planar(float(T[0, 3]), float(T[1, 3]), math.atan2(T[1, 0], T[0, 0]))
    out[2, 3] = z
    return out


def lipm(c: np.ndarray, cd: np.ndarray, p: np.ndarray, omega: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The linear inverted pendulum over ``dt`` with its ZMP held at ``p``."""
    ch, sh = math.cosh(omega * dt), math.sinh(omega * dt)
    return p + (c - p) * ch + cd * (sh / omega), (c - p) * (omega * sh) + cd * ch


class CaptureStep:
    """One recovery: steps that catch the DCM, then the CoM brought to rest over the feet (see the module)."""

    def __init__(self, engine: WalkEngine, estimator: PoseEstimator, p: WalkParams):
        self.engine, self.est, self.p = engine, estimator, p
        self.steps = 0
        self.phase = ""
        self.last: Sensed | None = None

    def _sense(self) -> Sensed:
        """Sensed now; the joints' share of the CoM's velocity from the last sample on this support. Sensed
        again in the same period (a touch-down, another step, a first step by the other foot), it is this
        period's sample, from the support now: a second sample would read the joints' motion as none."""
        old = self.last
        if old is not None and self.t == self.last_t:
            if self.last_support == self.support:
                return old
            T = old.soles[self.support]  # in the last sample's frame: its heading turns one frame into the other
            R = np.eye(3)
            R[:2, :2] = rotz2(-math.atan2(T[1, 0], T[0, 0]))
            s = sense(self.est, self.support, np.zeros(3))
            s.vel = R @ old.vel
        else:
            prev = old if old is not None and self.last_support == self.support else None
            s = sense(self.est, self.support, np.zeros(3), prev, self.t - self.last_t)
        self.last, self.last_support, self.last_t = s, self.support, self.t
        return s

    # ------------------------------------------------------------ start
    def begin(self, support: int, v_legs_plan: np.ndarray) -> None:
        """Take over now; ``support``: the sole carrying the robot (0 left, 1 right, the estimator's);
        ``v_legs_plan``: the CoM velocity the legs were commanded, in the plan frame."""
        e = self.engine
        self.support = support
        R = e.feet()[support][:3, :3].T
        s = sense(self.est, support, R @ v_legs_plan)
        self.t, self.steps = 0.0, 0
        self.last, self.last_support, self.last_t = s, support, 0.0
        airborne = s.soles[1 - support][2, 3] - s.floor_z(support) > self.p.capture_airborne_m
        swing = 1 - support if airborne else self._capturing_foot(s)
        self.support = 1 - swing
        if not airborne and swing == support:
            s = self._sense()
        self._start_step(s, swing, airborne)

    def _stepping_foot(self, s: Sensed) -> int:
        """From both feet: the one on the side the DCM moves towards, else the one farther from it."""
        xi = s.dcm
        f = [T[:2, 3] for T in s.soles]
        mid = (f[0] + f[1]) / 2
        th = sum(math.atan2(T[1, 0], T[0, 0]) for T in s.soles) / 2
        left_dir = np.array([-math.sin(th), math.cos(th)])  # the feet's lateral axis, not the line between them
        lat = float((xi - mid) @ left_dir)
        if abs(lat) > self.p.capture_lateral_m:
            return 0 if lat > 0 else 1
        return 0 if np.linalg.norm(xi - f[0]) > np.linalg.norm(xi - f[1]) else 1

    def _start_step(self, s: Sensed, swing: int, airborne: bool) -> None:
        """The ``swing`` foot steps: the legs are held from now as the IK has them, the swing foot
        placed relative to the torso as it really stands (``_swing``)."""
        e = self.engine
        self.swing, self.support, self.phase = swing, 1 - swing, "swing"
        self.T_step = self.p.capture_airborne_s if airborne else self.p.capture_step_s
        self.t_step0 = self.t
        self.start = s.soles[swing].copy()
        self.start[2, 3] -= s.floor_z(self.support)
        self.target = self._target(s)
        self.ik_support_g = level(s.soles[self.support])[:3, 3]
        self.ik_trunk = e.robot.get_T_world_frame("trunk").copy()
        self.ik_support = self._ik_foot(self.support)
        self.steps += 1

    def _ik_foot(self, side: int) -> np.ndarray:
        r = self.engine.robot
        return (r.get_T_world_left() if side == 0 else r.get_T_world_right()).copy()

    def _target(self, s: Sensed) -> np.ndarray:
        """Where the swing foot lands (G, level): the sole's middle where the DCM will be at touch-down,
        within the leg's reach, on its own side of the support foot."""
        return self._landing(s, self.swing, max(0.02, self.T_step - (self.t - self.t_step0)))[0]

    def _landing(self, s: Sensed, swing: int, rest: float) -> tuple[np.ndarray, np.ndarray]:
        """(where the ``swing`` foot lands, where the DCM is then) for a touch-down ``rest`` s from now, the
        other foot carrying the robot with its centre of pressure at its sole's edge towards the DCM."""
        p = self.p
        T_s = level(s.soles[1 - swing])
        xi = s.dcm
        zmp = clamp_to_polygon(xi, sole_corners(T_s, p.capture_zmp_margin))
        xi_T = zmp + (xi - zmp) * math.exp(s.omega * rest)
        r = rotz2(-math.atan2(T_s[1, 0], T_s[0, 0])) @ (xi_T - T_s[:2, 3])  # in the support sole's frame
        side = 1.0 if swing == 0 else -1.0
        ax = min(p.capture_reach_forward_m, max(-p.capture_reach_backward_m, float(r[0]) - sum(SOLE_X) / 2))
        ay = side * min(p.capture_width_max_m, max(p.capture_width_min_m, side * float(r[1])))
        return T_s @ planar(ax, ay, 0.0), xi_T

    def _capturing_foot(self, s: Sensed) -> int:
        """From both feet on the floor: the foot whose step leaves the DCM, at touch-down, nearest the feet (the
        other one may be unable to reach where it goes: across the stepping foot, or beyond its reach); if
        both catch it, ``_stepping_foot``'s choice."""
        miss = []
        for swing in (0, 1):
            target, xi_T = self._landing(s, swing, self.p.capture_step_s)
            feet = hull(np.vstack([sole_corners(level(s.soles[1 - swing]), 0.0), sole_corners(target, 0.0)]))
            miss.append(float(np.linalg.norm(clamp_to_polygon(xi_T, feet) - xi_T)))
        if max(miss) < 1e-4:
            return self._stepping_foot(s)
        return int(np.argmin(miss))

    # ------------------------------------------------------------ every control period
    def control(self) -> bool:
        """One control period of the recovery (the legs' IK solved); False once the robot stands at
        rest over its feet (or the recovery has run its time)."""
        self.t += self.p.control_dt
        if self.phase == "swing":
            self._swing()
            return True
        if self.phase == "settle":
            return self._settle()
        return self._tidy()

    def _swing(self) -> None:
        """The swing foot towards its target relative to the torso as sensed now; the rest held."""
        s = self._sense()
        tau = min(1.0, (self.t - self.t_step0) / self.T_step)
        if tau < self.p.capture_retarget_until:
            # the landing spot follows the DCM, but never back towards the support foot
            new = self._target(s)
            d = self.target[:2, 3] - self.ik_support_g[:2]
            if float((new[:2, 3] - self.target[:2, 3]) @ d) > 0:
                self.target = new
        sm = tau * tau * (3 - 2 * tau)
        a, b = self.start, self.target
        th_a, th_b = math.atan2(a[1, 0], a[0, 0]), math.atan2(b[1, 0], b[0, 0])
        xy = a[:2, 3] + (b[:2, 3] - a[:2, 3]) * sm
        foot = planar(float(xy[0]), float(xy[1]), th_a + (th_b - th_a) * sm)
        foot[2, 3] = s.floor_z(self.support) + (1 - tau) * a[2, 3] + self.p.capture_foot_height_m * math.sin(math.pi * tau)
        ik_foot = self.ik_trunk @ np.linalg.inv(s.trunk) @ foot
        feet = [None, None]
        feet[self.support], feet[self.swing] = self.ik_support, ik_foot
        self.engine.track_trunk(feet[0], feet[1], self.ik_trunk)
        # down: at the planned time, or once the FSRs feel the floor in the swing's second half (a body tipped
        # towards the landing side meets the floor early, and the swing's arc would lift the loaded foot again)
        if tau >= 1.0 or (tau >= self.p.capture_touch_tau and self.est.loads()[self.swing] > self.p.capture_touch_n):
            self._landed()

    def _landed(self) -> None:
        """The foot is down: the IK takes the body as sensed and settles it (``_settle``: a DCM outside
        both feet from the next period on takes another step)."""
        s = self._sense()
        self._sync(s)
        z = s.floor_z(self.support)
        self.feet = [level(T, 0.0) for T in s.soles]
        self.com_z = float(s.com[2]) - z
        self.c, self.cd, self.omega = s.com[:2].copy(), s.vel[:2].copy(), s.omega
        self.R0 = s.trunk[:3, :3]
        self.phase, self.t_settle, self.goal = "settle", 0.0, None

    def _outside(self, s: Sensed) -> bool:
        """The sensed DCM is not well inside both soles (``capture_inside_m``): it cannot be stopped there."""
        poly = hull(np.vstack([sole_corners(level(T), self.p.capture_inside_m) for T in s.soles]))
        return float(np.linalg.norm(clamp_to_polygon(s.dcm, poly) - s.dcm)) > 1e-4

    def _step_again(self, s: Sensed) -> None:
        """Another step, by the foot whose step catches the DCM (``_capturing_foot``)."""
        self.support = 1 - self._capturing_foot(s)
        s = self._sense()
        self._sync(s)
        self._start_step(s, 1 - self.support, False)

    def _sync(self, s: Sensed) -> None:
        """The IK's robot is put where the real one is: its joints from the encoders, the support sole
        at its sensed pose in G (the IK's frame from now on)."""
        e = self.engine
        for name, q in zip(LEG_JOINTS, self.est.measured_legs()):
            e.robot.set_joint(name, q)
        z = s.floor_z(self.support)
        T = s.soles[self.support].copy()
        T[2, 3] -= z
        e.robot.set_T_world_frame("left_foot" if self.support == 0 else "right_foot", T)
        e.robot.update_kinematics()

    def _settle(self) -> bool:
        """The CoM brought to rest over the feet (the pendulum's ZMP leads its DCM there); then, from an
        odd stance, a quasi-static step puts the feet back side by side (``_tidy``)."""
        p, dt = self.p, self.p.control_dt
        self.t_settle += dt
        s = self._sense()
        if self._outside(s) and self.steps < p.capture_max_steps:  # checked from the period after touch-down
            self._step_again(s)
            return True
        xi = self.c + self.cd / self.omega
        poly = hull(np.vstack([sole_corners(f, p.capture_zmp_margin) for f in self.feet]))
        if self.goal is None:  # the CoM comes to rest where the DCM is, kept well inside the feet
            inner = hull(np.vstack([sole_corners(f, p.capture_settle_inside_m) for f in self.feet]))
            self.goal = clamp_to_polygon(xi, inner)
        goal = self.goal
        zmp = clamp_to_polygon(xi + p.capture_dcm_gain * (xi - goal), poly)
        self.c, self.cd = lipm(self.c, self.cd, zmp, self.omega, dt)
        k = max(0.0, 1.0 - self.t_settle / p.capture_settle_s)
        k = 0.5 * (1 + math.cos(math.pi * (1 - k)))
        com = np.array([self.c[0], self.c[1], self.com_z + (p.com_height - self.com_z) * (1 - k)])
        self.R_settled = tilt_scaled(self.R0, k)
        self.engine.track(self.feet[0], self.feet[1], com, self.R_settled)
        rested = np.linalg.norm(xi - goal) < 0.01 and np.linalg.norm(self.cd) < 0.05
        if (self.t_settle > p.capture_settle_s and rested) or self.t_settle > p.capture_settle_max_s:
            self.com = com
            self.plan_tidy()
        return True

    # ------------------------------------------------------------ back to the stand's stance
    def plan_tidy(self) -> None:
        """Moves to the stand's stance, quasi-statically: the CoM over the foot that stays, the other
        foot beside it, the CoM back to the middle (each a half-cosine); none if the feet are there."""
        p = self.p
        near = int(np.argmin([np.linalg.norm(f[:2, 3] - self.com[:2]) for f in self.feet]))
        other = 1 - near
        side = 1.0 if other == 0 else -1.0
        target = self.feet[near] @ planar(0.0, side * p.feet_spacing, 0.0)
        d = np.linalg.inv(self.feet[near]) @ self.feet[other]
        th = math.atan2(d[1, 0], d[0, 0])
        if abs(d[0, 3]) < p.capture_tidy_m and abs(d[1, 3] - side * p.feet_spacing) < p.capture_tidy_m and abs(th) < 0.05:
            self.moves = []
        else:
            # over the staying sole's middle, 1 cm towards the foot that moves (1 cm away from it, as it was, put
            # the CoM nearer the outer edge: a robot leaning out after a wide step tipped over it)
            over = self.feet[near][:3, 3] + self.feet[near][:3, :3] @ np.array([sum(SOLE_X) / 2, side * 0.01, 0.0])
            mid = (self.feet[near][:3, 3] + target[:3, 3]) / 2  # over the ankles, as the stand has it
            over[2] = mid[2] = p.com_height
            s = p.capture_tidy_s
            self.moves = [("com", over, s), ("foot", (other, target), s), ("com", mid, s)]
        self.phase, self.t_move = "tidy", 0.0
        self.from_com, self.from_foot = self.com.copy(), None

    def _tidy(self) -> bool:
        if not self.moves:
            return False
        kind, what, dur = self.moves[0]
        self.t_move += self.p.control_dt
        tau = min(1.0, self.t_move / dur)
        sm = 0.5 * (1 - math.cos(math.pi * tau))
        if kind == "com":
            self.com = self.from_com + (what - self.from_com) * sm
        else:
            side, target = what
            if self.from_foot is None:
                self.from_foot = self.feet[side].copy()
            a = self.from_foot
            xy = a[:2, 3] + (target[:2, 3] - a[:2, 3]) * sm
            th_a, th_b = math.atan2(a[1, 0], a[0, 0]), math.atan2(target[1, 0], target[0, 0])
            foot = planar(float(xy[0]), float(xy[1]), th_a + (th_b - th_a) * sm)
            foot[2, 3] = self.p.capture_foot_height_m * math.sin(math.pi * tau)
            self.feet[side] = foot
        R = tilt_scaled(self.R_settled, 0.0)
        self.engine.track(self.feet[0], self.feet[1], self.com, R)
        if tau >= 1.0:
            self.moves.pop(0)
            self.t_move, self.from_com, self.from_foot = 0.0, self.com.copy(), None
        return True


def tilt_scaled(R: np.ndarray, k: float) -> np.ndarray:
    """``R`` with its tilt from the vertical scaled by ``k`` (its heading kept)."""
    z = R[:, 2]
    axis = np.cross([0.0, 0.0, 1.0], z)
    n = float(np.linalg.norm(axis))
    if n < 1e-9:
        return R
    ang = math.atan2(n, float(z[2]))
    axis = axis / n

    def rot(a: float) -> np.ndarray:
        K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        return np.eye(3) + math.sin(a) * K + (1 - math.cos(a)) * K @ K

    return rot(ang * k - ang) @ R


class DcmMonitor:
    """While walking: how far a shove has sent the DCM, judged from the IMU alone (cheap enough for
    every control period): a stiff robot pushed off its plan tips as one body, so its DCM moves by
    about com_height * tilt + com_height / omega * tilt rate (the gyro's, low-passed)."""

    def __init__(self, estimator: PoseEstimator, p: WalkParams):
        self.est, self.p = estimator, p
        self.h, self.omega = p.com_height, math.sqrt(GRAVITY / p.com_height)
        self.reset()

    def reset(self) -> None:
        self.ref = self.est.pitch_roll()
        self.rate = (0.0, 0.0)

    def departure(self) -> float:
        """The DCM's departure in units of the trigger: beyond 1, a capture step is due (the forward part
        against ``capture_trigger_m``, the sideways part against ``capture_trigger_lateral_m``: the walk
        itself sways less sideways)."""
        p, a = self.p, self.p.capture_rate_alpha
        pitch, roll = self.est.pitch_roll()
        wx, wy, _ = self.est.rate
        self.rate = ((1 - a) * self.rate[0] + a * wy, (1 - a) * self.rate[1] + a * wx)
        k = self.h / self.omega
        fwd = self.h * (pitch - self.ref[0]) + k * self.rate[0]
        side = self.h * (roll - self.ref[1]) + k * self.rate[1]
        return math.hypot(fwd / p.capture_trigger_m, side / p.capture_trigger_lateral_m)


class PushObserver:
    """While walking: a push forwards read from the accelerometer. Over its centre of pressure p, a body
    accelerates by omega^2 (c - p) horizontally (the inverted pendulum: the floor's push alone); what the torso's
    accelerometer reads beyond that, forwards, for ``capture_push_periods`` control periods in a row, is an
    outside force. It sees a 20 N shove forwards within 40-60 ms, where the DCM's departure (``DcmMonitor``)
    took up to 0.3 s: the walk sways forwards by as much as the shove moves the DCM then. Only forwards: the walk
    itself leaves up to 5 m/s^2 unexplained sideways (walking sideways, against the walk), which a 20 N shove
    to the side does not reach, and a shove backwards the ankles take first. The legs' forward kinematics
    every other control period: 24 us a period."""

    def __init__(self, estimator: PoseEstimator, p: WalkParams):
        self.est, self.p = estimator, p
        self.fsr_at = [estimator.fsr_at[k][:, :2].tolist() for k in (0, 1)]  # each foot's FSRs in its sole frame
        self.reset()

    def reset(self) -> None:
        self.r = 0.0  # the unexplained acceleration forwards, low-passed
        self.levels: list[float] = []
        self.periods = 0

    def push(self) -> float:
        """The unexplained acceleration forwards in units of ``capture_push_m_s2`` (low-passed), the least of the
        last ``capture_push_periods``: beyond 1, a capture step is due."""
        est = self.est
        # the legs' forward kinematics (the encoders') every other period: the soles and the CoM in the torso
        # frame move at the walk's speed, a few mm per period (0.1 m/s^2 here), and it costs half the observer.
        # In floats, not numpy: on 3-vectors numpy's overhead is most of the cost, and this runs every period.
        if self.periods % 2 == 0:
            T = est._soles_in_torso()
            self.feet = [(T[k][:3, :3].tolist(), T[k][:3, 3].tolist(), self.fsr_at[k]) for k in (0, 1)]
            self.com = est.kin.com_world().tolist()
        self.periods += 1
        sd = est.world.data.sensordata
        cop, total = [0.0, 0.0, 0.0], 0.0
        for (R_f, t_f, at), (i0, i1) in zip(self.feet, est.fsr):
            f = sd[i0:i1].tolist()
            w = f[0] + f[1] + f[2] + f[3]
            if w <= 0.0:
                continue
            x = sum(fi * a[0] for fi, a in zip(f, at))
            y = sum(fi * a[1] for fi, a in zip(f, at))
            for i in range(3):  # w times the foot's centre of pressure, in the torso frame
                cop[i] += R_f[i][0] * x + R_f[i][1] * y + t_f[i] * w
            total += w
        if total < 1.0:  # in the air: no floor to read a push against
            return 0.0
        d = [c - p / total for c, p in zip(self.com, cop)]
        R = quat_to_matrix(est.q).tolist()
        a = est.accel_read
        dw = [R[i][0] * d[0] + R[i][1] * d[1] + R[i][2] * d[2] for i in range(3)]
        k = GRAVITY / max(0.15, dw[2])
        heading = math.atan2(R[1][0], R[0][0])
        ch, sh = math.cos(heading), math.sin(heading)
        # forwards: the accelerometer (world axes) less the pendulum's omega^2 (c - p)
        fwd = sum((ch * R[0][j] + sh * R[1][j]) * a[j] for j in range(3)) - k * (ch * dw[0] + sh * dw[1])
        self.r = 0.5 * self.r + 0.5 * fwd
        self.levels = (self.levels + [self.r / self.p.capture_push_m_s2])[-self.p.capture_push_periods:]
        return min(self.levels) if len(self.levels) == self.p.capture_push_periods else 0.0


def distance_to_edge(poly: np.ndarray, p: np.ndarray, u: np.ndarray) -> float:
    """How far from ``p`` along the unit vector ``u`` the boundary of the convex polygon (counter-clockwise)
    is; 0 if ``p`` is not inside."""
    n, best = len(poly), math.inf
    for i in range(n):
        a, e = poly[i], poly[(i + 1) % n] - poly[i]
        if e[0] * (p - a)[1] - e[1] * (p - a)[0] < 0:
            return 0.0  # outside this edge
        det = u[1] * e[0] - u[0] * e[1]
        if abs(det) > 1e-12:
            w = a - p
            t, s = (w[1] * e[0] - w[0] * e[1]) / det, (u[0] * w[1] - u[1] * w[0]) / det
            if t >= 0 and 0 <= s <= 1:
                best = min(best, t)
    return 0.0 if math.isinf(best) else best


def held_without_a_step_n(dcm: np.ndarray, soles: np.ndarray, heading: np.ndarray, mass: float,
                          com_height: float, push_height: float, seconds: float) -> float:
    """The largest horizontal push (N) at ``push_height`` held for ``seconds`` along ``heading`` (a unit
    vector) that the soles on the floor (their hull ``soles``) can take without a step: the linear inverted
    pendulum with its centre of pressure at the soles' edge and no change of angular momentum.

    Moments about the centre of pressure p: m g (x - p) - m h x'' + F h_F = 0, so the DCM's distance past p,
    e = xi - p, grows as e' = w (e + a) with a = F h_F / (m g) and w = sqrt(g / h); from e0 < 0 it is back
    inside the soles after the push (e <= 0: the ankles bring it to rest) while
    a <= -e0 e^{wT} / (e^{wT} - 1). Swinging the arms or the trunk adds a little (angular momentum); a step
    adds only where a foot can go."""
    w = math.sqrt(GRAVITY / com_height)
    k = math.exp(w * seconds) / math.expm1(w * seconds)
    return mass * GRAVITY * distance_to_edge(soles, dcm, heading) * k / push_height
