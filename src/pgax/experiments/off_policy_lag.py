"""The off-policy problem of asynchronous actors, exactly: behaviour parameters k updates
behind the learner, corrected by V-trace, by per-decision importance sampling, or not at all.

IMPALA's learner (pgax.agents.impala) on CartPole-v1, compiled and vmapped over runs, with
`policy_lag` k ∈ {0, 1, 4, 16, 64}: the actors' data come from π_{θ_{n−k}} while the learner is
at θ_n, the lag an asynchronous actor has when k updates land between receiving parameters and
sending its trajectory (Espeholt et al. 2018, §4; Lecture 6, "off-policy corrections"). For
each correction and lag: the final greedy evaluation return (mean over runs, ± standard error),
the variance of the policy-gradient estimate itself (tr Cov of ĝ, from the environments'
independent estimates: IMPALAAgent.policy_gradient_variance), and the variance of its
score-function weights A_t over the batch, both averaged over training. What the lecture
predicts: no correction degrades as the lag grows (its returns are those of the behaviour
policy); full importance sampling stays unbiased but its variance grows with the lag
(products of ratios); V-trace's truncated ratios keep both in check.
"""

from __future__ import annotations

import numpy as np

from pgax.experiments._report import Curve, finish, new_figure, plot_curves

LAGS = (0, 1, 4, 16, 64)
CORRECTIONS = ("vtrace", "is", "none")
STEPS = 300_000


def run(runs: int = 4, seed: int = 0, out=None, show_progress: bool = True,
        steps: int = STEPS, lags=LAGS) -> dict:
    from pgax.api import train

    returns, variances, gradient_variances, ratios = {}, {}, {}, {}
    for correction in CORRECTIONS:
        for lag in lags:
            result = train("impala", "CartPole-v1", steps, seeds=runs, seed=seed, evals=4,
                           eval_episodes=8, progress=show_progress, correction=correction,
                           policy_lag=lag, measure_gradient_variance=True)
            returns[correction, lag] = np.asarray(result.eval_return_per_seed)
            variances[correction, lag] = np.nanmean(result.metrics["advantage_variance"],
                                                    axis=0)
            gradient_variances[correction, lag] = np.nanmean(
                result.metrics["policy_gradient_variance"], axis=0)
            ratios[correction, lag] = np.nanmean(result.metrics["mean_ratio"], axis=0)
    x = np.asarray(lags, dtype=np.float64)
    curves = [Curve.over_runs(f"{c}: final return", x,
                              np.stack([returns[c, k] for k in lags], axis=1))
              for c in CORRECTIONS]
    spread = [Curve.over_runs(f"{c}: tr Cov[ĝ]", x,
                              np.stack([gradient_variances[c, k] for k in lags], axis=1))
              for c in CORRECTIONS]
    weights = [Curve.over_runs(f"{c}: Var[A_t]", x,
                               np.stack([variances[c, k] for k in lags], axis=1))
               for c in CORRECTIONS]
    figure, (left, right, third) = new_figure(columns=3)
    plot_curves(left, curves, "policy lag k (updates)", "greedy return (CartPole-v1)",
                "Final return against the behaviour policy's lag")
    plot_curves(right, spread, "policy lag k (updates)", "tr Cov of the gradient estimate",
                "Variance of the policy-gradient estimate")
    plot_curves(third, weights, "policy lag k (updates)", "Var of the score-function weights",
                "Variance of A_t in the policy gradient")
    for axis in (left, right, third):
        axis.set_xscale("symlog", linthresh=1)
    right.set_yscale("log")
    third.set_yscale("log")
    table = {f"{c} k={k}": {"final_return_mean": float(returns[c, k].mean()),
                            "final_return_per_run": [float(v) for v in returns[c, k]],
                            "advantage_variance": float(variances[c, k].mean()),
                            "gradient_variance": float(gradient_variances[c, k].mean()),
                            "mean_ratio": float(ratios[c, k].mean())}
             for c in CORRECTIONS for k in lags}
    rows = {f"{c} k={k}": (f"return {table[f'{c} k={k}']['final_return_mean']:.1f}, "
                           f"tr Cov[g] {table[f'{c} k={k}']['gradient_variance']:.3g}, "
                           f"Var[A] {table[f'{c} k={k}']['advantage_variance']:.3g}")
            for c in CORRECTIONS for k in lags}
    extras = {"runs": runs, "steps": steps, "lags": list(lags), "by_setting": table}
    return finish("off-policy-lag", out, curves + spread + weights, figure, extras, extra_rows=rows)
