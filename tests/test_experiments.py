"""The named experiments at their default sizes reproduce the published shapes and levels.

These are the acceptance runs of `pgax experiment NAME`: each takes 10–45 s on 2 cores.
"""

import json

import numpy as np
import pytest

from pgax import experiments
from pgax.errors import ConfigError
from pgax.experiments.short_corridor import OPTIMAL_VALUE


def _run(name, tmp_path, **kwargs):
    summary = experiments.run(name, out=tmp_path, show_progress=False, **kwargs)
    for file in (f"{name}.png", "curves.csv", "summary.json"):
        assert (tmp_path / file).stat().st_size > 0, file
    assert json.loads((tmp_path / "summary.json").read_text()) == json.loads(
        json.dumps(summary))
    return summary


def _find(curves, *words):
    (label,) = [label for label in curves if all(w in label for w in words)]
    return curves[label]


@pytest.mark.learning
def test_gradient_bandit_reproduces_figure_2_5(tmp_path):
    curves = _run("gradient-bandit", tmp_path)["curves"]
    final = {label: c["final"] for label, c in curves.items()}
    with_01 = _find(curves, "0.1", "with baseline")["final"]
    with_04 = _find(curves, "0.4", "with baseline")["final"]
    without_01 = _find(curves, "0.1", "without")["final"]
    without_04 = _find(curves, "0.4", "without")["final"]
    assert 80 <= with_01 <= 90, final  # the book: ≈ 85 %
    assert with_01 > with_04 > max(without_01, without_04), final
    assert without_04 < 30, final
    lines = (tmp_path / "curves.csv").read_text().splitlines()
    assert lines[0] == "curve,x,mean,stderr" and len(lines) == 1 + 4 * 1000


def _check_corridor_level(summary, label_words):
    (label,) = [lab for lab in summary["final_100_episode_mean"] if all(
        w in lab for w in label_words)]
    # A run whose π(right) collapsed to ≈ 0 (see short_corridor's docstring) is rare; the
    # others must sit at the book's level, just under v*(s0) = −11.66.
    assert summary["stuck_runs"][label] <= 2, summary["stuck_runs"]
    level = summary["final_100_episode_mean_excluding_stuck"][label]
    assert -13.5 <= level <= -11.6 + 0.5, (label, level)
    if summary["stuck_runs"][label] == 0:
        assert summary["final_100_episode_mean"][label] == pytest.approx(level)


@pytest.mark.learning
def test_short_corridor_reinforce_reproduces_figure_13_1(tmp_path):
    summary = _run("short-corridor-reinforce", tmp_path)
    _check_corridor_level(summary, ["2^-13"])
    curves = summary["curves"]
    assert -90 <= _find(curves, "2^-13")["first"] <= -40  # starts near v(ε-greedy left) = −82
    # The smaller the step, the slower: at 1000 episodes α = 2^-14 is still clearly worse.
    assert _find(curves, "2^-14")["final"] < _find(curves, "2^-13")["final"] - 1.0
    assert summary["optimal_start_value"] == pytest.approx(OPTIMAL_VALUE)


@pytest.mark.learning
def test_short_corridor_baseline_reproduces_figure_13_2(tmp_path):
    summary = _run("short-corridor-baseline", tmp_path)
    _check_corridor_level(summary, ["REINFORCE α = 2^-13"])
    _check_corridor_level(summary, ["baseline"])
    first = summary["first_100_episode_mean"]
    plain = first["REINFORCE α = 2^-13"]
    (baseline_label,) = [label for label in first if "baseline" in label]
    assert first[baseline_label] > plain + 10, first  # clearly better early


@pytest.mark.learning
def test_aliased_gridworld_learns_the_stochastic_policy(tmp_path):
    summary = _run("aliased-gridworld", tmp_path)
    assert (tmp_path / "policy.png").stat().st_size > 0
    assert abs(summary["grey_prob_east"] - summary["grey_prob_west"]) < 0.05
    assert 0.4 <= summary["grey_prob_east"] <= 0.55
    assert abs(summary["grey_east_share"] - 0.5) < 0.05
    assert summary["success_rate_stochastic_by_start_min"] > 0.95  # reaches $ from every cell
    assert summary["success_rate_stochastic"] > 0.98
    assert summary["success_rate_deterministic"] == pytest.approx(0.6)  # stuck from one side
    assert summary["success_rate_epsilon_greedy"] < summary["success_rate_stochastic"] - 0.2
    assert summary["mean_steps_stochastic"] < 6


@pytest.mark.learning
def test_rock_paper_scissors_self_play_and_exploiters(tmp_path):
    summary = _run("rock-paper-scissors", tmp_path)
    assert summary["self_play_average_kl_to_uniform"] < 0.05
    assert summary["self_play_last_kl_to_uniform"] > 0.3
    assert summary["self_play_last_kl_to_uniform"] > 10 * summary[
        "self_play_average_kl_to_uniform"]
    assert summary["exploiter_win_rate_vs_deterministic"] > 0.95
    assert summary["exploiter_win_rate_vs_learned"] < 0.45
    assert summary["fixed_opponent_final_prob_paper"] > 0.9  # the deterministic best response


@pytest.mark.learning
def test_gradient_free_search_reaches_the_optimum_on_reinforces_budget(tmp_path):
    summary = _run("gradient-free", tmp_path)
    finals = summary["final_exact_start_value"]
    assert set(finals) == set(summary["curves"])
    for label, value in finals.items():
        assert value > -15.0, (label, value)  # from −82.1; optimum −11.66
    assert np.isclose(summary["curves"][next(iter(finals))]["first"], -82.1, atol=30)


def test_unknown_experiment_and_bad_runs_are_refused():
    with pytest.raises(ConfigError, match="gradient-bandit"):
        experiments.run("figure-99")
    with pytest.raises(ConfigError, match="runs"):
        experiments.run("gradient-bandit", runs=1)


@pytest.mark.learning
def test_off_policy_lag_shows_importance_sampling_variance_growing_with_the_lag(tmp_path):
    from pgax.experiments import off_policy_lag

    summary = off_policy_lag.run(runs=2, out=tmp_path, show_progress=False, steps=100_000,
                                 lags=(0, 64))
    by = summary["by_setting"]
    # Full per-decision IS multiplies ratios along the rollout: its weights' variance grows
    # with the lag (measured at the default size: 154 → 575 at k = 64), V-trace's does not.
    assert by["is k=64"]["advantage_variance"] > 2 * by["is k=0"]["advantage_variance"]
    assert by["vtrace k=64"]["advantage_variance"] < by["is k=64"]["advantage_variance"]
    # ... and so does the gradient estimate's (measured at the default size, tr Cov[ĝ] at
    # k = 64: IS 3.5, none 2.3, V-trace 1.2, from 3.1 at k = 0).
    assert by["vtrace k=64"]["gradient_variance"] < by["is k=64"]["gradient_variance"]
    assert by["vtrace k=0"]["final_return_mean"] > 100  # a random policy: about 22
    for name in ("off-policy-lag.png", "curves.csv", "summary.json"):
        assert (tmp_path / name).stat().st_size > 0


@pytest.mark.learning
def test_estimator_bias_variance_shows_the_trade_off_and_a_downhill_critic(tmp_path):
    summary = _run("estimator-bias-variance", tmp_path, runs=4000)
    rows = summary["estimates"]

    def value(problem, critic, estimator, field):
        (row,) = [r for r in rows if r["problem"].startswith(problem)
                  and r["critic"] == critic and r["estimator"] == estimator]
        return row[field]

    for problem in ("short corridor", "random MDP"):
        for n in ("1", "2", "4", "8", "∞"):
            assert value(problem, "exact critic", f"n-step, n = {n}", "bias") < 1e-8
        wrong = [value(problem, "wrong critic", f"n-step, n = {n}", "bias")
                 for n in ("1", "2", "4", "8")]
        assert wrong == sorted(wrong, reverse=True) and wrong[0] > 0.1
        variances = [value(problem, "exact critic", f"gae, λ = {lam}", "variance")
                     for lam in ("0", "0.5", "0.9", "1")]
        assert variances == sorted(variances)
    for problem in ("short corridor", "random MDP"):
        reinforce = [value(problem, "exact critic", kind, "variance")
                     for kind in ("reinforce_total", "reinforce", "reinforce_baseline")]
        assert reinforce == sorted(reinforce, reverse=True)  # each refinement lowers it
        (is_,) = [r for r in rows if r["problem"].startswith(problem)
                  and r["critic"] == "exact critic" and r["estimator"] == "importance_sampled"]
        assert is_["sampled_bias"] < 4 * is_["noise_floor"]  # unbiased for π's gradient
    vtrace = [r for r in rows if r["problem"] == "short corridor" and r["critic"] ==
              "exact critic" and r["estimator"].startswith("vtrace")]
    assert len(vtrace) == 2 and all(r["sampled_bias"] > 5 * r["noise_floor"] for r in vtrace)
    corridor = summary["problems"]["short corridor"]["downhill_case"]
    assert corridor["cosine"] < -0.99 and corridor["sampled_mean_dot_true_gradient"] < 0
    assert summary["problems"]["random MDP (γ = 0.9)"]["downhill_case"]["cosine"] < 0


@pytest.mark.learning
def test_td_fixed_points_each_critic_reaches_its_own_closed_form(tmp_path):
    summary = _run("td-fixed-points", tmp_path, runs=16)
    fixed = summary["fixed_points"]
    assert fixed["aliased x(s) = [1]"]["semi_gradient"] == pytest.approx(-35 / 3)
    assert fixed["aliased x(s) = [1]"]["residual"] == pytest.approx(-1.0)
    # With one-hot features TD's fixed point is v_π; the residual gradient's is not.
    onehot = fixed["one-hot x(s) = e_s"]
    assert onehot["semi_gradient"] == pytest.approx(onehot["true"], abs=1e-6)
    assert abs(onehot["residual"] - onehot["true"]) > 5
    for label, learned in summary["learned"].items():
        other = "residual" if "semi-gradient" in label else "semi_gradient"
        features = label.split(": ")[0]
        assert learned["mean"] == pytest.approx(learned["fixed_point"], abs=0.5), label
        assert abs(learned["mean"] - fixed[features][other]) > 5, label
