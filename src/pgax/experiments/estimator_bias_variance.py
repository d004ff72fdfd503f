"""Bias and variance of the policy-gradient estimators against n and λ, with the exact and a
wrong critic, on the short corridor (S&B Example 13.1) and a random MDP.

The lecture's trade-off, measured with the exact gradient as ground truth
(pgax.mdp.estimators): Monte-Carlo targets are unbiased and noisy, bootstrapped ones quieter
and, with an imperfect critic, biased — and a biased critic can point the expected update
downhill. The bias is exact (closed form); the variance per episode is sampled (`runs`
episodes per estimator). The third row searches random wrong critics v_π + σz, z ~ N(0, I),
and shows how often the expected update of each estimator has a negative cosine with ∇J as
the critic's error σ grows; the most negative case found is measured on samples as well.

The table (summary.json's "estimates") also holds the estimators that are not curves:
REINFORCE with the total return, with reward-to-go and with the critic as baseline, PPO's
clipped surrogate at ratio 1 (λ = 0.95), and, from episodes of a behaviour policy μ that
differs from π (uniform on the corridor, π(right) = 0.6 against μ(right) = 0.5; uniform on
the random MDP), per-decision importance sampling and V-trace with ρ̄ = c̄ = 1 and ∞.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from pgax.experiments._report import Curve, finish, plot_curves

NS = (1, 2, 4, 8, math.inf)
LAMBDAS = (0.0, 0.5, 0.9, 0.95, 1.0)
CRITIC_ERRORS = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0)
SEARCHED_CRITICS = 100
INFINITY_AT = 16  # where n = ∞ is drawn on the n axis


def _problems():
    """name → (mdp, policy_fn, θ, exact critic v_π, wrong critic)."""
    from pgax import mdp

    corridor = mdp.short_corridor()
    theta = jnp.array([0.0, -math.log(1.5)])  # π(right) = 0.6
    v = np.asarray(mdp.evaluate(corridor, mdp.short_corridor_policy(theta))[0])
    problems = {"short corridor": (corridor, mdp.short_corridor_policy, theta, v,
                                   v + np.array([5.0, -5.0, 3.0, 0.0]))}
    random = mdp.random_mdp(3, 4, 3, discount=0.9, termination=0.2)
    theta = jnp.asarray(np.random.default_rng(1).normal(size=(random.num_states, 3)))

    def softmax(th):
        return jax.nn.softmax(th, axis=-1)

    v = np.asarray(mdp.evaluate(random, softmax(theta))[0])
    problems["random MDP (γ = 0.9)"] = (
        random, softmax, theta, v, v + np.random.default_rng(2).normal(scale=2.0, size=v.shape))
    return problems


def _downhill_fraction(problem, estimator, rng):
    """For each critic error σ, the fraction of SEARCHED_CRITICS critics v_π + σz whose
    expected update has a negative cosine with ∇J (closed form), and the most negative case
    seen as (its rank, its cosine, its critic); ranks order by cosine, then by E ĝ · ∇J."""
    from pgax.mdp.estimators import exact_gradient, expected_gradients

    m, policy_fn, theta, v, _ = problem
    true = exact_gradient(m, policy_fn, theta)
    fractions, worst = [], ((1.0, 0.0), 1.0, None)
    for sigma in CRITIC_ERRORS:
        critics = v + sigma * rng.normal(size=(SEARCHED_CRITICS, *v.shape))
        means = expected_gradients(m, policy_fn, theta, critics, estimator)
        dots = means @ true
        cosines = dots / np.maximum(np.linalg.norm(means, axis=1) * np.linalg.norm(true), 1e-30)
        fractions.append(float(np.mean(cosines < 0)))
        # Ties in the cosine are common (on the corridor every E ĝ is parallel to ∇J, so each
        # cosine is ±1): among them the largest downhill step is the clearest on samples.
        ranks = [(round(float(c), 9), float(d)) for c, d in zip(cosines, dots, strict=True)]
        lowest = min(range(len(ranks)), key=ranks.__getitem__)
        if ranks[lowest] < worst[0]:
            worst = (ranks[lowest], float(cosines[lowest]), critics[lowest])
    return fractions, worst


TABLE_ONLY = (("reinforce_total", None), ("reinforce", None), ("reinforce_baseline", None),
              ("ppo", 0.95))
OFF_POLICY_ROWS = (("importance_sampled", None), ("vtrace", 1.0), ("vtrace", math.inf))


def run(runs: int = 20_000, seed: int = 0, out=None, show_progress: bool = True):
    """`runs` is the number of sampled episodes per estimator (the variances' sample)."""
    from pgax.io import plots
    from pgax.mdp.estimators import Estimator, measure

    with jax.enable_x64(True):
        problems = _problems()
        estimators = ([Estimator("n_step", n) for n in NS]
                      + [Estimator("gae", lam) for lam in LAMBDAS])
        curves, rows, extras = [], [], {"runs": runs, "seed": seed, "problems": {}}
        figure = plots.new_figure((6.4 * len(problems), 12.6))
        grid = figure.subplots(3, len(problems), squeeze=False)
        rng = np.random.default_rng(seed)
        for column, (name, problem) in enumerate(problems.items()):
            m, policy_fn, theta, v, wrong = problem
            key = jax.random.PRNGKey(seed)
            measured = {}
            behaviour = np.full((m.num_states, m.num_actions), 1.0 / m.num_actions)
            table_only = [Estimator(kind, p) for kind, p in TABLE_ONLY]
            off_policy = [Estimator(kind, p) for kind, p in OFF_POLICY_ROWS]
            for critic_name, critic in (("exact critic", v), ("wrong critic", wrong)):
                for r in measure(m, policy_fn, theta, critic, estimators + table_only, key,
                                 runs, 150):
                    measured[critic_name, r.estimator] = r
                    rows.append({"problem": name, "critic": critic_name, **r.row()})
                for r in measure(m, policy_fn, theta, critic, off_policy, key, runs, 400,
                                 behaviour=behaviour):
                    rows.append({"problem": name, "critic": critic_name,
                                 "behaviour": "uniform", **r.row()})
            for row, (kind, values, axis_name) in enumerate(
                    (("n_step", NS, "n"), ("gae", LAMBDAS, "λ"))):
                x = np.array([INFINITY_AT if math.isinf(p) else p for p in values], float)
                panel = []
                for critic_name in ("exact critic", "wrong critic"):
                    results = [measured[critic_name, Estimator(kind, p)] for p in values]
                    panel.append(Curve(f"{critic_name}: bias²", x,
                                       np.array([r.bias ** 2 for r in results])))
                    panel.append(Curve(f"{critic_name}: variance", x,
                                       np.array([r.variance for r in results])))
                axis = grid[row][column]
                plot_curves(axis, panel, axis_name, "bias² and variance per episode",
                            f"{name}: {'n-step' if kind == 'n_step' else 'GAE'} advantages")
                axis.set_yscale("symlog", linthresh=1e-3)
                axis.set_xticks(x, labels=["∞" if math.isinf(p) else "" if p == 0.95 else f"{p:g}"
                                           for p in values])  # 0.95 would overlap 0.9
                curves += [Curve(f"{name}, {kind}, {c.label}", c.x, c.y) for c in panel]
            downhill, worst_by = [], {}
            for estimator in (Estimator("n_step", 1), Estimator("n_step", 2),
                              Estimator("gae", 0.9)):
                fractions, worst = _downhill_fraction(problem, estimator, rng)
                downhill.append(Curve(f"{estimator.label}", np.array(CRITIC_ERRORS),
                                      100.0 * np.array(fractions)))
                worst_by[estimator] = worst
            axis = grid[2][column]
            plot_curves(axis, downhill, "critic error σ (v = v_π + σz)",
                        "% of critics with cos(E ĝ, ∇J) < 0",
                        f"{name}: a biased critic points the update downhill")
            axis.set_xscale("log")
            axis.set_xticks(CRITIC_ERRORS, labels=[f"{e:g}" for e in CRITIC_ERRORS])
            axis.minorticks_off()
            curves += [Curve(f"{name}, downhill %, {c.label}", c.x, c.y) for c in downhill]
            # The most negative case over all searched critics, confirmed on samples.
            estimator, (_, cosine, critic) = min(worst_by.items(), key=lambda kv: kv[1][0])
            (sampled,) = measure(m, policy_fn, theta, critic, [estimator],
                                 jax.random.PRNGKey(seed + 1), runs, 150)
            extras["problems"][name] = {
                "true_gradient": sampled.true_gradient.tolist(),
                "downhill_case": {
                    "estimator": estimator.label, "critic": np.asarray(critic).tolist(),
                    "exact_critic": np.asarray(v).tolist(), "cosine": cosine,
                    "sampled_cosine": float(
                        sampled.sampled_mean @ sampled.true_gradient
                        / (np.linalg.norm(sampled.sampled_mean)
                           * np.linalg.norm(sampled.true_gradient))),
                    "sampled_mean_dot_true_gradient": float(
                        sampled.sampled_mean @ sampled.true_gradient),
                },
            }
        figure.tight_layout()
        extras["estimates"] = rows
        lines = {f"{name}: most negative cosine ({case['downhill_case']['estimator']})":
                 case["downhill_case"]["cosine"] for name, case in extras["problems"].items()}
        return finish("estimator-bias-variance", out, curves, figure, extras, extra_rows=lines)
