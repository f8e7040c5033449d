"""The ``dynamic`` fidelity: the NAO walks each moveTo out with its own legs under MuJoCo physics.

World (``world.py``: model, ground truth, fall detection), walk engine
(``walk/engine.py``: footsteps, CoM, leg IK with placo) and the closed loop
(``walk/controller.py``: joint targets to the actuators, replanning from the
measured pose) are separate; this module is the Fidelity protocol over them:
reset, act, falls and their recovery.

Falls are detected (torso tilt beyond 40 degrees, or anything but a sole
touching the floor), counted, and recovered: by default the robot gets up
by its own motion under physics (``walk/getup.py``, ``recovered="get_up"``;
``getting_up`` is true meanwhile); with ``sim.recovery = "reset_in_place"``,
or when two get-ups in a row fail, it is stood up where its torso lies, same
heading — declared as ``recovered="reset_in_place"``, never hidden.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from teleolearn.config import SimConfig
from teleolearn.contract import Move, Pose
from teleolearn.sim.fidelity import ActResult, OnPose
from teleolearn.sim.walk.controller import MoveToController
from teleolearn.sim.walk.getup import GetUp
from teleolearn.sim.walk.params import WalkParams
from teleolearn.sim.world import NaoWorld
from teleolearn.task import wrap_angle

log = logging.getLogger("teleolearn.sim.dynamic")

SETTLE_AFTER_RESET_S = 0.2
GET_UP_ATTEMPTS = 2  # then a person stands it up (reset_in_place), and says so


class DynamicFidelity:
    name = "dynamic"
    physics = True

    def __init__(self, cfg: SimConfig, seed: int = 0, params: WalkParams | None = None):
        self.cfg = cfg
        self.rng = np.random.default_rng(seed)
        self.world = NaoWorld(timestep=cfg.physics_dt, ball_radius=cfg.ball_radius_m)
        self.controller = MoveToController(self.world, params=params, seed=int(self.rng.integers(2**31)))
        self._falls = 0
        self.last_recovery = ""
        self.last_getup_s = 0.0  # sim seconds the last recovery took
        self.getting_up = False  # a get-up is running (the service publishes it)
        c = self.controller
        self.getup = GetUp(self.world, c.tick, lambda: c.estimator.pitch_roll()[0], lambda: c.estimator.rate,
                           c.p.actuator_dt)
        self.reset((0.0, 0.0, 0.0), (1.0, 0.0))

    # ------------------------------------------------------------ protocol
    def reset(self, pose: Pose, ball: tuple[float, float]) -> None:
        """A new floor (friction, slope drawn from the settings), the robot standing at ``pose``."""
        lo, hi = self.cfg.friction
        self.friction = float(self.rng.uniform(lo, hi)) if hi > lo else float(lo)
        self.world.set_friction(self.friction)
        slope = math.radians(float(self.rng.uniform(0.0, self.cfg.slope_deg_max))) if self.cfg.slope_deg_max > 0 else 0.0
        self.world.set_slope(slope, float(self.rng.uniform(-math.pi, math.pi)), pivot=(float(pose[0]), float(pose[1])))
        self._stand_at((float(pose[0]), float(pose[1]), wrap_angle(float(pose[2]))), ball)

    @property
    def floor(self) -> dict:
        """The floor drawn at the last reset: friction, slope (deg) and the heading it falls towards (rad)."""
        return {"friction": self.friction, "slope_deg": math.degrees(self.world.slope[0]), "downhill": self.world.slope[1]}

    def _stand_at(self, pose: Pose, ball: tuple[float, float] | None) -> None:
        """Put the robot standing at ``pose`` and tell it where it stands (a reset: a person places it)."""
        self.world.reset(pose, ball)
        self.controller.hold_stand()
        self.controller.estimator.reset(pose)
        # put down, it settles onto the floor: no capture steps (its sensed DCM swings as it lands)
        self.controller.stand_for(SETTLE_AFTER_RESET_S, capture=False)

    def act(self, move: Move, on_pose: OnPose | None = None, on_tick=None) -> ActResult:
        self.controller.halt.clear()  # a halt stops the action in progress, not a later one
        hz = self.cfg.display_hz if on_pose is not None else 0.0
        t_act = self.world.time
        # display poses carry the time since the action began, a get-up's included
        shown = (lambda pose, _t: on_pose(pose, self.world.time - t_act)) if on_pose is not None else None
        pre = self.check_fall(on_pose=shown)  # knocked over between actions: recover first, and say so
        spent = self.last_getup_s if pre else 0.0
        r = self.controller.move_to(tuple(float(v) for v in move), shown, hz, on_tick=on_tick)
        fell = r.fell and self.check_fall(f"during moveTo{tuple(round(float(v), 3) for v in move)}", shown)
        spent += self.last_getup_s if fell else 0.0
        recovered = self.last_recovery if (fell or pre) else ""
        return ActResult(pose=self.pose, duration=r.duration + spent, fell=fell or pre, recovered=recovered,
                         halted=r.halted)

    def request_halt(self) -> None:
        """From any thread: the walk finishes the step in progress, closes its feet and stands;
        ``act`` then returns early, marked ``halted``."""
        self.controller.halt.set()

    def check_fall(self, when: str = "between actions", on_pose: OnPose | None = None) -> bool:
        """Detect a fall, count it and recover; True if the robot had fallen."""
        if not self.world.fallen():
            return False
        self._falls += 1
        how = self.recover(on_pose)
        log.warning("dynamic: the robot fell %s (fall %d); recovered: %s in %.1f s", when, self._falls, how,
                    self.last_getup_s)
        return True

    def recover(self, on_pose: OnPose | None = None) -> str:
        """Get up (``sim.recovery = "get_up"``), or stand the robot up where it lies; says which."""
        self.last_getup_s = 0.0
        if self.cfg.recovery == "get_up" and self.get_up(on_pose):
            self.last_recovery = "get_up"
        else:
            x, y, th = self.world.torso_pose()  # a person stands it up: same place, same heading
            self._stand_at((x, y, th), None)
            self.last_recovery = "reset_in_place"
        return self.last_recovery

    def get_up(self, on_pose: OnPose | None = None) -> bool:
        """The robot's own get-up (up to ``GET_UP_ATTEMPTS``); True if it stands; ``last_getup_s`` the sim
        seconds it took. Its odometry cannot follow a roll on the floor: it keeps its heading (gyro) and the
        position it believed before the fall."""
        x, y, _ = self.controller.estimator.pose()
        hz = self.cfg.display_hz if on_pose is not None else 0.0
        frame = [1.0 / hz if hz > 0 else math.inf]

        def display(t: float) -> None:
            t += self.last_getup_s  # over every attempt
            if t >= frame[0]:
                frame[0] += 1.0 / hz
                on_pose(self.pose, t)

        self.getting_up = True
        try:
            for _ in range(GET_UP_ATTEMPTS):
                r = self.getup.run(display if hz > 0 else None)
                self.last_getup_s += r.seconds
                if r.stood:
                    break
            else:
                return False
        finally:
            self.getting_up = False
        self.controller.hold_stand()
        self.controller.estimator.reset((x, y, self.controller.estimator.pose()[2]))
        return True

    @property
    def pose(self) -> Pose:
        x, y, th = self.world.pose()
        return (x, y, wrap_angle(th))

    @property
    def ball(self) -> tuple[float, float]:
        return self.world.ball

    @property
    def falls(self) -> int:
        return self._falls

    @property
    def estimated_pose(self) -> Pose:
        """Where the robot believes it is (its odometry), beside ``pose``, the ground truth."""
        x, y, th = self.controller.estimator.pose()
        return (x, y, wrap_angle(th))

    @property
    def fallen(self) -> bool:
        return self.world.fallen()

    def close(self) -> None:
        pass

    # ------------------------------------------------------------ extras
    def push(self, force: tuple[float, float, float], seconds: float = 0.2) -> bool:
        """Push the torso (N, world frame) for a while, then let physics run; True if it fell (tests)."""
        w = self.world

        def shove(t: float) -> None:
            w.data.xfrc_applied[w.torso, :3] = force if t < seconds else 0.0

        fell = self.controller.stand_for(seconds + 2.0, on_tick=shove)
        w.data.xfrc_applied[w.torso, :3] = 0.0
        return fell

    def render(self, camera: str = "top", width: int = 320, height: int = 240) -> np.ndarray:
        from teleolearn.sim.render import render_world

        return render_world(self.world, camera, width, height)


def heading_error(a: float, b: float) -> float:
    return abs(math.degrees(wrap_angle(a - b)))
