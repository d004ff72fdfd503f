"""pgax compare: final-return IQM / median / mean with bootstrap intervals, grouped runs."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

import pgax
from pgax.errors import ConfigError
from pgax.training.compare import (
    aggregate,
    bootstrap_interval,
    improvement_interval,
    iqm,
    load_groups,
    probability_of_improvement,
)


def test_the_iqm_is_rliables_25_percent_trimmed_mean():
    rng = np.random.default_rng(0)
    for n in (4, 5, 10, 17, 100):
        x = rng.normal(size=n) * 10
        assert iqm(x) == pytest.approx(stats.trim_mean(x, 0.25))
    assert iqm([1.0, 2.0, 3.0, 100.0]) == pytest.approx(2.5)  # the outlier is cut


def test_the_probability_of_improvement_is_mann_whitneys_u_over_n_m():
    assert probability_of_improvement([1, 3, 5], [2, 4]) == pytest.approx(0.5)
    assert probability_of_improvement([500, 500], [500, 10]) == pytest.approx(0.75)  # a tie
    rng = np.random.default_rng(1)
    for n, m in ((5, 7), (10, 3), (20, 20)):
        x, y = rng.integers(0, 6, n).astype(float), rng.integers(0, 6, m).astype(float)
        u = stats.mannwhitneyu(x, y, alternative="greater").statistic
        assert probability_of_improvement(x, y) == pytest.approx(u / (n * m))
    estimate, low, high = improvement_interval(rng.normal(1, 1, 30), rng.normal(0, 1, 30))
    assert 0.5 < low <= estimate <= high <= 1.0  # a shift of one σ: about 0.76


def test_the_bootstrap_interval_covers_the_mean_as_often_as_it_says():
    rng = np.random.default_rng(1)
    covered = 0
    for trial in range(200):
        sample = rng.normal(3.0, 1.0, 30)
        _, low, high = bootstrap_interval(sample, "mean", samples=1000, seed=trial)
        covered += low <= 3.0 <= high
    # 95 % nominal; the percentile bootstrap at n = 30 covers 91–96 % (binomial sd 1.5 %).
    assert 0.89 <= covered / 200 <= 0.99
    point, low, high = bootstrap_interval([5.0] * 8, "iqm")
    assert point == low == high == 5.0


def _pgax(*args, cwd):
    command = [str(Path(sys.executable).with_name("pgax")), *args]
    return subprocess.run(command, capture_output=True, text=True, cwd=cwd)


def test_pgax_compare_groups_runs_by_algorithm_and_sweep_value(tmp_path):
    ppo = pgax.train("ppo", "CartPole-v1", 4096, seeds=3, evals=2, progress=False)
    ppo.save(tmp_path / "ppo")
    swept = pgax.train("a2c", "CartPole-v1", 4096, seeds=2, evals=2, progress=False,
                       sweep={"learning_rate": [1e-3, 1e-4]})
    swept.save(tmp_path / "a2c")
    done = _pgax("compare", "ppo", "a2c", "--out", "cmp", cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    report = json.loads((tmp_path / "cmp" / "compare.json").read_text())
    groups = report["groups"]
    assert set(groups) == {"ppo CartPole-v1", "a2c CartPole-v1 learning_rate=0.001",
                           "a2c CartPole-v1 learning_rate=0.0001"}
    assert groups["ppo CartPole-v1"]["runs"] == 3
    finals = ppo.eval_return_per_seed
    assert groups["ppo CartPole-v1"]["mean"]["estimate"] == pytest.approx(np.mean(finals))
    assert groups["ppo CartPole-v1"]["median"]["estimate"] == pytest.approx(np.median(finals))
    for row in groups.values():
        for name in ("iqm", "median", "mean"):
            assert row[name]["low"] <= row[name]["estimate"] <= row[name]["high"]
    pairs = report["probability_of_improvement"]
    assert len(pairs) == 3  # every two of the three CartPole groups
    first = next(p for p in pairs if p["group"] == "ppo CartPole-v1"
                 and p["over"] == "a2c CartPole-v1 learning_rate=0.001")
    a2c = [v for r, v in zip(swept.run_settings(), swept.eval_return_per_seed, strict=True)
           if r["sweep"]["learning_rate"] == 1e-3]
    assert first["estimate"] == pytest.approx(probability_of_improvement(finals, a2c))
    assert (tmp_path / "cmp" / "compare.png").stat().st_size > 0
    missing = _pgax("compare", "nowhere", cwd=tmp_path)
    assert missing.returncode == 2 and "no results.json" in missing.stderr


def _results(directory, algo, env, finals, steps=(1000, 2000)):
    """A results.json with one evaluation curve per run ending at `finals`."""
    directory.mkdir(parents=True)
    curves = [[0.5 * f, f] for f in finals]
    (directory / "results.json").write_text(json.dumps({
        "algo": algo, "env": env,
        "eval_curve": {"steps": list(steps), "return_per_run": np.asarray(curves).T.tolist()},
        "run_settings": [{"seed": i, "sweep": {}} for i in range(len(finals))]}))


def test_across_tasks_scores_are_normalised_pooled_and_stratified(tmp_path):
    # Two tasks on very different scales: ppo is better on both.
    _results(tmp_path / "ppo-a", "ppo", "TaskA", [90.0, 100.0, 95.0, 80.0])
    _results(tmp_path / "a2c-a", "a2c", "TaskA", [10.0, 30.0, 20.0])
    _results(tmp_path / "ppo-b", "ppo", "TaskB", [-1.0, -2.0, -1.5])
    _results(tmp_path / "a2c-b", "a2c", "TaskB", [-9.0, -8.0, -10.0, -7.0, -9.5])
    groups = load_groups([tmp_path / d for d in ("ppo-a", "a2c-a", "ppo-b", "a2c-b")])
    across = aggregate(groups, samples=4000, seed=1)
    assert across["normalisation"]["TaskA"] == {"low": 10.0, "high": 100.0, "from": "runs"}
    ppo = across["methods"]["ppo"]
    a = (np.array([90, 100, 95, 80]) - 10) / 90
    b = (np.array([-1, -2, -1.5]) + 10) / 9
    assert ppo["runs"] == 7 and ppo["tasks"] == ["TaskA", "TaskB"]
    assert ppo["mean"]["estimate"] == pytest.approx(np.mean(np.r_[a, b]))
    assert ppo["iqm"]["estimate"] == pytest.approx(iqm(np.r_[a, b]))
    # The stratified bootstrap keeps each task's share: its resampled means stay between the
    # extremes of the per-task means weighted 4 : 3, never all-TaskA or all-TaskB.
    assert ppo["mean"]["low"] >= (4 * a.min() + 3 * b.min()) / 7 - 1e-9
    assert ppo["mean"]["high"] <= (4 * a.max() + 3 * b.max()) / 7 + 1e-9
    assert ppo["mean"]["low"] < ppo["mean"]["estimate"] < ppo["mean"]["high"]
    (pair,) = across["probability_of_improvement"]
    assert pair["method"] == "ppo" and pair["over"] == "a2c" and pair["estimate"] == 1.0
    with_reference = aggregate(groups, references={"TaskA": (0.0, 200.0)})
    assert with_reference["normalisation"]["TaskA"]["from"] == "reference"
    assert with_reference["methods"]["ppo"]["mean"]["estimate"] == pytest.approx(
        np.mean(np.r_[np.array([90, 100, 95, 80]) / 200, b]))
    with pytest.raises(ConfigError, match="no compared run has"):
        aggregate(groups, references={"TaskC": (0.0, 1.0)})
    with pytest.raises(ConfigError, match="must be above"):
        aggregate(groups, references={"TaskA": (5.0, 5.0)})
    assert aggregate({k: v for k, v in groups.items() if v["env"] == "TaskA"}) is None


def test_pgax_compare_prints_the_across_task_table_and_refuses_a_bad_reference(tmp_path):
    _results(tmp_path / "ppo-a", "ppo", "TaskA", [90.0, 100.0])
    _results(tmp_path / "ppo-b", "ppo", "TaskB", [-1.0, -2.0])
    _results(tmp_path / "a2c-a", "a2c", "TaskA", [10.0, 30.0])
    _results(tmp_path / "a2c-b", "a2c", "TaskB", [-9.0, -8.0])
    done = _pgax("compare", "ppo-a", "ppo-b", "a2c-a", "a2c-b", "--out", "cmp",
                 "--reference", "TaskA=0:100", cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "across tasks" in done.stdout and "P(ppo > a2c) over 2 tasks: 1.00" in done.stdout
    report = json.loads((tmp_path / "cmp" / "compare.json").read_text())
    assert report["aggregate"]["normalisation"]["TaskA"]["from"] == "reference"
    bad = _pgax("compare", "ppo-a", "--reference", "TaskA=zero:100", "--out", "c2",
                cwd=tmp_path)
    assert bad.returncode == 2 and "not ENV=LOW:HIGH" in bad.stderr
    assert "Traceback" not in bad.stderr
    nothing = _pgax("compare", "--out", "c3", cwd=tmp_path)  # it once wrote an empty table
    assert nothing.returncode == 2 and "no run directories were given" in nothing.stderr
    assert not (tmp_path / "c3").exists()


def test_a_run_that_has_not_finished_is_compared_and_evaluated_where_it_got_to(tmp_path):
    class Killed(pgax.training.Callback):  # the run dies after its second evaluation
        def on_evaluation(self, event):
            if event.index == 1:
                raise SystemExit("killed")

    out = tmp_path / "a2c"
    settings = dict(seeds=2, evals=4, progress=False, checkpoint=str(out),
                    sweep={"learning_rate": [1e-3, 3e-3]})
    with pytest.raises(SystemExit):
        pgax.train("a2c", "CartPole-v1", 4 * 2048, callbacks=[Killed()], **settings)
    assert not (out / "results.json").exists()
    groups = load_groups([out])
    labels = {f"a2c CartPole-v1 learning_rate={lr} (2 of 4 evaluations)": lr
              for lr in ("0.001", "0.003")}
    assert set(groups) == set(labels)
    for label in labels:
        assert len(groups[label]["steps"]) == 2 and len(groups[label]["curves"]) == 2
    # Its agents as they were at the second evaluation load and act: one update per 8 × 5
    # steps of each of the four runs.
    trained = pgax.load_agent(out)
    reached = groups[next(iter(labels))]["steps"][-1]
    assert np.asarray(trained.state.updates).tolist() == [reached // 40] * 4
    assert len(pgax.evaluate(out, episodes=2)["returns"]) == 2
    # Run on to the end: the finished run's own results are compared, at all four.
    run = pgax.train("a2c", "CartPole-v1", 4 * 2048, resume=True, **settings)
    run.save(out)
    finished = load_groups([out])
    first = finished["a2c CartPole-v1 learning_rate=0.001"]
    assert first["steps"] == [int(x) for x in run.eval_steps] and len(first["steps"]) == 4
    # The first two evaluations are the killed run's, carried into the resumed one; runs are
    # sweep point-major, seeds within a point.
    half = groups["a2c CartPole-v1 learning_rate=0.001 (2 of 4 evaluations)"]
    assert [c[:2] for c in first["curves"]] == half["curves"]
    assert first["steps"][:2] == half["steps"]
    assert first["final"] == run.eval_returns[-1].mean(axis=-1)[:2].tolist()
    # A checkpoint that is not one, and no results: one sentence, exit 2.
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "checkpoint.safetensors").write_bytes(b"not a checkpoint")
    done = _pgax("compare", "broken", cwd=tmp_path)
    assert done.returncode == 2 and "corrupt" in done.stderr and "Traceback" not in done.stderr
