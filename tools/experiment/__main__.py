"""``make experiment`` / ``make experiment-full``: run, then write reports/<date>-<name>/.

    python -m teleolearn_tools.experiment [--full] [--seeds 10] [--episodes 30] [--name NAME]
                                    [--set section.key=value ...] [--config FILE]

Main runs (the project's default and the thesis's profile, side by side) go
through the real services, one stack per seed, two stacks at a time; the
classic NFQ baseline and the ablations run in-process (same task, learner,
RPROP library and kinematic motion model, no services: no operator is
involved, or thousands of cheap repetitions are needed); the dynamic
(walking NAO) confirmation is one stack on the dynamic fidelity.
"""

from __future__ import annotations

import argparse
import datetime as dt
import importlib.util
import json
import logging
import os
import platform
import shlex
import shutil
import sys
import tempfile
import threading
import time
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from pathlib import Path

from tqdm import tqdm

from teleolearn import config as config_mod
from teleolearn.sim.fidelity import MOTION_MODEL_FILE
from teleolearn.task import evaluation_spots
from teleolearn_tools.experiment import generalisation, inproc, report
from teleolearn_tools.experiment.planner import mean_moves, optimal_steps, plan
from teleolearn_tools.teleop.scripted import OperatorProfile

log = logging.getLogger("teleolearn_tools.experiment")

# In-process ablations: (label, title, profile, overrides, operator). Each changes one thing from the default
# (or is a profile); the first is the default itself, so that in-process and stack numbers can be compared.
ABLATIONS = [
    ("inproc-default", "default (in-process)", "default", [], "expert"),
    # the stabilisation, one piece at a time taken out of the default, and the methods not chosen
    ("single-network", "one network, no gate, no margin, no clipping (the default until 2026-12-14)", "default",
     ["learner.ensemble=1", "learner.ensemble_budget=0", "learner.gate_starts=0", "learner.margin=0",
      "learner.q_clip=false"], "expert"),
    ("no-gate", "no promotion gate", "default", ["learner.gate_starts=0"], "expert"),
    ("no-ensemble", "one network instead of an ensemble of 5", "default", ["learner.ensemble=1"], "expert"),
    ("no-margin", "no DQfD margin", "default", ["learner.margin=0"], "expert"),
    ("average-5", "acting Q averaged over the last 5 cycles", "default", ["learner.average_cycles=5"], "expert"),
    ("weight-decay", "L2 weight decay 1e-5", "default", ["learner.weight_decay=1e-5"], "expert"),
    ("early-stopping", "early stopping on 20 % held-out patterns", "default", ["learner.heldout=0.2"], "expert"),
    ("no-hint", "no hint-to-goal patterns", "default", ["learner.hint_to_goal=0"], "expert"),
    ("plain-targets", "plain NFQ targets on the operator's data (no eq. 6.1)", "default",
     ["learner.modified_targets=false"], "expert"),
    ("sigmoid-output", "sigmoid output (thesis; caps Q near 1.09)", "default", ["learner.output=sigmoid"], "expert"),
    ("scaled-sigmoid", "sigmoid output, targets / 10", "default",
     ["learner.output=scaled_sigmoid", "learner.output_scale=10"], "expert"),
    ("warm-start", "warm start each cycle (thesis) instead of re-init", "default", ["learner.reinit_each_cycle=false"],
     "expert"),
    ("irprop-plus", "iRprop+ instead of iRprop-", "default", ["learner.algorithm=irprop+"], "expert"),
    ("no-q-clip", "bootstrap Q not clipped to [0, 10] (the default before 2026-12-15)", "default",
     ["learner.q_clip=false"], "expert"),
    ("iterations-3", "3 NFQ iterations per cycle", "default", ["learner.iterations=3"], "expert"),
    ("dmax-1", "Δmax = 1 instead of 50", "default", ["learner.delta_max=1"], "expert"),
    ("epochs-300", "300 epochs per cycle instead of 1000", "default", ["learner.epochs=300"], "expert"),
    ("hidden-10", "2 x 10 hidden units instead of 2 x 20", "default", ["learner.hidden=[10,10]"], "expert"),
    ("thesis-inproc", "thesis profile (in-process)", "thesis", [], "expert"),
    ("thesis-action3", "thesis's literal action 3 (y = +0.1)", "default",
     ["task.actions=[[0.25,0,0],[0.1,0.1,0.5235987755982988],[0.1,0.1,-0.5235987755982988]]"], "expert"),
    ("ramp", "fixed ramp schedule (thesis) instead of gated", "default", ["arbiter.schedule=ramp"], "expert"),
    ("gated-slow", "gated schedule, step up 0.25 instead of 0.5", "default", ["arbiter.gated_step_up=0.25"], "expert"),
    ("sloppy", "sloppy operator (15 % mistakes, 8° bias)", "default", [], "sloppy"),
    ("slow", "slow operator (acts on the state one step old)", "default", [], "slow"),
]


# Robustness rows of `make experiment` (in-process, 10 seeds each); the first is their reference, the default.
NOISY = OperatorProfile("noisy", mistake_rate=0.2)  # a random other action for 20 % of its decisions
ROBUSTNESS = [
    ("inproc-default", "default (in-process, the reference)", "default", [], "expert"),
    ("noisy-operator", "20 % noisy operator (a random other action for 20 % of its decisions)", "default", [], NOISY),
    ("slow-operator", "slow operator (acts on the state one step old)", "default", [], "slow"),
    ("actuation-noise", "actuation noise at the open-loop walk's measured spread", "default",
     ["sim.kinematic_noise=open_loop"], "expert"),
    ("goal-0.35", "0.35 m goal", "default", ["task.goal_distance_m=0.35"], "expert"),
]
# The confidence schedule, compared with the reference row above (the gated schedule).
CONFIDENCE = [
    ("confidence", "confidence schedule (ThriftyDAgger-style)", "default", ["arbiter.schedule=confidence"], "expert"),
]


def fit_provenance() -> str:
    """Which fit the kinematic runs used: its walk's feedback loop, floors and date (from the fit file)."""
    d = json.loads(MOTION_MODEL_FILE.read_text())
    return (f"walk closed on {d.get('feedback', 'ground_truth').replace('_', ' ')}, friction {d.get('friction')}, "
            f"slopes up to {d.get('slope_deg_max', 0)}°, {d.get('runs_per_action')} runs per action, made "
            f"{d.get('made', '?')} at commit {str(d.get('git_commit', '?'))[:7]}")


def available(sets: list[str]) -> str:
    """'' if every setting exists in this build, else why not."""
    try:
        config_mod.load("default", sets=sets)
    except ValueError as e:
        return str(e)
    return ""


class Progress:
    """One tqdm bar over every episode of the experiment; stack runs also report their last evaluation."""

    def __init__(self, total_episodes: int):
        self.bar = tqdm(total=total_episodes, unit="episode", desc="experiment", dynamic_ncols=True)
        self.lock = threading.Lock()
        self.last: dict[tuple, int] = {}

    def add(self, n: int) -> None:
        with self.lock:
            self.bar.update(n)

    def __call__(self, p: dict) -> None:
        with self.lock:
            key = (p["label"], p["seed"])
            self.bar.update(p["episode"] - self.last.get(key, 0))
            self.last[key] = p["episode"]
            self.bar.set_postfix_str(f"{p['label']} seed {p['seed']}: episode {p['episode']}/{p['episodes']}, MTI "
                                     f"{p['mti']:.2f}, test cost {p['test_cost']:.2f} ({100 * p['success']:.0f} %)")

    def close(self) -> None:
        self.bar.close()


def _inproc_job(args):
    label, profile, sets, seed, episodes, operator, epsilon, stop_when_solved, keep_steps, random_starts = args
    logging.disable(logging.WARNING)
    cfg = config_mod.load(profile, sets=["learner.threads=1", *sets])  # the pool already fills the cores
    return inproc.run(cfg, seed, label, episodes, operator=operator, epsilon=epsilon,
                      stop_when_solved=stop_when_solved, keep_steps=keep_steps, random_starts=random_starts)


def run_inproc_group(label, title, profile, sets, seeds, episodes, operator, pool, progress, epsilon=0.0,
                     stop_when_solved=False, keep_steps=False, random_starts=None) -> report.Group:
    jobs = [(label, profile, sets, s, episodes, operator, epsilon, stop_when_solved, keep_steps, random_starts)
            for s in seeds]
    runs = []
    for r in pool.map(_inproc_job, jobs):
        runs.append(r)
        progress.add(episodes)
        progress.bar.write(f"  {title} seed {r.seed}: {len(r.evaluations)} episodes, last success "
                           f"{100 * r.evaluations[-1]['success_rate']:.0f} %, {r.wall_s:.0f} s")
    cfg = config_mod.load(profile, sets=sets)
    return report.Group(label, title, runs, cfg.to_dict(), "in-process", "kinematic", episodes)


def arguments() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m teleolearn_tools.experiment", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--full", action="store_true", help="add the ablations and more dynamic seeds")
    p.add_argument("--name", default=None, help="report folder name (default: quick | full)")
    p.add_argument("--out", default="reports")
    p.add_argument("--seeds", type=int, default=10, help="seeds per configuration (>= 10 for the report's statistics)")
    p.add_argument("--episodes", type=int, default=30, help="episodes per run (fixed length)")
    p.add_argument("--parallel", type=int, default=2, help="stacks (or in-process runs) at a time")
    p.add_argument("--operator", default="expert", help="scripted operator profile for the main runs")
    p.add_argument("--profiles", default="default,thesis", help="main configurations, comma separated")
    p.add_argument("--nfq-cap", type=int, default=None, help="classic NFQ: episodes cap (default 40, full 100)")
    p.add_argument("--nfq-epsilon", type=float, default=0.1)
    p.add_argument("--nfq-seeds", type=int, default=None)
    p.add_argument("--no-nfq", action="store_true")
    p.add_argument("--ablation-seeds", type=int, default=10)
    p.add_argument("--fleet-seeds", type=int, default=5, help="with --full: seeds of the fleet comparison (0: none)")
    p.add_argument("--fleet-episodes", type=int, default=24, help="episodes per fleet run, all robots together")
    p.add_argument("--no-robustness", action="store_true", help="skip the robustness and confidence-schedule rows")
    p.add_argument("--dynamic-seeds", type=int, default=None, help="default 1, full 3; 0 skips")
    p.add_argument("--dynamic-episodes", type=int, default=None, help="episodes of a dynamic confirmation run")
    p.add_argument("--learners", default=None,
                   help="zoo learners run beside the main configurations, through the stack, with the same operator and "
                        "seeds (comma separated; default none, full: tabular,bc,hyperbox,garic)")
    p.add_argument("--in-process", action="store_true", help="main runs in-process too (development only)")
    p.add_argument("--keep-data", action="store_true", help="keep each stack's data folder (logs, SQLite)")
    config_mod.add_arguments(p)
    p.add_argument("--rebuild", metavar="DIR", help="rebuild the report in DIR from its results.json, run nothing")
    return p


# Long (about 200 lines): the run reads top to bottom in one place, as the experiment is described (set-up, the
# stack runs, NFQ alone, the in-process rows, ablations, the fleet, the report's notes); every phase shares the one
# process pool, the progress bar and the groups collected so far.
def main(argv=None) -> None:
    args = arguments().parse_args(argv)
    if args.rebuild:
        res = report.load_results(Path(args.rebuild) / "results.json")
        report.build(res, Path(args.rebuild))
        print(f"rebuilt {args.rebuild}/report.md")
        return
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(name)s %(levelname)s: %(message)s")
    logging.getLogger("httpx").setLevel(logging.WARNING)
    logging.getLogger("teleolearn.sim").setLevel(logging.ERROR)  # the 'not physics' banner, once per run

    t0 = time.monotonic()
    name = args.name or ("full" if args.full else "quick")
    date = dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%d")
    out = Path(args.out) / f"{date}-{name}"
    seeds = list(range(1, args.seeds + 1))
    nfq_cap = args.nfq_cap or (100 if args.full else 40)
    nfq_seeds = list(range(1, (args.nfq_seeds or args.seeds) + 1))
    dyn_seeds = args.dynamic_seeds if args.dynamic_seeds is not None else (3 if args.full else 1)
    dyn_eps = args.dynamic_episodes or (15 if args.full else 10)
    profiles = [s.strip() for s in args.profiles.split(",") if s.strip()]
    zoo = [s.strip() for s in (args.learners if args.learners is not None else
                               ("tabular,bc,hyperbox,garic" if args.full else "")).split(",") if s.strip()]
    sets = list(args.set)
    fitted = MOTION_MODEL_FILE.exists()
    fidelity_note = (f"kinematic motion model fitted to the dynamic walk (services/sim/data/kinematic_fit.json: "
                     f"{fit_provenance()})" if fitted
                     else "kinematic motion model, noise only (commanded moveTo + Gaussian noise: the fit to the dynamic "
                          "walk, services/sim/data/kinematic_fit.json, did not exist when this ran)")
    dynamic_available = importlib.util.find_spec("teleolearn.sim.dynamic") is not None
    base_cfg = config_mod.load(profiles[0], args.config, sets)
    moves = mean_moves(base_cfg.task)
    plans = optimal_steps(base_cfg.task, base_cfg.eval, moves)
    optimal = [pl.steps for pl in plans]
    random_starts = generalisation.random_start_set(base_cfg.task)
    random_optimal = [plan(pose, ball, base_cfg.task, moves).steps for pose, ball in random_starts]
    print(f"teleolearn experiment '{name}': {len(profiles)} configurations x {len(seeds)} seeds x {args.episodes} "
          f"episodes through the real services ({args.parallel} stacks at a time); fidelity: {fidelity_note}", flush=True)
    print(f"optimal steps per test spot (planner, mean action model): {optimal}", flush=True)

    total = (len(profiles) + len(zoo)) * len(seeds) * args.episodes + (0 if args.no_nfq else len(nfq_seeds) * nfq_cap // 3)
    if args.full:
        total += len(ABLATIONS) * args.ablation_seeds * args.episodes
    if not args.no_robustness:
        total += (len(ROBUSTNESS) + len(CONFIDENCE)) * len(seeds) * args.episodes
    if dynamic_available:
        total += dyn_seeds * dyn_eps
    progress = Progress(total)
    work = Path(tempfile.mkdtemp(prefix="teleolearn-experiment-"))
    groups: list[report.Group] = []
    titles = {"default": "default (project)", "thesis": "thesis profile"}

    with ProcessPoolExecutor(args.parallel) as pool:
        # 1. main configurations through the stack; the dynamic confirmation (slowest) is submitted first
        dyn_runs = []
        if args.in_process:
            for prof in profiles:
                groups.append(run_inproc_group(prof, titles.get(prof, prof) + " (in-process)", prof, sets, seeds,
                                               args.episodes, args.operator, pool, progress, keep_steps=True,
                                               random_starts=random_starts))
        else:
            from teleolearn_tools.experiment.runner import run_stack

            with ThreadPoolExecutor(args.parallel) as tp:
                dyn_futs = []
                if dynamic_available and dyn_seeds > 0:
                    print(f"dynamic confirmation: {dyn_seeds} seed(s) x {dyn_eps} episodes on the walking NAO (beside "
                          "the kinematic runs)", flush=True)
                    dyn_futs = [tp.submit(run_stack, profiles[0], sets, 100 + s, dyn_eps, "dynamic", work, args.operator,
                                          "dynamic", args.config, progress, 1800.0, args.keep_data)
                                for s in range(1, dyn_seeds + 1)]
                futs = {(prof, s): tp.submit(run_stack, prof, sets, s, args.episodes, prof, work, args.operator,
                                             "kinematic", args.config, progress, 900.0, args.keep_data,
                                             random_starts=random_starts)
                        for prof in profiles for s in seeds}
                # the zoo: the main profile's settings and the same operator and seeds, another learner process
                zoo_futs = {(learner, s): tp.submit(run_stack, profiles[0], sets, s, args.episodes, f"zoo-{learner}",
                                                    work, args.operator, "kinematic", args.config, progress, 900.0,
                                                    args.keep_data, learner)
                            for learner in zoo for s in seeds}
                for prof in profiles:
                    runs = [futs[(prof, s)].result() for s in seeds]
                    for r in runs:
                        if r.error:
                            print(f"!! {prof} seed {r.seed} failed: {r.error}", flush=True)
                    cfg = config_mod.load(prof, args.config, sets)
                    groups.append(report.Group(prof, titles.get(prof, prof), runs, cfg.to_dict(), "stack", "kinematic",
                                               args.episodes))
                for learner in zoo:  # (not `name`: that is the report's)
                    runs = [zoo_futs[(learner, s)].result() for s in seeds]
                    for r in runs:
                        if r.error:
                            print(f"!! zoo {learner} seed {r.seed} failed: {r.error}", flush=True)
                    cfg = config_mod.load(profiles[0], args.config, sets)
                    groups.append(report.Group(f"zoo-{learner}", f"{learner} learner", runs, cfg.to_dict(), "stack",
                                               "kinematic", args.episodes))
                dyn_runs = [f.result() for f in dyn_futs]
        # 2. the classic NFQ baseline
        baseline = None
        if not args.no_nfq:
            print(f"classic NFQ baseline (in-process, no operator, epsilon {args.nfq_epsilon}, cap {nfq_cap} episodes)",
                  flush=True)
            baseline = run_inproc_group("nfq", f"classic NFQ alone (ε-greedy {args.nfq_epsilon}, plain targets)", "default",
                                        sets + ["learner.modified_targets=false"], nfq_seeds, nfq_cap, None, pool,
                                        progress, epsilon=args.nfq_epsilon, stop_when_solved=True)
        # 3. robustness rows and the confidence schedule (in-process)
        robustness, confidence, skipped = [], [], []
        if not args.no_robustness:
            for which, rows in ((robustness, ROBUSTNESS), (confidence, CONFIDENCE)):
                for label, title, prof, extra, op in rows:
                    why = available(extra)
                    if why:
                        skipped.append(f"{title}: not run ({why})")
                        tqdm.write(f"!! {title}: not run ({why})")
                        continue
                    tqdm.write(f"robustness: {title}" if which is robustness else f"schedule: {title}")
                    which.append(run_inproc_group(label, title, prof, sets + extra, seeds, args.episodes, op, pool,
                                                  progress))
        # 4. ablations
        ablations = []
        if args.full:
            for label, title, prof, extra, op in ABLATIONS:
                print(f"ablation: {title}", flush=True)
                ablations.append(run_inproc_group(label, title, prof, sets + extra,
                                                  list(range(1, args.ablation_seeds + 1)), args.episodes, op, pool,
                                                  progress))
    # 5. a fleet: one robot vs two, each a stack as `make up ROBOTS=N` starts it
    fleet_result = None
    if args.full and args.fleet_seeds and not args.in_process:
        from teleolearn_tools.experiment import fleet

        runs = [fleet.run_fleet(n, s, args.fleet_episodes, out / "fleet-work")
                for s in tqdm(range(1, args.fleet_seeds + 1), desc="fleet seeds") for n in (1, 2)]
        shutil.rmtree(out / "fleet-work", ignore_errors=True)
        fleet_result = {"summary": fleet.summarise(runs),
                        "runs": [{k: v for k, v in r.items() if k not in ("episodes", "evaluations")} for r in runs]}
    # 4. the dynamic confirmation's group
    if dyn_runs:
        cfg = config_mod.load(profiles[0], args.config, sets + ["sim.fidelity=dynamic"])
        dyn_group = report.Group("dynamic", f"{titles.get(profiles[0], profiles[0])} on the dynamic NAO", dyn_runs,
                                 cfg.to_dict(), "stack", "dynamic", dyn_eps)
        ok = [r for r in dyn_runs if not r.error]
        dynamic_note = (f"{len(ok)} of {dyn_seeds} seed(s), {dyn_eps} episodes each, on the dynamic fidelity (MuJoCo NAO "
                        "walking moveTo, evaluation on the dynamic NAO too); its numbers are the 'dynamic' column. "
                        + ("" if len(ok) == dyn_seeds else "Failed: " + "; ".join(r.error for r in dyn_runs if r.error)))
        groups.append(dyn_group)
    elif not dynamic_available:
        dynamic_note = "missing: the dynamic fidelity (teleolearn.sim.dynamic) is not in this build."
    elif args.in_process:
        dynamic_note = "skipped (--in-process)."
    else:
        dynamic_note = "skipped (--dynamic-seeds 0)."

    spots = evaluation_spots(base_cfg.eval)
    meta = {
        "date": dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "command": "python -m teleolearn_tools.experiment " + " ".join(shlex.quote(a) for a in (argv or sys.argv[1:])),
        "args": vars(args), "wall_s": time.monotonic() - t0,
        "machine": f"{platform.node()} ({os.cpu_count()} cores, {platform.python_version()})",
        "fidelity_note": fidelity_note, "motion_model_fitted": fitted, "mean_moves": [list(m) for m in moves],
        "dynamic_note": dynamic_note,
        "goal_distance_m": base_cfg.task.goal_distance_m, "goal_angle_deg": base_cfg.task.goal_angle_deg,
        "figure_spot": len(optimal) - 1,
    }
    meta.update(notes(args, base_cfg, nfq_cap, len(seeds), skipped, len(random_starts)))
    res = report.Results(name, groups, optimal, [pl.path for pl in plans], spots, baseline, ablations, meta,
                         random_starts=random_starts, random_optimal=random_optimal, robustness=robustness,
                         confidence=confidence, fleet=fleet_result)
    out.mkdir(parents=True, exist_ok=True)
    report.save_results(res, out / "results.json")  # everything the report is built from: --rebuild DIR rebuilds it
    progress.close()
    summ = report.build(res, out)
    print(f"\nreport: {out}/report.md   (figure 6-2: {out}/fig6-2_test_cost.png)")
    print(json.dumps({k: summ[k] for k in ("episodes_to_all_success", "independent_from_episode", "steps_ratio_to_optimal",
                                           "transitions_ratio_vs_nfq", "seeds", "episodes_per_run")}, default=str))
    print(f"done in {(time.monotonic() - t0) / 60:.1f} min")


def notes(args, base_cfg, nfq_cap: int, n_seeds: int, skipped: list[str], n_random: int) -> dict:
    """The report's prose on how each part was run (its numbers are the run's settings)."""
    return {
        "main_note": ("one real stack per seed (router, sim kinematic fast, learner, arbiter, gateway as processes, "
                      "started by deploy/supervisor.py's Supervisor with a fresh namespace, port and data folder); the "
                      f"scripted operator ('{args.operator}') speaks the gateway's HTTP API (REST commands, WebSocket "
                      "turns); data from the arbiter's history queries." if not args.in_process else
                      "in-process (development mode, --in-process): no services."),
        "baseline_note": ("in-process (no operator, so no services are needed): the same task, learner "
                          "(teleolearn.learner.nfq with modified_targets=false), RPROP library and kinematic motion model "
                          "(teleolearn.sim.fidelity.KinematicFidelity); random starts, ε-greedy, the same evaluation "
                          f"after every episode; stops at the first 100 % test success or after {nfq_cap} episodes."),
        "ablation_note": ("in-process (same task, learner, RPROP library, scripted operator and kinematic motion model as "
                          f"the stack, no services), {args.ablation_seeds} seeds x {args.episodes} episodes each; one "
                          "setting changed from the default per row (or a profile)."),
        "fleet_note": fleet_note(args),
        "robustness_note": (
            f"in-process (the same task, learner, RPROP library, scripted operators and fitted kinematic motion model as "
            f"the stack), {n_seeds} seeds x {args.episodes} episodes each; one condition changed from the default per "
            "row; the first row is the default itself, run the same way." + (" " + " ".join(skipped) if skipped else "")),
        "confidence_note": (
            "the default with `arbiter.schedule=confidence`: the agent acts where its confidence in its greedy action "
            f"(the share of its ensemble's members voting for it) is at least {base_cfg.arbiter.confidence_threshold:g}, "
            f"the operator elsewhere, at most {base_cfg.arbiter.operator_budget} operator decisions per episode; against "
            "the gated schedule (the reference row of the robustness table, the same runs). 'Operator decisions until "
            "independence' counts every operator decision and override before the episode from which the agent is "
            "independent (all of them if it never is); 'failed while the agent drove' counts training episodes that "
            "ended at the step limit with some of their steps decided by the agent."),
        "random_note": (
            f"{n_random} random starts (distance {base_cfg.task.start_distance_m[0]:g}-"
            f"{base_cfg.task.start_distance_m[1]:g} m, any bearing and heading), drawn once from their own seed "
            f"({generalisation.RANDOM_START_SEED}); never used for training, the schedule or any selection (the "
            "promotion gate draws fresh starts from another stream every cycle). Each evaluated policy is run from every "
            "start through the arbiter's trial loop (core.run_trial) on the fitted kinematic motion model: in the "
            "in-process runs directly, for the stack runs by replaying the weights the learner published (the version each "
            "evaluation pinned)."),
    }


def fleet_note(args) -> str:
    return (f"{args.fleet_seeds} seeds x {args.fleet_episodes} episodes (all robots together) per fleet size; each run is a "
            "stack as `make up ROBOTS=N` starts it (kinematic, fast pace), one scripted expert operator per robot, "
            "one learner; each robot's episodes are evaluated on its own eval robot. Operator time is the robot "
            "seconds the operators' decisions walked (their own and their overrides) until every later evaluation "
            "of every robot succeeds; wall time is the slowest robot's walking time until then.")


if __name__ == "__main__":
    main()
