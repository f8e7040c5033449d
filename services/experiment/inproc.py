"""The experiment's loop in one process: no services, the same task, learner and motion model.

Used for what needs no operator or many cheap repetitions: the classic NFQ
baseline (Riedmiller 2005: epsilon-greedy from random starts, plain
targets), the ablations and the parameter sweeps. It mirrors the arbiter's
episode loop (services/arbiter/service.py): the autonomy schedule decides
who acts each step, the scripted operator (services/teleop/scripted.py)
answers for the operator, the motion model is
``teleolearn.sim.fidelity.KinematicFidelity``, one NFQ cycle
(``teleolearn.learner.nfq.train_cycle``) follows every episode, and the
greedy policy is evaluated on the fixed test spots with the cost cap.
Rows have the same shape as the arbiter's history rows, so the statistics
and the report treat both alike.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from teleolearn.arbiter.schedule import Schedule
from teleolearn.config import Config
from teleolearn.learner import nfq
from teleolearn.sim.fidelity import KinematicFidelity
from teleolearn.task import Task, evaluation_spots, relative
from teleolearn.teleop.scripted import PROFILES, OperatorProfile, ScriptedOperator


@dataclass
class RunData:
    label: str
    seed: int
    source: str  # "stack" (real services) | "in-process"
    fidelity: str
    episodes: list[dict] = field(default_factory=list)
    evaluations: list[dict] = field(default_factory=list)
    steps: list[dict] = field(default_factory=list)
    train: list[dict] = field(default_factory=list)
    wall_s: float = 0.0
    error: str = ""


def evaluate(cfg: Config, task: Task, qnet, fidelity: KinematicFidelity, episode: int) -> dict:
    trials = []
    cap = cfg.eval.cost_cap
    for i, (pose, ball) in enumerate(evaluation_spots(cfg.eval)):
        fidelity.reset(pose, ball)
        cost, steps, success, path = 0.0, 0, False, [tuple(pose)]
        while cost < cap - 1e-9 and qnet is not None:
            d, a = relative(fidelity.pose, fidelity.ball)
            act = int(np.argmin(qnet.q([task.features(d, a)])[0]))
            fidelity.act(cfg.task.actions[act])
            steps += 1
            path.append(tuple(fidelity.pose))
            d, a = relative(fidelity.pose, fidelity.ball)
            cost += task.cost(d, a)
            if task.in_goal(d, a):
                success = True
                break
        trials.append({"spot": i, "start_pose": list(pose), "ball": list(ball), "cost": cost if success else min(cost, cap),
                       "steps": steps, "success": success, "path": [list(p) for p in path]})
    return {"episode": episode, "avg_cost": float(np.mean([t["cost"] for t in trials])),
            "success_rate": float(np.mean([t["success"] for t in trials])), "trials": trials}


def run(cfg: Config, seed: int, label: str, episodes: int, operator: str | OperatorProfile | None = "expert",
        epsilon: float = 0.0, stop_when_solved: bool = False, keep_steps: bool = True) -> RunData:
    """One run. ``operator=None``: no operator (classic NFQ, epsilon-greedy, plain targets)."""
    t0 = time.monotonic()
    cfg.learner.seed = seed
    task = Task(cfg.task)
    out = RunData(label, seed, "in-process", "kinematic")
    rng = np.random.default_rng(seed + 1000)
    sim = KinematicFidelity(cfg.sim, seed=seed)
    eval_sim = KinematicFidelity(cfg.sim, seed=seed + 500)
    a = cfg.arbiter
    schedule = Schedule(a.schedule if operator is not None else "agent", a.ramp_episodes, a.gated_step_up,
                        a.gated_override_cut)
    op = None
    if operator is not None:
        prof = PROFILES[operator] if isinstance(operator, str) else operator
        op = ScriptedOperator(OperatorProfile(**{**prof.__dict__, "seed": seed}), task.n_actions)
    samples: list[tuple] = []
    qnet = None
    for k in range(1, episodes + 1):
        share = schedule.for_episode(k)
        pose, ball = task.random_start(rng)
        sim.reset(pose, ball)
        if op is not None:
            op.new_episode()
        counts = {"operator": 0, "agent": 0, "override": 0}
        cost_sum, reached, n = 0.0, False, 0
        while n < cfg.task.max_steps:
            d, ang = relative(sim.pose, sim.ball)
            s = task.features(d, ang)
            if op is None:
                if qnet is None or rng.random() < epsilon:
                    act = int(rng.integers(task.n_actions))
                else:
                    act = int(np.argmin(qnet.q([s])[0]))
                who = "agent"
            elif qnet is not None and rng.random() < share:
                act, who = int(np.argmin(qnet.q([s])[0])), "agent"
                op.observe(d, ang)
            else:
                act, who = op.decide(d, ang), "operator"
            p0 = sim.pose
            sim.act(cfg.task.actions[act])
            d2, a2 = relative(sim.pose, sim.ball)
            c = task.cost(d2, a2)
            term = task.in_goal(d2, a2)
            samples.append((*s, act, *task.features(d2, a2), c, term, who != "agent"))
            if keep_steps:
                out.steps.append({"episode": k, "step": n, "action": act, "decided_by": who, "cost": c,
                                  "terminal": int(term), "pose": list(p0), "pose2": list(sim.pose),
                                  "distance": d2, "angle": a2, "ball": list(ball)})
            counts[who] += 1
            cost_sum += c
            n += 1
            if term:
                reached = True
                break
        out.episodes.append({"episode": k, "steps": n, "reached_goal": int(reached), "cost": cost_sum,
                             "operator_steps": counts["operator"], "agent_steps": counts["agent"],
                             "override_steps": counts["override"], "agent_share": share,
                             "mti": counts["agent"] / n if n else 0.0, "start_pose": list(pose), "ball": list(ball)})
        arr = np.array(samples, dtype=np.float64)
        smp = nfq.Samples(arr[:, 0:2], arr[:, 2].astype(int), arr[:, 3:5], arr[:, 5], arr[:, 6] > 0.5, arr[:, 7] > 0.5)
        qnet, st = nfq.train_cycle(smp, qnet, cfg.learner, task, k - 1)
        out.train.append({"episode": k, **st})
        ev = evaluate(cfg, task, qnet, eval_sim, k)
        out.evaluations.append(ev)
        schedule.after_evaluation(ev["success_rate"])
        if stop_when_solved and ev["success_rate"] >= 1.0:
            break
    out.wall_s = time.monotonic() - t0
    return out
