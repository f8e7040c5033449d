"""One typed configuration for the whole system (CleanRL style).

Every number of the thesis's experiment (chapter 6; docs/experiment.md) is a field here.
Two profiles:

- ``thesis``: exactly what the thesis states (sigmoid output, warm start,
  action 3 printed with y = +0.1, the fixed autonomy ramp);
- ``default``: the project's best measured setting (mirrored action 3,
  re-initialised network each cycle, linear output, hint-to-goal patterns,
  performance-gated autonomy).

Overrides come from a TOML/JSON file (``--config FILE``) and from the command
line (``--set learner.epochs=500``). Each service reads its own section.
Every value is checked against its field's type when it is loaded: an
enumerated setting is a ``Literal`` and anything else is refused with one
line naming the valid values (:class:`ConfigError`; the entry points exit 2).
A list setting also takes a single value (``--set bus.connect=tcp/h:7447``).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import math
import sys
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from teleolearn.contract import Move  # moveTo(x, y, theta): metres, metres, radians, robot frame


@dataclass
class BusConfig:
    """How a service reaches Zenoh. Explicit endpoints, no multicast scouting."""

    namespace: str = "default"
    # Endpoints this session connects to (the router's); empty means none.
    connect: list[str] = field(default_factory=lambda: ["tcp/127.0.0.1:7447"])
    # Endpoints this session listens on (only the router normally listens).
    listen: list[str] = field(default_factory=list)
    mode: Literal["client", "peer", "router"] = "client"
    query_timeout_s: float = 10.0
    # A folder from `teleolearn-certs` (ca.pem, <role>.pem, <role>.key). Set: every endpoint must be tls/,
    # each session shows its role's certificate (mTLS) and the router applies deploy/acl.py (default deny).
    certs: str = ""


@dataclass
class TaskConfig:
    """Predator and prey: walk to the ball (thesis ch. 6)."""

    distance_scale_m: float = 5.0  # state distance = min(d / scale, 1)
    start_distance_m: tuple[float, float] = (0.5, 4.5)
    goal_distance_m: float = 0.5  # S+: d <= 0.5 m ...
    goal_angle_deg: float = 30.0  # ... and |alpha| < 30 degrees
    step_cost: float = 0.1
    goal_cost: float = 0.0
    gamma: float = 0.99
    max_steps: int = 100  # a training episode is truncated (not terminal) here
    actions: tuple[Move, ...] = (
        (0.25, 0.0, 0.0),  # walk straight
        (0.1, 0.1, math.pi / 6),  # turn left
        (0.1, -0.1, -math.pi / 6),  # turn right, mirrored (the thesis prints y = +0.1)
    )
    action_names: tuple[str, ...] = ("walk", "left", "right")


@dataclass
class EvalConfig:
    """Fixed test spots after every episode; greedy policy; cost cap."""

    spot_distances_m: tuple[float, ...] = (1.0, 3.0)
    spot_bearings_deg: tuple[float, ...] = (0.0, 90.0, -90.0, 180.0)
    cost_cap: float = 5.0  # a trial is cut here (about 50 steps) and fails
    enabled: bool = True


@dataclass
class LearnerConfig:
    """Modified NFQ (thesis eq. 6.1) trained by RPROP through libs/rprop_c."""

    hidden: tuple[int, ...] = (20, 20)
    hidden_activation: Literal["sigmoid", "tanh", "linear", "relu"] = "sigmoid"
    # sigmoid: the thesis (caps Q near 1.09); scaled_sigmoid: targets / output_scale
    # through a sigmoid; linear: unbounded output.
    output: Literal["sigmoid", "scaled_sigmoid", "linear"] = "linear"
    output_scale: float = 1.0
    epochs: int = 1000
    algorithm: Literal["rprop+", "rprop-", "irprop+", "irprop-", "backprop"] = "irprop-"
    eta_plus: float = 1.2
    eta_minus: float = 0.5
    delta0: float = 0.1
    delta_min: float = 1e-6
    delta_max: float = 50.0
    init: Literal["uniform", "fan_in"] = "uniform"  # uniform: U(+-init_range)
    init_range: float = 0.5
    reinit_each_cycle: bool = True  # Riedmiller's NFQ; the thesis warm-starts
    # Target for the non-chosen actions of an operator's goal step (thesis silent).
    operator_goal_other_target: Literal["step_cost_plus_max", "max"] = "step_cost_plus_max"
    modified_targets: bool = True  # eq. 6.1; False = plain NFQ targets
    # Clip the Q(s', .) used in targets to [0, step_cost / (1 - gamma)], the range a discounted cost can take
    # (keeps the eq. 6.1 max-targets from feeding on the network's own extrapolation). Default since
    # 2026-12-15, on the stabilised default below, 10 seeds x 30 episodes, paired by seed: through the stack
    # every later evaluation succeeds from episode 2 [1-10] against 5.5 [1-19] without it (earlier on 5
    # seeds, later on 1), independent from 4 against 6.5, steps 1.12x the optimum against 1.24x, operator
    # decisions until independence 30 against 36.5; in-process 4 against 5.5 (earlier on 6, later on 1).
    # Free at training time. The thesis does not clip.
    q_clip: bool = True
    # Riedmiller's hint-to-goal heuristic: this many artificial states inside S+, every action target goal_cost.
    # On the stabilised default it no longer changes the headline (docs/report-full, 10 seeds, in-process: every
    # later evaluation succeeds from 5 [1.4-14.4] without it, 5.5 [2-12] with it), but without it the largest
    # training target grows to 3.4e4 against 2.8: kept for that. The thesis does not use it.
    hint_to_goal: int = 50
    # NFQ iterations per training cycle (one cycle after each episode); the thesis does one. Each iteration
    # propagates costs one step further back from the goal.
    iterations: int = 1
    # Stabilisation. The defaults are the best combination of the tuning sweeps (docs/report-full/tuning.md:
    # 10 seeds x 30 episodes each, in-process, expert operator): an ensemble of 5 within 5000 patterns x networks,
    # the promotion gate on 200 starts and a DQfD margin of 0.1 — every later evaluation succeeds from episode
    # 5.5 [2-12] (10/10 seeds), independent from 6.5, 14 pass/fail flips over all seeds; the single network
    # (the previous default) 27 [14-31] (8/10), 27.5, 84 flips. Alone, the gate gave 9-11, the ensemble 18.5,
    # the margin 22, averaging over cycles 22.5; weight decay, early stopping and clipped targets did not help.
    # Each piece taken out of this default (docs/report-full's ablations, the same 10 seeds): no gate 15.5,
    # one network 8, no margin 7.5; adding averaging over 5 cycles 5.5, weight decay 6.5, early stopping 6.
    # Clipping (q_clip, above) on this default: 4 [1.2-12.1], earlier on 6 of the 10 seeds, later on 1 — and
    # through the stack 2 against 5.5: adopted.
    ensemble: int = 5  # networks trained per cycle (one C call, a thread per network); Q is their mean
    ensemble_budget: int = 5000  # at most this many patterns x networks per cycle (fewer networks on more data); 0: no cap
    average_cycles: int = 1  # the acting Q is the mean over the last this-many cycles' networks (targets: the newest)
    weight_decay: float = 0.0  # L2 in RPROP's objective: E + weight_decay / 2 * sum(w^2)
    heldout: float = 0.0  # share of the patterns held out for early stopping (the best held-out epoch is kept)
    patience: int = 0  # with heldout: stop after this many epochs without a new best (0: train every epoch)
    margin: float = 0.1  # DQfD large margin: the operator's other actions cost at least its action's target + margin
    # Promotion gate: a new policy acts only if it succeeds from at least as many of this many fresh random starts
    # (on the fitted motion model, teleolearn.learner.gate) as the acting one; 0: every new policy acts.
    gate_starts: int = 200
    gate_cost_cap: float = 5.0  # a gate trial fails at this cost, like the evaluation's (eval.cost_cap)
    dtype: Literal["float64", "float32"] = "float64"  # training and acting
    threads: int = 0  # 0: one per core, up to one per network; results do not depend on it
    seed: int = 0
    train: bool = True  # False: store samples but never train (tests' control arm)


@dataclass
class ArbiterConfig:
    """Who decides each step."""

    schedule: Literal["gated", "ramp", "operator", "agent", "confidence"] = "gated"
    ramp_episodes: int = 15  # ramp: p = min(1, (k - 1) / ramp_episodes) in episode k
    # gated: the agent's share moves towards its last evaluation's success rate,
    # and is cut by this factor each time the operator overrides it.
    gated_step_up: float = 0.5
    gated_override_cut: float = 0.5
    # confidence (ThriftyDAgger-style): the agent acts where its confidence in its greedy action (the learner's
    # ensemble vote) is at least this, the operator elsewhere, at most operator_budget decisions per episode
    confidence_threshold: float = 0.8
    operator_budget: int = 100
    # realtime pace: how long the agent's proposal waits for an operator to override it (fast pace: 0).
    # 1.5 s: a person who sees "agent proposes: left" needs about a second to decide and tap.
    proposal_grace_s: float = 1.5
    seed: int = 0
    episodes: int = 0  # 0: run until stopped; >0: the run ends after that many
    autostart: bool = False  # start a run (and its first episode) as soon as the sim is up
    fresh: bool = False  # at start, end the stored run (it is kept) and begin a new one
    # the agent acts only while an operator's page holding the control seat is connected
    # (the gateway's liveliness token alive/operator/<client>); otherwise the run waits
    deadman: bool = False
    # Evaluate after each episode with weights at least that new; wait this long for them.
    eval_wait_s: float = 120.0
    # Start the next episode only after the last one's evaluation (reproducible experiments);
    # otherwise it runs beside the next episode, so that the operator is not kept waiting.
    wait_for_evaluation: bool = False


@dataclass
class SimConfig:
    # dynamic: the MuJoCo NAO walking (the real thing, the default); kinematic: the motion model
    # fitted to it (not physics; tests and large sweeps set it explicitly)
    fidelity: Literal["dynamic", "kinematic"] = "dynamic"
    pace: Literal["fast", "realtime"] = "fast"
    # kinematic fidelity until the fit to the dynamic walk exists:
    # commanded moveTo plus Gaussian noise (sd of x, y in metres, theta in radians).
    noise_sd: tuple[float, float, float] = (0.01, 0.01, math.radians(2.0))
    # kinematic fidelity: the spread it draws each action's displacement with. fitted: the closed-loop walk's
    # own (about 1 mm and 0.1 degrees); open_loop: the open-loop walk's, around the same means (a robustness row)
    kinematic_noise: Literal["fitted", "open_loop"] = "fitted"
    action_duration_s: float = 4.0
    display_hz: float = 10.0
    ball_radius_m: float = 0.05
    seed: int = 0
    # dynamic fidelity (MuJoCo NAO): physics step; the floor drawn at each reset: friction uniform
    # in this range, a slope uniform in [0, slope_deg_max] degrees falling towards a random heading
    physics_dt: float = 0.0025
    friction: tuple[float, float] = (0.5, 1.2)
    slope_deg_max: float = 3.0
    # after a fall the dynamic robot gets up by its own motion (get_up), or is stood up where it lies
    # (reset_in_place: a person puts it back, declared as such in the state)
    recovery: Literal["get_up", "reset_in_place"] = "get_up"


@dataclass
class FleetConfig:
    """The robots: each one people teach has its own headless evaluation robot (same order). One robot is
    ("operator",) with ("eval",); a fleet teaching one learner, e.g. ("r1", "r2") with ("r1-eval", "r2-eval")."""

    robots: tuple[str, ...] = ("operator",)
    eval_robots: tuple[str, ...] = ("eval",)


@dataclass
class StoreConfig:
    data_dir: str = "data"


@dataclass
class GatewayConfig:
    host: str = "127.0.0.1"
    port: int = 8000
    # A token, or its hash "sha256:<hex>" (what every dump of the config holds: see Config.to_dict).
    operator_token: str = ""  # empty: generated at start and printed
    viewer_token: str = ""
    # HTTPS: a PEM certificate and its key (e.g. certs/gateway.pem from teleolearn-certs); empty: plain HTTP.
    certificate: str = ""
    private_key: str = ""
    max_body_bytes: int = 65536  # a larger request body is refused (413) before it is read
    header_timeout_s: float = 10.0  # a connection that has not sent its request head by then is closed
    max_connections: int = 1024  # open HTTP + WebSocket connections; beyond it new ones get 503


@dataclass
class Config:
    profile: Literal["default", "thesis"] = "default"
    bus: BusConfig = field(default_factory=BusConfig)
    task: TaskConfig = field(default_factory=TaskConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    learner: LearnerConfig = field(default_factory=LearnerConfig)
    arbiter: ArbiterConfig = field(default_factory=ArbiterConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    fleet: FleetConfig = field(default_factory=FleetConfig)
    store: StoreConfig = field(default_factory=StoreConfig)
    gateway: GatewayConfig = field(default_factory=GatewayConfig)

    def to_dict(self) -> dict:
        """Every setting, the gateway's tokens as hashes: what is written anywhere (files, stores, logs)."""
        d = dataclasses.asdict(self)
        for key in ("operator_token", "viewer_token"):
            d["gateway"][key] = hashed_token(d["gateway"][key])
        return d


def hashed_token(token: str) -> str:
    """``sha256:<hex>`` of a token (a hash is kept as it is; empty stays empty)."""
    if not token or token.startswith("sha256:"):
        return token
    return "sha256:" + hashlib.sha256(token.encode()).hexdigest()


def thesis_overrides() -> dict:
    """The thesis exactly as written (chapter 6)."""
    return {
        "task": {"actions": [(0.25, 0.0, 0.0), (0.1, 0.1, math.pi / 6), (0.1, 0.1, -math.pi / 6)]},
        "learner": {"output": "sigmoid", "output_scale": 1.0, "reinit_each_cycle": False, "hint_to_goal": 0,
                    "q_clip": False, "iterations": 1, "ensemble": 1, "ensemble_budget": 0, "average_cycles": 1, "weight_decay": 0.0,
                    "heldout": 0.0, "patience": 0, "margin": 0.0, "gate_starts": 0,
                    "dtype": "float64", "epochs": 1000},
        "arbiter": {"schedule": "ramp"},
    }


PROFILES = {"default": dict, "thesis": thesis_overrides}


class ConfigError(ValueError):
    """A setting that does not exist or does not fit its type; the message is one line."""


def _scalar(tp, value):
    if typing.get_origin(tp) is Literal:
        choices = typing.get_args(tp)
        if value not in choices or type(value) is not type(choices[0]):
            raise ConfigError(f"{value!r} is not one of {', '.join(map(str, choices))}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"expected a number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"expected a string, got {value!r}")
        return value
    raise ConfigError(f"cannot set a {tp} from {value!r}")


def _parse(tp, text: str):
    """A command-line string: JSON for anything but a string (or a string choice, or a list of strings)."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        if tp is str or typing.get_origin(tp) is Literal:
            return text
        args = typing.get_args(tp)
        if typing.get_origin(tp) in (list, tuple) and args and args[0] is str:
            return text  # one item of a list of strings, e.g. bus.connect=tcp/127.0.0.1:7447
        raise ConfigError(f"cannot read {text!r} as {getattr(tp, '__name__', tp)}") from None


def _coerce(tp, value):
    """Turn a parsed value (from TOML, JSON or a CLI string) into the field's type."""
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"expected a table for {tp.__name__}, got {value!r}")
        return value
    if isinstance(value, str) and tp is not str:
        value = _parse(tp, value)
    if origin not in (tuple, list):
        return _scalar(tp, value)
    args = typing.get_args(tp)
    variable = origin is list or (len(args) == 2 and args[1] is Ellipsis)
    if variable and not isinstance(value, (list, tuple)):
        value = [value]  # a list setting takes a single value
    if not isinstance(value, (list, tuple)):
        raise ConfigError(f"expected a list, got {value!r}")
    if origin is list:
        return [_coerce(args[0], v) for v in value]
    if variable:
        return tuple(_coerce(args[0], v) for v in value)
    if len(args) != len(value):
        raise ConfigError(f"expected {len(args)} values, got {value!r}")
    return tuple(_coerce(a, v) for a, v in zip(args, value))


def _apply(obj, overrides: dict, path: str = "") -> None:
    hints = typing.get_type_hints(type(obj))
    for key, value in overrides.items():
        if key not in hints:
            raise ConfigError(f"unknown setting {path}{key}")
        tp = hints[key]
        if dataclasses.is_dataclass(tp):
            _apply(getattr(obj, key), _coerce(tp, value), f"{path}{key}.")
        else:
            try:
                setattr(obj, key, _coerce(tp, value))
            except ConfigError as e:
                raise ConfigError(f"{path}{key}: {e}") from None


def _dotted(assignments: list[str]) -> dict:
    out: dict = {}
    for item in assignments:
        if "=" not in item:
            raise ConfigError(f"override {item!r} is not of the form section.key=value")
        dotted, value = item.split("=", 1)
        node = out
        parts = dotted.strip().split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = value
    return out


def load(profile: str = "default", file: str | Path | None = None, sets: list[str] = ()) -> Config:
    """Build a config: profile, then the file, then command-line assignments."""
    if profile not in PROFILES:
        raise ConfigError(f"unknown profile {profile!r}; choose one of {', '.join(sorted(PROFILES))}")
    cfg = Config(profile=profile)
    _apply(cfg, PROFILES[profile]())
    if file:
        try:
            text = Path(file).read_text()
            data = json.loads(text) if str(file).endswith(".json") else tomllib.loads(text)
        except (OSError, UnicodeDecodeError, ValueError) as e:  # JSON and TOML errors are ValueErrors
            raise ConfigError(f"config file {file}: {e}") from None
        if not isinstance(data, dict):
            raise ConfigError(f"config file {file}: expected a table of settings")
        if "profile" in data and data["profile"] != profile:
            prof = data.pop("profile")
            cfg = load(prof)
        data.pop("profile", None)
        _apply(cfg, data)
    _apply(cfg, _dotted(list(sets)))
    return cfg


def from_dict(data: dict) -> Config:
    """Rebuild a config written by ``Config.to_dict`` (e.g. passed to a subprocess)."""
    data = dict(data)
    cfg = Config()
    _apply(cfg, {"profile": data.pop("profile", "default")})
    _apply(cfg, data)
    return cfg


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--profile", default="default", help=f"one of {', '.join(sorted(PROFILES))}")
    parser.add_argument("--config", help="TOML or JSON file of overrides")
    parser.add_argument(
        "--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
        help="override one setting, e.g. --set learner.epochs=500 (repeatable)",
    )


def from_args(args: argparse.Namespace, prog: str = "teleolearn") -> Config:
    """The config a command line asks for; a bad setting exits 2 with one line on stderr (no traceback)."""
    try:
        return load(args.profile, args.config, args.set)
    except ConfigError as e:
        print(f"{prog}: bad setting: {e}", file=sys.stderr, flush=True)
        raise SystemExit(2) from None
