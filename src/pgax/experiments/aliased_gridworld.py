"""The lecture's aliased gridworld: with wall features as the only observation, the grey cells
c1 and c3 look the same, so the best memoryless policy there is stochastic (E or W with
probability ½); every deterministic one gets stuck from one side.

REINFORCE with a learned baseline trains a tabular softmax over the observations (16 codes of
the wall bits), and the same learner with full observation is run for contrast. Success
statistics are computed exactly from the tabular model: the probability of reaching $ within
the environment's time limit, from the uniform start or from each cell.
"""

from __future__ import annotations

import itertools

import jax
import numpy as np

from pgax.envs import AliasedGridworld
from pgax.envs.gridworld import EAST, NORTH, SOUTH, WEST
from pgax.experiments._report import Curve, finish, new_figure, plot_curves
from pgax.io.files import save_figure
from pgax.io.progress import run_vmapped
from pgax.learners import Reinforce, ReinforceConfig
from pgax.nets import TabularSoftmax, TabularValue, argmax_index, binary_index

GREY_CELL = 1  # c1; c3 has the same observation
EPSILON = 0.1


def success_statistics(mdp, policy, horizon: int):
    """(P(reach $ within `horizon` steps) from each state, E[steps | reached] from each state).

    $ is the transition with positive reward; mass is pushed through the model exactly.
    """
    transitions = np.asarray(mdp.transitions, dtype=np.float64)
    rewards = np.asarray(mdp.rewards, dtype=np.float64)
    policy = np.asarray(policy, dtype=np.float64)
    num_states = transitions.shape[0]
    distribution = np.eye(num_states)  # one row per start state
    reached = np.zeros(num_states)
    steps = np.zeros(num_states)
    success = (rewards > 0).astype(np.float64)
    for t in range(1, horizon + 1):
        flow = distribution[:, :, None] * policy[None]  # [start, s, a]
        arrived = np.einsum("isa,sa->i", flow, success)
        reached += arrived
        steps += t * arrived
        distribution = np.einsum("isa,sap->ip", flow, transitions)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_steps = np.where(reached > 0, steps / reached, np.nan)
    return reached, mean_steps


def _from_uniform_start(mdp, per_state):
    initial = np.asarray(mdp.initial, dtype=np.float64)
    return float(initial @ np.nan_to_num(per_state))


def _uniform_start_statistics(mdp, policy, horizon):
    reached, mean_steps = success_statistics(mdp, policy, horizon)
    initial = np.asarray(mdp.initial, dtype=np.float64)
    rate = float(initial @ reached)
    steps = float((initial * reached) @ np.nan_to_num(mean_steps) / rate) if rate > 0 else None
    return rate, steps, reached


def best_deterministic_policy(env, params, horizon):
    """Search every deterministic memoryless policy over the distinct observations."""
    mdp = env.tabular_mdp(params)
    codes = np.asarray(binary_index(env.observations(params)))
    distinct = sorted(set(codes[:5].tolist()))
    best = None
    for choice in itertools.product(range(4), repeat=len(distinct)):
        table = dict(zip(distinct, choice, strict=True))
        policy = np.zeros((6, 4))
        for cell in range(5):
            policy[cell, table[codes[cell]]] = 1.0
        policy[5] = 0.25
        rate, steps, _ = _uniform_start_statistics(mdp, policy, horizon)
        key = (rate, -(steps or np.inf))
        if best is None or key > best[0]:
            best = (key, policy)
    return best[1]


def _learn(env, runs, episodes, seed, description, show, learning_rate, baseline_rate):
    params = env.default_params
    if env.fully_observed:
        policy = TabularSoftmax(5, 4, state_of=argmax_index)
        value = TabularValue(5, state_of=argmax_index)
    else:
        policy = TabularSoftmax(16, 4, state_of=binary_index)
        value = TabularValue(16, state_of=binary_index)
    learner = Reinforce(env, policy, ReinforceConfig(
        learning_rate=learning_rate, baseline_learning_rate=baseline_rate,
        gamma=float(params.discount), update="end_of_episode", max_steps=100), value=value)
    state = jax.vmap(learner.init, (0, None))(jax.random.split(jax.random.PRNGKey(seed), runs),
                                               params)
    state, metrics = run_vmapped(learner.run, state, params, episodes, 10, description,
                                 show=show)
    probabilities = jax.vmap(lambda theta: jax.vmap(
        lambda obs: policy.distribution(theta, obs).probs)(env.observations(params)))(
        state.policy_params)
    return np.asarray(metrics.returns), np.asarray(probabilities, dtype=np.float64)


def _plot_policy(path, probabilities):
    """Arrows in each top-row cell, length ∝ the mean learned probability of the move."""
    import matplotlib.patches as patches

    figure, (axis,) = new_figure(width=7.0, height=3.2)
    for cell in range(5):
        axis.add_patch(patches.Rectangle((cell, 1), 1, 1, fill=cell in (1, 3),
                                         facecolor="0.8", edgecolor="black"))
        if cell % 2 == 0:
            axis.add_patch(patches.Rectangle((cell, 0), 1, 1, fill=False, edgecolor="black"))
            axis.text(cell + 0.5, 0.5, "$" if cell == 2 else "X", ha="center", va="center",
                      fontsize=18, color="green" if cell == 2 else "red")
        directions = {NORTH: (0, 1), EAST: (1, 0), SOUTH: (0, -1), WEST: (-1, 0)}
        for action, (dx, dy) in directions.items():
            p = probabilities[cell, action]
            if p > 0.02:
                axis.arrow(cell + 0.5, 1.5, 0.42 * p * dx, 0.42 * p * dy, width=0.03 * p + 0.005,
                           head_width=0.12 * np.sqrt(p), length_includes_head=True, color="C0")
        axis.text(cell + 0.5, 1.9, f"c{cell}", ha="center", va="top", fontsize=8)
    axis.set_xlim(-0.1, 5.1)
    axis.set_ylim(-0.1, 2.1)
    axis.set_aspect("equal")
    axis.axis("off")
    axis.set_title("Learned policy from wall features (arrow length = probability)")
    save_figure(figure, path)


def run(runs: int = 100, episodes: int = 2000, seed: int = 0, out=None, show_progress=True,
        learning_rate: float = 0.1, baseline_learning_rate: float = 0.1):
    aliased, observed = AliasedGridworld(), AliasedGridworld(fully_observed=True)
    params = aliased.default_params
    horizon = int(params.max_steps_in_episode)
    mdp = aliased.tabular_mdp(params)

    returns, probabilities = _learn(aliased, runs, episodes, seed, "wall features", show_progress,
                                    learning_rate, baseline_learning_rate)
    observed_returns, _ = _learn(observed, runs, episodes, seed, "full observation",
                                 show_progress, learning_rate, baseline_learning_rate)
    curves = [
        Curve.over_runs("wall features (aliased): REINFORCE with baseline",
                        np.arange(1, episodes + 1), returns),
        Curve.over_runs("full observation: REINFORCE with baseline",
                        np.arange(1, episodes + 1), observed_returns),
    ]

    per_run = [_uniform_start_statistics(mdp, p, horizon) for p in probabilities]
    deterministic = best_deterministic_policy(aliased, params, horizon)
    epsilon_greedy = (1 - EPSILON) * deterministic + EPSILON / 4
    det_rate, det_steps, det_by_start = _uniform_start_statistics(mdp, deterministic, horizon)
    eps_rate, eps_steps, _ = _uniform_start_statistics(mdp, epsilon_greedy, horizon)
    mean_policy = probabilities.mean(axis=0)
    extras = {
        "runs": runs, "episodes": episodes, "seed": seed,
        "grey_prob_east": float(probabilities[:, GREY_CELL, EAST].mean()),
        "grey_prob_west": float(probabilities[:, GREY_CELL, WEST].mean()),
        "grey_east_share": float((probabilities[:, GREY_CELL, EAST] / (
            probabilities[:, GREY_CELL, EAST] + probabilities[:, GREY_CELL, WEST])).mean()),
        "grey_prob_east_per_run_std": float(probabilities[:, GREY_CELL, EAST].std()),
        "success_rate_stochastic": float(np.mean([r[0] for r in per_run])),
        "success_rate_stochastic_by_start_min": float(
            np.min([r[2][:5].min() for r in per_run])),
        "mean_steps_stochastic": float(np.mean([r[1] for r in per_run])),
        "success_rate_deterministic": det_rate,
        "success_rate_deterministic_by_start": det_by_start[:5].tolist(),
        "mean_steps_deterministic": det_steps,
        "success_rate_epsilon_greedy": eps_rate,
        "mean_steps_epsilon_greedy": eps_steps,
        "epsilon": EPSILON,
        "horizon": horizon,
        "mean_learned_policy": mean_policy[:5].round(4).tolist(),
    }
    figure, (axis,) = new_figure()
    plot_curves(axis, curves, "episode", "return (mean over runs)",
                f"Aliased gridworld, REINFORCE with baseline, {runs} runs")
    if out is not None:
        from pathlib import Path

        _plot_policy(Path(out) / "policy.png", mean_policy)
    rows = {key: extras[key] for key in (
        "grey_prob_east", "success_rate_stochastic", "mean_steps_stochastic",
        "success_rate_deterministic", "success_rate_epsilon_greedy", "mean_steps_epsilon_greedy")}
    return finish("aliased-gridworld", out, curves, figure, extras, extra_rows=rows)
