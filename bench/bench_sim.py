"""The simulation: the walking NAO's speed, accuracy and falls, and the kinematic mode's speed.

Every figure is printed beside its baseline measured in the same run:

1. ``physics_rtf``: bare MuJoCo physics of the same model (the robot standing,
   holding its stand) on one thread — the bound the walk engine works against;
   ``rtf``: the dynamic sim with the walk engine (IK every 10 ms, footstep
   correction each step), sim seconds per wall second over the random actions.
2. Random thesis actions (``--actions``, default 1000), chained as in episodes,
   floor friction uniform in ``sim.friction`` (re-drawn at a reset every 25
   actions, at a random pose): ``falls_per_1000``; ``moveto_error`` per action
   (translation error in % of the commanded translation and in metres, heading
   error in degrees, mean and worst, from MuJoCo's ground truth after the
   robot settled); sim seconds and wall seconds per action. Baseline: the same
   walk open loop (no correction from the measured pose, no final-step bias),
   ``--baseline-actions`` per action.
3. ``forward_speed_mps``: steady walking speed in the middle of a 1 m moveTo,
   and the mean speed of the thesis's walk action (start and stop included);
   reference: NAOqi's default walk, about 0.1 m/s.
4. ``kinematic_actions_per_s`` beside the dynamic fidelity's actions per second.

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

import numpy as np

from teleolearn.config import Config, SimConfig
from teleolearn.sim.dynamic import DynamicFidelity
from teleolearn.sim.fidelity import KinematicFidelity
from teleolearn.sim.walk.params import WalkParams
from teleolearn.sim.world import NaoWorld
from teleolearn.task import apply_move, wrap_angle

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
TARGETS = {"rtf": 40.0, "falls_per_1000": 0.0, "moveto_error_pct": 2.0, "moveto_error_deg": 1.5,
           "sim_s_per_action": 4.0, "forward_speed_mps": 0.15}


def physics_rtf(seconds: float, dt: float) -> tuple[float, float]:
    """(CPU-time, wall-clock) real-time factor of bare physics."""
    w = NaoWorld(timestep=dt)
    w.reset((0.0, 0.0, 0.0))
    n = int(seconds / dt)
    c, t = time.process_time(), time.perf_counter()
    w.step(n)
    return n * dt / (time.process_time() - c), n * dt / (time.perf_counter() - t)


def run_actions(n: int, seed: int, closed_loop: bool = True, per_action: int | None = None) -> dict:
    """Chained random thesis actions (or ``per_action`` of each, in turn)."""
    cfg = SimConfig(fidelity="dynamic")
    params = WalkParams() if closed_loop else WalkParams(final_bias_m=0.0, final_bias_m_per_rad=0.0)
    fid = DynamicFidelity(cfg, seed=seed, params=params)
    fid.controller.replanning = closed_loop
    actions = list(Config().task.actions)
    rng = np.random.default_rng(seed)
    rows: dict[int, list] = {i: [] for i in range(len(actions))}
    falls, sim, wall, cpu = 0, 0.0, 0.0, 0.0
    order = ([i for i in range(len(actions)) for _ in range(per_action)] if per_action
             else [int(rng.integers(len(actions))) for _ in range(n)])
    for k, i in enumerate(order):
        if k % 25 == 0:
            fid.reset((float(rng.uniform(-2, 2)), float(rng.uniform(-2, 2)), float(rng.uniform(-math.pi, math.pi))), (0.0, 0.0))
        move = actions[i]
        start = fid.pose
        t, c = time.perf_counter(), time.process_time()
        res = fid.act(move)
        wall += time.perf_counter() - t
        cpu += time.process_time() - c
        sim += res.duration
        if res.fell:
            falls += 1
            continue
        target = apply_move(start, move)
        err = math.hypot(res.pose[0] - target[0], res.pose[1] - target[1])
        rows[i].append((err, 100 * err / math.hypot(move[0], move[1]), math.degrees(wrap_angle(res.pose[2] - target[2])),
                        res.duration, wall))
    per = []
    for i, move in enumerate(actions):
        a = np.array(rows[i]) if rows[i] else np.zeros((0, 5))
        per.append({
            "action": list(move), "n": len(a),
            "error_m_mean": float(a[:, 0].mean()) if len(a) else None,
            "error_m_worst": float(a[:, 0].max()) if len(a) else None,
            "error_pct_mean": float(a[:, 1].mean()) if len(a) else None,
            "error_pct_worst": float(a[:, 1].max()) if len(a) else None,
            "error_deg_mean_abs": float(np.abs(a[:, 2]).mean()) if len(a) else None,
            "error_deg_worst": float(np.abs(a[:, 2]).max()) if len(a) else None,
            "error_deg_bias": float(a[:, 2].mean()) if len(a) else None,
            "sim_s_mean": float(a[:, 3].mean()) if len(a) else None,
            "sim_s_max": float(a[:, 3].max()) if len(a) else None,
        })
    return {"actions": len(order), "falls": falls, "falls_per_1000": 1000.0 * falls / len(order),
            "sim_s": sim, "wall_s": wall, "cpu_s": cpu, "rtf": sim / cpu, "rtf_wall": sim / wall,
            "wall_s_per_action": wall / len(order), "cpu_s_per_action": cpu / len(order),
            "actions_per_s": len(order) / cpu, "per_action": per}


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
    r = fid.act((0.25, 0.0, 0.0))
    return {"steady_mps": steady, "moveto_1m_mean_mps": 1.0 / res.duration, "walk_action_mean_mps": 0.25 / r.duration,
            "moveto_1m_s": res.duration}


def kinematic_rate(seconds: float) -> float:
    """Actions per CPU second."""
    k = KinematicFidelity(SimConfig(), seed=0)
    acts = list(Config().task.actions)
    n, t0 = 0, time.process_time()
    while time.process_time() - t0 < seconds:
        k.act(acts[n % 3])
        n += 1
    return n / (time.process_time() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a short run (100 actions)")
    ap.add_argument("--actions", type=int, default=1000)
    ap.add_argument("--baseline-actions", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    n = 100 if a.quick else a.actions
    nb = 5 if a.quick else a.baseline_actions
    dt = SimConfig().physics_dt
    print(f"NAO H25 V5 in MuJoCo, dt {dt} s, walk engine placo (IK every 20 ms, actuator targets every 10 ms); load average {os.getloadavg()[0]:.2f}")

    phys, phys_wall = physics_rtf(20.0, dt)
    phys_2ms, _ = physics_rtf(10.0, 0.002)
    closed = run_actions(n, a.seed)
    open_loop = run_actions(0, a.seed + 1, closed_loop=False, per_action=nb)
    speed = forward_speed(a.seed)
    kin = kinematic_rate(2.0)

    print(f"\n{'figure':34} {'value':>10} {'baseline':>10}  baseline is / target")
    print("real-time factors are sim seconds per CPU second of this process (one core, whatever else the machine runs);")
    print("the wall-clock figures beside them depend on the machine's load")
    print(f"{'rtf (walk engine, one thread)':34} {closed['rtf']:10.1f} {phys:10.1f}  bare physics, same model, same run; target >= {TARGETS['rtf']:.0f}")
    print(f"{'  wall-clock':34} {closed['rtf_wall']:10.1f} {phys_wall:10.1f}  load average {os.getloadavg()[0]:.2f}")
    print(f"{'physics_rtf at dt 0.002':34} {phys_2ms:10.1f} {'':>10}  (the probe's 77x)")
    print(f"{'falls_per_1000 (random friction)':34} {closed['falls_per_1000']:10.1f} {open_loop['falls_per_1000']:10.1f}  open loop; target 0 "
          f"({closed['falls']} falls in {closed['actions']} actions)")
    for c, o in zip(closed["per_action"], open_loop["per_action"]):
        name = str(tuple(round(v, 3) for v in c["action"]))
        print(f"{'moveTo error ' + name:34} {c['error_pct_mean']:9.2f}% {o['error_pct_mean']:9.2f}%  open loop; worst {c['error_pct_worst']:.2f}% "
              f"(target 2 %), n {c['n']}")
        print(f"{'  heading error (deg, mean |.|)':34} {c['error_deg_mean_abs']:10.2f} {o['error_deg_mean_abs']:10.2f}  open loop; worst "
              f"{c['error_deg_worst']:.2f} (target 1.5)")
        print(f"{'  sim s per action (mean/max)':34} {c['sim_s_mean']:10.2f} {o['sim_s_mean']:10.2f}  open loop; max {c['sim_s_max']:.2f} (target <= 4)")
    print(f"{'wall s per thesis action':34} {closed['wall_s_per_action']:10.3f} {'':>10}  CPU s {closed['cpu_s_per_action']:.3f}")
    print(f"{'forward_speed_mps (steady)':34} {speed['steady_mps']:10.3f} {0.1:10.3f}  NAOqi's default walk (reference); stretch {TARGETS['forward_speed_mps']}")
    print(f"{'  mean over the walk action':34} {speed['walk_action_mean_mps']:10.3f} {'':>10}  start and stop included")
    print(f"{'kinematic_actions_per_s':34} {kin:10.0f} {closed['actions_per_s']:10.1f}  dynamic actions per second")

    out = {
        "rtf": closed["rtf"],
        "physics_rtf": phys,
        "rtf_wall": closed["rtf_wall"],
        "physics_rtf_wall": phys_wall,
        "rtf_basis": "sim seconds per CPU second of the benchmark process (time.process_time); *_wall: per wall second",
        "physics_rtf_dt_0.002": phys_2ms,
        "falls_per_1000": closed["falls_per_1000"],
        "forward_speed_mps": speed["steady_mps"],
        "forward_speed": speed,
        "moveto_error": {str(tuple(round(v, 4) for v in c["action"])): c for c in closed["per_action"]},
        "kinematic_actions_per_s": kin,
        "dynamic_actions_per_s": closed["actions_per_s"],
        "wall_s_per_action": closed["wall_s_per_action"],
        "cpu_s_per_action": closed["cpu_s_per_action"],
        "random_actions": {k: v for k, v in closed.items() if k != "per_action"},
        "baseline_open_loop": open_loop,
        "targets": TARGETS,
        "physics_dt": dt,
        "friction": list(SimConfig().friction),
        "quick": a.quick,
        "load_average": os.getloadavg()[0],
        "machine": f"{platform.machine()} {os.cpu_count()} cpus, {platform.python_version()}",
        "timestamp": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
    }
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "sim.json").write_text(json.dumps(out, indent=1) + "\n")
    print("wrote", RESULTS / "sim.json")


if __name__ == "__main__":
    main()
