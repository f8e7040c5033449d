"""A stand-in backbone for the gateway's own tests and for working on the page.

It answers the arbiter's keys (cmd, control, history), publishes the sim's
state of the operator robot and the arbiter's events, and holds "sim" and
"arbiter" liveliness tokens, with the same refusal rules as the real
arbiter (wrong episode or step, walking, paused, no episode). The motion is
the commanded moveTo, no noise: it is not the simulator.

    python -m teleolearn.gateway.fake --set bus.namespace=dev   # beside a gateway
"""

from __future__ import annotations

import argparse
import math
import signal
import threading
import time
import uuid

from teleolearn import config as config_mod
from teleolearn import contract as c
from teleolearn.bus import Bus
from teleolearn.config import Config


class FakeBackbone:
    def __init__(self, cfg: Config, walk_s: float = 0.0, display_hz: float = 10.0, robot: str = "operator"):
        self.cfg = cfg
        self.walk_s = walk_s
        self.display_hz = display_hz
        self.robot = robot
        self.bus = Bus(cfg.bus, "arbiter", "fake")
        k = self.bus.keys
        self.lock = threading.RLock()
        self.run_id = uuid.uuid4().hex
        self.episode_id: str | None = None
        self.episode = 0
        self.step = 0
        self.paused = False
        self.walking = False
        self.seq = 0
        self.last: c.State | None = None
        self.pose = (0.0, 0.0, 0.0)
        self.ball = (2.0, 0.0)
        self.schedule = c.Schedule(mode="operator", ramp_episodes=15, agent_share=0.0)
        self.episodes: list[dict] = []
        self.steps: list[dict] = []
        self.commands: list[c.OperatorCommand] = []
        self.state_pub = self.bus.publisher(k.sim_state(robot))
        self.event_pub = self.bus.publisher(k.arbiter_events)
        self.bus.serve(k.arbiter_cmd, self.on_cmd, c.OperatorCommand)
        self.bus.serve(k.arbiter_control, self.on_control, c.ControlRequest)
        self.bus.serve(k.arbiter_history, self.on_history, c.HistoryQuery)
        self.bus.announce()
        self.sim_token = self.bus.session.liveliness().declare_token(k.alive("sim", "fake"))
        self.threads: list[threading.Thread] = []

    # ---- world ------------------------------------------------------------
    def state(self, walking: bool = False) -> c.State:
        x, y, th = self.pose
        bx, by = self.ball
        d = math.hypot(bx - x, by - y)
        ang = math.atan2(by - y, bx - x) - th
        ang = (ang + math.pi) % (2 * math.pi) - math.pi
        self.seq += 1
        return c.State(robot=self.robot, seq=self.seq, t=time.time(), pose=self.pose, ball=self.ball,
                       distance=d, angle=ang, walking=walking, fidelity="kinematic", physics=False)

    def _moved(self, pose, move, f=1.0):
        x, y, th = pose
        dx, dy, dth = (m * f for m in move)
        return (x + dx * math.cos(th) - dy * math.sin(th), y + dx * math.sin(th) + dy * math.cos(th), th + dth)

    def status(self) -> dict:
        return {"run_id": self.run_id, "episode_id": self.episode_id, "episode": self.episode, "step": self.step,
                "who": "operator" if self.episode_id and not self.walking else None, "walking": self.walking,
                "paused": self.paused, "running": self.episode_id is not None, "agent_share": 0.0,
                "weights_version": 0, "last_evaluation": None, "mti": 0.0}

    # ---- handlers ---------------------------------------------------------
    def _start_episode(self) -> None:
        self.episode += 1
        self.episode_id = uuid.uuid4().hex
        self.step = 0
        self.pose = (0.0, 0.0, 0.0)
        self.ball = (2.0, 0.6)
        st = self.last = self.state()
        self.bus.publish(self.state_pub, st)
        self.bus.publish(self.event_pub, c.EpisodeStart(run_id=self.run_id, episode_id=self.episode_id,
                                                        episode=self.episode, agent_share=0.0, state=st))
        self._turn()

    def _turn(self) -> None:
        self.bus.publish(self.event_pub, c.Turn(run_id=self.run_id, episode_id=self.episode_id,
                                                episode=self.episode, step=self.step, who="operator",
                                                state=self.last))

    def on_cmd(self, cmd: c.OperatorCommand) -> c.CommandReply:
        with self.lock:
            ref = None
            if self.episode_id is None:
                ref = "no episode is running; start one"
            elif self.paused:
                ref = "the run is paused"
            elif self.walking:
                ref = "the robot is still walking"
            elif cmd.episode_id != self.episode_id:
                ref = f"episode {cmd.episode_id!r} is not the current episode"
            elif cmd.step != self.step:
                ref = f"step {cmd.step} is not the current step ({self.step})"
            elif cmd.action >= len(self.cfg.task.actions):
                ref = f"unknown action {cmd.action}"
            if ref:
                return c.CommandReply(accepted=False, reason=ref, episode_id=self.episode_id or "", step=self.step)
            self.walking = True
            self.commands.append(cmd)
            t = threading.Thread(target=self._execute, args=(cmd,), daemon=True)
            self.threads.append(t)
            t.start()
            return c.CommandReply(accepted=True, episode_id=self.episode_id, step=cmd.step, decided_by="operator")

    def _execute(self, cmd: c.OperatorCommand) -> None:
        move = self.cfg.task.actions[cmd.action]
        start = self.pose
        if self.walk_s > 0:
            n = max(1, int(self.walk_s * self.display_hz))
            for i in range(1, n):
                time.sleep(self.walk_s / n)
                with self.lock:
                    self.pose = self._moved(start, move, i / n)
                    self.bus.publish(self.state_pub, self.state(walking=True))
            time.sleep(self.walk_s / n)
        with self.lock:
            self.pose = self._moved(start, move)
            st = self.last = self.state()
            self.bus.publish(self.state_pub, st)
            goal = st.distance <= self.cfg.task.goal_distance_m and abs(st.angle) < math.radians(
                self.cfg.task.goal_angle_deg)
            trunc = not goal and self.step + 1 >= self.cfg.task.max_steps
            row = {"run_id": self.run_id, "episode_id": self.episode_id, "step": self.step, "action": cmd.action,
                   "decided_by": "operator", "cost": 0.0 if goal else 0.1}
            self.steps.append(row)
            self.bus.publish(self.event_pub, c.StepDone(
                run_id=self.run_id, episode_id=self.episode_id, episode=self.episode, step=self.step,
                action=cmd.action, decided_by="operator", cost=row["cost"], terminal=goal, truncated=trunc,
                state=st, mti=0.0))
            self.step += 1
            self.walking = False
            if goal or trunc:
                ep = {"run_id": self.run_id, "episode_id": self.episode_id, "episode": self.episode,
                      "steps": self.step, "reached_goal": goal, "cost": 0.1 * (self.step - 1), "mti": 0.0}
                self.episodes.append(ep)
                self.bus.publish(self.event_pub, c.EpisodeEnd(
                    **ep, operator_steps=self.step, agent_steps=0, override_steps=0))
                self._start_episode()
            else:
                self._turn()

    def on_control(self, req: c.ControlRequest) -> c.ControlReply:
        with self.lock:
            if req.op == "start":
                if self.episode_id is not None:
                    return c.ControlReply(ok=False, error="an episode is already running", status=self.status())
                self._start_episode()
            elif req.op == "pause":
                self.paused = True
            elif req.op == "resume":
                self.paused = False
            elif req.op == "reset":
                self._start_episode()
            elif req.op == "set_schedule":
                if req.schedule is None:
                    return c.ControlReply(ok=False, error="set_schedule needs a schedule")
                self.schedule = req.schedule
            return c.ControlReply(ok=True, status=self.status(), schedule=self.schedule)

    def on_history(self, q: c.HistoryQuery) -> c.HistoryReply:
        with self.lock:
            if q.run_id not in (None, self.run_id):
                return c.HistoryReply(ok=False, error=f"unknown run {q.run_id!r}")
            rows = {"runs": [{"run_id": self.run_id, "episodes": len(self.episodes)}],
                    "episodes": self.episodes, "evaluations": [],
                    "steps": [s for s in self.steps if s["episode_id"] == q.episode_id]}[q.what]
            return c.HistoryReply(ok=True, rows=rows[-q.limit:])

    def close(self) -> None:
        for t in self.threads:
            t.join(timeout=5)
        try:
            self.sim_token.undeclare()
        except Exception:
            pass
        self.bus.close()


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    config_mod.add_arguments(p)
    p.add_argument("--walk-s", type=float, default=1.0, help="how long a step takes (walking states meanwhile)")
    args = p.parse_args(argv)
    cfg = config_mod.from_args(args)
    fake = FakeBackbone(cfg, walk_s=args.walk_s, display_hz=cfg.sim.display_hz)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *a: stop.set())
    signal.signal(signal.SIGINT, lambda *a: stop.set())
    print("fake backbone up (not the simulator)", flush=True)
    stop.wait()
    fake.close()


if __name__ == "__main__":
    main()
