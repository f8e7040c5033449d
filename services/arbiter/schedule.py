"""The autonomy schedule: the probability that the agent decides a step.

- ``ramp`` (the thesis): p = min(1, (k - 1) / ramp_episodes) in episode k, whatever the agent can do;
- ``gated`` (default): the share grows by at most ``gated_step_up`` per episode and never above the
  last evaluation's success rate; each operator override cuts it by ``gated_override_cut``;
- ``operator`` / ``agent``: always one of them.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class Schedule:
    mode: str = "gated"
    ramp_episodes: int = 15
    step_up: float = 0.5
    override_cut: float = 0.5
    share: float = 0.0  # gated: the current share

    def for_episode(self, k: int) -> float:
        if self.mode == "ramp":
            return min(1.0, max(0.0, (k - 1) / self.ramp_episodes))
        if self.mode == "operator":
            return 0.0
        if self.mode == "agent":
            return 1.0
        return self.share

    def after_evaluation(self, success_rate: float) -> None:
        self.share = min(success_rate, self.share + self.step_up)

    def after_override(self) -> None:
        self.share *= self.override_cut
