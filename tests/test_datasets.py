"""Teaching data out and in: a recorded run exported as LeRobot v3, MCAP and parquet; trained on offline.

One real stack records a run taught by the scripted expert (modified NFQ);
it is exported through the arbiter's history query. The MCAP file is read
back with the ``mcap`` reader, the parquet tables with pyarrow, the LeRobot
dataset with pyarrow here and with lerobot's own LeRobotDataset in
tests/test_lerobot_load.py (``make test-lerobot``: lerobot needs torch).
A policy trained offline from the recorded run solves the test spots as well
as the online one did at the same episode, and a new run starts warm from it.
"""

from __future__ import annotations

import json
import sqlite3

import numpy as np
import pyarrow.parquet as pq
import pytest
from mcap.reader import make_reader

from support.stack import Stack
from support.teaching import teach
from teleolearn import config as config_mod
from teleolearn import contract as c
from teleolearn import seeding
from teleolearn.cli import main as cli
from teleolearn.datasets.atomic import written_atomically
from teleolearn.datasets.load import read_lerobot
from teleolearn.datasets.train import train_from
from teleolearn.qnet import QNetwork
from teleolearn.task import Task
from teleolearn_tools.experiment.inproc import LocalRobot, evaluate

SEED = 1


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A finished run of 8 episodes (seed 1), exported in the three formats."""
    root = tmp_path_factory.mktemp("recorded")
    with Stack(root / "stack", [f"arbiter.seed={SEED}", f"sim.seed={SEED}", f"learner.seed={SEED}",
                                "arbiter.episodes=8"]) as st:
        st.start_operator("expert")
        assert st.control("start").ok
        st.wait(lambda: st.status().finished and len(st.history("evaluations")) >= 8, 150, "8 evaluated episodes")
        st.stop_operator()
        evaluations = st.history("evaluations")
        cfg_file = str(st.sup.config_file)
        for fmt, name in (("lerobot", "lerobot"), ("mcap", "run.mcap"), ("parquet", "tables")):
            cli(["export", "latest", "--format", fmt, "--out", str(root / name), "--config", cfg_file])
        n_steps = sum(e["steps"] for e in st.history("episodes"))
        sim_log = st.sim_log("operator")
    return {"root": root, "evaluations": evaluations, "steps": n_steps, "sim_log": sim_log,
            "cfg": config_mod.load(sets=["sim.fidelity=kinematic", f"learner.seed={SEED}"])}


def test_lerobot_dataset_layout_and_content(recorded):
    root = recorded["root"] / "lerobot"
    info = json.loads((root / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["total_episodes"] == 8
    assert info["total_frames"] == recorded["steps"]
    data = pq.read_table(root / "data" / "chunk-000" / "file-000.parquet").to_pydict()
    assert len(data["index"]) == recorded["steps"]
    # every executed action is a frame, in order, with who decided it
    assert data["action"] == [e["action"] for e in recorded["sim_log"]]
    assert set(data["complementary_info.is_intervention"]) <= {0.0, 1.0}
    assert 0 < sum(data["next.done"]) <= 8
    eps = pq.read_table(root / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pydict()
    assert eps["dataset_to_index"][-1] == recorded["steps"] and eps["dataset_from_index"][0] == 0
    _, items = read_lerobot(root)
    assert sum(1 for i in items if i.type == "transition") == recorded["steps"]


def test_mcap_reads_back(recorded):
    with open(recorded["root"] / "run.mcap", "rb") as f:
        reader = make_reader(f)
        topics = [ch.topic for _, ch, _ in reader.iter_messages()]
    assert topics.count("/teleolearn/step") == recorded["steps"]
    assert topics.count("/robot/pose") == recorded["steps"]
    assert topics.count("/teleolearn/evaluation") == len(recorded["evaluations"])
    with open(recorded["root"] / "run.mcap", "rb") as f:
        first = next(json.loads(m.data) for _, ch, m in make_reader(f).iter_messages(topics=["/teleolearn/step"]))
    assert first["step"] == 0 and first["decided_by"] in ("operator", "agent", "override")


def test_parquet_tables_read_back(recorded):
    t = recorded["root"] / "tables"
    assert {p.stem for p in t.glob("*.parquet")} == {"runs", "episodes", "steps", "evaluations", "trials"}
    assert pq.read_table(t / "steps.parquet").num_rows == recorded["steps"]
    assert pq.read_table(t / "trials.parquet").num_rows == 8 * len(recorded["evaluations"])


def test_steps_count_from_zero_and_mti_is_the_agents_share(recorded):
    """docs/contract.md: steps 0..steps-1 per episode, episode_end.steps = last + 1, mti = agent_steps / steps;
    booleans in the step history are booleans."""
    t = recorded["root"] / "tables"
    steps = pq.read_table(t / "steps.parquet")
    assert str(steps.schema.field("terminal").type) == "bool"
    rows = steps.to_pylist()
    for ep in pq.read_table(t / "episodes.parquet").to_pylist():
        numbers = [r["step"] for r in rows if r["episode_id"] == ep["episode_id"]]
        assert numbers == list(range(ep["steps"]))
        assert ep["mti"] == (ep["agent_steps"] / ep["steps"] if ep["steps"] else 0.0)
        assert ep["agent_steps"] == sum(r["decided_by"] == "agent" for r in rows if r["episode_id"] == ep["episode_id"])


def test_an_export_that_fails_leaves_nothing(tmp_path):
    final = tmp_path / "ds"
    with pytest.raises(RuntimeError):
        with written_atomically(final) as tmp:
            tmp.mkdir()
            (tmp / "half").write_text("x")
            raise RuntimeError("crash mid-export")
    assert not final.exists() and list(tmp_path.iterdir()) == []
    with pytest.raises(FileExistsError):
        final.mkdir()
        with written_atomically(final):
            pass


def online_network(recorded, version: int, task: Task) -> QNetwork:
    """The online learner's network of that version (its checkpoint: the test reads the store it started)."""
    db = sqlite3.connect(recorded["root"] / "stack" / "learner.sqlite")
    try:
        blob = db.execute("SELECT message FROM checkpoints WHERE version=?", (version,)).fetchone()[0]
    finally:
        db.close()
    return QNetwork.from_message(c.decode(blob, c.Weights), task)


def test_offline_policy_solves_as_well_as_the_online_one_did(recorded, tmp_path):
    evs = recorded["evaluations"]
    solved = [e["episode"] for e in evs if e["success_rate"] == 1.0]
    k = solved[0] if solved else evs[-1]["episode"]
    at_k = next(e for e in evs if e["episode"] == k)
    cfg = recorded["cfg"]
    task = Task(cfg.task)
    offline, _ = train_from(recorded["root"] / "lerobot", "nfq", tmp_path / "nfq", cfg, episodes=k)
    online = online_network(recorded, at_k["weights_version"], task)
    grid = np.stack(np.meshgrid(np.linspace(0, 1, 21), np.linspace(0, 1, 37)), -1).reshape(-1, 2)
    # the dataset carries everything the learner saw: the offline network is the online one
    np.testing.assert_allclose(offline.q(grid), online.q(grid), rtol=0, atol=1e-9)
    spots = [evaluate(cfg, task, net, LocalRobot(cfg, seeding.offset(SEED, "eval_robot"), "eval"), "offline", k) for net in (offline, online)]
    assert spots[0]["success_rate"] >= spots[1]["success_rate"]
    assert [t["steps"] for t in spots[0]["trials"]] == [t["steps"] for t in spots[1]["trials"]]


def test_a_new_run_starts_warm_from_the_offline_policy(recorded, tmp_path):
    data = tmp_path / "warm"
    cfg = recorded["cfg"]
    _, version = train_from(recorded["root"] / "lerobot", "nfq", data, cfg)
    with Stack(data, ["arbiter.seed=7", "sim.seed=7", "learner.seed=7", "arbiter.episodes=1"]) as st:
        # before the new run has taught anything, the agent's network is the offline one (asked for when the
        # learner comes up)
        st.wait(lambda: st.status().weights_version == version, 15, "the arbiter to hold the offline policy")
        teach(st, 1)
        st.wait(lambda: st.status().weights_version > version, 30, "the first training of the new run")
        w = st.bus.query(st.bus.keys.learner_weights, c.WeightsQuery(), c.Weights)
        episode = st.history("episodes")[0]
        # ... and its first training is on the imported samples plus the new episode's
        assert w.trained_on == recorded["steps"] + episode["steps"]
        assert "resumed from checkpoint" in (data / "learner.log").read_text()
