"""moveTo(x, y, theta) on the MuJoCo NAO: the walk engine's joint targets, closed on the measured pose.

Per control period (20 ms): the engine advances and solves the leg IK; the
joint targets go to the position actuators, interpolated every 10 ms; physics
runs the substeps, and the robot's own pose estimate (``estimator.py``:
encoders, IMU, FSRs) follows every 10 ms. At each step (once per single
support, when the pattern generator can replan) the estimated robot frame
re-anchors the engine's plan frame on the odometry frame, and the remaining
footsteps are replanned so that the robot ends at its target there (slip it
cannot see stays uncorrected: that is a real walk's drift). ``feedback``
selects what closes the loop: ``"estimator"`` (the default, what a robot
has), ``"ground_truth"`` (MuJoCo's pose: an upper bound, for the bench) or
``"none"`` (open loop). After the walk the robot settles in its stand.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Callable, Literal

import numpy as np

from teleolearn.sim.walk.balance import AnkleBalance
from teleolearn.sim.walk.capture import (
    CaptureStep,
    DcmMonitor,
    PushObserver,
    clamp_to_polygon,
    hull,
    level,
    sense,
    sole_corners,
)
from teleolearn.sim.walk.engine import WalkEngine, planar, to_planar
from teleolearn.sim.walk.estimator import EstimatorParams, PoseEstimator
from teleolearn.sim.walk.getup import stall_torques
from teleolearn.sim.walk.params import WalkParams
from teleolearn.sim.world import NaoWorld
from teleolearn.task import apply_move, wrap_angle

OnPose = Callable[[tuple[float, float, float], float], None]
Feedback = Literal["estimator", "ground_truth", "none"]
FALL_CHECK_TICKS = 4  # look for a fall every 40 ms (the contact check costs as much as the estimator)


@dataclass
class WalkResult:
    duration: float  # sim seconds, settling included
    fell: bool
    steps: int
    replans: int
    target: tuple[float, float, float]  # the target in the frame of the feedback (odometry or world)
    halted: bool = False  # a halt was requested: the walk ended after the step in progress and stood


def planar_world(pose: tuple[float, float, float]) -> np.ndarray:
    return planar(*pose)


class MoveToController:
    def __init__(self, world: NaoWorld, engine: WalkEngine | None = None, params: WalkParams | None = None,
                 estimator: EstimatorParams | None = None, seed: int = 0, feedback: Feedback = "estimator"):
        self.world = world
        self.engine = engine or WalkEngine(params)
        self.p = self.engine.p
        self.substeps = max(1, round(self.p.actuator_dt / world.model.opt.timestep))
        self.interp = max(1, round(self.p.control_dt / self.p.actuator_dt))
        self.q_index = self.engine.offsets(world.actuator_joints)
        est = estimator or EstimatorParams()
        est.dt = self.substeps * world.model.opt.timestep
        self.estimator = PoseEstimator(world, est, seed)
        self.feedback: Feedback = feedback
        self.halt = threading.Event()  # set from another thread: stop after the step in progress
        self.balance = AnkleBalance(self.estimator, world.actuator_joints, self.p)
        self.capture = CaptureStep(self.engine, self.estimator, self.p)
        self.monitor = DcmMonitor(self.estimator, self.p)
        self.observer = PushObserver(self.estimator, self.p)
        self.recoveries = 0  # capture steps taken, over the controller's life (bench, tests)
        self.walk_forces = world.model.actuator_forcerange.copy()
        st = stall_torques(world.actuator_joints)
        self.stall_forces = np.stack([-st, st], axis=1)

    def targets(self) -> np.ndarray:
        return self.engine.robot.state.q[self.q_index]

    def hold_stand(self) -> None:
        """Reset the engine to its stand and send it (the robot is standing)."""
        self.engine.stand()
        self.world.data.ctrl[:] = self.targets()

    def sensed_pose(self) -> tuple[float, float, float]:
        """The robot frame the loop is closed on: the robot's estimate, or ground truth (bench only)."""
        return self.world.pose() if self.feedback == "ground_truth" else self.estimator.pose()

    def tick(self) -> None:
        """One actuator period of physics, then the robot's senses."""
        self.world.step(self.substeps)
        self.estimator.update()

    def stand_for(self, seconds: float, on_tick: Callable[[float], None] | None = None, capture: bool = True) -> bool:
        """Stand (the actuator targets held, the ankles balancing, capture steps if ``capture``) for a
        while; True if the robot fell. ``on_tick(t)`` is called every 10 ms with the time since the
        stand began (tests push there)."""
        ctrl = self.world.data.ctrl
        base = ctrl.copy()
        balance, engaged = self.balance.enabled, False
        if balance:
            self.balance.still()  # the tilt it stands at now (a slope, the walk's last lean) is its own
        n = max(1, round(seconds / (self.substeps * self.world.model.opt.timestep)))
        fell = False
        t0, recoveries = self.world.time, 0
        for i in range(n):
            if balance and (engaged or self.balance.disturbed()):
                engaged = True
                ctrl[:] = base
                if capture and recoveries < self.p.capture_max_recoveries and self._dcm_escapes():
                    recoveries += 1  # beyond what the ankles can hold: step
                    fell = self._recover(base, on_tick, t0)[0]
                    if fell or self.world.time - t0 >= seconds:
                        break
                    base, engaged = ctrl.copy(), False
                    self.balance.still()
                    continue
                self.balance.apply(ctrl, roll=capture)  # a reset's landing: pitch alone, as the walk was fitted
            if on_tick is not None:
                on_tick(i * self.substeps * self.world.model.opt.timestep)
            self.tick()
            if (i % FALL_CHECK_TICKS == 0 or i == n - 1) and self.world.fallen():
                fell = True
                break
        ctrl[:] = base
        return fell

    def _anchor(self) -> np.ndarray:
        """Sensed frame -> plan frame, from the robot frame (both feet on the floor)."""
        return self.engine.robot_frame() @ np.linalg.inv(planar(*self.sensed_pose()))

    def _bias(self, move) -> np.ndarray:
        # the last step's error is along the final heading, in proportion to the forward
        # (overshoot) or backward (undershoot) part of the move
        fwd = max(0.0, min(1.0, move[0] / 0.05))
        back = max(0.0, min(1.0, -move[0] / 0.05))
        b = (self.p.final_bias_m + self.p.final_bias_m_per_rad * abs(move[2])) * fwd + self.p.final_bias_back_m * back
        return planar(-b, self.p.final_bias_y_per_rad * move[2] * fwd, 0.0)

    def move_to(self, move, on_pose: OnPose | None = None, display_hz: float = 0.0,
                max_s: float = 15.0, on_tick: Callable[[float], None] | None = None) -> WalkResult:
        w, e = self.world, self.engine
        t0 = w.time
        target = apply_move(self.sensed_pose(), move)
        self.hold_stand()
        bias = self._bias(move)
        e.start(to_planar(planar(*move) @ bias))
        T_target = planar(*target) @ bias
        display_dt = 1.0 / display_hz if display_hz > 0 else math.inf
        next_display = display_dt
        fell = stepped = corrected = False
        halted: str = ""  # "", "after_step" (the walk was cut), "now" (before any step)
        replans = n_tick = recoveries = 0
        q_prev = self.targets()
        self.monitor.reset()
        self.observer.reset()
        while e.t < e.t_end and not fell:
            n_tick += 1
            e.tick()
            q_prev = self._actuate(q_prev, self.targets(), on_tick, t0)
            if self._shoved() and recoveries < self.p.capture_max_recoveries:
                recoveries += 1
                fell, q_prev = self._recover(q_prev, on_tick, t0)
                if fell or self.halt.is_set():
                    halted = "after_step" if not fell else halted
                    break
                # from the stance it caught itself in, walk on to the target
                if not self._walk_on(T_target):
                    break
                corrected = stepped = False
                self.monitor.reset()
                self.observer.reset()
                continue
            single = e.support_side() != "both"
            stepped |= single
            if self.halt.is_set() and not halted:
                halted = self._halt_walk(single, stepped)
                if halted == "now":
                    break
            if not single:
                corrected = False
            elif self.feedback != "none" and not corrected and e.can_retarget():
                # a foot has just lifted: the robot frame sensed as the double support ends
                # re-anchors the plan frame, and the remaining steps are corrected
                corrected = True
                replans += e.retarget(self._anchor() @ T_target)
            fell = n_tick % (FALL_CHECK_TICKS // self.interp) == 0 and w.fallen()
            el = w.time - t0
            if on_pose is not None and el >= next_display:
                next_display += display_dt
                on_pose(w.pose(), el)
            if el > max_s:
                break
        if halted == "now":
            fell = self._ease_to_stand(q_prev, 0.2)
        if not fell:
            fell = self.stand_for(self.p.settle_s)
        return WalkResult(duration=w.time - t0, fell=fell, steps=e.n_steps(), replans=replans, target=target,
                          halted=bool(halted))

    def _walk_on(self, T_target: np.ndarray) -> bool:
        """Plan the walk again from the stance a recovery ended in; False if placo cannot (it stands)."""
        try:
            self.engine.start(to_planar(np.linalg.inv(planar(*self.sensed_pose())) @ T_target))
            return True
        except RuntimeError:  # placo: "Failed to plan CoM trajectory"
            self.engine.trajectory = None
            return False

    def _dcm_escapes(self) -> bool:
        """Standing: the sensed DCM has come to the soles' edge (within ``-capture_standing_margin_m``)."""
        if self.p.capture_trigger_m <= 0:
            return False
        s = sense(self.estimator, self.estimator.support, np.zeros(3))
        poly = hull(np.vstack([sole_corners(level(T), -self.p.capture_standing_margin_m) for T in s.soles]))
        return float(np.linalg.norm(clamp_to_polygon(s.dcm, poly) - s.dcm)) > 1e-4

    def _shoved(self) -> bool:
        """The DCM has left the plan, or the robot is being pushed (from the IMU): a capture step is due."""
        p = self.p
        if p.capture_trigger_m <= 0:
            return False
        return self.monitor.departure() > 1.0 or (p.capture_push_m_s2 > 0 and self.observer.push() > 1.0)

    def _v_legs(self) -> np.ndarray:
        """The CoM velocity the legs are commanded now (plan frame): the walk's, or none standing."""
        e = self.engine
        if e.trajectory is None:
            return np.zeros(3)
        return np.asarray(e.trajectory.get_v_world_CoM(min(e.t, e.t_end)))

    def _recover(self, q_prev: np.ndarray, on_tick, t0: float) -> tuple[bool, np.ndarray]:
        """Capture steps until the robot stands at rest over its feet; (fell, the last joint targets)."""
        self.recoveries += 1
        m = self.world.model
        if self.p.capture_full_torque:  # a recovery is a burst at the motors' full current, as a get-up is
            m.actuator_forcerange[:] = self.stall_forces
        try:
            self.capture.begin(self.estimator.support, self._v_legs())
            arms = self._arm_strategy()
            n_tick = 0
            while self.capture.control():
                n_tick += 1
                q = self.targets()
                if arms and self.capture.phase != "tidy":  # stepping and settling; back at the side to tidy up
                    q = q.copy()
                    q[arms[0]] = arms[1]
                q_prev = self._actuate(q_prev, q, on_tick, t0)
                if n_tick % (FALL_CHECK_TICKS // self.interp) == 0 and self.world.fallen():
                    return True, q_prev
            # the feet side by side again: into the stand's joint angles, from which any walk starts
            fell = self._ease_to_stand(q_prev, self.p.capture_ease_s, on_tick, t0)
            return fell, self.targets()
        finally:
            m.actuator_forcerange[:] = self.walk_forces

    def _arm_strategy(self) -> tuple[list[int], list[float]] | None:
        """Tipping sideways (IMU: roll and its rate, as the DCM moves): the arm on the other side swings out,
        the one on the tipping side in; their mass moves against the fall and the swing turns the body back.
        (actuator indices, targets) while the recovery steps and settles, or None (forwards, backwards:
        swinging the arms there measured worse)."""
        if self.p.capture_arm_out_rad <= 0:
            return None
        pitch, roll = self.estimator.pitch_roll()
        wx, wy, _ = self.estimator.rate
        k = 1.0 / math.sqrt(9.81 / self.p.com_height)
        fwd, side = pitch + k * wy, roll + k * wx  # tipping forwards / to its right
        if abs(side) <= 0.5 * abs(fwd):
            return None
        out, inward = self.p.capture_arm_out_rad, self.p.capture_arm_in_rad
        targets = {"LShoulderRoll": out, "RShoulderRoll": inward} if side > 0 else {"RShoulderRoll": -out, "LShoulderRoll": -inward}
        j = self.world.actuator_joints
        return [j.index(n) for n in targets], list(targets.values())

    def _actuate(self, q_prev: np.ndarray, q_new: np.ndarray, on_tick, t0: float) -> np.ndarray:
        """One control period: the IK's targets, linearly interpolated over the actuator ticks."""
        ctrl, k = self.world.data.ctrl, self.interp
        for j in range(1, k + 1):
            ctrl[:] = q_prev + (q_new - q_prev) * (j / k) if k > 1 else q_new
            if on_tick is not None:
                on_tick(self.world.time - t0)
            self.tick()
        return q_new

    def _halt_walk(self, single: bool, stepped: bool) -> str:
        """A halt was asked for: stop after the step in progress ("after_step"), at once if no
        step has begun yet ("now"), or "" to try again at the next tick (between steps, or
        when the CoM could not be replanned at this instant)."""
        if not stepped:
            return "now"
        if single and self.engine.stop_after_step():
            return "after_step"
        return ""

    def _ease_to_stand(self, q_from: np.ndarray, seconds: float, on_tick=None, t0: float = 0.0) -> bool:
        """Back to the stand from the weight shift before the first step (or a recovery's last pose);
        True if the robot fell."""
        self.engine.stand()
        q_stand = self.targets()
        n = max(1, round(seconds / self.p.actuator_dt))
        for i in range(1, n + 1):
            self.world.data.ctrl[:] = q_from + (q_stand - q_from) * (i / n)
            if on_tick is not None:
                on_tick(self.world.time - t0)
            self.tick()
        return self.world.fallen()


def pose_error(reached, target) -> tuple[float, float]:
    return math.hypot(reached[0] - target[0], reached[1] - target[1]), wrap_angle(reached[2] - target[2])
