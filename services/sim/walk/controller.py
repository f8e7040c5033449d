"""moveTo(x, y, theta) on the MuJoCo NAO: the walk engine's joint targets, closed on the measured pose.

Per control period (10 ms): the engine advances and solves the leg IK; the
joint targets go to the position actuators; physics runs the substeps. At
each step (once per single support, when the pattern generator can replan)
the measured support foot (MuJoCo ground truth) re-anchors the engine's
plan frame on the world, and the remaining footsteps are replanned so that
the robot ends at the world target (slip and compliant tracking are corrected
on the next steps). After the walk the robot settles in its stand.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from teleolearn.sim.walk.balance import GyroBalance
from teleolearn.sim.walk.engine import WalkEngine, planar, to_planar
from teleolearn.sim.walk.params import WalkParams
from teleolearn.sim.world import NaoWorld
from teleolearn.task import apply_move, wrap_angle

OnPose = Callable[[tuple[float, float, float], float], None]


@dataclass
class WalkResult:
    duration: float  # sim seconds, settling included
    fell: bool
    steps: int
    replans: int
    target: tuple[float, float, float]  # world target


def planar_world(pose: tuple[float, float, float]) -> np.ndarray:
    return planar(*pose)


class MoveToController:
    def __init__(self, world: NaoWorld, engine: WalkEngine | None = None, params: WalkParams | None = None):
        self.world = world
        self.engine = engine or WalkEngine(params)
        self.p = self.engine.p
        self.substeps = max(1, round(self.p.actuator_dt / world.model.opt.timestep))
        self.interp = max(1, round(self.p.control_dt / self.p.actuator_dt))
        self.q_index = self.engine.offsets(world.actuator_joints)
        self.replanning = True
        self.balance = GyroBalance(world, self.p.gyro_pitch, self.p.gyro_roll,
                                   kp_pitch=self.p.tilt_pitch, kp_roll=self.p.tilt_roll)

    def targets(self) -> np.ndarray:
        return self.engine.robot.state.q[self.q_index]

    def hold_stand(self) -> None:
        """Reset the engine to its stand and send it (the robot is standing)."""
        self.engine.stand()
        self.world.data.ctrl[:] = self.targets()

    def _anchor(self) -> np.ndarray:
        """World -> plan frame, from the robot frame (both feet on the floor)."""
        return self.engine.robot_frame() @ np.linalg.inv(planar(*self.world.pose()))

    def _bias(self, move) -> np.ndarray:
        # the overshoot is along the final heading, in proportion to the forward part of the move
        b = self.p.final_bias_m + self.p.final_bias_m_per_rad * abs(move[2])
        f = max(0.0, min(1.0, move[0] / 0.05))
        return planar(-b * f, self.p.final_bias_y_per_rad * move[2] * f, 0.0)

    def move_to(self, move, on_pose: OnPose | None = None, display_hz: float = 0.0,
                max_s: float = 15.0, on_tick: Callable[[float], None] | None = None) -> WalkResult:
        w, e = self.world, self.engine
        t0 = w.time
        start = w.pose()
        target_world = apply_move(start, move)
        self.hold_stand()
        bias = self._bias(move)
        e.start(to_planar(planar(*move) @ bias))
        T_target = planar(*target_world) @ bias
        display_dt = 1.0 / display_hz if display_hz > 0 else math.inf
        next_display = display_dt
        fell = False
        replans = 0
        replanned_phase = False
        ctrl = w.data.ctrl
        q_prev = self.targets()
        k = self.interp
        balance = self.balance.enabled
        self.balance.reset()
        while e.t < e.t_end:
            e.tick()
            q_new = self.targets()
            for j in range(1, k + 1):
                ctrl[:] = q_prev + (q_new - q_prev) * (j / k) if k > 1 else q_new
                if balance:
                    self.balance.apply(ctrl, self.p.actuator_dt)
                if on_tick is not None:
                    on_tick(w.time - t0)
                w.step(self.substeps)
            q_prev = q_new
            if e.support_side() == "both":
                replanned_phase = False
            elif self.replanning and not replanned_phase and e.can_retarget():
                # a foot has just lifted: the robot frame measured as the double support ends
                # re-anchors the plan frame on the world, and the remaining steps are corrected
                replanned_phase = True
                if e.retarget(self._anchor() @ T_target):
                    replans += 1
            if w.fallen():
                fell = True
                break
            el = w.time - t0
            if on_pose is not None and el >= next_display:
                next_display += display_dt
                on_pose(w.pose(), el)
            if el > max_s:
                break
        if not fell:
            n = max(1, round(self.p.settle_s / w.model.opt.timestep))
            w.step(n)
            fell = w.fallen()
        return WalkResult(duration=w.time - t0, fell=fell, steps=e.n_steps(), replans=replans, target=target_world)


def pose_error(reached, target) -> tuple[float, float]:
    return math.hypot(reached[0] - target[0], reached[1] - target[1]), wrap_angle(reached[2] - target[2])
