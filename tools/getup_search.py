"""Search the NAO's get-up keyframes: our designed sequences, tuned by the cross-entropy method under physics.

The designed start (``design``) comes from the NAO's joint limits and link lengths (the MJCF) and simple
statics. Lying on its front, the arms cannot push the chest up: swung from along the body towards the floor
they saturate at their stall torque (2.15 N·m) with the hand 0.22 m from the shoulder. So:

- from the front: the arms go out sideways along the floor, turn up about the shoulder's lateral axis and
  sweep over the head, unloaded; the straight legs lift the hips into a pike (the legs' pitch joints give
  8.5 N·m); then the legs turn out (HipYawPitch, which lets the trunk fold past the hip pitch's 88 deg limit)
  and draw in to a four-point stance: soles flat, hands on the floor, the centre of mass over the feet
  (``four_point_stance``, a static search over symmetric joint angles). From there the hands carry no
  weight and the robot rises to the walk's stand;
- from the back: a sit-up has the same trouble (the straight legs weigh less than the trunk, so flexing
  the hips lifts the legs, and the sit-up we tried, propped on the elbows, did not lift the trunk), so it
  rolls onto its front: the right knee drawn up with the foot flat, the right arm raised
  across, the head turned; the right foot pushes the pelvis over. Then the front's get-up.

The search draws every keyframe's joint targets and duration around the current mean, plays each candidate
from lying states made by real falls (shoves standing and mid-walk, heading jittered, on the default varied
floors; for the front also falls onto the back followed by the roll, and each state at full and at 80 % of the
stall torque) and keeps the best. Objective: ends upright and still on the soles (``score``; for the roll: ends lying
on the front, ``score_roll``). The result is written
to ``services/sim/data/nao/getup.json``, which ``teleolearn.sim.walk.getup`` plays.

    nice -n 19 python -m teleolearn_tools.getup_search --side roll   # then --side front (minutes each)
"""

from __future__ import annotations

import argparse
import json
import math
import os
import tempfile
from dataclasses import dataclass, replace

import mujoco
import numpy as np
from tqdm import tqdm

from teleolearn.config import SimConfig
from teleolearn.sim.dynamic import DynamicFidelity
from teleolearn.sim.walk import getup
from teleolearn.sim.world import NaoWorld

# The designed start. Symmetric joints ("S" sets both sides, mirrored); each keyframe: (seconds, targets).
DESIGN: dict[str, list[tuple[float, dict[str, float]]]] = {
    "front": [
        (0.4, {"SShoulderRoll": 1.3, "SElbowRoll": -0.05, "SElbowYaw": 0.0}),  # arms out sideways, on the floor
        (0.4, {"SShoulderPitch": -1.5}),  # turned up about the shoulder's lateral axis
        (0.4, {"SShoulderRoll": 0.1}),  # swept over the head along the floor: no load on the shoulders
        (0.8, {"SHipPitch": -1.5, "SKneePitch": 0.0, "SAnklePitch": -0.7}),  # pike: hips up on straight legs
        # then the four-point stance (``four_point_stance``, added by ``design``)
    ],
    # from the back it rolls onto its front (then the front's get-up): the right knee drawn up with the foot
    # flat, the right arm raised across, the head turned left; the right foot pushes the pelvis over
    "roll": [
        (0.5, {"RHipPitch": -1.2, "RKneePitch": 2.0, "RAnklePitch": -0.8, "RShoulderPitch": -0.3,
               "RShoulderRoll": 0.3, "RElbowRoll": 0.05, "LShoulderPitch": 1.5, "LShoulderRoll": 0.0, "HeadYaw": 1.0}),
        (0.4, {"RHipRoll": 0.38, "RAnklePitch": 0.3, "RHipPitch": -0.4, "RShoulderPitch": 0.5}),
        (0.5, {"RShoulderPitch": 1.0, "RKneePitch": 0.5, "LHipRoll": -0.3}),
        (0.5, {"SHipPitch": 0.0, "SKneePitch": 0.0, "SAnklePitch": 0.0, "SHipRoll": 0.0, "SHipYawPitch": 0.0,
               "SShoulderPitch": 1.5, "SShoulderRoll": 0.1, "HeadYaw": 0.0}),  # lying on its front
    ],
}


def design(side: str) -> list[tuple[float, dict[str, float]]]:
    """The designed start. From the front, after the pike: the four-point stance of the static search, first
    with the knees a little bent and the arms still reaching forward (the legs draw in), then as found."""
    if side != "front":
        return DESIGN[side]
    stance = four_point_stance(0)
    drawing_in = stance | {"SKneePitch": 0.2, "SShoulderPitch": -0.3}
    return DESIGN["front"] + [(0.6, drawing_in), (0.8, stance)]


# the settings of the searches that made data/nao/getup.json (with --seed 0 and --population 20)
SETTINGS = {"front": {"falls": 6, "rolled": 4, "strengths": "1.0,0.8", "iterations": 6, "sigma": 0.15, "fixed": 3},
            "roll": {"falls": 8, "rolled": 0, "strengths": "1.0", "iterations": 8, "sigma": 0.25, "fixed": 0}}

SHOVES = {"standing": (60.0, 0.3), "walking": (120.0, 0.1)}  # N, s (as the bench's get-up trials)
SIDE_TOWARDS = {"front": 0.0, "back": math.pi, "roll": math.pi}  # shoved from behind: on its front; from the front: on its back


@dataclass
class Lying:
    """A robot lying still after a fall: its simulation state and its floor."""
    data: mujoco.MjData
    friction: np.ndarray
    floor_quat: np.ndarray
    floor_pos: np.ndarray
    strength: float = 1.0  # the servos' torque limit while it gets up, times the stall torque


STANCE_JOINTS = ("HipYawPitch", "HipRoll", "HipPitch", "KneePitch", "AnklePitch", "AnkleRoll", "ShoulderPitch",
                 "ShoulderRoll", "ElbowRoll")


def four_point_stance(seed: int = 0, restarts: int = 20) -> dict[str, float]:
    """A static search (kinematics only): symmetric joint angles with both soles flat on the floor, the hands
    touching it, nothing else below 1 cm, and the centre of mass over the feet. The front get-up passes
    through it: from there the hands carry no weight and the robot can rise."""
    world = NaoWorld()
    m, d = world.model, mujoco.MjData(world.model)
    lo, hi = (np.array([m.jnt_range[m.joint("L" + n).id, k] for n in STANCE_JOINTS]) for k in (0, 1))
    hands = [m.geom(n).id for n in ("l_wrist_geom", "r_wrist_geom")]
    others = [g for g in world.body_geoms if g not in hands]
    rng = np.random.default_rng(seed)

    def lowest(g: int) -> float:  # a capsule's lowest point (the others: 2 cm below their centre)
        size, axis_z = m.geom_size[g], d.geom_xmat[g][8]
        return float(d.geom_xpos[g][2] - (size[0] + size[1] * abs(axis_z) if m.geom_type[g] == 3 else 0.02))

    def cost(x: np.ndarray) -> float:
        joints = getup.expand({"S" + n: v for n, v in zip(STANCE_JOINTS, np.clip(x, lo, hi))})
        joints["RHipYawPitch"] = joints["LHipYawPitch"]
        d.qpos[:] = 0.0
        d.qpos[3] = 1.0
        for n, v in joints.items():
            d.qpos[m.jnt_qposadr[m.joint(n).id]] = v
        mujoco.mj_kinematics(m, d)
        sole = world.sole_sites
        R, p = d.site_xmat[sole[0]].reshape(3, 3), (d.site_xpos[sole[0]] + d.site_xpos[sole[1]]) / 2
        mujoco.mju_mat2Quat(d.qpos[3:7], R.T.flatten())  # the torso turned so that the soles lie flat
        d.qpos[0:3] = -R.T @ p
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        feet = (d.site_xpos[sole[0]] + d.site_xpos[sole[1]]) / 2
        return (10 * float(np.linalg.norm(d.subtree_com[world.torso][:2] - feet[:2]))
                + 10 * sum(abs(lowest(h)) for h in hands) + 20 * max(0.0, 0.01 - min(lowest(g) for g in others)))

    best = (math.inf, lo)
    for _ in range(restarts):  # the cross-entropy method from random starts
        mean, std = rng.uniform(lo, hi), (hi - lo) / 4
        for _ in range(60):
            xs = np.clip(mean + std * rng.standard_normal((30, lo.size)), lo, hi)
            elite = xs[np.argsort([cost(x) for x in xs])[:6]]
            mean, std = elite.mean(axis=0), 0.8 * std + 0.2 * elite.std(axis=0) + 1e-3
        best = min(best, (cost(mean), np.clip(mean, lo, hi)), key=lambda b: b[0])
    return {"S" + n: round(float(v), 2) for n, v in zip(STANCE_JOINTS, best[1])}


def lying_states(side: str, n: int, seed: int) -> tuple[DynamicFidelity, list[Lying]]:
    """``n`` falls onto ``side`` from shoves standing and mid-walk, heading jittered +-30 deg, default floors."""
    fid = DynamicFidelity(SimConfig(fidelity="dynamic", recovery="reset_in_place"), seed=seed)
    rng = np.random.default_rng(seed)
    w, m, out = fid.world, fid.world.model, []
    while len(out) < n:
        fid.reset((float(rng.uniform(-2, 2)), float(rng.uniform(-2, 2)), float(rng.uniform(-math.pi, math.pi))),
                  (5.0, 5.0))
        phase = "standing" if len(out) % 2 == 0 else "walking"
        force, secs = SHOVES[phase]
        th = fid.pose[2] + SIDE_TOWARDS[side] + math.radians(float(rng.uniform(-30, 30)))
        f = (force * math.cos(th), force * math.sin(th), 0.0)
        if phase == "standing":
            fid.push(f, secs)
        else:
            c = fid.controller

            def shove(t: float) -> None:
                w.data.xfrc_applied[w.torso, :3] = f if 1.0 <= t < 1.0 + secs else 0.0

            c.move_to((1.0, 0.0, 0.0), None, 0.0, on_tick=shove)
            w.data.xfrc_applied[w.torso, :3] = 0.0
        if not w.fallen():
            continue
        fid.getup._lie_still(w.data.ctrl.copy(), None, w.time)
        x_axis_z = float(w.data.xmat[w.torso][6])
        if (x_axis_z < -0.5) != (side == "front") or abs(x_axis_z) < 0.5:
            continue
        d = mujoco.MjData(m)
        mujoco.mj_copyData(d, m, w.data)
        out.append(Lying(d, m.geom_friction.copy(), m.geom_quat.copy(), m.geom_pos.copy()))
    return fid, out


def rolled_states(fid: DynamicFidelity, n: int, seed: int) -> list[Lying]:
    """``n`` falls onto the back, then the roll of ``data/nao/getup.json``: lying on the front as the back's
    get-up continues from there (those that did not turn over are left out)."""
    _, on_back = lying_states("back", n, seed + 1)
    out, w = [], fid.world
    for s in on_back:
        restore(fid, s)
        score_roll(fid, [(k.seconds, k.joints) for k in getup.sequence("roll")])
        if float(w.data.xmat[w.torso][6]) < -0.8:
            d = mujoco.MjData(w.model)
            mujoco.mj_copyData(d, w.model, w.data)
            out.append(Lying(d, s.friction, s.floor_quat, s.floor_pos))
    return out


def restore(fid: DynamicFidelity, s: Lying) -> None:
    m = fid.world.model
    m.geom_friction[:], m.geom_quat[:], m.geom_pos[:] = s.friction, s.floor_quat, s.floor_pos
    mujoco.mj_copyData(fid.world.data, m, s.data)
    mujoco.mj_forward(m, fid.world.data)
    stall = getup.stall_torques(fid.world.actuator_joints)
    fid.getup.getup_forces = np.stack([-stall, stall], axis=1) * s.strength


def score(fid: DynamicFidelity, keyframes: list[tuple[float, dict[str, float]]]) -> tuple[float, bool]:
    """Play ``keyframes`` then the rise and the hold (as ``GetUp.run``). Score: 10 for ending upright
    (tilt < 15 deg) and still on the soles; else the way there: minus the centre of mass's distance from
    over the feet when the keyframes end (m x 10; 0.3 m if a sole is off the floor), plus the torso's height at the end (m x 10), minus its
    tilt (rad)."""
    g, w = fid.getup, fid.world
    m = w.model
    q = w.data.ctrl.copy()
    m.actuator_forcerange[:] = g.getup_forces
    try:
        for seconds, joints in keyframes:
            q = g._move(q, g._targets(q, joints), seconds, None, 0.0)
        feet = (w.data.site_xpos[w.sole_sites[0]][:2] + w.data.site_xpos[w.sole_sites[1]][:2]) / 2
        on_soles = max(w.data.site_xpos[i][2] - w.floor_height(*w.data.site_xpos[i][:2]) for i in w.sole_sites) < 0.03
        off_feet = float(np.linalg.norm(w.com()[:2] - feet)) if on_soles else 0.3
        g._move(q, g.stand, getup.RISE_S, None, 0.0)
        m.actuator_forcerange[:] = g.walk_forces
        g._move(g.stand, g.stand, getup.HOLD_S, None, 0.0)
    finally:
        m.actuator_forcerange[:] = g.walk_forces
    ok = w.data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number == 0
    still = float(np.linalg.norm(w.data.qvel[:6])) < 0.3
    stood = ok and not w.fallen() and w.tilt() < math.radians(15.0) and still
    height = float(w.data.xpos[w.torso][2] - w.floor_height(*w.data.xpos[w.torso][:2]))
    return (10.0 if stood else 10.0 * (height - off_feet) - w.tilt()), stood


def score_roll(fid: DynamicFidelity, keyframes: list[tuple[float, dict[str, float]]]) -> tuple[float, bool]:
    """Play the roll, then lie still for 0.5 s. Score: 10 for lying on the front (the torso's forward axis
    pointing down: its z component below -0.8), else how far it turned (that z component, negated)."""
    g, w = fid.getup, fid.world
    m = w.model
    q = w.data.ctrl.copy()
    m.actuator_forcerange[:] = g.getup_forces
    try:
        for seconds, joints in keyframes:
            q = g._move(q, g._targets(q, joints), seconds, None, 0.0)
        g._move(q, q, 0.5, None, 0.0)
    finally:
        m.actuator_forcerange[:] = g.walk_forces
    x_axis_z = float(w.data.xmat[w.torso][6])
    return (10.0 if x_axis_z < -0.8 else -x_axis_z), x_axis_z < -0.8


def evaluate(fid: DynamicFidelity, states: list[Lying], keyframes, side: str) -> tuple[float, int]:
    total, up = 0.0, 0
    for s in states:
        restore(fid, s)
        fid.world.data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number = 0
        v, stood = (score_roll if side == "roll" else score)(fid, keyframes)
        total, up = total + v, up + stood
    return total / len(states), up


def flatten(keyframes) -> tuple[np.ndarray, list[tuple[int, str]]]:
    """The searched vector: each keyframe's duration then its joints' targets, in a fixed order."""
    x, layout = [], []
    for i, (seconds, joints) in enumerate(keyframes):
        x.append(seconds)
        layout.append((i, "seconds"))
        for k in sorted(joints):
            x.append(joints[k])
            layout.append((i, k))
    return np.array(x), layout


def unflatten(x: np.ndarray, layout, n: int) -> list[tuple[float, dict[str, float]]]:
    out: list[tuple[float, dict[str, float]]] = [(0.0, {}) for _ in range(n)]
    for v, (i, k) in zip(x, layout):
        if k == "seconds":
            out[i] = (float(np.clip(v, 0.1, 2.0)), out[i][1])
        else:
            out[i][1][k] = round(float(v), 3)
    return [(round(s, 2), j) for s, j in out]


def cem(fid, states, side: str, start, iterations: int, population: int, elite: int, sigma: float, seed: int, fixed: int):
    """The cross-entropy method around ``start``: joints drawn with ``sigma`` rad, durations with sigma/2 s;
    the first ``fixed`` keyframes are kept as they are."""
    rng = np.random.default_rng(seed)
    mean, layout = flatten(start)
    std = np.array([0.0 if i < fixed else sigma / 2 if k == "seconds" else sigma for i, k in layout])
    best = (evaluate(fid, states, start, side), start)
    print(f"start: score {best[0][0]:.2f}, stood {best[0][1]}/{len(states)}", flush=True)
    for it in range(iterations):
        xs = [mean] + [mean + std * rng.standard_normal(mean.size) for _ in range(population - 1)]
        results = []
        for x in tqdm(xs, desc=f"iteration {it + 1}/{iterations}", mininterval=10, leave=False):
            kf = unflatten(x, layout, len(start))
            results.append((evaluate(fid, states, kf, side), kf, x))
        results.sort(key=lambda r: -r[0][0])
        elites = np.array([r[2] for r in results[:elite]])
        mean, std = elites.mean(axis=0), 0.7 * std + 0.3 * elites.std(axis=0)
        if results[0][0][0] >= best[0][0]:  # a tie goes to the later, more central candidate
            best = (results[0][0], results[0][1])
        print(f"iteration {it + 1}: best {results[0][0][0]:.2f} (stood {results[0][0][1]}/{len(states)}), "
              f"elite mean {np.mean([r[0][0] for r in results[:elite]]):.2f}; overall {best[0][0]:.2f}", flush=True)
    return best


def within_limits(keyframes, world: NaoWorld) -> list[tuple[float, dict[str, float]]]:
    """Each target clipped to its joint's range, as the servos get it (``S`` keys: the left joint's range)."""
    m = world.model

    def clip(k: str, v: float) -> float:
        lo, hi = m.jnt_range[m.joint(("L" + k[1:]) if k.startswith("S") else k).id]
        return round(float(np.clip(v, lo, hi)), 3)

    return [(s, {k: clip(k, v) for k, v in j.items()}) for s, j in keyframes]


def write(side: str, keyframes, meta: dict) -> None:
    path = getup.KEYFRAMES
    table = json.loads(path.read_text()) if path.exists() else {}
    table[side] = [{"seconds": s, "joints": j} for s, j in keyframes]
    table.setdefault("search", {})[side] = meta
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    with os.fdopen(fd, "w") as fh:
        json.dump(table, fh, indent=1)
        fh.write("\n")
    os.replace(tmp, path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stance", action="store_true", help="print the four-point stance of the static search")
    ap.add_argument("--side", choices=("front", "roll"),
                    help="front: the get-up from the front; roll: from the back onto the front")
    ap.add_argument("--falls", type=int, help="lying states the candidates are scored on")
    ap.add_argument("--rolled", type=int, help="and (front) lying on the front after the roll from the back")
    ap.add_argument("--strengths", help="the torque limits each state is scored at, times the stall torque")
    ap.add_argument("--iterations", type=int)
    ap.add_argument("--population", type=int, default=20)
    ap.add_argument("--elite", type=int, default=5)
    ap.add_argument("--sigma", type=float, help="rad")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--fixed", type=int, help="the first keyframes, kept as designed")
    ap.add_argument("--from", dest="start", choices=("design", "current"), default="design")
    a = ap.parse_args()
    if a.stance:
        print(four_point_stance(a.seed))
        return
    if a.side is None:
        ap.error("--side is required")
    for k, v in SETTINGS[a.side].items():  # the settings that made data/nao/getup.json, unless given
        if getattr(a, k) is None:
            setattr(a, k, v)
    fid, states = lying_states("back" if a.side == "roll" else a.side, a.falls, a.seed)
    states += rolled_states(fid, a.rolled, a.seed) if a.rolled else []
    states = [replace(s, strength=float(k)) for k in a.strengths.split(",") for s in states]
    start = design(a.side) if a.start == "design" else [(k.seconds, dict(k.joints)) for k in getup.sequence(a.side)]
    (value, stood), kf = cem(fid, states, a.side, start, a.iterations, a.population, a.elite, a.sigma, a.seed, a.fixed)
    print(f"best: score {value:.2f}, stood {stood}/{len(states)}")
    write(a.side, within_limits(kf, fid.world), {
        "seed": a.seed, "falls": a.falls, "rolled": a.rolled, "strengths": a.strengths, "iterations": a.iterations,
        "population": a.population, "elite": a.elite, "sigma": a.sigma, "fixed": a.fixed, "start": a.start,
        "score": round(value, 3), "stood": f"{stood}/{len(states)}"})


if __name__ == "__main__":
    main()
