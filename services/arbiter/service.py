"""The arbiter service: runs, episodes, who decides each step, evaluation, the outbox.

One episode loop (main thread) walks through the steps. Each step: decide
whose turn it is (the autonomy schedule), wait for the operator's command
or take the agent's greedy action (publishing the proposal first, so that
an operator can override it), have the sim walk it out, record the
transition with its outbox row in one SQLite transaction, and publish the
step. A delivery thread drains the outbox into the learner until each row
is acknowledged. After every episode the newest weights are evaluated on
the fixed test spots on the headless "eval" robot.
"""

from __future__ import annotations

import logging
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from teleolearn import contract as c
from teleolearn.arbiter.schedule import Schedule
from teleolearn.arbiter.store import ArbiterStore
from teleolearn.bus import Bus, QueryFailed
from teleolearn.config import Config
from teleolearn.qnet import QNetwork
from teleolearn.service_main import run_service
from teleolearn.task import Task, evaluation_spots

log = logging.getLogger("teleolearn.arbiter")


class Aborted(Exception):
    """The episode was reset, or the service is stopping."""


@dataclass
class Episode:
    run_id: str
    episode_id: str
    index: int
    share: float
    step: int = 0
    awaiting: str = ""  # "operator" | "proposal" | "" (not accepting commands)
    walking: bool = False
    command: c.OperatorCommand | None = None
    decided_by: str = ""
    counts: dict = field(default_factory=lambda: {"operator": 0, "agent": 0, "override": 0})
    cost: float = 0.0
    state: c.State | None = None


class Arbiter:
    def __init__(self, cfg: Config, bus: Bus, stop: threading.Event):
        self.cfg, self.bus, self.stop = cfg, bus, stop
        self.task = Task(cfg.task)
        self.keys = bus.keys
        self.store = ArbiterStore(Path(cfg.store.data_dir) / "arbiter.sqlite")
        a = cfg.arbiter
        self.schedule = Schedule(a.schedule, a.ramp_episodes, a.gated_step_up, a.gated_override_cut)
        self.cond = threading.Condition()
        self.run_id: str | None = None
        self.running = False
        self.paused = False
        self.finished = False
        self.reset_requested = False
        self.ep: Episode | None = None
        self.qnet: QNetwork | None = None
        self.policy_version = 0  # a policy-only learner's version (no weights published)
        self.last_eval: dict | None = None
        self.eval_done = threading.Event()
        self.eval_done.set()
        self.up: dict[str, set[str]] = {}
        self.outbox_wake = threading.Event()
        self.rng = np.random.default_rng(a.seed)
        self.events = bus.publisher(self.keys.arbiter_events)
        bus.subscribe(self.keys.learner_weights, self.on_weights, c.Weights)
        bus.watch_alive(self.on_alive)
        bus.serve(self.keys.arbiter_cmd, self.on_command, c.OperatorCommand)
        bus.serve(self.keys.arbiter_control, self.on_control, c.ControlRequest)
        bus.serve(self.keys.arbiter_history, self.on_history, c.HistoryQuery)
        run = self.store.open_run()
        if run is not None:  # resume after a restart
            self.run_id = run["run_id"]
            self.running = True
            last = self.store.last_evaluation(self.run_id)
            if last is not None:
                self.last_eval = {"episode": last["episode"], "avg_cost": last["avg_cost"], "success_rate": last["success_rate"]}
                self.schedule.share = min(1.0, last["success_rate"])
            log.info("resuming run %s after episode %d", self.run_id, self.store.episodes_done(self.run_id))
        self.outbox_thread = threading.Thread(target=self.deliver_outbox, name="outbox", daemon=True)
        self.outbox_thread.start()

    # ---- bus callbacks -----------------------------------------------------
    def on_alive(self, service: str, instance: str, up: bool) -> None:
        with self.cond:
            s = self.up.setdefault(service, set())
            (s.add if up else s.discard)(instance)
            self.cond.notify_all()
        if service == "learner" and up:
            self.outbox_wake.set()

    def sim_up(self) -> bool:
        return bool(self.up.get("sim"))

    def on_weights(self, msg: c.Weights) -> None:
        try:
            net = QNetwork.from_message(msg, self.task)
        except ValueError as e:
            self.bus.rejected[self.keys.learner_weights] += 1
            log.warning("ignoring weights v%d: %s", msg.version, e)
            return
        with self.cond:
            if self.qnet is None or msg.version > self.qnet.version:
                self.qnet = net
                self.cond.notify_all()

    def fetch_weights(self) -> None:
        try:
            self.on_weights(self.bus.query(self.keys.learner_weights, c.WeightsQuery(), c.Weights, timeout=2.0))
        except QueryFailed:
            pass

    def on_command(self, cmd: c.OperatorCommand) -> c.CommandReply:
        def refuse(reason: str) -> c.CommandReply:
            return c.CommandReply(accepted=False, reason=reason, episode_id=cmd.episode_id, step=cmd.step)

        with self.cond:
            ep = self.ep
            if ep is None or not self.running:
                return refuse("no episode is running")
            if self.paused:
                return refuse("the arbiter is paused")
            if cmd.episode_id != ep.episode_id:
                return refuse(f"command for episode {cmd.episode_id} but the current episode is {ep.episode_id}")
            if ep.walking:
                return refuse(f"the robot is still walking (step {ep.step})")
            if cmd.step != ep.step:
                return refuse(f"command for step {cmd.step} but the current step is {ep.step}")
            if cmd.action >= self.task.n_actions:
                return refuse(f"unknown action {cmd.action}; actions are 0..{self.task.n_actions - 1}")
            if ep.command is not None:
                return refuse(f"step {ep.step} already has a command")
            if ep.awaiting not in ("operator", "proposal"):
                return refuse(f"step {ep.step} is not open for commands yet")
            ep.command = cmd
            by = "operator" if ep.awaiting == "operator" else "override"
            self.cond.notify_all()
            return c.CommandReply(accepted=True, episode_id=cmd.episode_id, step=cmd.step, decided_by=by)

    def status(self) -> dict:
        ep = self.ep
        return {
            "run_id": self.run_id, "running": self.running, "paused": self.paused, "finished": self.finished,
            "episode_id": ep.episode_id if ep else None, "episode": ep.index if ep else None,
            "step": ep.step if ep else None,
            "who": ({"operator": "operator", "proposal": "agent"}.get(ep.awaiting) if ep else None),
            "walking": ep.walking if ep else False, "last_decided_by": ep.decided_by if ep else "",
            "mti": (ep.counts["agent"] / ep.step) if ep and ep.step else 0.0,
            "agent_share": ep.share if ep else self.schedule.for_episode(1),
            "weights_version": self.qnet.version if self.qnet else self.policy_version,
            "last_evaluation": self.last_eval, "outbox_pending": self.store.outbox_pending(),
            "services_up": sorted(s for s, inst in self.up.items() if inst),
            "rejected_messages": dict(self.bus.rejected),
            "state": ep.state.model_dump() if ep and ep.state else None,
        }

    def on_control(self, req: c.ControlRequest) -> c.ControlReply:
        with self.cond:
            if req.op == "start":
                if self.run_id is None or self.finished:
                    self.new_run()
                self.running, self.paused = True, False
            elif req.op == "pause":
                self.paused = True
            elif req.op == "resume":
                self.paused = False
            elif req.op == "reset":
                if self.ep is None:
                    return c.ControlReply(ok=False, error="no episode is running", status=self.status())
                self.reset_requested = True
            elif req.op == "set_schedule":
                if req.schedule is None:
                    return c.ControlReply(ok=False, error="set_schedule needs a schedule")
                self.schedule.mode = req.schedule.mode
                self.schedule.ramp_episodes = req.schedule.ramp_episodes
                if req.schedule.agent_share is not None:
                    self.schedule.share = req.schedule.agent_share
            self.cond.notify_all()
            sched = c.Schedule(mode=self.schedule.mode, ramp_episodes=self.schedule.ramp_episodes,
                               agent_share=self.schedule.share)
            return c.ControlReply(ok=True, status=self.status(), schedule=sched)

    def on_history(self, q: c.HistoryQuery) -> c.HistoryReply:
        run_id = q.run_id or self.run_id
        if q.what in ("episodes", "evaluations") and run_id is None:
            return c.HistoryReply(ok=False, error="no run yet")
        if q.what == "steps" and not q.episode_id:
            return c.HistoryReply(ok=False, error="steps needs an episode_id")
        return c.HistoryReply(ok=True, rows=self.store.history(q.what, run_id, q.episode_id, q.limit))

    def publish(self, msg: c.Message) -> None:
        self.events.put(c.encode(msg))

    # ---- outbox ------------------------------------------------------------
    def deliver_outbox(self) -> None:
        while not self.stop.is_set():
            rows = self.store.undelivered()
            if not rows:
                self.outbox_wake.wait(0.5)
                self.outbox_wake.clear()
                continue
            items = [c.decode(p, c.Transition, c.EpisodeEnd) for _, p in rows]
            try:
                reply = self.bus.query(self.keys.learner_ingest, c.IngestRequest(items=items), c.IngestReply, timeout=5.0)
            except QueryFailed as e:
                log.debug("outbox: learner not reachable (%s); %d rows wait", e, len(rows))
                self.stop.wait(0.5)
                continue
            ids = [r[0] for r in rows]
            self.store.mark_delivered([ids[i] for i in reply.acked if 0 <= i < len(ids)])
            if reply.rejected:
                log.error("learner rejected %d outbox rows: %s", len(reply.rejected), reply.rejected[:3])
                self.store.mark_delivered([ids[r["index"]] for r in reply.rejected if 0 <= r.get("index", -1) < len(ids)], "rejected")

    # ---- runs and episodes -------------------------------------------------
    def new_run(self) -> None:
        self.run_id = str(uuid.uuid4())
        self.finished = False
        self.store.new_run(self.run_id, self.cfg.to_dict(), self.cfg.arbiter.seed)
        log.info("run %s started", self.run_id)

    def wait_until(self, predicate, timeout: float | None = None) -> bool:
        """Wait on the condition (held by the caller) until predicate(); raises Aborted on stop."""
        end = None if timeout is None else time.monotonic() + timeout
        while not predicate():
            if self.stop.is_set():
                raise Aborted()
            left = 0.2 if end is None else min(0.2, end - time.monotonic())
            if left <= 0:
                return False
            self.cond.wait(left)
        return True

    def sim_query(self, key: str, msg: c.Message) -> c.State:
        """Query the sim; while it is gone, the arbiter waits (pauses)."""
        while True:
            try:
                return self.bus.query(key, msg, c.State, timeout=max(30.0, self.cfg.bus.query_timeout_s))
            except QueryFailed as e:
                if self.stop.is_set():
                    raise Aborted() from None
                log.warning("sim query failed (%s); waiting for the sim", e)
                with self.cond:
                    self.wait_until(self.sim_up)
                self.stop.wait(0.5)

    def execute(self, robot: str, move, action: int, tag: str) -> c.State:
        """Walk one action exactly once, even if the reply was lost (the sim's state names its last tag)."""
        while True:
            try:
                return self.bus.query(self.keys.sim_act(robot), c.ActRequest(move=move, action=action, tag=tag),
                                      c.State, timeout=max(60.0, self.cfg.bus.query_timeout_s))
            except QueryFailed as e:
                if self.stop.is_set():
                    raise Aborted() from None
                log.warning("act %s failed (%s); checking the sim", tag, e)
                snap = self.sim_query(self.keys.sim_snapshot(robot), c.SnapshotRequest())
                if snap.tag == tag:
                    return snap

    def probe_policy(self) -> None:
        """A policy-only learner publishes no weights: ask it for its version."""
        self.policy_q((0.5, 0.5))

    def agent_q(self, state: c.State) -> np.ndarray | None:
        s = self.task.features(state.distance, state.angle)
        with self.cond:
            net = self.qnet
        if net is not None:
            return net.q([s])[0]
        return self.policy_q(s)

    def policy_q(self, s) -> np.ndarray | None:
        try:
            reply = self.bus.query(self.keys.learner_policy, c.PolicyQuery(states=[s]), c.PolicyReply, timeout=2.0)
        except QueryFailed:
            return None
        self.policy_version = max(self.policy_version, reply.version)
        q = np.asarray(reply.q, dtype=float)
        return q[0] if q.shape == (1, self.task.n_actions) else None

    def run_episode(self) -> None:
        run_id = self.run_id
        row = self.store.open_episode(run_id)
        if row is None:
            index = self.store.episodes_done(run_id) + 1
            share = self.schedule.for_episode(index)
            state = self.sim_query(self.keys.sim_reset("operator"), c.ResetRequest())
            ep = Episode(run_id, str(uuid.uuid4()), index, share, state=state)
            self.store.new_episode(run_id, ep.episode_id, index, share, state.pose, state.ball)
        else:
            ep = self.resume_episode(row)
        with self.cond:
            self.ep = ep
        if ep.step == 0:
            self.publish(c.EpisodeStart(run_id=run_id, episode_id=ep.episode_id, episode=ep.index,
                                        agent_share=ep.share, state=ep.state))
        log.info("episode %d (%s) from step %d, agent share %.2f", ep.index, ep.episode_id, ep.step, ep.share)
        reached = False
        try:
            while ep.step < self.cfg.task.max_steps:
                terminal = self.run_step(ep)
                if terminal:
                    reached = True
                    break
        except Aborted:
            if self.stop.is_set():
                raise
        self.end_episode(ep, reached)

    def resume_episode(self, row) -> Episode:
        ep = Episode(row["run_id"], row["episode_id"], row["episode"], row["agent_share"], step=row["steps"],
                     cost=row["cost"])
        ep.counts = {"operator": row["operator_steps"], "agent": row["agent_steps"], "override": row["override_steps"]}
        snap = self.sim_query(self.keys.sim_snapshot("operator"), c.SnapshotRequest())
        pending = self.store.get_pending(ep.episode_id)
        if pending is not None and pending["tag"] == snap.tag:
            # The action ran before the crash: record it now.
            before = c.State.model_validate_json(pending["state"])
            self.record(ep, before, pending["action"], pending["decided_by"], snap)
        elif pending is not None:
            self.store.clear_pending(ep.episode_id)
        ep.state = snap
        return ep

    def run_step(self, ep: Episode) -> bool:
        """One decision and one action; returns True when the goal is reached."""
        state = ep.state
        with self.cond:
            self.wait_until(lambda: not self.paused or self.reset_requested)
            if self.reset_requested:
                raise Aborted()
        q = None
        if self.rng.random() < ep.share:
            q = self.agent_q(state)
        who = "agent" if q is not None else "operator"
        with self.cond:
            # Open the step for commands before anyone hears of it: an operator who answers the
            # Turn event at once must not be refused.
            ep.command = None
            ep.awaiting = "operator" if who == "operator" else "proposal"
            self.cond.notify_all()
        self.publish(c.Turn(run_id=ep.run_id, episode_id=ep.episode_id, episode=ep.index, step=ep.step, who=who,
                            state=state))
        with self.cond:
            if who == "operator":
                self.wait_until(lambda: ep.command is not None or self.reset_requested)
            else:
                action = int(np.argmin(q))
                grace = self.cfg.arbiter.proposal_grace_s if self.cfg.sim.pace == "realtime" else 0.0
                self.publish(c.Proposal(run_id=ep.run_id, episode_id=ep.episode_id, episode=ep.index, step=ep.step,
                                        action=action, q=[float(v) for v in q], deadline_s=grace))
                if grace > 0:
                    self.wait_until(lambda: ep.command is not None or self.reset_requested, timeout=grace)
            if self.reset_requested:
                ep.awaiting = ""
                raise Aborted()
            if ep.command is not None:
                action, decided_by = ep.command.action, ("operator" if who == "operator" else "override")
            else:
                decided_by = "agent"
            ep.awaiting, ep.walking, ep.decided_by = "", True, decided_by
            if decided_by == "override":
                self.schedule.after_override()
        tag = f"{ep.episode_id}/{ep.step}"
        self.store.set_pending(ep.episode_id, ep.step, action, decided_by, tag, state)
        state2 = self.execute("operator", self.cfg.task.actions[action], action, tag)
        terminal = self.record(ep, state, action, decided_by, state2)
        with self.cond:
            ep.walking = False
            ep.state = state2
            self.cond.notify_all()
        return terminal

    def record(self, ep: Episode, state: c.State | None, action: int, decided_by: str, state2: c.State) -> bool:
        state = state or state2
        terminal = self.task.in_goal(state2.distance, state2.angle)
        cost = self.task.cost(state2.distance, state2.angle)
        truncated = not terminal and ep.step + 1 >= self.cfg.task.max_steps
        t = c.Transition(
            run_id=ep.run_id, episode_id=ep.episode_id, step=ep.step,
            s=self.task.features(state.distance, state.angle), a=action,
            s2=self.task.features(state2.distance, state2.angle), cost=cost, terminal=terminal,
            decided_by=decided_by, pose=state.pose, pose2=state2.pose,
        )
        self.store.record_step(t, truncated, state2)
        self.outbox_wake.set()
        ep.counts[decided_by] += 1
        ep.cost += cost
        ep.step += 1
        self.publish(c.StepDone(run_id=ep.run_id, episode_id=ep.episode_id, episode=ep.index, step=t.step, action=action,
                                decided_by=decided_by, cost=cost, terminal=terminal, truncated=truncated, state=state2,
                                mti=ep.counts["agent"] / ep.step))
        return terminal

    def end_episode(self, ep: Episode, reached: bool) -> None:
        with self.cond:
            self.reset_requested = False
            version_before = self.qnet.version if self.qnet else self.policy_version
        end = c.EpisodeEnd(
            run_id=ep.run_id, episode_id=ep.episode_id, episode=ep.index, steps=ep.step, reached_goal=reached,
            cost=ep.cost, mti=(ep.counts["agent"] / ep.step) if ep.step else 0.0,
            operator_steps=ep.counts["operator"], agent_steps=ep.counts["agent"], override_steps=ep.counts["override"],
        )
        self.store.end_episode(end)
        self.outbox_wake.set()
        self.publish(end)
        log.info("episode %d ended: %d steps, goal %s, MTI %.2f", ep.index, ep.step, reached, end.mti)
        with self.cond:
            self.ep = None
        if self.cfg.eval.enabled and ep.step > 0:
            self.eval_done.clear()
            threading.Thread(target=self.evaluate, args=(ep.run_id, ep.index, version_before), daemon=True,
                             name="evaluation").start()
        if 0 < self.cfg.arbiter.episodes <= ep.index:
            with self.cond:
                self.running, self.finished = False, True
            self.store.end_run(ep.run_id)
            log.info("run %s finished after %d episodes", ep.run_id, ep.index)

    # ---- evaluation --------------------------------------------------------
    def current_version(self) -> int:
        with self.cond:
            return self.qnet.version if self.qnet else self.policy_version

    def evaluate(self, run_id: str, episode: int, version_before: int) -> None:
        try:
            self._evaluate(run_id, episode, version_before)
        except Aborted:
            pass
        except Exception:
            log.exception("evaluation after episode %d failed", episode)
        finally:
            self.eval_done.set()

    def _evaluate(self, run_id: str, episode: int, version_before: int) -> None:
        # Wait for weights trained on this episode (unless the learner is gone).
        deadline = time.monotonic() + self.cfg.arbiter.eval_wait_s
        while self.current_version() <= version_before and time.monotonic() < deadline:
            if self.stop.is_set():
                return
            if self.qnet is None:
                self.fetch_weights()
                if self.qnet is None:
                    self.probe_policy()
            if not self.up.get("learner"):
                break
            self.stop.wait(0.05)
        version = self.current_version()
        trials = []
        cap = self.cfg.eval.cost_cap
        for i, (pose, ball) in enumerate(evaluation_spots(self.cfg.eval)):
            st = self.sim_query(self.keys.sim_reset("eval"), c.ResetRequest(pose=pose, ball=ball))
            cost, steps, success, path = 0.0, 0, False, [tuple(st.pose)]
            while cost < cap - 1e-9:
                q = self.agent_q(st)
                if q is None:
                    break
                a = int(np.argmin(q))
                st = self.execute("eval", self.cfg.task.actions[a], a, f"eval/{run_id}/{episode}/{i}/{steps}")
                steps += 1
                path.append(tuple(st.pose))
                cost += self.task.cost(st.distance, st.angle)
                if self.task.in_goal(st.distance, st.angle):
                    success = True
                    break
            trials.append(c.Trial(spot=i, start_pose=pose, ball=ball, cost=min(cost, cap) if not success else cost,
                                  steps=steps, success=success, path=path))
        ev = c.Evaluation(run_id=run_id, episode=episode, weights_version=version,
                          avg_cost=float(np.mean([t.cost for t in trials])),
                          success_rate=float(np.mean([t.success for t in trials])), trials=trials)
        self.store.record_evaluation(ev)
        with self.cond:
            self.schedule.after_evaluation(ev.success_rate)
            self.last_eval = {"episode": episode, "avg_cost": ev.avg_cost, "success_rate": ev.success_rate,
                              "weights_version": version}
        self.publish(ev)
        log.info("evaluation after episode %d (weights v%d): avg cost %.2f, success %.0f%%", episode, version,
                 ev.avg_cost, 100 * ev.success_rate)

    # ---- main loop ---------------------------------------------------------
    def loop(self) -> None:
        self.fetch_weights()
        if self.cfg.arbiter.autostart and self.run_id is None:
            with self.cond:
                self.new_run()
                self.running = True
        while not self.stop.is_set():
            with self.cond:
                ready = self.wait_until(lambda: self.running and not self.paused and self.sim_up(), timeout=0.5)
            if not ready:
                continue
            if self.cfg.arbiter.wait_for_evaluation:
                while not self.eval_done.wait(0.2):
                    if self.stop.is_set():
                        return
            try:
                self.run_episode()
            except Aborted:
                return

    def close(self) -> None:
        self.outbox_thread.join(timeout=10)
        self.store.close()


def serve(cfg: Config, bus: Bus, stop: threading.Event) -> None:
    arbiter = Arbiter(cfg, bus, stop)
    bus.announce()
    log.info("arbiter up (schedule %s)", cfg.arbiter.schedule)
    try:
        arbiter.loop()
    finally:
        stop.set()
        arbiter.eval_done.wait(5.0)
        arbiter.close()


def main(argv: list[str] | None = None) -> None:
    run_service("arbiter", serve, argv)


if __name__ == "__main__":
    main()
