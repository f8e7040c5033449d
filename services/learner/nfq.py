"""Modified Neural Fitted Q Iteration (thesis eq. 6.1), one training cycle.

Reads top to bottom: samples -> patterns (with the current Q-network) ->
a network trained by RPROP in C -> the new Q-network. Q is a cost to
minimise (0 at the goal).

Patterns, for a sample (s, a, s', c) with q' = Q(s', .):
- terminal (s' in S+): target c for (s, a);
- otherwise target c + gamma * min q' for (s, a);
- decided by the operator (or an override), with ``modified_targets``: every
  other action b != a also gets a pattern, target c + gamma * max q'
  ("the operator knew better"); at a goal step its c is the step cost (the
  other actions are not known to reach the goal), a setting.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from teleolearn.config import LearnerConfig, TaskConfig
from teleolearn.qnet import QNetwork
from teleolearn.rprop import MLP
from teleolearn.task import Task


@dataclass
class Samples:
    """Transitions as arrays (one row each)."""

    s: np.ndarray  # (n, 2) task features
    a: np.ndarray  # (n,) action index
    s2: np.ndarray  # (n, 2)
    cost: np.ndarray  # (n,)
    terminal: np.ndarray  # (n,) bool: reached S+
    by_operator: np.ndarray  # (n,) bool: decided by the operator or an override

    def __len__(self) -> int:
        return len(self.a)

    @classmethod
    def empty(cls) -> "Samples":
        return cls(np.zeros((0, 2)), np.zeros(0, int), np.zeros((0, 2)), np.zeros(0), np.zeros(0, bool), np.zeros(0, bool))


def new_network(cfg: LearnerConfig, n_actions: int, seed: int) -> MLP:
    out_act = "linear" if cfg.output == "linear" else "sigmoid"
    return MLP(
        layers=[2 + n_actions, *cfg.hidden, 1],
        activations=[cfg.hidden_activation] * len(cfg.hidden) + [out_act],
        seed=seed, init=cfg.init, init_range=cfg.init_range, dtype=np.float64,
    )


def goal_states(task: TaskConfig, n: int) -> np.ndarray:
    """``n`` fixed task-feature states inside S+ (distance <= goal, |angle| < goal angle), for hint-to-goal."""
    rng = np.random.default_rng(12345)
    d = rng.uniform(0.0, task.goal_distance_m, n) / task.distance_scale_m
    a = np.radians(rng.uniform(-task.goal_angle_deg, task.goal_angle_deg, n))
    return np.column_stack([np.minimum(d, 1.0), (a + np.pi) / (2 * np.pi)])


def make_patterns(samples: Samples, q_next: np.ndarray, task: TaskConfig, cfg: LearnerConfig):
    """Inputs (state, one-hot action) and cost targets, before output scaling."""
    n, na = len(samples), len(task.actions)
    gamma = task.gamma
    if cfg.q_clip:
        q_next = np.clip(q_next, 0.0, task.step_cost / (1.0 - gamma))
    chosen = np.where(samples.terminal, samples.cost, samples.cost + gamma * q_next.min(axis=1))
    rows_s, rows_a, targets = [samples.s], [samples.a], [chosen]
    if cfg.hint_to_goal > 0:
        hint = goal_states(task, cfg.hint_to_goal)
        for b in range(na):
            rows_s.append(hint)
            rows_a.append(np.full(len(hint), b))
            targets.append(np.full(len(hint), task.goal_cost))
    if cfg.modified_targets:
        op = np.flatnonzero(samples.by_operator)
        other_cost = samples.cost[op].copy()
        if cfg.operator_goal_other_target == "step_cost_plus_max":
            other_cost[samples.terminal[op]] = task.step_cost
        worst = other_cost + gamma * q_next[op].max(axis=1)
        for shift in range(1, na):
            rows_s.append(samples.s[op])
            rows_a.append((samples.a[op] + shift) % na)
            targets.append(worst)
    s = np.concatenate(rows_s)
    a = np.concatenate(rows_a).astype(int)
    x = np.zeros((len(a), 2 + na))
    x[:, :2] = s
    x[np.arange(len(a)), 2 + a] = 1.0
    return x, np.concatenate(targets).reshape(-1, 1)


def train_cycle(samples: Samples, current: QNetwork | None, cfg: LearnerConfig, task: Task, cycle: int) -> tuple[QNetwork, dict]:
    """One training cycle on all samples: ``cfg.iterations`` NFQ iterations (patterns regenerated with the
    network of the previous iteration each time); returns the new Q-network and its statistics."""
    version = current.version if current is not None else 0
    n = max(1, cfg.iterations)
    for i in range(n):
        current, stats = _iteration(samples, current, cfg, task, cycle * n + i)
    current.version = version + 1
    stats["iterations"] = n
    return current, stats


def _iteration(samples: Samples, current: QNetwork | None, cfg: LearnerConfig, task: Task, k: int) -> tuple[QNetwork, dict]:
    """One NFQ iteration (the k-th of the run): patterns from ``current``, a network trained on them."""
    scale = cfg.output_scale
    # 1. Targets from the current network (a fresh random one before the first cycle).
    if current is None:
        current = QNetwork(new_network(cfg, task.n_actions, cfg.seed), task, scale)
    q_next = current.q(samples.s2)
    x, y = make_patterns(samples, q_next, task.cfg, cfg)
    y_net = y / scale
    if cfg.output == "sigmoid" or cfg.output == "scaled_sigmoid":
        y_net = np.clip(y_net, 0.0, 1.0)  # what a sigmoid output can represent
    # 2. The network to train: fresh each cycle (Riedmiller) or warm-started (the thesis).
    if cfg.reinit_each_cycle or k == 0:
        net = new_network(cfg, task.n_actions, cfg.seed + k)
    else:
        net = current.net.copy()  # the current network keeps answering policy queries meanwhile
    # 3. Full-batch RPROP in C.
    res = net.train(
        x, y_net, epochs=cfg.epochs, algorithm=cfg.algorithm, eta_plus=cfg.eta_plus, eta_minus=cfg.eta_minus,
        delta0=cfg.delta0, delta_min=cfg.delta_min, delta_max=cfg.delta_max,
    )
    new = QNetwork(net, task, scale, current.version + 1)
    stats = {
        "patterns": int(len(y)), "samples": int(len(samples)), "epochs": int(res.epochs), "mse": float(res.mse),
        "target_max": float(y.max()) if len(y) else 0.0, "weight_max": float(np.abs(net.weights).max()),
    }
    return new, stats
