"""The sim service: one fidelity per robot instance, served through the contract.

Per robot (``fleet.robots`` and ``fleet.eval_robots``, e.g. "operator" and "eval"): a queryable
for act, reset, snapshot and render (offscreen PNG), and a publisher of State messages (after every
action, and at the display rate while walking). Every executed action is
appended to the sim's own log (``<data>/sim-<robot>.log``, one JSON line per
action), the ground truth that tests check the learner's store against.
"""

from __future__ import annotations

import json
import logging
import threading
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from teleolearn import contract as c
from teleolearn import seeding
from teleolearn.bus import Bus
from teleolearn.config import Config
from teleolearn.service_main import run_service
from teleolearn.sim.fidelity import Fidelity, make_fidelity
from teleolearn.task import Task, relative

log = logging.getLogger("teleolearn.sim")


def render(fidelity, msg: c.RenderRequest) -> c.RenderReply:
    # Imported when first asked (it loads the GL backend), here in the render thread: imported in Zenoh's query
    # thread it kept that query alive, and the first render's reply reached the caller only at its timeout (60 s).
    from teleolearn.sim.render import handle_render

    return handle_render(fidelity, msg)


class Robot:
    """One robot instance: its fidelity, its keys, its state sequence."""

    def __init__(self, name: str, cfg: Config, bus: Bus, seed: int, realtime: bool, log_dir: Path,
                 renderer: ThreadPoolExecutor):
        self.name, self.cfg, self.bus = name, cfg, bus
        self.task = Task(cfg.task)
        self.fidelity: Fidelity = make_fidelity(cfg.sim, seed)
        self.rng = np.random.default_rng(seeding.offset(seed, "sim.starts"))
        self.realtime = realtime
        self.seq = 0
        self.duration = 0.0
        self.t = 0.0
        self.tag = ""
        self.halted = False
        # A new world each time this process starts: a caller that sees another world knows the
        # robot and ball it knew are gone (the sim restarted) and must not join the two.
        self.world_id = uuid.uuid4().hex[:12]
        self.lock = threading.Lock()  # one action at a time per robot
        self.seq_lock = threading.Lock()
        self.walking = False
        self.pub = bus.publisher(bus.keys.sim_state(name))
        self.action_log = open(log_dir / f"sim-{name}.log", "a", buffering=1)
        robot, ball = self.task.random_start(self.rng)
        self.fidelity.reset(robot, ball)
        bus.serve(bus.keys.sim_act(name), self.on_act, c.ActRequest)
        bus.serve(bus.keys.sim_reset(name), self.on_reset, c.ResetRequest)
        bus.serve(bus.keys.sim_snapshot(name), self.on_snapshot, c.SnapshotRequest)
        self.renderer = renderer
        bus.serve(bus.keys.sim_render(name), self.on_render, c.RenderRequest)
        bus.serve(bus.keys.sim_halt(name), self.on_halt, c.HaltRequest)

    def state(self, pose=None, walking: bool = False, fell: bool = False, recovered: str = "") -> c.State:
        pose = self.fidelity.pose if pose is None else pose
        ball = self.fidelity.ball
        d, a = relative(pose, ball)
        with self.seq_lock:
            self.seq += 1
            seq = self.seq
        return c.State(
            robot=self.name, seq=seq, t=self.t, pose=tuple(pose), ball=tuple(ball), distance=d, angle=a,
            fallen=bool(fell), falls=int(self.fidelity.falls), recovered=recovered, walking=walking,
            getting_up=bool(getattr(self.fidelity, "getting_up", False)),
            fidelity=self.fidelity.name, physics=self.fidelity.physics, duration=self.duration, tag=self.tag,
            world=self.world_id, halted=self.halted and not walking,
        )

    def on_halt(self, _msg: c.HaltRequest) -> c.State:
        """Answered at once; the action in progress (if any) ends at its next safe point."""
        halt = getattr(self.fidelity, "request_halt", None)
        if self.walking and halt is not None:
            halt()
        elif self.walking:
            log.warning("the %s fidelity cannot halt: the action runs to its end", self.fidelity.name)
        return self.state(walking=self.walking)

    def on_render(self, msg: c.RenderRequest) -> c.RenderReply:
        # One thread owns every GL context: Zenoh answers queries from a pool of threads.
        return self.renderer.submit(render, self.fidelity, msg).result(timeout=60)

    def on_snapshot(self, _msg: c.SnapshotRequest) -> c.State:
        with self.lock:  # a snapshot reflects only completed actions
            return self.state()

    def on_reset(self, msg: c.ResetRequest) -> c.Message:
        with self.lock:
            if msg.pose is not None and msg.ball is not None:
                pose, ball = msg.pose, msg.ball
            elif msg.pose is None and msg.ball is None:
                rng = np.random.default_rng(msg.seed) if msg.seed is not None else self.rng
                pose, ball = self.task.random_start(rng)
            else:
                return c.ErrorReply(error="reset needs both pose and ball, or neither (random start)", code="invalid")
            self.fidelity.reset(pose, ball)
            self.duration = 0.0
            self.halted = False
            st = self.state()
            self.pub.put(c.encode(st))
            return st

    def on_act(self, msg: c.ActRequest) -> c.Message:
        if not self.lock.acquire(blocking=False):
            return c.ErrorReply(error=f"robot {self.name} is still walking", code="busy")
        try:
            t0 = time.monotonic()

            def on_pose(pose, t_action):
                if self.realtime:  # pace the display to the walk
                    lag = t_action - (time.monotonic() - t0)
                    if lag > 0:
                        time.sleep(lag)
                self.pub.put(c.encode(self.state(pose=pose, walking=True)))

            self.walking = True
            try:
                # fast pace: no display frames (they would all go out at once, and cost the step)
                res = self.fidelity.act(tuple(msg.move), on_pose if self.realtime else None)
            finally:
                self.walking = False
            if self.realtime and not res.halted:
                lag = res.duration - (time.monotonic() - t0)
                if lag > 0:
                    time.sleep(lag)
            self.t += res.duration
            self.duration = res.duration
            self.tag = msg.tag
            self.halted = res.halted
            st = self.state(fell=res.fell, recovered=res.recovered)
            self.pub.put(c.encode(st))  # the state first: the log line is for audits, not on the step's path
            self.action_log.write(json.dumps({
                "tag": msg.tag, "action": msg.action, "move": list(msg.move), "pose": list(res.pose),
                "duration": res.duration, "fell": res.fell, "halted": res.halted, "seq": st.seq,
                "world": self.world_id,
            }) + "\n")
            return st
        finally:
            self.lock.release()

    def close(self) -> None:
        self.fidelity.close()
        self.action_log.close()


def serve(cfg: Config, bus: Bus, stop: threading.Event) -> None:
    data = Path(cfg.store.data_dir)
    data.mkdir(parents=True, exist_ok=True)
    robots = []
    renderer = ThreadPoolExecutor(max_workers=1, thread_name_prefix="render")
    for i, name in enumerate(cfg.fleet.robots + cfg.fleet.eval_robots):
        # The operator's robot walks at the configured pace; the evaluation robot is headless and fast.
        realtime = cfg.sim.pace == "realtime" and name in cfg.fleet.robots
        robots.append(Robot(name, cfg, bus, seeding.indexed(cfg.sim.seed, i), realtime, data, renderer))
    fid = robots[0].fidelity
    if not fid.physics:
        log.warning("sim fidelity %s is NOT PHYSICS (%s)", fid.name, getattr(fid, "source", ""))
    bus.announce()
    log.info("sim up: robots %s (evaluation: %s), fidelity %s, pace %s", list(cfg.fleet.robots),
             list(cfg.fleet.eval_robots), cfg.sim.fidelity, cfg.sim.pace)
    stop.wait()
    renderer.shutdown(wait=True)
    for r in robots:
        r.close()


def main(argv: list[str] | None = None) -> None:
    run_service("sim", serve, argv)


if __name__ == "__main__":
    main()
