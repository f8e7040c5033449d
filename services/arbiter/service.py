"""The arbiter service: the rules of ``arbiter.core`` on the bus, in a durable store.

Per robot (``arbiter.robots``; one, or a fleet) a ``RobotLoop`` (arbiter/robot.py) runs the
episodes in one thread and the evaluations on the robot's own eval robot in another. Shared by
every robot: the run, the autonomy schedule, the policy, the store, and the outbox thread that
drains recorded transitions into the learner until each is acknowledged. Operator commands are
committed durably in the command handler (a Zenoh callback) before they are accepted.

One condition variable guards the rules' state; every control change is stored before it is
answered, so a restarted arbiter goes on exactly where the old one stood.
"""

from __future__ import annotations

import logging
import threading
import time
import uuid
from pathlib import Path

import numpy as np

from teleolearn import contract as c
from teleolearn import seeding
from teleolearn.arbiter import core
from teleolearn.arbiter.robot import Aborted, RobotLoop, SimRefused
from teleolearn.arbiter.store import ArbiterStore
from teleolearn.bus import Bus, QueryFailed, SentQuery
from teleolearn.config import Config
from teleolearn.qnet import QNetwork
from teleolearn.service_main import run_service
from teleolearn.task import Task

log = logging.getLogger("teleolearn.arbiter")
OUTBOX_BATCH_S = 0.05


class Arbiter:
    def __init__(self, cfg: Config, bus: Bus, stop: threading.Event):
        self.cfg, self.bus, self.stop = cfg, bus, stop
        a, fleet = cfg.arbiter, cfg.fleet
        if len(fleet.robots) != len(fleet.eval_robots) or not fleet.robots:
            raise ValueError("fleet.robots and fleet.eval_robots must name as many robots, at least one")
        self.task = Task(cfg.task)
        self.keys = bus.keys
        self.store = ArbiterStore(Path(cfg.store.data_dir) / "arbiter.sqlite")
        self.cond = threading.Condition()
        self.schedule = core.Schedule(a.schedule, a.ramp_episodes, a.gated_step_up, a.gated_override_cut,
                                      confidence_threshold=a.confidence_threshold, operator_budget=a.operator_budget)
        self.control = core.Control(deadman=a.deadman)
        self.profile = ""
        self.qnet: QNetwork | None = None
        self.policy_version = 0  # a policy-only learner's version (no weights published)
        self.last_eval: c.EvaluationSummary | None = None
        self.up: dict[str, set[str]] = {}
        self.outbox_wake = threading.Event()
        self.grace_s = a.proposal_grace_s if cfg.sim.pace == "realtime" else 0.0
        self.loops = {r: RobotLoop(self, r, e, seeding.fleet(a.seed, i)) for i, (r, e) in
                      enumerate(zip(fleet.robots, fleet.eval_robots))}
        self.restore()
        self.events = bus.publisher(self.keys.arbiter_events)
        bus.subscribe(self.keys.learner_weights, self.on_weights, c.Weights)
        bus.watch_alive(self.on_alive)
        bus.serve(self.keys.arbiter_cmd, self.on_command, c.OperatorCommand)
        bus.serve(self.keys.arbiter_control, self.on_control, c.ControlRequest)
        bus.serve(self.keys.arbiter_history, self.on_history, c.HistoryQuery)
        self.outbox_thread = threading.Thread(target=self.deliver_outbox, name="outbox", daemon=True)
        self.outbox_thread.start()

    # ---- durable control state ----------------------------------------------
    def restore(self) -> None:
        """The stored control state and open run, as the last arbiter left them."""
        saved = self.store.load_control()
        if "schedule" in saved:
            s = saved["schedule"]
            self.schedule.mode, self.schedule.ramp_episodes = s["mode"], s["ramp_episodes"]
        self.control.paused = bool(saved.get("paused", False))
        run = self.store.open_run()
        if run is not None and (self.cfg.arbiter.fresh or run["profile"] != self.cfg.profile):
            why = "a fresh run was asked for" if self.cfg.arbiter.fresh else \
                f"it was started with profile {run['profile'] or '?'!r}, this arbiter runs {self.cfg.profile!r}"
            log.info("not resuming run %s (%s); it is kept, a new run starts", run["run_id"], why)
            self.store.end_run(run["run_id"])
            run = None
        if run is None:
            return
        self.control.run_id, self.control.running, self.profile = run["run_id"], True, run["profile"]
        self.schedule.share = float(saved.get("share", {}).get(run["run_id"], 0.0))
        last = self.store.last_evaluation(run["run_id"])
        if last is not None:
            self.last_eval = c.EvaluationSummary(episode=last["episode"], avg_cost=last["avg_cost"],
                                                 success_rate=last["success_rate"],
                                                 weights_version=last["weights_version"])
        log.info("resuming run %s after episode %d (profile %s, schedule %s%s)", run["run_id"],
                 self.store.episodes_done(run["run_id"]), run["profile"], self.schedule.mode,
                 ", paused" if self.control.paused else "")

    def save_control(self) -> None:
        """With the lock held: the schedule, the run's share and pause, on disk."""
        values = {"schedule": {"mode": self.schedule.mode, "ramp_episodes": self.schedule.ramp_episodes},
                  "paused": self.control.paused}
        if self.control.run_id:
            values["share"] = {self.control.run_id: self.schedule.share}
        self.store.save_control(values)

    # ---- bus callbacks ---------------------------------------------------------
    def on_alive(self, service: str, instance: str, up: bool) -> None:
        with self.cond:
            s = self.up.setdefault(service, set())
            (s.add if up else s.discard)(instance)
            present = bool(self.up.get("operator"))
            changed = present != self.control.operator_present
            self.control.operator_present = present
            sim_changed = bool(self.up.get("sim")) != self.control.sim_present
            self.control.sim_present = bool(self.up.get("sim"))
            self.cond.notify_all()
        if sim_changed and self.control.run_id:
            self.announce("the sim is up" if self.control.sim_present else "the sim is not reachable: the run waits")
        if service == "learner" and up:
            self.outbox_wake.set()
            # A learner that (re)starts publishes its policy once, maybe before our subscription reaches it:
            # ask for it (a query: not on Zenoh's thread).
            threading.Thread(target=self.fetch_weights, name="fetch-weights", daemon=True).start()
        if changed and self.control.deadman:
            self.announce("operator connected" if present else "no operator connected: the run waits (deadman)")

    def sim_up(self) -> bool:
        return bool(self.up.get("sim"))

    def agent_ready(self) -> bool:
        return self.qnet is not None or bool(self.up.get("learner"))

    def on_weights(self, msg: c.Weights) -> None:
        try:
            net = QNetwork.from_message(msg, self.task)
        except ValueError as e:
            self.bus.rejected[self.keys.learner_weights] += 1
            log.warning("ignoring weights v%d: %s", msg.version, e)
            return
        with self.cond:
            why = c.check_version(msg.version, self.qnet.version if self.qnet else None)
            if not why:
                self.qnet = net
                self.cond.notify_all()
        if why and self.qnet and msg.version != self.qnet.version:
            self.bus.rejected[self.keys.learner_weights] += 1
            log.warning("ignoring weights: %s", why)

    def fetch_weights(self) -> None:
        try:
            self.on_weights(self.bus.query(self.keys.learner_weights, c.WeightsQuery(), c.Weights, timeout=2.0))
        except QueryFailed:
            pass

    def on_command(self, cmd: c.OperatorCommand) -> c.CommandReply:
        with self.cond:
            loop = self.loops.get(cmd.robot)
            result = self.control.refuse_command() or (
                loop.command(cmd) if loop else core.Refusal("no_episode", f"no robot {cmd.robot!r} here"))
        if isinstance(result, core.Refusal):
            return c.CommandReply(accepted=False, reason=result.reason, code=result.code, episode_id=cmd.episode_id,
                                  step=cmd.step)
        return c.CommandReply(accepted=True, episode_id=cmd.episode_id, step=cmd.step, decided_by=result.decided_by)

    def status(self, robot: str | None = None) -> c.Status:
        """With the lock held: the run, and one robot's episode (the first robot by default)."""
        loop = self.loops.get(robot) if robot else next(iter(self.loops.values()))
        ep = loop.ep if loop else None
        return c.Status(
            robot=loop.robot if loop else (robot or ""), robots=list(self.loops), run_id=self.control.run_id,
            profile=self.profile, running=self.control.running, paused=self.control.paused,
            hold=self.control.hold(), finished=self.control.finished,
            episodes_done=self.store.episodes_done(self.control.run_id) if self.control.run_id else 0,
            episode_id=ep.episode_id if ep else None, episode=ep.index if ep else None,
            step=ep.step if ep else None, who=ep.who if ep and ep.accepting else None,
            walking=bool(ep and ep.walking), last_decided_by=loop.last_decided_by if loop else "",
            mti=ep.mti if ep else 0.0, agent_share=ep.share if ep else self.schedule.for_episode(1),
            schedule=self.schedule.view(), weights_version=self.current_version_locked(),
            last_evaluation=self.last_eval, evaluating=any(lp.evals.busy for lp in self.loops.values()),
            outbox_pending=self.store.outbox_pending(),
            services_up=sorted(s for s, inst in self.up.items() if inst), rejected_messages=dict(self.bus.rejected),
            state=ep.state if ep else None,
        )

    def announce(self, change: str) -> None:
        with self.cond:
            st = self.status()
        self.publish(c.StatusEvent(status=st, change=change))

    def on_control(self, req: c.ControlRequest) -> c.ControlReply:
        with self.cond:
            error, change = self.apply_control(req)
            code = None if not error else "invalid" if req.op == "set_schedule" else "conflict"
            reply = c.ControlReply(ok=not error, error=error, code=code, status=self.status(req.robot),
                                   schedule=self.schedule.view())
            halt = [lp.robot for lp in self.loops.values() if req.op == "stop" and not error and lp.ep
                    and lp.ep.walking]
            self.cond.notify_all()
        for robot in halt:
            threading.Thread(target=self.halt_robot, args=(robot,), name="halt", daemon=True).start()
        if change:
            self.publish(c.StatusEvent(status=reply.status, change=change))
        return reply

    def apply_control(self, req: c.ControlRequest) -> tuple[str, str]:
        """With the lock held: validate, store, then apply. Returns (error, what changed)."""
        ctl = self.control
        if req.robot is not None and req.robot not in self.loops:
            return f"no robot {req.robot!r} here (robots: {', '.join(self.loops)})", ""
        if req.op in ("status", "get_schedule"):
            return "", ""
        if req.op == "set_schedule":
            if req.schedule is None:
                return "set_schedule needs a schedule", ""
            self.schedule.mode, self.schedule.ramp_episodes = req.schedule.mode, req.schedule.ramp_episodes
            if req.schedule.agent_share is not None:
                self.schedule.share = req.schedule.agent_share
            self.save_control()
            for lp in self.loops.values():
                if lp.ep is not None:
                    lp.ep.share = self.schedule.for_episode(lp.ep.index)
                    lp.reopen_requested = True
            return "", f"schedule {self.schedule.mode}, from this step"
        if req.op == "reset":
            lp = self.loops[req.robot] if req.robot else next(iter(self.loops.values()))
            if lp.ep is None:
                return "no episode is running", ""
            lp.reset_requested = True
            return "", f"episode reset ({lp.robot})"
        if req.op in ("start", "new_run"):
            if req.op == "new_run" and ctl.run_id is not None:
                if any(lp.ep is not None for lp in self.loops.values()):
                    return "an episode is running: reset it or let it end, then start a new run", ""
                self.store.end_run(ctl.run_id)
                ctl.run_id = None
            if ctl.run_id is None or ctl.finished:
                self.new_run()
            ctl.running, ctl.paused = True, False
            self.save_control()
            return "", "running"
        if req.op in ("pause", "stop", "resume"):
            ctl.paused = req.op != "resume"
            self.save_control()
            return "", {"pause": "paused", "stop": "stopped: the robot halts", "resume": "resumed"}[req.op]
        return f"unknown op {req.op}", ""

    def halt_robot(self, robot: str) -> None:
        try:
            self.bus.query(self.keys.sim_halt(robot), c.HaltRequest(), c.State, timeout=2.0)
        except QueryFailed as e:
            log.warning("halt %s: %s", robot, e)

    def on_history(self, q: c.HistoryQuery) -> c.HistoryReply:
        run_id = q.run_id or self.control.run_id
        if q.what in ("episodes", "evaluations") and run_id is None:
            return c.HistoryReply(ok=False, error="no run yet", code="not_found")
        if q.what == "steps" and not q.episode_id:
            return c.HistoryReply(ok=False, error="steps needs an episode_id", code="invalid")
        return c.HistoryReply(ok=True, rows=self.store.history(q.what, run_id, q.episode_id, q.limit))

    def publish(self, msg: c.Message) -> None:
        self.events.put(c.encode(msg))

    # ---- the run -------------------------------------------------------------
    def new_run(self) -> None:
        """With the lock held."""
        self.control.run_id, self.control.finished, self.profile = str(uuid.uuid4()), False, self.cfg.profile
        self.schedule.share = 0.0
        config = self.cfg.to_dict()
        config.pop("gateway", None)  # the gateway's tokens (even hashed) are not part of a run's record
        self.store.new_run(self.control.run_id, config, self.cfg.arbiter.seed, self.cfg.profile)
        log.info("run %s started (profile %s)", self.control.run_id, self.cfg.profile)

    def episode_ended(self, ep: core.Episode) -> None:
        """With the lock held: a run of ``arbiter.episodes`` ends after that many (all robots together)."""
        n = self.cfg.arbiter.episodes
        if 0 < n <= self.store.episodes_done(ep.run_id) and not any(lp.ep for lp in self.loops.values()):
            self.control.running, self.control.finished = False, True
            self.store.end_run(ep.run_id)
            log.info("run %s finished after %d episodes", ep.run_id, n)

    def evaluated(self, ev: c.Evaluation) -> None:
        self.store.record_evaluation(ev)
        with self.cond:
            if ev.run_id == self.control.run_id:
                self.schedule.after_evaluation(ev.success_rate)
                self.save_control()
            self.last_eval = c.EvaluationSummary(episode=ev.episode, avg_cost=ev.avg_cost,
                                                 success_rate=ev.success_rate, weights_version=ev.weights_version)
        self.publish(ev)

    # ---- outbox ------------------------------------------------------------
    def deliver_outbox(self) -> None:
        while not self.stop.is_set():
            rows = self.store.undelivered()
            if not rows:
                self.outbox_wake.wait(0.5)
                self.outbox_wake.clear()
                # A step wakes the outbox as it is recorded: let that step's events go out, and the next
                # few steps join this batch, before competing with the step for the store and the GIL.
                self.stop.wait(OUTBOX_BATCH_S)
                continue
            items = [c.decode(p, c.Transition, c.EpisodeEnd) for _, p in rows]
            try:
                reply = self.bus.query(self.keys.learner_ingest, c.IngestRequest(items=items), c.IngestReply,
                                       timeout=5.0)
            except QueryFailed as e:
                log.debug("outbox: learner not reachable (%s); %d rows wait", e, len(rows))
                self.stop.wait(0.5)
                continue
            ids = [r[0] for r in rows]
            self.store.mark_delivered([ids[i] for i in reply.acked if 0 <= i < len(ids)])
            if reply.rejected:
                log.error("learner rejected %d outbox rows: %s", len(reply.rejected), reply.rejected[:3])
                self.store.mark_delivered([ids[r.index] for r in reply.rejected if r.index < len(ids)], "rejected")

    # ---- the sim -------------------------------------------------------------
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
        """Query the sim; while it is gone, the arbiter waits. A sim that answers but keeps failing raises
        SimRefused (the episode cannot go on; retrying forever would only hide it)."""
        failures = 0
        while True:
            try:
                return self.bus.query(key, msg, c.State, timeout=max(30.0, self.cfg.bus.query_timeout_s))
            except QueryFailed as e:
                if self.stop.is_set():
                    raise Aborted() from None
                if e.code in ("invalid", "internal"):
                    failures += 1
                    if failures >= 3:
                        raise SimRefused(f"{key}: {e}") from None
                log.warning("sim query failed (%s); waiting for the sim", e)
                with self.cond:
                    self.wait_until(self.sim_up)
                self.stop.wait(0.5)

    def send_act(self, robot: str, action: int, tag: str) -> SentQuery:
        msg = c.ActRequest(move=self.cfg.task.actions[action], action=action, tag=tag)
        return self.bus.send_query(self.keys.sim_act(robot), msg, c.State,
                                   timeout=max(60.0, self.cfg.bus.query_timeout_s))

    def execute(self, robot: str, action: int, tag: str, world: str, sent: SentQuery | None = None) -> c.State:
        """Walk one action exactly once, even if the reply was lost (the sim's state names its last tag).

        ``sent``: this act, already on its way (``send_act``). If the sim's world changed meanwhile (it
        restarted), the new world's state is returned as it is: the caller sees the world change and does
        not record the step.
        """
        while True:
            try:
                return (sent or self.send_act(robot, action, tag)).reply()
            except QueryFailed as e:
                sent = None
                if self.stop.is_set():
                    raise Aborted() from None
                log.warning("act %s failed (%s); checking the sim", tag, e)
                snap = self.sim_query(self.keys.sim_snapshot(robot), c.SnapshotRequest())
                if snap.tag == tag or snap.world != world:
                    return snap
                if e.code in ("invalid", "internal"):  # it answered, and it will not: sending it again won't help
                    raise SimRefused(f"the sim refused act {tag}: {e}") from None

    # ---- the policy ------------------------------------------------------------
    def agent_q(self, s, version: int | None = None) -> np.ndarray | None:
        """Q per action for features ``s`` from the newest network, or the learner's policy query."""
        qc = self.agent_qc(s, version)
        return None if qc is None else qc[0]

    def agent_qc(self, s, version: int | None = None) -> tuple[np.ndarray, np.ndarray | None] | None:
        """(Q per action, confidence per action or None) for features ``s``."""
        with self.cond:
            net = self.qnet
        if net is not None and version in (None, net.version):
            return net.q([s])[0], net.confidence([s])[0]
        return self.policy_q(s, version)

    def policy_q(self, s, version: int | None = None) -> tuple[np.ndarray, np.ndarray | None] | None:
        try:
            reply = self.bus.query(self.keys.learner_policy, c.PolicyQuery(states=[s], version=version),
                                   c.PolicyReply, timeout=2.0)
        except QueryFailed:
            return None
        if version is not None and reply.version != version:
            return None  # the learner cannot answer for the pinned version
        with self.cond:
            if not c.check_version(reply.version, self.policy_version or None):
                self.policy_version = reply.version
        q = np.asarray(reply.q, dtype=float)
        if q.shape != (1, self.task.n_actions):
            return None
        conf = np.asarray(reply.confidence, dtype=float) if reply.confidence is not None else None
        return q[0], (conf[0] if conf is not None and conf.shape == q.shape else None)

    def current_version_locked(self) -> int:
        return self.qnet.version if self.qnet else self.policy_version

    def current_version(self) -> int:
        with self.cond:
            return self.current_version_locked()

    def pinned_policy(self, job: core.EvaluationJob) -> tuple[core.Policy, int] | None:
        """One policy version for every trial: the newest network, or a version the learner pins.
        Waits (``arbiter.eval_wait_s``, while a learner is up) for a version newer than the job's."""
        deadline = time.monotonic() + self.cfg.arbiter.eval_wait_s
        while self.current_version() <= job.min_version and time.monotonic() < deadline:
            if self.stop.is_set():
                raise Aborted()
            if self.qnet is None:
                self.fetch_weights()
                if self.qnet is None:
                    self.policy_q((0.5, 0.5))  # a policy-only learner: learn its version
            if not self.up.get("learner"):
                break
            self.stop.wait(0.05)
        with self.cond:
            net, version = self.qnet, self.policy_version
        if net is not None:
            return (lambda s: net.q([s])[0]), net.version
        if version > 0 and self.policy_q((0.5, 0.5), version) is not None:
            return (lambda s: (self.policy_q(s, version) or (None,))[0]), version
        return None

    # ---- main ----------------------------------------------------------------
    def run(self) -> None:
        self.fetch_weights()
        with self.cond:
            if self.cfg.arbiter.autostart and self.control.run_id is None:
                self.new_run()
                self.control.running = True
                self.save_control()
        for lp in self.loops.values():
            for t in lp.threads:
                t.start()
        self.stop.wait()

    def close(self) -> None:
        """After ``stop``: every thread sees it within half a second (or its query's deadline), then the store."""
        self.outbox_wake.set()
        with self.cond:
            self.cond.notify_all()
        for t in [self.outbox_thread] + [t for lp in self.loops.values() for t in lp.threads]:
            if t.is_alive():
                t.join(timeout=1.5)
        self.store.close()


def serve(cfg: Config, bus: Bus, stop: threading.Event) -> None:
    arbiter = Arbiter(cfg, bus, stop)
    bus.announce()
    log.info("arbiter up (robots %s, schedule %s)", ", ".join(arbiter.loops), arbiter.schedule.mode)
    try:
        arbiter.run()
    finally:
        stop.set()
        arbiter.close()


def main(argv: list[str] | None = None) -> None:
    run_service("arbiter", serve, argv)


if __name__ == "__main__":
    main()
