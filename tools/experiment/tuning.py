"""The tuning sweeps behind the learner's defaults: ``python -m teleolearn_tools.experiment.tuning``.

Each setting runs in-process (teleolearn_tools.experiment.inproc: the same task,
learner, RPROP library, scripted operator and fitted kinematic motion model
as the stack, no services) over N seeds x E episodes, and is judged on:

- ``stable from``: episodes_to_all_success (the episode after which every
  later 8-spot evaluation succeeds; a seed that never does counts as E + 1);
- ``random``: success from a fixed set of random starts (never used for
  training, the schedule or any selection: its own seed), checked after
  every episode on the fitted motion model, and ``random stable from``
  (every later check >= 99 %);
- ``indep``: independent_from_episode; ``flips``: pass/fail changes of the
  8-spot evaluation over episodes 2..E summed over seeds; ``cycle s``: the
  median wall time of one training cycle at the end of the run.

The output (``--out``, default docs/report-full/tuning.md, and a JSON of every
number beside it) is the tuning page; nothing in it is typed by hand.

    python -m teleolearn_tools.experiment.tuning [--seeds 10] [--episodes 30] [--only NAME,...] [--out FILE]
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import logging
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np
from tqdm import tqdm

from teleolearn import config as config_mod
from teleolearn import seeding
from teleolearn_tools.experiment import confidence, generalisation, stats
from teleolearn_tools.experiment.inproc import RunData

CONFIDENCE_EPISODES = (3, 5, 10, 20, 30)

# Every row is read against the single network, the default before these sweeps (and the first row): the
# rows were run, and are cached, as overrides of it. The default chosen from them is the
# ens5b5000+gate200+margin0.1 row.
PREVIOUS_DEFAULT = ["learner.ensemble=1", "learner.ensemble_budget=0", "learner.gate_starts=0", "learner.margin=0.0",
                    "learner.q_clip=false"]

# (name, what it changes, overrides). The first is the reference every other row is read against.
SETTINGS = [
    ("single", "one network per cycle (the previous default)", []),
    ("gate50", "promotion gate, 50 fresh random starts", ["learner.gate_starts=50"]),
    ("gate200", "promotion gate, 200 fresh random starts", ["learner.gate_starts=200"]),
    ("ens5", "ensemble of 5, Q averaged", ["learner.ensemble=5"]),
    ("ens5+gate50", "ensemble of 5 + gate (50 starts)", ["learner.ensemble=5", "learner.gate_starts=50"]),
    ("ens5b5000+gate50", "ensemble of up to 5 within 5000 patterns x networks per cycle + gate (50 starts)",
     ["learner.ensemble=5", "learner.ensemble_budget=5000", "learner.gate_starts=50"]),
    ("ens5b5000+gate200", "ensemble of up to 5 within 5000 patterns x networks per cycle + gate (200 starts)",
     ["learner.ensemble=5", "learner.ensemble_budget=5000", "learner.gate_starts=200"]),
    ("ens5b5000+gate200+margin0.1", "ensemble (budget 5000) + gate (200 starts) + DQfD margin 0.1",
     ["learner.ensemble=5", "learner.ensemble_budget=5000", "learner.gate_starts=200", "learner.margin=0.1"]),
    ("ens5b5000+gate200+margin0.3", "ensemble (budget 5000) + gate (200 starts) + DQfD margin 0.3",
     ["learner.ensemble=5", "learner.ensemble_budget=5000", "learner.gate_starts=200", "learner.margin=0.3"]),
    ("gate200+margin0.1", "gate (200 starts) + DQfD margin 0.1, one network",
     ["learner.gate_starts=200", "learner.margin=0.1"]),
    ("ens5b5000+gate200+it2", "ensemble (budget 5000) + gate (200 starts) + 2 NFQ iterations per cycle",
     ["learner.ensemble=5", "learner.ensemble_budget=5000", "learner.gate_starts=200", "learner.iterations=2"]),
    ("avg5-act", "acting Q averaged over the last 5 cycles (targets from the newest)", ["learner.average_cycles=5"]),
    ("wd1e-5", "L2 weight decay 1e-5", ["learner.weight_decay=1e-5"]),
    ("wd1e-4", "L2 weight decay 1e-4", ["learner.weight_decay=1e-4"]),
    ("heldout20", "early stopping on 20 % held-out patterns (best held-out epoch kept)", ["learner.heldout=0.2"]),
    ("margin0.1", "DQfD large margin 0.1 on the operator's actions", ["learner.margin=0.1"]),
    ("qclip", "bootstrap targets clipped to [0, 10]", ["learner.q_clip=true"]),
    ("single-f32", "one network, float32", ["learner.dtype=float32"]),
    ("ens5-f32-e300", "ensemble of 5, float32, 300 epochs",
     ["learner.ensemble=5", "learner.dtype=float32", "learner.epochs=300"]),
]


def _job(args):
    name, sets, seed, episodes = args
    logging.disable(logging.WARNING)
    from teleolearn.learner import nfq
    from teleolearn_tools.experiment import inproc

    cfg = config_mod.load("default", sets=["learner.threads=1", *PREVIOUS_DEFAULT, *sets])
    policies, times, conf = [], [], []
    inner = nfq.train_cycle

    def traced(samples, current, lcfg, task, cycle):  # keeps each acting policy for the random-start checks
        t0 = time.perf_counter()
        out = inner(samples, current, lcfg, task, cycle)
        times.append(time.perf_counter() - t0)
        policies.append(out[0])
        if len(out[0].nets) > 1 and cycle + 1 in CONFIDENCE_EPISODES:
            conf.append({"episode": cycle + 1, **confidence.evaluate(out[0], samples, cfg, seeding.indexed(seed, cycle))})
        return out

    nfq.train_cycle = traced
    try:
        run = inproc.run(cfg, seed, name, episodes, keep_steps=False)
    finally:
        nfq.train_cycle = inner
    rand = [generalisation.random_start_success(p, cfg) for p in policies]
    run.train = [{**t, "confidence": next((c for c in conf if c["episode"] == t["episode"]), None)} for t in run.train]
    return name, seed, run, rand, times


def _key(job) -> str:
    _name, sets, seed, episodes = job
    return hashlib.sha1(json.dumps([sorted(sets), seed, episodes]).encode()).hexdigest()[:16]


def _cached(cache: Path | None, job):
    f = cache / f"{_key(job)}.json" if cache else None
    if f is None or not f.exists():
        return None
    d = json.loads(f.read_text())
    return d["seed"], RunData(**d["run"]), d["random"], d["times"]


def _store(cache: Path | None, job, result) -> None:
    if cache is None:
        return
    cache.mkdir(parents=True, exist_ok=True)
    seed, run, rand, times = result
    f = cache / f"{_key(job)}.json"
    tmp = f.with_suffix(".tmp")
    tmp.write_text(json.dumps({"seed": seed, "run": dataclasses.asdict(run), "random": rand, "times": times},
                              default=float))
    tmp.replace(f)


def summarize(name, runs, episodes) -> dict:
    cap = episodes + 1
    ks = [stats.episodes_to_all_success(r.evaluations) for r, _, _ in runs]
    ind = [stats.independent_from_episode(r.episodes, r.evaluations) for r, _, _ in runs]
    first = [next((e["episode"] for e in r.evaluations if e["success_rate"] >= 1.0), None) for r, _, _ in runs]
    rand = np.array([rs for _, rs, _ in runs])
    rk = [generalisation.episodes_to_random_success(rs) for _, rs, _ in runs]
    flips = sum(int(np.sum(np.diff([e["success_rate"] >= 1.0 for e in r.evaluations]) != 0)) for r, _, _ in runs)
    cyc = [float(np.median(t[-5:])) for _, _, t in runs]
    last10 = float(np.mean([np.mean([e["success_rate"] for e in r.evaluations][-10:]) for r, _, _ in runs]))
    ratio = [stats.run_summary(r.episodes, r.evaluations, [1] * 8)["ratio_to_optimal"] for r, _, _ in runs]

    def med(v):
        return float(np.median([cap if x is None else x for x in v]))

    return {
        "name": name, "seeds": len(runs),
        "stable_from": {"median": med(ks), "min": min(cap if x is None else x for x in ks),
                        "max": max(cap if x is None else x for x in ks), "reached": sum(x is not None for x in ks),
                        "per_seed": ks},
        "first_all_success": {"median": med(first), "per_seed": first},
        "independent_from": {"median": med(ind), "reached": sum(x is not None for x in ind), "per_seed": ind},
        "random_stable_from": {"median": med(rk), "reached": sum(x is not None for x in rk), "per_seed": rk},
        "random_success_at": {str(k): float(np.median(rand[:, k - 1])) for k in (5, 10, 20, episodes) if k <= rand.shape[1]},
        "flips": flips, "last10": last10, "cycle_s": float(np.median(cyc)),
        "steps_total_ratio_ok": sum(r is not None and r["total"] is not None for r in ratio),
        "confidence": _confidence_summary(runs),
    }


def _confidence_summary(runs) -> dict:
    """Median over seeds and checked episodes of each confidence measure's AUC (ensembles only)."""
    rows = [t["confidence"] for r, _, _ in runs for t in r.train if t.get("confidence")]
    if not rows:
        return {}
    keys = [k for k in rows[0] if k != "episode"]
    return {k: float(np.median([x[k] for x in rows if x[k] is not None])) for k in keys} | {"checks": len(rows)}


def write_page(rows: list[dict], meta: dict, out: Path) -> None:
    E = meta["episodes"]
    L = ["# How the learner's default was chosen: the tuning sweeps\n",
         f"Generated {meta['date']} by `{meta['command']}` in {meta['wall_s'] / 60:.1f} min on {meta['machine']} "
         f"(load average at the start {meta['load']:.1f}).\n",
         __doc__.split("\n\n", 1)[1].split("\n    python")[0].strip() + "\n",
         f"Each row: {meta['seeds']} seeds x {E} episodes, expert operator, the default profile with the "
         f"previous default's learner (`{' '.join(PREVIOUS_DEFAULT)}`), then the row's overrides (and "
         "`learner.threads=1`); medians over seeds, [min–max] where given; a seed that never "
         f"reaches a criterion counts as {E + 1}.\n",
         "| setting | overrides | stable from | first 100 % | independent from | random at 5 / 10 / 20 / "
         f"{E} | random stable from | flips | last-10 success | cycle s |",
         "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        sf = r["stable_from"]
        rs = " / ".join(f"{v:.2f}" for v in r["random_success_at"].values())
        L.append(f"| {r['title']} | `{' '.join(r['overrides']) or '—'}` | {sf['median']:g} [{sf['min']}–{sf['max']}] "
                 f"({sf['reached']}/{r['seeds']}) | {r['first_all_success']['median']:g} | "
                 f"{r['independent_from']['median']:g} ({r['independent_from']['reached']}/{r['seeds']}) | {rs} | "
                 f"{r['random_stable_from']['median']:g} ({r['random_stable_from']['reached']}/{r['seeds']}) | "
                 f"{r['flips']} | {r['last10']:.2f} | {r['cycle_s']:.3f} |")
    conf = [r for r in rows if r.get("confidence")]
    if conf:
        L.append("\n## Which confidence: ROC AUC of each measure of the greedy action's confidence\n")
        L.append(confidence.__doc__.split("\n\n", 1)[1].strip() + "\n")
        L.append(f"Medians over seeds and the checks after episodes {', '.join(map(str, CONFIDENCE_EPISODES))}:\n")
        L.append("| setting | checks | greedy = expert's | reaches S+ | vote: agrees / reaches | spread: agrees / "
                 "reaches | nearest stored state: agrees / reaches |")
        L.append("|---|---|---|---|---|---|---|")
        for r in conf:
            c = r["confidence"]
            L.append(f"| {r['title']} | {c['checks']} | {c['agrees_share']:.2f} | {c['reaches_share']:.2f} | "
                     + " | ".join(f"{c[m + '_auc_agrees']:.2f} / {c[m + '_auc_reaches']:.2f}"
                                  for m in ("vote", "spread", "nearest_state")) + " |")
    L.append("\nPer seed (`stable from`, None = never):\n")
    for r in rows:
        L.append(f"- {r['name']}: {r['stable_from']['per_seed']}")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".md.tmp")
    tmp.write_text("\n".join(L) + "\n")
    tmp.replace(out)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(prog="python -m teleolearn_tools.experiment.tuning", description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--episodes", type=int, default=30)
    ap.add_argument("--parallel", type=int, default=2)
    ap.add_argument("--only", default="", help="comma-separated setting names")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=OVERRIDE;OVERRIDE",
                    help="an extra setting, e.g. --set 'ens3=learner.ensemble=3'")
    ap.add_argument("--out", default="docs/report-full/tuning.md")
    ap.add_argument("--cache", default="", help="folder keeping each finished run (JSON): a re-run reuses the runs "
                    "of the same overrides, seed and episodes (delete it after changing the learner)")
    ap.add_argument("--cached-only", action="store_true", help="summarise the cached runs, run nothing")
    args = ap.parse_args(argv)
    settings = [(n, t, s) for n, t, s in SETTINGS if not args.only or n in args.only.split(",")]
    for extra in args.set:
        n, _, rest = extra.partition("=")
        settings.append((n, n, [x for x in rest.split(";") if x]))
    t0 = time.monotonic()
    load = os.getloadavg()[0]
    jobs = [(n, s, seed, args.episodes) for n, _, s in settings for seed in range(1, args.seeds + 1)]
    results: dict[str, list] = {n: [] for n, _, _ in settings}
    cache = Path(args.cache) if args.cache else None
    todo = []
    for j in jobs:
        hit = _cached(cache, j)
        if hit is not None:
            results[j[0]].append(hit)
        elif not args.cached_only:
            todo.append(j)
    with ProcessPoolExecutor(args.parallel) as pool, tqdm(total=len(jobs), initial=len(jobs) - len(todo),
                                                          desc="tuning runs", unit="run") as bar:
        futs = {pool.submit(_job, j): j for j in todo}
        for f in as_completed(futs):
            name, seed, run, rand, times = f.result()
            results[name].append((seed, run, rand, times))
            _store(cache, futs[f], (seed, run, rand, times))
            bar.update(1)
    rows = []
    for n, title, sets in settings:
        if not results[n]:
            continue
        runs = [(r, rd, t) for _, r, rd, t in sorted(results[n], key=lambda x: x[0])]
        row = summarize(n, runs, args.episodes)
        row.update(title=title, overrides=sets)
        rows.append(row)
    meta = {"date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "wall_s": time.monotonic() - t0,
            "command": "python -m teleolearn_tools.experiment.tuning " + " ".join(sys.argv[1:] if argv is None else argv),
            "seeds": args.seeds,
            "episodes": args.episodes, "machine": f"{os.uname().nodename} ({os.cpu_count()} cores)", "load": load}
    out = Path(args.out)
    write_page(rows, meta, out)
    out.with_suffix(".json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
