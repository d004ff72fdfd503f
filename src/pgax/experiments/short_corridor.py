"""Sutton & Barto (2018) Figures 13.1 and 13.2 on the short corridor (Example 13.1), and
gradient-free search on the same problem and the same budget of episodes.

Features x(s, right) = [1, 0], x(s, left) = [0, 1] in every (aliased) cell; θ starts at
π(right) = 0.05, the book's "ε-greedy left" policy, whose value −82.1 matches the start of
the book's curves. γ = 1, reward −1 per step; v*(s0) = −11.66 at π(right) = 2 − √2.

The figures default to `update="end_of_episode"` (every policy step of an episode taken at the
θ that generated it). The book's literal pseudocode, `update="in_episode"`, moves θ inside
long early episodes and then, at α = 2⁻¹², drives π(right) to ≈ 0 in about 5 of 100 runs —
an absorbing failure (the left action's score is ≈ p, so nothing pulls it back) that the
book's curves do not show. A run whose final 100-episode mean is below −100 is counted in
`stuck_runs`.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from pgax.envs import ShortCorridor
from pgax.experiments._report import Curve, finish, new_figure, plot_curves
from pgax.io.progress import run_vmapped
from pgax.learners import (
    EvolutionStrategy,
    EvolutionStrategyConfig,
    GeneticAlgorithm,
    GeneticAlgorithmConfig,
    HillClimbing,
    HillClimbingConfig,
    Reinforce,
    ReinforceConfig,
    SampledReturn,
    exact_objective,
)
from pgax.mdp import short_corridor_start_value
from pgax.nets import ActionFeatureSoftmax, LinearValue

INITIAL_RIGHT_PROBABILITY = 0.05
OPTIMAL_VALUE = float(short_corridor_start_value(2.0 - math.sqrt(2.0)))
STUCK_BELOW = -100.0  # a final 100-episode mean this low means π(right) collapsed towards 0


def corridor_features(observation):
    """x(s, right) = [1, 0], x(s, left) = [0, 1], whatever the observation."""
    return jnp.eye(2, dtype=jnp.float32)


def corridor_policy() -> ActionFeatureSoftmax:
    p = INITIAL_RIGHT_PROBABILITY
    return ActionFeatureSoftmax(corridor_features, 2, initial_theta=(0.0, math.log((1 - p) / p)))


def _reinforce_runs(learner, runs, episodes, seed, description, show):
    env_params = learner.env.default_params
    state = jax.vmap(learner.init, (0, None))(jax.random.split(jax.random.PRNGKey(seed), runs),
                                               env_params)
    _, metrics = run_vmapped(learner.run, state, env_params, episodes, 10, description,
                             show=show)
    return np.asarray(metrics.returns)


def _curve_from_returns(label, returns):
    return Curve.over_runs(label, np.arange(1, returns.shape[1] + 1), returns)


def _curves(returns_by_label: dict) -> list[Curve]:
    """One curve per learner over all runs, plus, where some runs collapsed, one over the
    others — labelled as such, so the plot shows both the mean and what the mean hides."""
    curves = []
    for label, returns in returns_by_label.items():
        curves.append(_curve_from_returns(label, returns))
        healthy = returns[:, -100:].mean(axis=1) >= STUCK_BELOW
        if 1 < healthy.sum() < len(healthy):
            curves.append(_curve_from_returns(
                f"{label} ({len(healthy) - healthy.sum()} stuck runs left out)",
                returns[healthy]))
    return curves


def _corridor_extras(returns_by_label: dict, update: str, runs: int, episodes: int, seed: int):
    finals = {label: r[:, -100:].mean(axis=1) for label, r in returns_by_label.items()}
    return {
        "runs": runs, "episodes": episodes, "seed": seed, "update": update,
        "optimal_start_value": OPTIMAL_VALUE,
        "initial_start_value": float(short_corridor_start_value(INITIAL_RIGHT_PROBABILITY)),
        "final_100_episode_mean": {label: float(f.mean()) for label, f in finals.items()},
        "first_100_episode_mean": {label: float(r[:, :100].mean())
                                   for label, r in returns_by_label.items()},
        "stuck_runs": {label: int((f < STUCK_BELOW).sum()) for label, f in finals.items()},
        "final_100_episode_mean_excluding_stuck": {
            label: float(f[f >= STUCK_BELOW].mean()) if (f >= STUCK_BELOW).any() else None
            for label, f in finals.items()},
    }


def _plot(curves, title):
    figure, (axis,) = new_figure()
    plot_curves(axis, curves, "episode", "total reward on episode (mean over runs)", title)
    axis.axhline(OPTIMAL_VALUE, linestyle="--", color="grey", linewidth=0.8)
    axis.text(0, OPTIMAL_VALUE + 1, "v*(s0)", color="grey", fontsize=8)
    axis.set_ylim(-90, -10)
    return figure


def run_reinforce(runs: int = 100, episodes: int = 1000, seed: int = 0, out=None,
                  update: str = "end_of_episode", show_progress=True):
    """Figure 13.1: REINFORCE with α ∈ {2⁻¹², 2⁻¹³, 2⁻¹⁴}."""
    env, policy = ShortCorridor(), corridor_policy()
    returns = {}
    for power in (12, 13, 14):
        label = f"REINFORCE α = 2^-{power}"
        learner = Reinforce(env, policy, ReinforceConfig(learning_rate=2.0**-power, update=update))
        returns[label] = _reinforce_runs(learner, runs, episodes, seed, label, show_progress)
    curves = _curves(returns)
    figure = _plot(curves, f"REINFORCE on the short corridor (S&B Fig 13.1), {runs} runs")
    extras = _corridor_extras(returns, update, runs, episodes, seed)
    return finish("short-corridor-reinforce", out, curves, figure, extras,
                  extra_rows={"v*(s0)": OPTIMAL_VALUE, "stuck runs": extras["stuck_runs"]})


def run_baseline(runs: int = 100, episodes: int = 1000, seed: int = 0, out=None,
                 update: str = "end_of_episode", show_progress=True):
    """Figure 13.2: REINFORCE α = 2⁻¹³ against REINFORCE with baseline v̂ = w, α_θ = 2⁻⁹,
    α_w = 2⁻⁶."""
    env, policy = ShortCorridor(), corridor_policy()
    plain = Reinforce(env, policy, ReinforceConfig(learning_rate=2.0**-13, update=update))
    with_baseline = Reinforce(
        env, policy,
        ReinforceConfig(learning_rate=2.0**-9, baseline_learning_rate=2.0**-6, update=update),
        value=LinearValue(),  # the corridor's observation is [1], so v̂(s, w) = w
    )
    returns = {
        "REINFORCE α = 2^-13": _reinforce_runs(plain, runs, episodes, seed, "REINFORCE",
                                               show_progress),
        "REINFORCE with baseline α_θ = 2^-9, α_w = 2^-6": _reinforce_runs(
            with_baseline, runs, episodes, seed, "with baseline", show_progress),
    }
    curves = _curves(returns)
    figure = _plot(curves, f"REINFORCE with baseline (S&B Fig 13.2), {runs} runs")
    extras = _corridor_extras(returns, update, runs, episodes, seed)
    return finish("short-corridor-baseline", out, curves, figure, extras,
                  extra_rows={"v*(s0)": OPTIMAL_VALUE,
                              "first 100 episodes": extras["first_100_episode_mean"]})


def run_gradient_free(runs: int = 100, episodes: int = 1000, seed: int = 0, out=None,
                      show_progress=True):
    """Hill climbing, an evolution strategy and a genetic algorithm (sampled-return fitness)
    against REINFORCE,
    each given `episodes` episodes; y = the exact v_π(s0) of the current θ."""
    env, policy = ShortCorridor(), corridor_policy()
    env_params = env.default_params
    keys = jax.random.split(jax.random.PRNGKey(seed), runs)
    value_of = jax.jit(jax.vmap(lambda theta: exact_objective(env, policy, theta, env_params)))

    def trace(learner, state, total, chunks, per_iteration, description):
        points = [(0, np.asarray(value_of(state.policy_params)))]
        run_vmapped(learner.run, state, env_params, total, chunks, description,
                    on_chunk=lambda s, done: points.append(
                        (done * per_iteration, np.asarray(value_of(s.policy_params)))),
                    show=show_progress)
        x = np.array([p[0] for p in points])
        return x, np.stack([p[1] for p in points], axis=1)

    theta0 = jax.vmap(lambda k: policy.init(k))(keys)
    curves, finals = [], {}

    reinforce = Reinforce(env, policy, ReinforceConfig(learning_rate=2.0**-13,
                                                        update="end_of_episode"))
    state = jax.vmap(reinforce.init, (0, None))(keys, env_params)
    x, values = trace(reinforce, state, episodes, 50, 1, "REINFORCE")
    curves.append(Curve.over_runs("REINFORCE α = 2^-13", x, values))

    hill_fitness = SampledReturn(env, policy, episodes=10)
    hill = HillClimbing(hill_fitness, HillClimbingConfig(noise_std=0.5))
    iterations = max(1, episodes // (2 * hill_fitness.episodes))
    x, values = trace(hill, jax.vmap(hill.init, (0, None, 0))(keys, env_params, theta0),
                      iterations, 25, 2 * hill_fitness.episodes,
                      "hill climbing")
    curves.append(Curve.over_runs("hill climbing (σ = 0.5, 10 episodes per fitness)", x, values))

    es_fitness = SampledReturn(env, policy, episodes=1)
    es_config = EvolutionStrategyConfig(population=10, noise_std=0.5, learning_rate=0.5)
    es = EvolutionStrategy(es_fitness, es_config)
    iterations = max(1, episodes // es_config.population)
    x, values = trace(es, jax.vmap(es.init, (0, None, 0))(keys, env_params, theta0),
                      iterations, 25, es_config.population, "ES")
    curves.append(Curve.over_runs("evolution strategy (n = 10, σ = 0.5, α = 0.5)", x, values))

    ga_fitness = SampledReturn(env, policy, episodes=1)
    ga_config = GeneticAlgorithmConfig(population=10, parents=3, elites=1, crossover_rate=0.5,
                                       mutation_std=0.3)
    ga = GeneticAlgorithm(ga_fitness, ga_config)
    iterations = max(1, episodes // ga_config.population)
    x, values = trace(ga, jax.vmap(ga.init, (0, None, 0))(keys, env_params, theta0),
                      iterations, 25, ga_config.population, "GA")
    curves.append(Curve.over_runs("genetic algorithm (n = 10, 3 parents, 1 elite, σ = 0.3)", x,
                                  values))

    for curve in curves:
        finals[curve.label] = float(curve.y[-1])
    figure, (axis,) = new_figure()
    plot_curves(axis, curves, "episodes used", "exact v_π(s0) of the current policy",
                f"Gradient-free search vs REINFORCE, short corridor, {runs} runs")
    axis.axhline(OPTIMAL_VALUE, linestyle="--", color="grey", linewidth=0.8)
    axis.set_ylim(-90, -10)
    extras = {"runs": runs, "episodes": episodes, "seed": seed,
              "optimal_start_value": OPTIMAL_VALUE, "final_exact_start_value": finals}
    return finish("gradient-free", out, curves, figure, extras,
                  extra_rows={"v*(s0)": OPTIMAL_VALUE})
