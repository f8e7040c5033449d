"""The simulation: the walking NAO's speed, accuracy on its own senses, and falls; the kinematic mode's speed.

Every figure is printed beside its baseline measured in the same run:

1. ``physics_rtf``: bare MuJoCo physics of the same model (the robot standing)
   on one thread — the bound the walk works against — run for 2 s of sim
   after each episode, so that it shares the machine's load with the walk;
   ``rtf``: the walk as users run it (IK every 20 ms, actuator targets every
   10 ms, the state estimator every 10 ms, footstep correction each step),
   sim seconds per CPU second over the random actions.
2. Random thesis actions (``--actions``, default 1000), chained as in
   episodes of 10, each episode on a new floor drawn at reset as users run
   it (friction uniform in ``sim.friction``, slope up to
   ``sim.slope_deg_max``): ``falls_per_1000`` overall and per floor
   condition, moveTo error per action, and the estimator's drift: the gap
   between where the robot believes it is and where it is after the 10
   actions.
3. The three-way table: the final-pose error of the thesis's actions and of
   a backward and a sideways move (``--runs`` each, after a random warm-up
   action, random pose and floor), with the loop closed three ways:
   ``none`` (open loop, no final-step bias), ``estimator`` (the robot's own
   odometry: the default) and ``ground_truth`` (MuJoCo's pose: a bound no
   robot has). Errors are measured on ground truth after settling:
   translation in % of the commanded translation, heading in degrees.
   ``moveto_error_estimator_pct`` is the worst of the thesis actions' mean
   errors with the estimator, ``heading_error_estimator_deg`` likewise.
4. ``forward_speed_mps``: steady walking speed in the middle of a 1 m moveTo;
   reference: NAOqi's default walk, about 0.1 m/s.
5. ``kinematic_actions_per_s`` beside the dynamic fidelity's actions per second.
6. Shoves: per direction (8 headings) and phase (standing; mid-walk, 1 s
   into the walk action, the right foot carrying the robot), the largest
   0.2 s push at the torso up to which every push is survived, in 0.5 N
   steps from 0.5 N (survival is not monotone in the force: a bisection
   steps over the weak shoves that fell it). Baselines in the same run:
   without capture steps (the ankle strategy alone: the walk as it was
   before them), capture steps within the walk's force ranges (no burst at
   the stall torque), neither capture steps nor the ankle strategy, capture
   steps whose swing ignores the FSRs (``without_touch_down``), and neither
   the arms swung out nor the ankles rolled against a sideways tilt
   (``without_arms_and_ankle_roll``). ``push_survived_n_min`` is the
   smallest over directions and phases. Beside them, what the soles on the
   floor at the onset hold without a step (``push_held_without_a_step_n``,
   the inverted pendulum's bound, ground truth), and the target it implies
   (``push_target_n``: 20 N, or that bound mid-walk pushed towards the foot
   carrying the robot, where no foot can step out); ``push_short_of_target_n``
   is the largest shortfall. ``push_survival_grid``: how many of three
   robots (seeds 1-3) stay up at 4, 6, ... 22 N, per direction and phase, by
   default, without capture steps, without touch-down and without the arms
   and the ankle roll. ``--only shoves`` runs this alone.
7. Get-up: falls from the front and from the back (shoved over standing and
   mid-walk, default floors), the robot's own get-up: ``getup_success_front``
   / ``_back`` (stood within two attempts) and the median sim seconds from the
   fall's detection to standing still. Baselines: the same motion with the
   servos held to the walk's force ranges (the MJCF's), and
   ``reset_in_place`` (a person stands it up: 0 s). ``--only getup`` runs
   this alone.

Writes bench/results/sim.json. ``python bench/bench_sim.py --quick`` for a short run.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
from datetime import datetime, timezone
from pathlib import Path

import mujoco
import numpy as np
from tqdm import tqdm

from teleolearn.config import Config, SimConfig
from teleolearn.sim.dynamic import DynamicFidelity
from teleolearn.sim.fidelity import KinematicFidelity
from teleolearn.sim.walk.capture import GRAVITY, held_without_a_step_n, hull, sole_corners
from teleolearn.sim.walk.engine import planar
from teleolearn.sim.walk.params import WalkParams
from teleolearn.sim.world import NaoWorld
from teleolearn.task import apply_move, wrap_angle

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
TARGETS = {"rtf": 40.0, "falls_per_1000": 0.0, "moveto_error_estimator_pct": 2.0, "heading_error_estimator_deg": 1.5,
           "sim_s_per_action": 4.0, "forward_speed_mps": 0.15, "push_survived_n_min": 20.0}
THESIS = [tuple(a) for a in Config().task.actions]
OTHER = [(-0.2, 0.0, 0.0), (0.0, 0.2, 0.0)]  # backward, sideways
FEEDBACKS = ("none", "estimator", "ground_truth")


def key(move) -> str:
    return str(tuple(round(v, 4) for v in move))


def physics_rtf(seconds: float, dt: float) -> tuple[float, float]:
    """(CPU-time, wall-clock) real-time factor of bare physics."""
    w = NaoWorld(timestep=dt)
    w.reset((0.0, 0.0, 0.0))
    n = int(seconds / dt)
    c, t = time.process_time(), time.perf_counter()
    mujoco.mj_step(w.model, w.data, nstep=n)  # every sensor in every step, as MuJoCo steps a model
    return n * dt / (time.process_time() - c), n * dt / (time.perf_counter() - t)


def make(feedback: str, seed: int, cfg: SimConfig | None = None) -> DynamicFidelity:
    params = WalkParams() if feedback != "none" else WalkParams(final_bias_m=0.0, final_bias_m_per_rad=0.0,
                                                                  final_bias_back_m=0.0, final_bias_y_per_rad=0.0)
    fid = DynamicFidelity(cfg or SimConfig(fidelity="dynamic"), seed=seed, params=params)
    fid.controller.feedback = feedback
    return fid


def random_pose(rng) -> tuple[float, float, float]:
    return float(rng.uniform(-2, 2)), float(rng.uniform(-2, 2)), float(rng.uniform(-math.pi, math.pi))


def error(start, move, reached) -> tuple[float, float, float]:
    """(metres, % of the commanded translation, signed degrees) of ``reached`` against the target."""
    target = apply_move(start, move)
    err = math.hypot(reached[0] - target[0], reached[1] - target[1])
    return err, 100 * err / max(1e-9, math.hypot(move[0], move[1])), math.degrees(wrap_angle(reached[2] - target[2]))


def stats(rows: list[tuple[float, float, float]]) -> dict:
    a = np.array(rows) if rows else np.zeros((0, 3))
    if not len(a):
        return {"n": 0}
    return {"n": len(a), "error_m_mean": float(a[:, 0].mean()), "error_m_worst": float(a[:, 0].max()),
            "error_pct_mean": float(a[:, 1].mean()), "error_pct_worst": float(a[:, 1].max()),
            "error_deg_mean_abs": float(np.abs(a[:, 2]).mean()), "error_deg_worst": float(np.abs(a[:, 2]).max()),
            "error_deg_bias": float(a[:, 2].mean())}


FRICTION_BINS = (0.5, 0.7, 0.9, 1.2001)
SLOPE_BINS = (0.0, 1.0, 2.0, 3.0001)


def run_episodes(n: int, seed: int, length: int = 10) -> dict:
    """Chained random thesis actions with the default walk, ``length`` per episode, each episode on a
    new floor (the defaults: friction and slope drawn at reset): falls per floor condition, errors,
    the estimator's drift over the episode, speed."""
    fid = DynamicFidelity(SimConfig(fidelity="dynamic"), seed=seed)
    bare = NaoWorld(timestep=fid.world.model.opt.timestep)  # the baseline, interleaved: the same load for both
    bare.reset((0.0, 0.0, 0.0))
    bare_n = max(1, round(2.0 / bare.model.opt.timestep))
    rng = np.random.default_rng(seed)
    rows: dict[int, list] = {i: [] for i in range(len(THESIS))}
    durations: dict[int, list] = {i: [] for i in range(len(THESIS))}
    floors, falls, drift_m, drift_deg = [], [], [], []
    sim, wall, cpu, bare_sim, bare_cpu = 0.0, 0.0, 0.0, 0.0, 0.0
    episodes = max(1, n // length)
    for _ in tqdm(range(episodes), desc=f"random thesis actions ({length} per floor)", mininterval=5):
        fid.reset(random_pose(rng), (0.0, 0.0))
        floors.append(fid.floor)
        falls.append(0)
        for _ in range(length):
            i = int(rng.integers(len(THESIS)))
            start = fid.pose
            t, c = time.perf_counter(), time.process_time()
            res = fid.act(THESIS[i])
            wall += time.perf_counter() - t
            cpu += time.process_time() - c
            sim += res.duration
            if res.fell:
                falls[-1] += 1
                continue
            rows[i].append(error(start, THESIS[i], res.pose))
            durations[i].append(res.duration)
        c = time.process_time()
        mujoco.mj_step(bare.model, bare.data, nstep=bare_n)
        bare_cpu += time.process_time() - c
        bare_sim += bare_n * bare.model.opt.timestep
        est, true = fid.estimated_pose, fid.pose
        drift_m.append(math.hypot(est[0] - true[0], est[1] - true[1]))
        drift_deg.append(abs(math.degrees(wrap_angle(est[2] - true[2]))))
    per = {key(m): stats(rows[i]) | {"sim_s_mean": float(np.mean(durations[i])), "sim_s_max": float(np.max(durations[i]))}
           for i, m in enumerate(THESIS) if rows[i]}
    n = episodes * length
    return {"actions": n, "falls": sum(falls), "falls_per_1000": 1000.0 * sum(falls) / n, "sim_s": sim, "wall_s": wall,
            "cpu_s": cpu, "rtf": sim / cpu, "rtf_wall": sim / wall, "wall_s_per_action": wall / n,
            "physics_rtf_interleaved": bare_sim / bare_cpu,
            "cpu_s_per_action": cpu / n, "actions_per_s": n / cpu, "per_action": per,
            "falls_by_floor": falls_by_floor(floors, falls, length),
            "capture_steps": fid.controller.recoveries,  # none unshoved: the walk the kinematic fit measured
            "estimator_drift": {"episodes": episodes, "actions_per_episode": length,
                                "position_m_mean": float(np.mean(drift_m)), "position_m_worst": float(np.max(drift_m)),
                                "heading_deg_mean": float(np.mean(drift_deg)), "heading_deg_worst": float(np.max(drift_deg))}}


def falls_by_floor(floors: list[dict], falls: list[int], length: int) -> list[dict]:
    """Fall rate per (friction, slope) bin of the floors drawn."""
    out = []
    for f0, f1 in zip(FRICTION_BINS, FRICTION_BINS[1:]):
        for s0, s1 in zip(SLOPE_BINS, SLOPE_BINS[1:]):
            k = [i for i, fl in enumerate(floors) if f0 <= fl["friction"] < f1 and s0 <= fl["slope_deg"] < s1]
            n = len(k) * length
            out.append({"friction": [f0, round(f1, 2)], "slope_deg": [s0, round(s1, 2)], "actions": n,
                        "falls": sum(falls[i] for i in k), "falls_per_1000": 1000.0 * sum(falls[i] for i in k) / n if n else None})
    return out


def three_way(runs: int, seed: int) -> dict:
    """Final-pose error per move and per feedback, same protocol for each."""
    out: dict[str, dict] = {}
    for fb in FEEDBACKS:
        fid = make(fb, seed)
        rng = np.random.default_rng(seed)  # the same poses, warm-ups and floors for each feedback
        out[fb] = {}
        for move in tqdm(THESIS + OTHER, desc=f"three-way: {fb}", mininterval=5):
            rows, falls = [], 0
            for _ in range(runs):
                fid.reset(random_pose(rng), (0.0, 0.0))
                fid.act(THESIS[int(rng.integers(len(THESIS)))])
                start = fid.pose
                res = fid.act(move)
                if res.fell:
                    falls += 1
                    continue
                rows.append(error(start, move, res.pose))
            out[fb][key(move)] = stats(rows) | {"falls": falls}
    return out


SHOVE_S = 0.2
SHOVE_AT_S = 1.0  # into the walk action: its third step
DIRECTIONS_DEG = tuple(range(0, 360, 45))  # the force's heading in the robot frame: 0 pushes it forwards


def survives_shove(fid: DynamicFidelity, phase: str, heading: float, force: float) -> bool:
    """A 0.2 s shove at the torso, standing or mid-walk; True if the robot is still up 1-2 s later."""
    fid.reset((0.0, 0.0, 0.0), (2.0, 0.0))
    f = (force * math.cos(heading), force * math.sin(heading), 0.0)
    if phase == "standing":
        return not fid.push(f, SHOVE_S)
    w = fid.world

    def shove(t: float) -> None:
        w.data.xfrc_applied[w.torso, :3] = f if SHOVE_AT_S <= t < SHOVE_AT_S + SHOVE_S else 0.0

    res = fid.act(THESIS[0], on_tick=shove)
    w.data.xfrc_applied[w.torso, :3] = 0.0
    return not res.fell and not fid.controller.stand_for(1.0)


SHOVE_BASELINES = {
    "without_capture_steps": WalkParams(capture_trigger_m=0.0),
    "without_full_torque": WalkParams(capture_full_torque=False),
    "without_balance": WalkParams(capture_trigger_m=0.0, ankle_pitch_kp=0.0, ankle_pitch_kd=0.0, ankle_roll_kp=0.0),
    "without_touch_down": WalkParams(capture_touch_n=math.inf),
    "without_arms_and_ankle_roll": WalkParams(capture_arm_out_rad=0.0, ankle_roll_kp=0.0),
}
GRID_BASELINES = ("without_capture_steps", "without_touch_down", "without_arms_and_ankle_roll")


def shove_section(step: float) -> dict:
    """The shove tables (the default walk, then each baseline) and their keys for sim.json."""
    shoves = shove_table(step)
    out = {"push_survived_n_min": min(min(v.values()) for v in shoves.values()), "push_survived_n": shoves}
    for name, params in SHOVE_BASELINES.items():
        out[f"push_survived_n_{name}"] = shove_table(step, params)
    held = held_without_a_step(DynamicFidelity(SimConfig(fidelity="dynamic", friction=(1.0, 1.0), slope_deg_max=0.0), seed=1))
    out["push_held_without_a_step_n"] = held["n"]
    out["push_target_n"] = shove_targets(held)
    out["push_short_of_target_n"] = round(max(0.0, max(out["push_target_n"][ph][d] - shoves[ph][d]
                                                       for ph in shoves for d in shoves[ph])), 1)
    out["push_survival_grid"] = {"forces_n": list(GRID_FORCES), "robots": len(GRID_SEEDS), "default": survival_grid(None)}
    for name in GRID_BASELINES:
        out["push_survival_grid"][name] = survival_grid(SHOVE_BASELINES[name])
    out["push_protocol"] = (f"{SHOVE_S} s at the torso, flat floor, friction 1; standing, or {SHOVE_AT_S} s into the "
                            "walk action (its third step); direction = the force's heading in the robot frame "
                            f"(0: pushed forwards, 90: to its left); every force survived up to the figure, from {step:g} N in {step:g} N steps")
    out["push_measured"] = {"timestamp": now(), "load_average": os.getloadavg()[0]}
    return out


GRID_FORCES = tuple(float(f) for f in range(4, 24, 2))  # from small shoves up: a weak one can fell it where a stronger one does not
GRID_SEEDS = (1, 2, 3)  # robots: their sensor noise and gyro bias differ


def survival_grid(params: WalkParams | None) -> dict:
    """How many of three robots survive each grid force, per phase and direction: survival is not
    monotone in the force near the limit, and it depends on the sensor noise drawn."""
    cfg = SimConfig(fidelity="dynamic", friction=(1.0, 1.0), slope_deg_max=0.0, recovery="reset_in_place")
    out = {ph: {str(d): [0] * len(GRID_FORCES) for d in DIRECTIONS_DEG} for ph in ("standing", "walking")}
    for seed in GRID_SEEDS:
        fid = DynamicFidelity(cfg, seed=seed, params=params)
        for phase in out:
            for deg in DIRECTIONS_DEG:
                for j, force in enumerate(GRID_FORCES):
                    out[phase][str(deg)][j] += survives_shove(fid, phase, math.radians(deg), force)
    return out


def shove_table(step: float = 0.5, params: WalkParams | None = None) -> dict:
    """Per direction and phase, the largest force up to which every shove is survived, in ``step`` N (flat floor,
    friction 1): survival is not monotone in the force near the limit, so a bisection can step over a fall."""
    cfg = SimConfig(fidelity="dynamic", friction=(1.0, 1.0), slope_deg_max=0.0, recovery="reset_in_place")
    fid = DynamicFidelity(cfg, seed=1, params=params)  # survival only: a fall is stood up at once
    out: dict[str, dict[str, float]] = {}
    for phase in ("standing", "walking"):
        out[phase] = {}
        for deg in tqdm(DIRECTIONS_DEG, desc=f"shoves ({phase})", mininterval=5):
            force = step
            while force <= 60.0 and survives_shove(fid, phase, math.radians(deg), force):
                force += step
            out[phase][str(deg)] = round(force - step, 2)
    return out


def held_without_a_step(fid: DynamicFidelity) -> dict:
    """Per phase and direction, the largest shove the soles on the floor at the shove's onset could hold
    without a step (``capture.held_without_a_step_n``: the ankles' bound, ground truth, at the onset the bench
    pushes at). Pushed towards the foot that carries it mid-walk no foot can step out (the swing foot does not
    cross the support leg: the NAO's hip roll), so there it bounds what any balance can survive."""
    import mujoco

    w = fid.world
    m, d = w.model, w.data
    out: dict[str, dict[str, float]] = {}
    carrying: dict[str, list[int]] = {}
    for phase in ("standing", "walking"):
        fid.reset((0.0, 0.0, 0.0), (2.0, 0.0))
        onset: dict = {}

        def at_onset(t: float) -> None:
            if not onset and t >= SHOVE_AT_S:
                mujoco.mj_subtreeVel(m, d)
                h = float(d.subtree_com[w.torso][2])
                onset.update(h=h, xi=d.subtree_com[w.torso][:2] + d.subtree_linvel[w.torso][:2] / math.sqrt(GRAVITY / h),
                             push_height=float(d.xipos[w.torso][2]), yaw=w.pose()[2],
                             carrying=[s for s, n in enumerate(fid.controller.estimator.loads()) if n > 5.0])
                onset["soles"] = [w.foot(s) for s in onset["carrying"]]

        if phase == "standing":
            at_onset(SHOVE_AT_S)
        else:
            fid.act(THESIS[0], on_tick=at_onset)
        carrying[phase] = onset["carrying"]
        soles = hull(np.vstack([sole_corners(planar(*w_foot), 0.0) for w_foot in onset["soles"]]))
        mass = float(m.body_subtreemass[w.torso])
        out[phase] = {}
        for deg in DIRECTIONS_DEG:
            a = onset["yaw"] + math.radians(deg)
            u = np.array([math.cos(a), math.sin(a)])
            out[phase][str(deg)] = round(float(held_without_a_step_n(onset["xi"], soles, u, mass, onset["h"],
                                                                onset["push_height"], SHOVE_S)), 1)
    return {"n": out, "carrying": carrying}


def shove_targets(held: dict) -> dict:
    """20 N, or what the soles alone hold where no foot can step out: mid-walk on one foot, pushed towards
    its side (the swing foot cannot cross the support leg)."""
    out = {}
    for phase, row in held["n"].items():
        out[phase] = {}
        for deg in DIRECTIONS_DEG:
            lateral = math.sin(math.radians(deg))  # > 0: towards the robot's left
            one = held["carrying"][phase]
            towards = len(one) == 1 and lateral * (1 if one[0] == 0 else -1) > 1e-6
            out[phase][str(deg)] = min(TARGETS["push_survived_n_min"], row[str(deg)]) if towards else TARGETS["push_survived_n_min"]
    return out


GETUP_SHOVES = {"standing": (60.0, 0.3), "walking": (120.0, 0.1)}  # N, s


def lying_side(world: NaoWorld) -> str:
    """Ground truth, lying still: the torso's forward axis pointing down is lying on the front, up on the back."""
    x_axis_z = float(world.data.xmat[world.torso][6])
    return "front" if x_axis_z < -0.5 else "back" if x_axis_z > 0.5 else "side"


def getup_trials(n: int, seed: int, walk_forces: bool = False, strength: float = 1.0) -> dict:
    """``n`` shoves per direction and phase on the default floors (friction and slope drawn at each reset):
    from behind (it falls on its front), the front (on its back) or a side, the heading jittered +-30 deg,
    while standing (60 N for 0.3 s) or 1 s into the walk action (120 N for 0.1 s); the robot gets up as users
    run it (``sim.recovery = "get_up"``: it waits for the fall to end, then up to two attempts). Success:
    standing still on its soles; time: sim seconds from the fall's detection to standing still. The baseline
    (``walk_forces``): the same motion with the servos held to the walk's force ranges (the MJCF's); the margin:
    at ``strength`` times the stall torque (a gear efficiency below 1)."""
    fid = DynamicFidelity(SimConfig(fidelity="dynamic"), seed=seed)
    fid.getup.getup_forces *= strength
    if walk_forces:
        fid.getup.getup_forces = fid.world.model.actuator_forcerange.copy()
    rng = np.random.default_rng(seed)
    run, seen = fid.getup.run, []

    def recorded(on_tick=None):
        side = lying_side(fid.world)
        r = run(on_tick)
        seen.append({"side": side, "stood": r.stood})
        return r

    fid.getup.run = recorded
    rows = []
    towards = (0.0, math.pi, math.pi / 2, -math.pi / 2)  # falls on its front, back, right side, left side
    desc = "get-up trials" + (" (walk's forces)" if walk_forces else f" ({strength:.0%} stall)" if strength < 1 else "")
    for k in tqdm(range(8 * n), desc=desc, mininterval=5):
        phase = "standing" if (k // 4) % 2 == 0 else "walking"
        fid.reset(random_pose(rng), (0.0, 0.0))
        force, secs = GETUP_SHOVES[phase]
        th = fid.pose[2] + towards[k % 4] + math.radians(float(rng.uniform(-30, 30)))
        f = (force * math.cos(th), force * math.sin(th), 0.0)
        seen.clear()
        if phase == "standing":
            fid.push(f, secs)
            fid.check_fall()
        else:
            w = fid.world

            def shove(t: float) -> None:
                w.data.xfrc_applied[w.torso, :3] = f if SHOVE_AT_S <= t < SHOVE_AT_S + secs else 0.0

            fid.act(THESIS[0], on_tick=shove)
            w.data.xfrc_applied[w.torso, :3] = 0.0
        if not seen:
            rows.append({"phase": phase, "side": "did not fall"})
            continue
        rows.append({"phase": phase, "side": seen[0]["side"], "friction": round(fid.floor["friction"], 3),
                     "slope_deg": round(fid.floor["slope_deg"], 2), "attempts": [a["stood"] for a in seen],
                     "recovered": fid.last_recovery, "seconds": round(fid.last_getup_s, 2)})
    cols = ("phase", "side", "friction", "slope_deg", "attempts", "recovered", "seconds")
    return {"protocol": getup_trials.__doc__.replace("\n    ", " "), "by_side": summarise_getups(rows),
            "trial_columns": cols, "trials": [[r.get(c) for c in cols] for r in rows]}


def summarise_getups(rows: list[dict]) -> dict:
    out = {}
    for side in ("front", "back", "side"):
        t = [r for r in rows if r["side"] == side]
        first = [r for r in t if r["attempts"][0]]
        up = [r for r in t if r["recovered"] == "get_up"]
        secs = [r["seconds"] for r in up]
        out[side] = {"falls": len(t), "stood": len(up), "stood_first_attempt": len(first),
                     "success_rate": len(up) / len(t) if t else None,
                     "first_attempt_rate": len(first) / len(t) if t else None,
                     "seconds_median": float(np.median(secs)) if secs else None,
                     "seconds_max": float(max(secs)) if secs else None}
    out["did_not_fall"] = sum(1 for r in rows if r["side"] == "did not fall")
    return out


def print_getups(g: dict) -> None:
    print("\nget-up after a fall (own motion under physics; the fall's side from ground truth, lying still):")
    for name, by_side in (("", g["by_side"]), ("baseline, the walk's force ranges: ", g["baseline_walk_forces"])):
        for side in ("front", "back", "side"):
            c = by_side[side]
            if c["falls"]:
                time = f"time median {c['seconds_median']:.1f} s, max {c['seconds_max']:.1f} s" if c["stood"] else ""
                print(f"  {name}{side:6} {c['stood']}/{c['falls']} stood ({c['stood_first_attempt']} at the first "
                      f"attempt); {time}")
    print("  baseline, sim.recovery = reset_in_place: every fall 'stood' in 0 s (a person puts it back)")
    for strength, by_side in g["margin_by_strength"].items():
        print(f"  at {float(strength):.0%} of the stall torque: " + ", ".join(
            f"{side} {by_side[side]['stood']}/{by_side[side]['falls']}" for side in ("front", "back", "side")))


def getup_with_baseline(n: int, seed: int) -> dict:
    g = getup_trials(n, seed)
    few = max(1, n // 5)
    return g | {"baseline_walk_forces": getup_trials(few, seed, walk_forces=True)["by_side"],
                "margin_by_strength": {str(s): getup_trials(few, seed, strength=s)["by_side"] for s in (0.8, 0.6)}}


def forward_speed(seed: int) -> dict:
    fid = DynamicFidelity(SimConfig(fidelity="dynamic", friction=(1.0, 1.0), display_hz=50.0), seed=seed)
    fid.reset((0.0, 0.0, 0.0), (2.0, 0.0))
    samples = []
    res = fid.act((1.0, 0.0, 0.0), lambda p, t: samples.append((t, p[0])))
    t = np.array([s[0] for s in samples])
    x = np.array([s[1] for s in samples])
    mid = (t > 0.25 * res.duration) & (t < 0.75 * res.duration)
    steady = float(np.polyfit(t[mid], x[mid], 1)[0])
    fid.reset((0.0, 0.0, 0.0), (2.0, 0.0))
    r = fid.act(THESIS[0])
    return {"steady_mps": steady, "moveto_1m_mean_mps": 1.0 / res.duration, "walk_action_mean_mps": THESIS[0][0] / r.duration,
            "moveto_1m_s": res.duration}


def kinematic_rate(seconds: float) -> float:
    """Actions per CPU second."""
    k = KinematicFidelity(SimConfig(), seed=0)
    n, t0 = 0, time.process_time()
    while time.process_time() - t0 < seconds:
        k.act(THESIS[n % 3])
        n += 1
    return n / (time.process_time() - t0)


def print_table(closed: dict, phys: float, phys_wall: float, ways: dict, speed: dict, kin: float) -> None:
    print(f"\n{'figure':36} {'value':>10} {'baseline':>10}  baseline is / target")
    print("real-time factors are sim seconds per CPU second of this process (one core, whatever else the machine runs)")
    print(f"{'rtf (walk + estimator, one thread)':36} {closed['rtf']:10.1f} {closed['physics_rtf_interleaved']:10.1f}  "
          f"bare physics, same model, 2 s after each episode; target >= {TARGETS['rtf']:.0f}")
    print(f"{'  ratio to bare physics':36} {closed['rtf'] / closed['physics_rtf_interleaved']:10.2f} {'':>10}  "
          f"(bare physics alone at the start: {phys:.1f})")
    print(f"{'  wall-clock':36} {closed['rtf_wall']:10.1f} {phys_wall:10.1f}  load average {os.getloadavg()[0]:.2f}")
    print(f"{'falls_per_1000 (varied floors)':36} {closed['falls_per_1000']:10.1f} {'':>10}  target 0 "
          f"({closed['falls']} falls in {closed['actions']} actions; {closed['capture_steps']} capture steps)")
    for row in closed["falls_by_floor"]:
        if row["actions"]:
            print(f"{'  friction %.2f-%.2f, slope %.0f-%.0f deg' % (*row['friction'], *row['slope_deg']):36} "
                  f"{row['falls_per_1000']:10.1f} {'':>10}  per 1000 ({row['falls']} in {row['actions']})")
    for k, c in closed["per_action"].items():
        print(f"{'moveTo error ' + k:36} {c['error_pct_mean']:9.2f}% {'':>10}  worst {c['error_pct_worst']:.2f}%; heading "
              f"{c['error_deg_mean_abs']:.2f} deg, worst {c['error_deg_worst']:.2f}; sim s {c['sim_s_mean']:.2f}")
    d = closed["estimator_drift"]
    print(f"estimator drift after {d['actions_per_episode']} actions: {1000 * d['position_m_mean']:.1f} mm mean, "
          f"{1000 * d['position_m_worst']:.1f} worst; {d['heading_deg_mean']:.2f} deg mean, "
          f"{d['heading_deg_worst']:.2f} worst ({d['episodes']} episodes)")
    print(f"\nthree-way: final-pose error, mean % (worst %) / mean |deg| (worst), {ways['none'][key(THESIS[0])]['n']} runs each")
    print(f"{'move':22}" + "".join(f"{fb:>28}" for fb in FEEDBACKS))
    for move in THESIS + OTHER:
        cells = [ways[fb][key(move)] for fb in FEEDBACKS]
        print(f"{key(move):22}" + "".join(f"   {c['error_pct_mean']:6.2f}% ({c['error_pct_worst']:5.2f}) "
                                          f"{c['error_deg_mean_abs']:4.2f} ({c['error_deg_worst']:4.2f})" for c in cells))
    print(f"\n{'forward_speed_mps (steady)':36} {speed['steady_mps']:10.3f} {0.1:10.3f}  NAOqi's default walk (reference)")
    print(f"{'kinematic_actions_per_s':36} {kin:10.0f} {closed['actions_per_s']:10.1f}  dynamic actions per CPU second")


def print_shoves(sec: dict) -> None:
    print("\nlargest 0.2 s shove survived (N), by the force's heading (0 pushes the robot forwards, 90 to its left)")
    for name in [""] + [f"_{b}" for b in SHOVE_BASELINES]:
        table = sec[f"push_survived_n{name}"]
        print(f"{(name[1:] or 'capture steps + ankle strategy (default)').replace('_', ' ')}:")
        print(f"  {'phase':10}" + "".join(f"{d:>6}" for d in DIRECTIONS_DEG) + "   min")
        for phase, row in table.items():
            print(f"  {phase:10}" + "".join(f"{row[str(d)]:6.1f}" for d in DIRECTIONS_DEG) + f"{min(row.values()):6.1f}")
    g = sec["push_survival_grid"]
    print(f"robots of {g['robots']} still up at {', '.join(f'{f:g}' for f in g['forces_n'])} N (digits in that order)")
    for name in ("default",) + GRID_BASELINES:
        for phase, row in g[name].items():
            print(f"  {name.replace('_', ' '):22} {phase:9}" + "".join(f"{''.join(map(str, row[str(d)])):>{len(GRID_FORCES) + 2}}"
                                                                   for d in DIRECTIONS_DEG))
        print(f"  {'':22} total {sum(sum(sum(r) for r in t.values()) for t in g[name].values())}")
    print("what the soles alone hold, without a step (the linear inverted pendulum's bound, ground truth at the onset):")
    print("  target: 20 N, or that bound mid-walk pushed towards the foot carrying the robot (no foot can step out there)")
    for name, table in (("held", sec["push_held_without_a_step_n"]), ("target", sec["push_target_n"])):
        for phase, row in table.items():
            print(f"  {name:8} {phase:10}" + "".join(f"{row[str(d)]:6.1f}" for d in DIRECTIONS_DEG))
    print(f"push_survived_n_min {sec['push_survived_n_min']:.1f} N (the issue's target >= 20); "
          f"push_short_of_target_n {sec['push_short_of_target_n']:.1f} N (0: every direction meets its target)")


# Long (67 lines): the benchmark's tables in the order they print, each measured beside its baseline.
def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a short run")
    ap.add_argument("--actions", type=int, default=1000)
    ap.add_argument("--runs", type=int, default=20, help="runs per move and feedback in the three-way table")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--getups", type=int, default=25, help="falls per side and phase in the get-up trials")
    ap.add_argument("--only", choices=("getup", "shoves"), help="run one section and update its keys in sim.json")
    a = ap.parse_args()
    if a.quick:
        a.actions, a.runs, a.getups = 100, 4, 3
    if a.only == "shoves":
        sec = shove_section(2.0 if a.quick else 0.5)
        print_shoves(sec)
        previous = json.loads((RESULTS / "sim.json").read_text()) if (RESULTS / "sim.json").exists() else {}
        stale = [k for k in previous if k.startswith("push_survived_n")]  # a baseline renamed leaves no stale key
        write_results({k: v for k, v in previous.items() if k not in stale} | sec)
        plot_shoves(sec, RESULTS / "sim_shoves.png")
        return
    if a.only == "getup":
        getups = getup_with_baseline(a.getups, a.seed)
        print_getups(getups)
        previous = json.loads((RESULTS / "sim.json").read_text()) if (RESULTS / "sim.json").exists() else {}
        write_results(previous | getup_keys(getups))
        return
    cfg = SimConfig()
    dt = cfg.physics_dt
    print(f"NAO H25 V5 in MuJoCo, dt {dt} s, walk engine placo (IK every 20 ms, actuator targets and the "
          f"state estimator every 10 ms); floors: friction {cfg.friction}, slope up to {cfg.slope_deg_max} deg; "
          f"load average {os.getloadavg()[0]:.2f}")

    phys, phys_wall = physics_rtf(20.0, dt)
    closed = run_episodes(a.actions, a.seed)
    ways = three_way(a.runs, a.seed + 1)
    speed = forward_speed(a.seed)
    kin = kinematic_rate(2.0)
    getups = getup_with_baseline(a.getups, a.seed)
    shoves = shove_section(2.0 if a.quick else 0.5)
    print_table(closed, phys, phys_wall, ways, speed, kin)
    print_shoves(shoves)
    print_getups(getups)

    est = [ways["estimator"][key(m)] for m in THESIS]
    out = {
        "rtf": closed["rtf"],
        "physics_rtf": closed["physics_rtf_interleaved"],
        "physics_rtf_at_start": phys,
        "rtf_wall": closed["rtf_wall"],
        "physics_rtf_wall": phys_wall,
        "rtf_basis": "sim seconds per CPU second of the benchmark process (time.process_time); *_wall: per wall second",
        "falls_per_1000": closed["falls_per_1000"],
        "falls_by_floor": closed["falls_by_floor"],
        "moveto_error_estimator_pct": max(c["error_pct_mean"] for c in est),
        "heading_error_estimator_deg": max(c["error_deg_mean_abs"] for c in est),
        "moveto_three_way": ways,
        "estimator_drift": closed["estimator_drift"],
        "forward_speed_mps": speed["steady_mps"],
        "forward_speed": speed,
        "moveto_error": closed["per_action"],
        "kinematic_actions_per_s": kin,
        "dynamic_actions_per_s": closed["actions_per_s"],
        "wall_s_per_action": closed["wall_s_per_action"],
        "cpu_s_per_action": closed["cpu_s_per_action"],
        "random_actions": {k: v for k, v in closed.items() if k not in ("per_action", "falls_by_floor", "estimator_drift")},
        "targets": TARGETS,
        "physics_dt": dt,
        "friction": list(cfg.friction),
        "slope_deg_max": cfg.slope_deg_max,
        "quick": a.quick,
        "load_average": os.getloadavg()[0],
        "machine": f"{platform.machine()} {os.cpu_count()} cpus, {platform.python_version()}",
        "timestamp": now(),
    } | shoves | getup_keys(getups)
    write_results(out)
    plot_shoves(shoves, RESULTS / "sim_shoves.png")


def now() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def getup_keys(g: dict) -> dict:
    """The get-up's figures (their own time stamp and load: ``--only getup`` updates them alone)."""
    f, b = g["by_side"]["front"], g["by_side"]["back"]
    return {"getup_success_front": f["success_rate"], "getup_success_back": b["success_rate"],
            "getup_seconds_front_median": f["seconds_median"], "getup_seconds_back_median": b["seconds_median"],
            "getup": g | {"timestamp": now(), "load_average": os.getloadavg()[0]}}


def plot_shoves(sec: dict, path: Path) -> None:
    """Per phase, a polar plot by the force's heading: every shove survived up to (the default and the walk
    without capture steps), what the soles alone hold without a step, and the target."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    theta = [math.radians(d) for d in DIRECTIONS_DEG + (DIRECTIONS_DEG[0],)]
    fig, axes = plt.subplots(1, 2, subplot_kw={"projection": "polar"}, figsize=(10, 5.2))
    lines = (("push_survived_n", "survived (every shove up to)", "tab:green", "-", 2.5),
             ("push_survived_n_without_capture_steps", "survived, no capture steps", "tab:gray", "-", 1.2),
             ("push_held_without_a_step_n", "the soles alone hold (no step: pendulum bound)", "tab:blue", "--", 1.5),
             ("push_target_n", "target", "tab:red", ":", 1.5))
    for ax, (phase, title) in zip(axes, (("standing", "standing"), ("walking", "mid-walk (on its right foot)"))):
        for key, label, colour, style, width in lines:
            row = sec[key][phase]
            r = [row[str(d)] for d in DIRECTIONS_DEG + (DIRECTIONS_DEG[0],)]
            ax.plot(theta, r, style, color=colour, lw=width, label=label)
        ax.set_theta_zero_location("N")  # the robot faces up: 0 pushes it forwards, 90 to its left
        ax.set_rlim(0, 30)
        ax.set_title(title)
    axes[0].legend(loc="lower left", bbox_to_anchor=(-0.15, -0.2), fontsize=8, ncol=2)
    fig.suptitle("0.2 s shoves at the torso (N), by the force's heading (0: pushed forwards, 90: to its left)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    print("wrote", path)


def write_results(out: dict) -> None:
    RESULTS.mkdir(exist_ok=True)
    tmp = RESULTS / "sim.json.tmp"
    tmp.write_text(json.dumps(out, indent=1) + "\n")
    tmp.replace(RESULTS / "sim.json")
    print("wrote", RESULTS / "sim.json")


if __name__ == "__main__":
    main()
