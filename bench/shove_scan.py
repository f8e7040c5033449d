"""Shoves on fresh robots, from weak ones up: per heading and robot, the first force that fells it.

The bench's shove table (``bench_sim.py``) pushes one robot through every trial in turn, so a cell moves with
the sensor noise the earlier trials left; a weak shove that fells a robot can hide there. This scan starts a
fresh robot for every heading and pushes it from ``--from`` to ``--to`` N (the way the 5 N backward hole was
found, and shown closed). With ``--vs k=v ...`` the same scan runs with those walk parameters too, in the same
process, one robot after the other: a change and its baseline side by side.

    python bench/shove_scan.py --phase walking                       # 8 headings x robots 1-3, 1-24 N (3 min)
    python bench/shove_scan.py --phase standing --headings 180 --set capture_step_s=0.18 --vs capture_step_s=0.2
"""

from __future__ import annotations

import argparse
import dataclasses
import math

from bench_sim import survives_shove

from teleolearn.config import SimConfig
from teleolearn.sim.dynamic import DynamicFidelity
from teleolearn.sim.walk.params import WalkParams

FLAT = SimConfig(fidelity="dynamic", friction=(1.0, 1.0), slope_deg_max=0.0, recovery="reset_in_place")


def params(pairs: list[str]) -> WalkParams:
    """WalkParams with ``name=value`` overrides (the field's own type)."""
    types = {f.name: type(f.default) for f in dataclasses.fields(WalkParams)}
    kv = {}
    for pair in pairs:
        name, value = pair.split("=", 1)
        kv[name] = value.lower() in ("1", "true") if types[name] is bool else types[name](float(value))
    return WalkParams(**kv)


def scan(p: WalkParams, phase: str, heading: float, robot: int, forces: list[float]) -> tuple[float | None, int]:
    """(the first force that fells a fresh robot, or None; how many of the shoves it survived)."""
    fid = DynamicFidelity(FLAT, seed=robot, params=p)
    first, up = None, 0
    for f in forces:
        ok = survives_shove(fid, phase, math.radians(heading), f)
        up += ok
        if not ok and first is None:
            first = f
    return first, up


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--phase", choices=("standing", "walking"), default="walking")
    ap.add_argument("--headings", type=float, nargs="+", default=list(range(0, 360, 45)))
    ap.add_argument("--robots", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--from", dest="lo", type=float, default=1.0)
    ap.add_argument("--to", dest="hi", type=float, default=24.0)
    ap.add_argument("--step", type=float, default=0.5)
    ap.add_argument("--set", nargs="*", default=[], help="walk parameters of the run: name=value")
    ap.add_argument("--vs", nargs="*", default=None, help="and a baseline's: name=value (none: the defaults)")
    a = ap.parse_args()
    forces = [a.lo + a.step * i for i in range(int(round((a.hi - a.lo) / a.step)) + 1)]
    runs = {"this": params(a.set)} | ({"baseline": params(a.vs)} if a.vs is not None else {})
    total = dict.fromkeys(runs, 0)
    print(f"{a.phase}: first fall (N) per robot {a.robots}, shoves survived of {len(a.robots) * len(forces)}, "
          f"{a.lo:g}-{a.hi:g} N by {a.step:g}", flush=True)
    for heading in a.headings:
        for name, p in runs.items():
            rows = [scan(p, a.phase, heading, r, forces) for r in a.robots]
            up = sum(u for _, u in rows)
            total[name] += up
            firsts = ", ".join("-" if f is None else f"{f:g}" for f, _ in rows)
            print(f"  {heading:5.0f} deg  {name:8s}  first fall {firsts:20s}  up {up}", flush=True)
    for name, up in total.items():
        print(f"total {name}: {up} of {len(a.headings) * len(a.robots) * len(forces)} survived")


if __name__ == "__main__":
    main()
