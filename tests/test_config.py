import math

import pytest

from teleolearn import config


def test_default_and_thesis_profiles_differ_where_the_thesis_says_so():
    d, t = config.load("default"), config.load("thesis")
    assert d.task.actions[2] == (0.1, -0.1, -math.pi / 6)
    assert t.task.actions[2] == (0.1, 0.1, -math.pi / 6)  # the thesis's literal +0.1
    assert (t.learner.output, t.learner.reinit_each_cycle, t.arbiter.schedule) == ("sigmoid", False, "ramp")
    for cfg in (d, t):  # the numbers of EXPERIMENT.md
        assert (cfg.task.gamma, cfg.task.step_cost, cfg.task.goal_distance_m, cfg.task.goal_angle_deg) == (0.99, 0.1, 0.5, 30.0)
        assert (cfg.learner.eta_plus, cfg.learner.eta_minus, cfg.learner.epochs, cfg.learner.hidden) == (1.2, 0.5, 1000, (20, 20))
        assert cfg.eval.cost_cap == 5.0 and len(cfg.eval.spot_bearings_deg) * len(cfg.eval.spot_distances_m) == 8


def test_overrides_from_file_and_command_line(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text('[learner]\nepochs = 300\n[task]\nmax_steps = 50\n')
    cfg = config.load("thesis", f, ["learner.epochs=200", "arbiter.schedule=gated", "eval.spot_distances_m=[2.0]"])
    assert cfg.learner.epochs == 200 and cfg.task.max_steps == 50 and cfg.arbiter.schedule == "gated"
    assert cfg.eval.spot_distances_m == (2.0,) and cfg.learner.output == "sigmoid"


@pytest.mark.parametrize("bad", ["learner.nope=1", "learner.epochs=many", "learner.epochs=1.5", "learner", "task.gamma=true"])
def test_bad_overrides_are_clear_errors(bad):
    with pytest.raises(ValueError):
        config.load("default", sets=[bad])


def test_round_trip_through_a_dict():
    cfg = config.load("thesis", sets=["learner.epochs=7"])
    assert config.from_dict(cfg.to_dict()) == cfg
