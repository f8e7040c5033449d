"""The walk pattern: footsteps, CoM trajectory and leg IK, in the engine's own frame.

placo (Rhoban, MIT) does the three jobs: ``FootstepsPlannerNaive`` plans the
footsteps to a target pose within the step limits, ``WalkPatternGenerator``
plans a CoM trajectory that keeps the ZMP in the support polygon (DCM/LIPM,
solved as a QP over the planned horizon), and ``KinematicsSolver`` with
``WalkTasks`` turns feet and CoM targets into joint angles on the NAO's
URDF (generated from the same facts as the MJCF).

The engine knows nothing of MuJoCo: it is kinematic and works in its own
world frame ("plan frame"). The controller (``controller.py``) maps the
measured pose into this frame and calls :meth:`retarget` to replan.

Traps handled (found by the feasibility probe, docs/history/sim-walking-probe.md):
foot width 0.06 so that forward steps are not
clipped; HipYawPitch coupled as a hard pair of half-spaces, with the trunk
yaw masked so the feet can still turn; the leading foot is the one on the
side of the move (right for right turns and rightward steps).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import placo

from teleolearn.sim.walk.params import WalkParams

URDF = Path(__file__).parent.parent / "model" / "nao.urdf"

# Upper body held still while walking (rad): arms down at the sides, head straight.
POSTURE = {
    "HeadYaw": 0.0, "HeadPitch": 0.0,
    "LShoulderPitch": 1.45, "LShoulderRoll": 0.15, "LElbowYaw": -1.2, "LElbowRoll": -0.5, "LWristYaw": 0.0, "LHand": 0.0,
    "RShoulderPitch": 1.45, "RShoulderRoll": -0.15, "RElbowYaw": 1.2, "RElbowRoll": 0.5, "RWristYaw": 0.0, "RHand": 0.0,
}

LEFT, RIGHT = placo.HumanoidRobot_Side.left, placo.HumanoidRobot_Side.right


def planar(x: float, y: float, th: float) -> np.ndarray:
    T = np.eye(4)
    c, s = math.cos(th), math.sin(th)
    T[:2, :2] = [[c, -s], [s, c]]
    T[0, 3], T[1, 3] = x, y
    return T


def to_planar(T: np.ndarray) -> tuple[float, float, float]:
    return float(T[0, 3]), float(T[1, 3]), math.atan2(T[1, 0], T[0, 0])


def planar_xy(T: np.ndarray) -> tuple[float, float]:
    """A footstep's position, rounded to 0.1 µm: the same footstep in another support compares equal."""
    return round(float(T[0, 3]), 7), round(float(T[1, 3]), 7)


def mid_frame(TL: np.ndarray, TR: np.ndarray) -> np.ndarray:
    """The robot frame (NAOqi's FRAME_ROBOT): between the feet, mean foot yaw, on the floor."""
    l, r = to_planar(TL), to_planar(TR)
    th = math.atan2(math.sin(l[2]) + math.sin(r[2]), math.cos(l[2]) + math.cos(r[2]))
    return planar((l[0] + r[0]) / 2, (l[1] + r[1]) / 2, th)


class WalkEngine:
    def __init__(self, params: WalkParams | None = None, urdf: Path = URDF):
        self.p = params or WalkParams()
        self.robot = placo.HumanoidRobot(str(urdf))
        self.hp = self._humanoid_parameters()
        self.solver = placo.KinematicsSolver(self.robot)
        self.solver.enable_velocity_limits(True)
        self.solver.dt = self.p.control_dt
        self.tasks = placo.WalkTasks()
        self.tasks.initialize_tasks(self.solver, self.robot)
        # trap 2: with coupled hip yaw-pitch the trunk cannot follow the feet's yaw
        self.tasks.trunk_orientation_task.mask.set_axises("xy", "local")
        self._couple_hip_yaw_pitch()
        for name, v in POSTURE.items():
            self.robot.set_joint(name, v)
            self.solver.mask_dof(name)
        self.walk = placo.WalkPatternGenerator(self.robot, self.hp)
        self.planner = placo.FootstepsPlannerNaive(self.hp)
        self.trajectory = None
        self.t = 0.0
        self.target: np.ndarray | None = None  # plan-frame robot-frame target of the current walk
        self._stand_q: np.ndarray | None = None
        self.stand()

    # ------------------------------------------------------------ set-up
    def _humanoid_parameters(self) -> placo.HumanoidParameters:
        p, hp = self.p, placo.HumanoidParameters()
        hp.single_support_duration = p.single_support
        hp.single_support_timesteps = p.single_support_timesteps
        hp.double_support_ratio = p.double_support_ratio
        hp.startend_double_support_ratio = p.startend_ratio
        hp.planned_timesteps = p.planned_timesteps
        hp.walk_com_height = p.com_height
        hp.walk_foot_height = p.foot_height
        hp.walk_trunk_pitch = p.trunk_pitch
        hp.feet_spacing = p.feet_spacing
        hp.foot_length = p.foot_length
        hp.foot_width = p.foot_width
        hp.zmp_margin = p.zmp_margin
        hp.walk_max_dx_forward = p.max_dx_forward
        hp.walk_max_dx_backward = p.max_dx_backward
        hp.walk_max_dy = p.max_dy
        hp.walk_max_dtheta = p.max_dtheta
        return hp

    def _couple_hip_yaw_pitch(self) -> None:
        n = self.robot.state.q.shape[0]
        iL, iR = self.robot.get_joint_offset("LHipYawPitch"), self.robot.get_joint_offset("RHipYawPitch")
        A = np.zeros((2, n))
        A[0, iL], A[0, iR], A[1, iL], A[1, iR] = 1, -1, -1, 1
        self.solver.add_joint_space_half_spaces_constraint(A, np.zeros(2))

    def stand(self) -> None:
        """Standing pose, feet centred on the plan frame's origin (the same joint angles every time)."""
        if getattr(self, "_stand_q", None) is not None:
            self.robot.state.q = self._stand_q.copy()
            self.robot.state.qd = np.zeros_like(self.robot.state.qd)
            self.robot.update_kinematics()
            self.trajectory = None
            self.t = 0.0
            return
        self.tasks.reach_initial_pose(planar(0, self.p.feet_spacing / 2, 0), self.p.feet_spacing, self.p.com_height, self.p.trunk_pitch)
        # reach_initial_pose moves the masked upper body too: put it back and re-balance the CoM
        for name, v in POSTURE.items():
            self.robot.set_joint(name, v)
        TL, TR = self.feet()
        self.tasks.update_tasks(TL, TR, np.array([0.0, 0.0, self.p.com_height]), np.eye(3))
        for _ in range(5):
            self.robot.update_kinematics()
            self.solver.solve(True)
        self.robot.update_kinematics()
        self._stand_q = self.robot.state.q.copy()
        self.trajectory = None
        self.t = 0.0

    # ------------------------------------------------------------ frames
    def feet(self) -> tuple[np.ndarray, np.ndarray]:
        return (placo.flatten_on_floor(self.robot.get_T_world_left()), placo.flatten_on_floor(self.robot.get_T_world_right()))

    def robot_frame(self) -> np.ndarray:
        return mid_frame(*self.feet())

    def q(self, names: list[str]) -> np.ndarray:
        return np.array([self.robot.get_joint(n) for n in names])

    def offsets(self, names: list[str]) -> np.ndarray:
        return np.array([self.robot.get_joint_offset(n) for n in names])

    # ------------------------------------------------------------ planning
    def _foot_targets(self, T_mid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        h = self.p.feet_spacing / 2
        return T_mid @ planar(0, h, 0), T_mid @ planar(0, -h, 0)

    @staticmethod
    def _first_side(move: tuple[float, float, float]):
        """Trap 3: the foot on the side of the move leads (right for right turns / rightward steps)."""
        _, dy, dth = move
        key = dth if abs(dth) > 1e-3 else dy
        # placo's FootstepsPlannerNaive.plan(side, ...) takes the side of the foot that moves first
        return LEFT if key > 0 else RIGHT

    def start(self, move: tuple[float, float, float]) -> None:
        """Plan a walk from the current stand to ``move`` (robot frame)."""
        T0 = self.robot_frame()
        self.target = T0 @ planar(*move)
        TL, TR = self.feet()
        self.planner.configure(*self._foot_targets(self.target))
        footsteps = self.planner.plan(self._first_side(move), TL, TR)
        supports = placo.FootstepsPlanner.make_supports(footsteps, 0.0, True, self.hp.has_double_support(), True)
        self.t = 0.0
        self.trajectory = self.walk.plan(supports, self.robot.com_world(), 0.0)

    def n_steps(self) -> int:
        return sum(1 for s in self.trajectory.get_supports() if not s.is_both()) if self.trajectory else 0

    def can_retarget(self) -> bool:
        return self.trajectory is not None and self.walk.can_replan_supports(self.trajectory, self.t)

    def retarget(self, target: np.ndarray) -> bool:
        """Correct the remaining footsteps towards a new plan-frame target (from the measured pose).

        The footsteps still to be placed are moved rigidly by the correction
        (``target`` from the old target), the foot on the ground stays, and the
        CoM trajectory is replanned from now (``WalkPatternGenerator.replan``,
        in the original trajectory's time). The step count never changes, so
        the walk cannot re-target forever and step in place (the probe's
        trap); corrections below ``replan_min_*`` are ignored, and a
        correction is capped at ``replan_max_m`` / ``replan_max_rad``.
        """
        if not self.can_retarget():
            return False
        dx, dy, dth = to_planar(np.linalg.inv(self.target) @ target)
        if math.hypot(dx, dy) < self.p.replan_min_m and abs(dth) < self.p.replan_min_rad:
            return False
        scale = min(1.0, self.p.replan_max_m / max(1e-9, math.hypot(dx, dy)))
        dth = max(-self.p.replan_max_rad, min(self.p.replan_max_rad, dth))
        target = self.target @ planar(dx * scale, dy * scale, dth)
        correction = target @ np.linalg.inv(self.target)
        supports = self._remaining_supports()
        planted = [planar_xy(f.frame) for f in supports[0].footsteps]
        moved = 0
        for support in list(supports)[1:]:
            for f in support.footsteps:
                if planar_xy(f.frame) not in planted:
                    f.frame = correction @ f.frame
                    moved += 1
        if moved == 0:
            return False
        return self._replan(supports, target)

    def _replan(self, supports, target: np.ndarray) -> bool:
        """Replan the CoM from now on ``supports``; on a failed QP keep the current plan (False)."""
        trajectory = self.walk.replan(supports, self.trajectory, self.t)
        if not trajectory.replan_success:  # placo then returns the old plan, trimmed
            return False
        self.trajectory = trajectory
        self.target = target
        return True

    def stop_after_step(self) -> bool:
        """End the walk after the step in progress (call in a single support): the other foot then
        closes beside the landed one, and the CoM is replanned from now, so the motion stays continuous.

        True when the walk now ends after this step (or already did: its last steps); False when
        the CoM could not be replanned at this instant (late in a support): try again later.
        """
        if not self.can_retarget():
            return True
        supports = list(self._remaining_supports())
        if len(supports) < 4 or supports[3].end:
            return True
        landed = supports[2].footsteps[0]  # the single support on the foot now swinging
        closing = supports[3]
        h = self.p.feet_spacing
        for f in closing.footsteps:
            if f.side != landed.side:
                f.frame = landed.frame @ planar(0.0, -h if f.side == RIGHT else h, 0.0)
        closing.set_end(True)
        out = placo.Supports()
        for sp in supports[:4]:
            out.append(sp)
        return self._replan(out, mid_frame(*(f.frame for f in sorted(closing.footsteps, key=lambda f: f.side != LEFT))))

    def _remaining_supports(self):
        """The current plan's supports from the one under the robot now on."""
        allsup = list(self.trajectory.get_supports())
        now = self.trajectory.get_support(self.t).t_start
        i = max(k for k, sp in enumerate(allsup) if sp.t_start <= now + 1e-9)
        out = placo.Supports()
        for sp in allsup[i:]:
            out.append(sp)
        return out

    @property
    def t_end(self) -> float:
        return self.trajectory.t_end if self.trajectory is not None else 0.0

    def support_side(self) -> str:
        """'both', 'left' or 'right' at the current time."""
        if self.trajectory is None or self.trajectory.support_is_both(self.t):
            return "both"
        return "left" if self.trajectory.support_side(self.t) == LEFT else "right"

    def track(self, T_left: np.ndarray, T_right: np.ndarray, com: np.ndarray, R_trunk: np.ndarray) -> None:
        """Solve the IK for given feet, CoM and trunk orientation (plan frame), off the trajectory
        (a capture step, ``capture.py``); a walk afterwards starts again from here (``start``)."""
        self.trajectory = None
        self.tasks.trunk_mode = False
        self.tasks.update_tasks(T_left, T_right, com, R_trunk)
        self.robot.update_kinematics()
        self.solver.solve(True)
        self.robot.update_kinematics()

    def track_trunk(self, T_left: np.ndarray, T_right: np.ndarray, T_trunk: np.ndarray) -> None:
        """Solve the IK for given feet and trunk pose (plan frame): the trunk held, the legs move."""
        self.trajectory = None
        self.tasks.trunk_mode = True
        self.tasks.update_tasks(T_left, T_right, T_trunk[:3, 3].copy(), T_trunk[:3, :3].copy())
        self.robot.update_kinematics()
        self.solver.solve(True)
        self.robot.update_kinematics()

    def tick(self) -> None:
        """Advance one control period and solve the IK at the new time."""
        self.tasks.trunk_mode = False
        self.t += self.p.control_dt
        t = min(self.t, self.t_end)
        self.tasks.update_tasks_from_trajectory(self.trajectory, t)
        self.robot.update_kinematics()
        self.solver.solve(True)
        self.robot.update_kinematics()
