"""The learner zoo behind one contract: each learner passes the conformance kit and the teaching test.

Checked: the project's NFQ, the zoo (tabular, bc, hyperbox, garic), examples/numpy_learner.py and
examples/c_learner (behaviour cloning in C on zenoh-c).

The kit (teleolearn.contract.check) starts each learner itself, so it can
kill -9 and restart it; the teaching test swaps the learner process of a real
stack (router, sim, arbiter) and teaches it with the scripted expert.
"""

from __future__ import annotations

import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from support.stack import C_LEARNER, Stack
from support.teaching import assert_store_matches_sim_log, teach
from teleolearn import config as config_mod
from teleolearn.contract.check import check
from teleolearn.learner.nfq import Samples
from teleolearn.learners import LEARNERS, ZOO, algorithm
from teleolearn.task import Task

ROOT = Path(__file__).resolve().parents[1]
CHECKED = [*LEARNERS, str(ROOT / "examples" / "numpy_learner.py"), C_LEARNER]


def as_samples(rows: list[tuple]) -> Samples:
    """Rows of (s, a, s2, cost, terminal, by_operator) as the learner's samples."""
    arr = np.array(rows, dtype=np.float64).reshape(-1, 8)
    return Samples(arr[:, 0:2], arr[:, 2].astype(int), arr[:, 3:5], arr[:, 5], arr[:, 6] > 0.5, arr[:, 7] > 0.5)


def test_every_learner_passes_the_conformance_kit(tmp_path):
    # Three kits at a time: each has its own router, namespace and data folder.
    with ThreadPoolExecutor(3) as pool:
        reports = dict(zip(CHECKED, pool.map(
            lambda name: check(["--role", "learner", "--learner", name, "--json", str(tmp_path / f"{Path(name).stem}.json")]),
            CHECKED)))
    failed = {n: [r.name for r in rep.results if r.status == "FAIL"] for n, rep in reports.items() if not rep.ok}
    assert set(reports) == set(CHECKED)
    assert not failed, failed
    for name, rep in reports.items():
        passed = {r.name for r in rep.results if r.status == "PASS"}
        assert "rows acked just before kill -9 are still stored (acks only when durable)" in passed, name
        assert len(passed) >= 20, (name, len(passed))


def test_the_kit_finds_what_does_not_conform(tmp_path):
    """A learner that acks before it stores (and forgets on restart) fails the kit, by name."""
    bad = tmp_path / "forgetful_learner.py"
    source = (ROOT / "examples" / "numpy_learner.py").read_text()
    # the same learner with its store in memory: acks that are not durable
    bad.write_text(source.replace('sqlite3.connect(path, isolation_level=None', 'sqlite3.connect(":memory:", isolation_level=None'))
    rep = check(["--role", "learner", "--run", f"{sys.executable} {bad} --config {{config}}"])
    failed = {r.name for r in rep.results if r.status == "FAIL"}
    assert "rows acked just before kill -9 are still stored (acks only when durable)" in failed
    assert "after a restart the version did not go back" in failed
    assert not rep.ok


def taught(tmp_path, name: str) -> str:
    """Teach one learner through a real stack; '' when it conforms, else what went wrong."""
    # Up to 20 episodes (teach stops at the first evaluation that solves every spot): on the kinematic fit
    # of the estimator-corrected walk (more spread than the ground-truth one) tabular needs 19 at seed 2.
    with Stack(tmp_path / name, ["arbiter.seed=2", "sim.seed=2", "learner.seed=2", "arbiter.episodes=20"],
               modules={"learner": C_LEARNER if name == "c" else LEARNERS[name]}) as st:
        evs = teach(st, 20)
        st.wait(lambda: st.status().outbox_pending == 0, 30, "the outbox to drain")
        assert_store_matches_sim_log(st)
        if not any(e["success_rate"] == 1.0 for e in evs):
            return f"{name}: never solved every spot: {[e['success_rate'] for e in evs]}"
        # the agent acted on this learner's policy: its proposals are that policy's arg-min
        proposals = [e for e in st.events if e.TYPE == "proposal"]
        if not proposals or not all(int(np.argmin(p.q)) == p.action for p in proposals):
            return f"{name}: {len(proposals)} proposals, not all the policy's arg-min"
    return ""


def test_every_zoo_learner_is_taught_end_to_end(tmp_path):
    # Three stacks at a time (each its own router, namespace and data folder).
    with ThreadPoolExecutor(3) as pool:
        problems = [p for p in pool.map(lambda n: taught(tmp_path, n), [*ZOO, "c"]) if p]
    assert not problems, problems


@pytest.mark.parametrize("name", ZOO)
def test_zoo_model_round_trips_through_bytes(name):
    task = Task(config_mod.load().task)
    rng = np.random.default_rng(0)
    rows = [(*rng.uniform(0, 1, 2), int(rng.integers(3)), *rng.uniform(0, 1, 2), 0.1, False, True) for _ in range(40)]
    model = algorithm(name)(task, seed=0)
    model.fit(as_samples(rows))
    states = rng.uniform(0, 1, (25, 2))
    back = algorithm(name).from_bytes(task, model.to_bytes())
    np.testing.assert_array_equal(back.q(states), model.q(states))
    assert model.q(states).shape == (25, 3) and np.all(np.isfinite(model.q(states)))
