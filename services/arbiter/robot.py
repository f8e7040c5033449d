"""One robot's side of the arbiter: its episodes (a thread) and its evaluations (another thread, on the
robot's own headless eval robot). The run, the schedule, the policy and the store are the arbiter's
and shared by every robot of a fleet; the rules are ``arbiter.core``'s."""

from __future__ import annotations

import logging
import threading
import time
import uuid
from typing import TYPE_CHECKING

import numpy as np

from teleolearn import contract as c
from teleolearn.arbiter import core
from teleolearn.bus import SentQuery
from teleolearn.task import evaluation_spots

if TYPE_CHECKING:
    from teleolearn.arbiter.service import Arbiter

log = logging.getLogger("teleolearn.arbiter")


class Aborted(Exception):
    """The episode was reset, or the service is stopping."""


class SimRefused(Exception):
    """The sim answers, but cannot carry out or report an action (e.g. the robot left the world's bounds)."""


class RobotLoop:
    def __init__(self, arbiter: "Arbiter", robot: str, eval_robot: str, seed: int):
        self.a, self.robot, self.eval_robot = arbiter, robot, eval_robot
        self.ep: core.Episode | None = None
        self.evals = core.EvaluationQueue()
        self.reset_requested = False
        self.reopen_requested = False
        self.last_decided_by = ""
        self.sent_act: tuple[str, SentQuery] | None = None  # (tag, the act on its way), set at commit
        self.rng = np.random.default_rng(seed)
        self.threads = [threading.Thread(target=self.loop, name=f"episodes-{robot}", daemon=True),
                        threading.Thread(target=self.evaluator, name=f"evaluator-{robot}", daemon=True)]

    def publish(self, msg: c.Message) -> None:
        self.a.publish(msg)

    # ---- the episode loop ------------------------------------------------------------
    def loop(self) -> None:
        a = self.a
        while not a.stop.is_set():
            try:
                with a.cond:
                    ready = a.wait_until(self.may_start_episode, timeout=0.5)
                if ready:
                    self.run_episode()
            except Aborted:
                return
            except Exception:  # never silently: log it, wait, go on (the store is consistent)
                log.exception("robot %s: the episode loop failed; going on in 1 s", self.robot)
                a.stop.wait(1.0)

    def may_start_episode(self) -> bool:
        a = self.a
        if a.control.hold() or not a.sim_up():
            return False
        if a.store.open_episode(a.control.run_id, self.robot) is not None:
            return True  # a resumed episode goes on regardless
        n = a.cfg.arbiter.episodes
        if 0 < n < a.store.next_episode(a.control.run_id):
            return False  # the run's last episodes are under way (on other robots)
        return not a.cfg.arbiter.wait_for_evaluation or self.evals.idle  # experiments wait for the evaluation

    def run_episode(self) -> None:
        run_id = self.a.control.run_id
        row = self.a.store.open_episode(run_id, self.robot)
        ep = self.start_episode(run_id) if row is None else self.resume_episode(row)
        if ep is None:
            return
        with self.a.cond:
            # A schedule change that landed while the episode was being set up (the sim's reset or snapshot)
            # found no episode here to apply to: its share is taken now, when set_schedule can first see it.
            ep.share = self.a.schedule.for_episode(ep.index)
            self.ep = ep
        if ep.step == 0 and ep.phase == "closed":
            self.publish(c.EpisodeStart(robot=self.robot, run_id=run_id, episode_id=ep.episode_id, episode=ep.index,
                                        agent_share=ep.share, state=ep.state))
        log.info("%s: episode %d (%s) from step %d, agent share %.2f", self.robot, ep.index, ep.episode_id, ep.step,
                 ep.share)
        reached = interrupted = False
        try:
            while ep.step < self.a.cfg.task.max_steps:
                outcome = self.run_step(ep)
                if isinstance(outcome, core.Interrupted):
                    log.warning("%s: episode %d interrupted at step %d: %s", self.robot, ep.index, ep.step,
                                outcome.reason)
                    interrupted = True
                    break
                if outcome.terminal:
                    reached = True
                    break
        except Aborted:
            if self.a.stop.is_set():
                raise
        self.end_episode(ep, reached, interrupted)

    def start_episode(self, run_id: str) -> core.Episode | None:
        """A new episode, or None if another robot took the run's last one while the sim was reset."""
        a = self.a
        state = a.sim_query(a.keys.sim_reset(self.robot), c.ResetRequest())
        with a.cond:  # numbered and stored under the lock: a fleet's robots never share a number
            index = a.store.next_episode(run_id)
            if 0 < a.cfg.arbiter.episodes < index:
                return None
            share = a.schedule.for_episode(index)
            ep = core.Episode(run_id, str(uuid.uuid4()), index, share, state, state.world, robot=self.robot)
            a.store.new_episode(run_id, ep.episode_id, index, share, state, self.robot)
        return ep

    def resume_episode(self, row) -> core.Episode:
        a = self.a
        with a.cond:
            share = a.schedule.for_episode(row["episode"])
        snap = a.sim_query(a.keys.sim_snapshot(self.robot), c.SnapshotRequest())
        ep = core.Episode(row["run_id"], row["episode_id"], row["episode"], share, snap, row["world"],
                          step=row["steps"], cost=row["cost"], robot=self.robot)
        ep.counts = {"operator": row["operator_steps"], "agent": row["agent_steps"], "override": row["override_steps"]}
        if snap.world != ep.world:
            return ep  # the sim restarted meanwhile: the first step reports the interruption
        decision = a.store.decision(ep.episode_id)
        if decision is not None:
            ep.state = decision.state
            ep.restore(decision)  # accepted before the crash: it is carried out (or already was)
            if snap.tag == decision.tag:
                ep.start_walk()
                self.record(ep, snap)
        return ep

    # ---- one step --------------------------------------------------------------------
    def run_step(self, ep: core.Episode) -> core.StepOutcome | core.Interrupted:
        """One decision and one action."""
        if ep.state.world != ep.world:
            return core.Interrupted("the sim's world changed while the arbiter was away")
        while ep.phase != "committed":
            self.open_step(ep)
            with self.a.cond:
                self.wait_for_decision(ep)
        d = ep.start_walk()
        sent, self.sent_act = self.sent_act, None
        try:
            state2 = self.a.execute(self.robot, d.action, d.tag, ep.world, sent[1] if sent and sent[0] == d.tag else None)
        except SimRefused as e:
            return ep.abandon(str(e))
        return self.record(ep, state2)

    def open_step(self, ep: core.Episode) -> None:
        """Decide whose step it is (or decide again after a schedule change) and announce it."""
        a = self.a
        with a.cond:
            self.reopen_requested = False
            a.wait_until(lambda: not a.control.hold() or self.reset_requested)
            if self.reset_requested:
                raise Aborted()
            if ep.phase == "committed":
                return
            draw, ready, asks = self.rng.random(), a.agent_ready(), a.schedule.needs_confidence
        # The confidence schedule asks the policy first: whose step it is depends on its confidence.
        proposal = self.propose(ep) if asks and ready else None
        with a.cond:
            conf = proposal.confidence[proposal.action] if proposal is not None and proposal.confidence else None
            who = a.schedule.who(ep.share, draw, ready, conf, ep.counts["operator"])
        if who == "agent" and proposal is None:
            proposal = self.propose(ep)
        elif who == "operator":
            proposal = None
        with a.cond:
            if ep.phase == "committed":
                return
            who = "agent" if proposal is not None else "operator"
            if ep.phase == "closed":
                ep.open(who, proposal)
            elif not ep.reopen(who, proposal):
                return
            a.cond.notify_all()
        # The step is open before anyone hears of it: an operator answering at once is not refused.
        self.publish(c.Turn(robot=self.robot, run_id=ep.run_id, episode_id=ep.episode_id, episode=ep.index,
                            step=ep.step, who=who, state=ep.state))
        if proposal is not None:
            self.publish(c.Proposal(robot=self.robot, run_id=ep.run_id, episode_id=ep.episode_id, episode=ep.index,
                                    step=ep.step, action=proposal.action, q=list(proposal.q),
                                    confidence=list(proposal.confidence) if proposal.confidence else None,
                                    deadline_s=a.grace_s))

    def propose(self, ep: core.Episode) -> core.AgentProposal | None:
        qc = self.a.agent_qc(self.a.task.features(ep.state.distance, ep.state.angle))
        if qc is None:
            return None
        q, conf = qc
        return core.AgentProposal(int(np.argmin(q)), tuple(float(v) for v in q),
                                  None if conf is None else tuple(float(v) for v in conf),
                                  time.monotonic() + self.a.grace_s)

    def wait_for_decision(self, ep: core.Episode) -> None:
        """With the lock held: until the step is committed (a command, or the proposal's deadline), the
        schedule changes (reopen), or the episode is reset."""
        a = self.a
        while ep.phase != "committed":
            if self.reset_requested:
                raise Aborted()
            if self.reopen_requested:
                return
            if ep.phase == "proposal" and not a.control.hold() and time.monotonic() >= ep.proposal.deadline:
                self.commit(ep.commit_agent())
                return
            if a.stop.is_set():
                raise Aborted()
            left = ep.proposal.deadline - time.monotonic() if ep.phase == "proposal" else 0.2
            a.cond.wait(min(0.2, max(left, 0.001)))

    def command(self, cmd: c.OperatorCommand) -> core.Decision | core.Refusal:
        """With the lock held: an operator's command for this robot's open step."""
        if self.ep is None:
            return core.Refusal("no_episode", "no episode is running")
        result = self.ep.command(cmd, self.a.task.n_actions)
        if isinstance(result, core.Decision):
            self.commit(result)
        return result

    def commit(self, d: core.Decision) -> None:
        """With the lock held: the decision on disk first, then the walk is sent, then it counts (and is
        announced). The act goes out from the committing thread (an operator's command: Zenoh's) rather
        than after this robot's thread has woken: the walk is what the operator waits for."""
        a, ep = self.a, self.ep
        a.store.save_decision(d)
        self.sent_act = (d.tag, a.send_act(self.robot, d.action, d.tag))
        if d.decided_by == "override":
            a.schedule.after_override()
            ep.share = a.schedule.for_episode(ep.index)
            a.save_control()
        self.last_decided_by = d.decided_by
        self.publish(c.Accepted(robot=self.robot, run_id=ep.run_id, episode_id=d.episode_id, episode=ep.index,
                                step=d.step, action=d.action, decided_by=d.decided_by))
        a.cond.notify_all()

    def record(self, ep: core.Episode, state2: c.State) -> core.StepOutcome | core.Interrupted:
        outcome = ep.executed(state2, self.a.task)
        if isinstance(outcome, core.Interrupted):
            return outcome
        t = outcome.transition
        self.a.store.record_step(t, outcome.truncated, state2)
        self.a.outbox_wake.set()
        self.publish(c.StepDone(robot=self.robot, run_id=ep.run_id, episode_id=ep.episode_id, episode=ep.index,
                                step=t.step, action=t.a, decided_by=t.decided_by, cost=t.cost,
                                terminal=outcome.terminal, truncated=outcome.truncated, state=state2, mti=outcome.mti))
        with self.a.cond:
            self.a.cond.notify_all()
        return outcome

    def end_episode(self, ep: core.Episode, reached: bool, interrupted: bool) -> None:
        a = self.a
        with a.cond:
            self.reset_requested = False
            version = a.current_version_locked()
        end = ep.end(reached, interrupted)
        a.store.end_episode(end)
        a.outbox_wake.set()
        self.publish(end)
        log.info("%s: episode %d ended: %d steps, goal %s, MTI %.2f%s", self.robot, ep.index, ep.step, reached,
                 end.mti, ", interrupted" if interrupted else "")
        with a.cond:
            self.ep = None
            if a.cfg.eval.enabled and ep.step > 0:
                self.evals.episode_ended(ep.run_id, ep.index, version)
            a.episode_ended(ep)
            a.cond.notify_all()

    # ---- evaluations on this robot's eval robot ---------------------------------------
    def evaluator(self) -> None:
        a = self.a
        while not a.stop.is_set():
            with a.cond:
                job = self.evals.take()
                if job is None:
                    a.cond.wait(0.2)
                    continue
            try:
                self.evaluate(job)
            except Aborted:
                return
            except Exception:
                log.exception("%s: evaluation of episodes %s failed", self.robot, list(job.episodes))
            finally:
                with a.cond:
                    self.evals.done()
                    a.cond.notify_all()

    def evaluate(self, job: core.EvaluationJob) -> None:
        a = self.a
        pinned = a.pinned_policy(job)
        if pinned is None:
            log.warning("no evaluation after episode %d: no policy could be pinned (is a learner up?)",
                        job.episodes[-1])
            return
        policy, version = pinned
        world = BusTrialWorld(a, self.eval_robot)
        trials = []
        for i, (pose, ball) in enumerate(evaluation_spots(a.cfg.eval)):
            trial = self.trial(i, pose, ball, policy, world, f"eval/{job.run_id}/{job.episodes[-1]}/{i}")
            if trial is None:
                log.warning("evaluation after episode %d abandoned: the pinned policy v%d stopped answering, "
                            "or the eval robot kept restarting", job.episodes[-1], version)
                return
            trials.append(trial)
        ev = core.summarise(job.run_id, job, version, trials, self.robot)
        a.evaluated(ev)
        log.info("%s: evaluation of episodes %s (weights v%d): avg cost %.2f, success %.0f%%", self.robot,
                 list(job.episodes), version, ev.avg_cost, 100 * ev.success_rate)

    def trial(self, i, pose, ball, policy, world, tag) -> c.Trial | None:
        """A trial, run again from its start if the eval robot's world is replaced under it."""
        for attempt in range(3):
            try:
                return core.run_trial(i, pose, ball, policy, world, self.a.task, self.a.cfg.eval.cost_cap,
                                      f"{tag}/{attempt}")
            except core.WorldChanged as e:
                log.warning("%s; running the trial again", e)
        return None


class BusTrialWorld(core.TrialWorld):
    """A headless eval robot over the bus: only its robot's evaluator thread uses it, one trial at a time."""

    def __init__(self, arbiter: "Arbiter", robot: str):
        self.arbiter, self.robot = arbiter, robot
        self.world = ""

    def reset(self, pose, ball) -> c.State:
        st = self.arbiter.sim_query(self.arbiter.keys.sim_reset(self.robot), c.ResetRequest(pose=pose, ball=ball))
        self.world = st.world
        return st

    def act(self, action: int, tag: str) -> c.State:
        return self.arbiter.execute(self.robot, action, tag, self.world)
