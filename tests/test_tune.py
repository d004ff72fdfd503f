"""pgax.tune and `pgax tune`: the search space, batches of trials as one vmapped program,
pruning and divergence per trial, resuming a killed study, and best_config.yaml."""

import csv
import json
import types

import numpy as np
import pytest

optuna = pytest.importorskip("optuna")

from pgax import tuning  # noqa: E402
from pgax.agents import make_config  # noqa: E402
from pgax.errors import ConfigError  # noqa: E402
from pgax.training.results import read_run_config  # noqa: E402

SMALL = dict(num_envs=4, rollout_length=32, epochs=1, minibatches=2)


def test_dimensions_parse_ranges_and_choices():
    config = make_config("ppo")
    space = tuning.parse_space(["learning_rate=log:1e-5:1e-2", "gae_lambda=0.8:1.0",
                                "epochs=int:1:8", "gamma=0.9,0.99",
                                "hidden_sizes=32x32,64x64", "anneal_lr=true,false"], config)
    assert space["learning_rate"] == tuning.Dimension("log", 1e-5, 1e-2)
    assert space["gae_lambda"] == tuning.Dimension("float", 0.8, 1.0)
    assert space["epochs"] == tuning.Dimension("int", 1, 8)
    assert space["gamma"].choices == (0.9, 0.99)
    assert space["hidden_sizes"].choices == ((32, 32), (64, 64))
    assert space["anneal_lr"].choices == (True, False)
    assert tuning.parse_space({"learning_rate": ("log", 1e-4, 1e-3), "epochs": [2, 4]},
                              config)["epochs"].choices == (2, 4)


@pytest.mark.parametrize("entry, words", [
    ("learning_rate=log:0:1", "LOW must be > 0"),
    ("learning_rate=1e-3:1e-4", "LOW < HIGH"),
    ("epochs=int:1.5:4", "whole LOW"),
    ("learning_rat=1e-4:1e-3", "no such hyper-parameter"),
    ("learning_rate", "no '='"),
    ("gamma=0.9,,0.99", "not a range or a list"),
])
def test_bad_space_entries_are_one_sentence(entry, words):
    with pytest.raises(ConfigError, match=words):
        tuning.parse_space([entry], make_config("ppo"))


def test_every_end_and_choice_is_checked_before_training():
    config = make_config("ppo")
    with pytest.raises(ConfigError, match=r"allows -1\.0, which is refused"):
        tuning.check_space(tuning.parse_space(["learning_rate=-1:1e-3"], config), config)
    with pytest.raises(ConfigError, match="gamma"):
        tuning.check_space(tuning.parse_space(["gamma=0.9,1.5"], config), config)
    assert set(tuning.default_space(config)) == {"learning_rate", "gamma", "gae_lambda",
                                                  "entropy_coef", "value_coef"}
    with pytest.raises(ConfigError, match="vectorization is 'gpu'"):  # before any study
        tuning.tune("ppo", "CartPole-v1", trials=1, steps=2048, vectorization="gpu")


def test_a_batch_is_one_vmapped_program_and_writes_a_runnable_best_config(tmp_path):
    report = tuning.tune("ppo", "CartPole-v1", trials=6, batch=3, steps=2048, evals=2,
                         eval_episodes=4, out=tmp_path, progress=False, pruner="none",
                         **SMALL)
    assert report["finished"] == 6 and report["complete"] == 6
    with open(tmp_path / "trials.csv") as file:
        rows = list(csv.DictReader(file))
    assert [int(r["lanes"]) for r in rows] == [3] * 6  # two programs of three lanes
    values = [float(r["value"]) for r in rows]
    assert max(values) == pytest.approx(report["best_value"])
    assert len(set(r["learning_rate"] for r in rows)) == 6  # the trials differ
    assert all(8 <= v <= 500 for v in values)  # CartPole returns, not placeholders
    described = read_run_config(tmp_path / "best_config.yaml")
    assert described["seeds"] == 3 and described["steps"] == 2048
    assert described["config"]["learning_rate"] == pytest.approx(
        report["best_params"]["learning_rate"])
    assert described["config"]["num_envs"] == 4  # the fixed values are kept
    saved = json.loads((tmp_path / "tune.json").read_text())
    assert saved["trials_per_hour"] > 0 and (tmp_path / "tune.png").stat().st_size > 0

    from pgax.cli import parse_train

    algo, options = parse_train(["--config", str(tmp_path / "best_config.yaml")])
    assert algo == "ppo" and options.config.gamma == described["config"]["gamma"]


def test_a_structural_dimension_splits_a_batch_into_programs(tmp_path):
    report = tuning.tune("a2c", "CartPole-v1", trials=4, batch=4, steps=1024, evals=1,
                         eval_episodes=2, out=tmp_path, progress=False, pruner="none",
                         space=["learning_rate=log:1e-4:1e-2", "num_envs=2,4"], seed=3,
                         rollout_length=16)
    with open(tmp_path / "trials.csv") as file:
        rows = list(csv.DictReader(file))
    counts = {}
    for row in rows:
        counts[row["num_envs"]] = counts.get(row["num_envs"], 0) + 1
    # each trial's program holds exactly the trials of its batch with its num_envs
    assert all(int(r["lanes"]) == counts[r["num_envs"]] for r in rows)
    assert report["finished"] == 4


def test_a_killed_study_resumes_and_redoes_its_running_trials(tmp_path):
    common = dict(batch=2, steps=1024, evals=1, eval_episodes=2, out=tmp_path, progress=False,
                  pruner="none", **SMALL)
    tuning.tune("ppo", "CartPole-v1", trials=2, **common)
    study = optuna.load_study(study_name=tuning.STUDY_NAME,
                              storage=f"sqlite:///{tmp_path / 'study.db'}")
    left = study.ask({"learning_rate": optuna.distributions.FloatDistribution(1e-5, 1e-2,
                                                                             log=True)})
    report = tuning.tune("ppo", "CartPole-v1", trials=3, **common)
    assert report["finished"] == 3
    trials = study.get_trials()
    interrupted = [t for t in trials if t.user_attrs.get("interrupted")]
    assert [t.number for t in interrupted] == [left.number]
    assert interrupted[0].state == optuna.trial.TrialState.FAIL
    redone = [t for t in trials if t.number > left.number]
    assert redone[0].params["learning_rate"] == left.params["learning_rate"]
    assert redone[0].state == optuna.trial.TrialState.COMPLETE
    with pytest.raises(ConfigError, match="differ in steps"):
        tuning.tune("ppo", "CartPole-v1", trials=4, **dict(common, steps=2048))


class _Trial:
    def __init__(self, number, prune):
        self.number, self.prune, self.reports = number, prune, []

    def report(self, value, step):
        self.reports.append((step, value))

    def should_prune(self):
        return self.prune


def _event(returns, policy_loss):
    stopped = []
    return types.SimpleNamespace(returns=np.asarray(returns, np.float64), steps=100,
                                 metrics={"policy_loss": np.asarray(policy_loss)},
                                 stop=lambda: stopped.append(True)), stopped


def test_each_trial_reports_its_own_lanes_and_a_nan_lane_fails_alone():
    trials = [_Trial(0, False), _Trial(1, False)]
    diverged, pruned = set(), set()
    reports = tuning._TrialReports(trials, 2, diverged, pruned)
    # runs are trial-major: lanes 0-1 are trial 0's two seeds, lanes 2-3 trial 1's
    event, stopped = _event([[10, 20], [30, 40], [1, 1], [3, 3]],
                            [[0.1, 0.2, np.nan, 0.1]])
    reports.on_evaluation(event)
    assert trials[0].reports == [(100, 25.0)]
    assert diverged == {1} and trials[1].reports == [] and not stopped


def test_a_batch_stops_when_every_trial_is_pruned():
    trials = [_Trial(0, True), _Trial(1, True)]
    reports = tuning._TrialReports(trials, 1, set(), set())
    event, stopped = _event([[1.0], [2.0]], [[0.0, 0.0]])
    reports.on_evaluation(event)
    assert reports.pruned == {0, 1} and stopped == [True]


def test_host_environment_trials_run_one_at_a_time(tmp_path):
    report = tuning.tune("ppo", "gymnasium:CartPole-v1", trials=2, batch=4, steps=512,
                         evals=1, eval_episodes=2, out=tmp_path, progress=False,
                         pruner="none", space=["learning_rate=log:1e-4:1e-2"], **SMALL)
    with open(tmp_path / "trials.csv") as file:
        assert [r["lanes"] for r in csv.DictReader(file)] == ["1", "1"]
    assert report["finished"] == 2


def test_the_command_line(tmp_path, capsys):
    from pgax.cli import main

    status = main(["tune", "ppo", "--trials", "2", "--batch", "2", "--steps", "1024",
                   "--evals", "1", "--eval-episodes", "2", "--num-envs", "4",
                   "--rollout-length", "32", "--pruner", "none", "--space",
                   "learning_rate=log:1e-4:1e-2", "clip_eps=0.1:0.3", "--out", str(tmp_path)])
    assert status == 0
    assert "pgax train --config" in capsys.readouterr().out
    assert set(read_run_config(tmp_path / "best_config.yaml")["config"]) >= {"clip_eps"}
    assert main(["tune", "ppo", "--space", "learning_rate=log:0:1", "--out",
                 str(tmp_path / "x")]) == 2
    assert "learning_rate=" in capsys.readouterr().err
    assert main(["tune", "ppo", "--trials", "0"]) == 2
    assert "--trials is 0" in capsys.readouterr().err


def test_values_that_do_not_go_together_fail_at_once_and_count_as_finished():
    config = make_config("ppo", num_envs=4, rollout_length=2, minibatches=4)
    space = tuning.parse_space(["num_envs=2,4", "minibatches=4,8"], config)
    tuning.check_space(space, config)  # each value alone is fine
    study = optuna.create_study(direction="maximize")
    for num_envs, minibatches in ((2, 8), (4, 8), (2, 4)):
        study.enqueue_trial({"num_envs": num_envs, "minibatches": minibatches})
    distributions = {name: d.distribution() for name, d in space.items()}
    asked = [study.ask(distributions) for _ in range(3)]
    kept, values, configs = tuning.refuse_invalid(study, asked, space, config)
    assert [t.number for t in kept] == [1, 2]
    # 2 envs × 2 steps cannot be cut into 8 minibatches; the other two can
    assert values == [{"num_envs": 4, "minibatches": 8}, {"num_envs": 2, "minibatches": 4}]
    assert [c.num_envs for c in configs] == [4, 2]
    refused = study.trials[0]
    assert refused.state == optuna.trial.TrialState.FAIL
    assert "must divide" in refused.user_attrs["refused"]
    assert [t.number for t in tuning._finished(study)] == [0]
