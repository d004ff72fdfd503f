"""Semi-gradient TD(0) against the residual gradient: which fixed point each critic reaches.

The critic of `pgax.learners.ActorCritic` evaluates a fixed policy, π(right) = 0.6, on the
short corridor (S&B Example 13.1), with two feature maps:

- aliased, x(s) = [1] in every state (the lecture's corridor, which the agent cannot tell
  apart): TD's fixed point Φᵀ D (Φ − γ P_π Φ) w = Φᵀ D r_π (Tsitsiklis & Van Roy 1997) is
  v(s0) = −E[T] = −35/3, while the residual gradient (Baird 1995) minimises E[δ²], whose
  minimiser is −1 — every step's δ is −1 except the last;
- one-hot, x(s) = e_s: TD's fixed point is v_π itself, and the residual gradient's is not,
  because π makes S' random and the single-sample gradient minimises E[δ²] rather than the
  Bellman error (S&B §11.5, "double sampling").

Both fixed points come in closed form (`learners.actor_critic.td_fixed_point`,
`residual_fixed_point`); the curves are v_w(s0) over episodes, the dashed lines those values.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from pgax import envs, learners, mdp, nets
from pgax.experiments._report import Curve, finish, new_figure, plot_curves
from pgax.learners.actor_critic import residual_fixed_point, td_fixed_point

THETA = (0.0, -math.log(1.5))  # x(s, right) = [1, 0], x(s, left) = [0, 1]: π(right) = 0.6
CRITIC_LOSSES = ("semi_gradient", "residual")
FEATURES = {"aliased x(s) = [1]": ("ShortCorridor", np.ones((4, 1))),
            "one-hot x(s) = e_s": ("ShortCorridor-observed", np.eye(4, 3))}


def closed_forms(features) -> dict[str, float]:
    """v_w(s0) at each critic's fixed point, and v_π(s0), under π(right) = 0.6."""
    corridor = mdp.short_corridor()
    pi = np.asarray(mdp.short_corridor_policy(jnp.asarray(THETA)), np.float64)
    with jax.enable_x64(True):
        start = np.asarray(features, np.float64)[0]
        return {"semi_gradient": float(start @ td_fixed_point(corridor, pi, features)),
                "residual": float(start @ residual_fixed_point(corridor, pi, features)),
                "true": float(mdp.evaluate(corridor, pi)[0][0])}


def run(runs: int = 100, episodes: int = 2000, seed: int = 0, out=None, show_progress=True,
        chunk: int = 20, critic_learning_rate: float = 0.02):
    policy = nets.ActionFeatureSoftmax(lambda o: jnp.eye(2), 2, initial_theta=THETA)
    figure, axes = new_figure(columns=2)
    curves, fixed_points, learned = [], {}, {}
    for axis, (name, (env_id, features)) in zip(axes, FEATURES.items(), strict=True):
        env, params = envs.make(env_id)
        fixed_points[name] = closed_forms(features)
        start = jnp.asarray(features[0], jnp.float32)
        panel = []
        for critic_loss in CRITIC_LOSSES:
            learner = learners.ActorCritic(env, policy, nets.LinearValue(),
                                           learners.ActorCriticConfig(
                                               actor_learning_rate=1e-12,  # π held fixed
                                               critic_learning_rate=critic_learning_rate,
                                               gamma=1.0, critic_loss=critic_loss))
            keys = jax.random.split(jax.random.PRNGKey(seed), runs)
            state = jax.vmap(learner.init, (0, None))(keys, params)
            step = jax.jit(jax.vmap(learner.run, (0, None, None)), static_argnums=2)
            estimates = []
            for _ in range(episodes // chunk):
                state, _ = step(state, params, chunk)
                estimates.append(np.asarray(state.value_params["weights"] @ start))
            per_run = np.stack(estimates, axis=1)  # [runs, points]
            label = f"{name}: {critic_loss.replace('_', '-')}"
            curve = Curve.over_runs(label, chunk * np.arange(1, per_run.shape[1] + 1), per_run)
            panel.append(curve)
            final = per_run[:, -1]
            learned[label] = {"mean": float(final.mean()),
                              "stderr": float(final.std(ddof=1) / math.sqrt(runs)),
                              "fixed_point": fixed_points[name][critic_loss]}
        plot_curves(axis, panel, "episodes", "v_w(s0)", f"{name}, π(right) = 0.6")
        for key, style, text in (("semi_gradient", "--", "TD fixed point"),
                                 ("residual", ":", "residual fixed point"),
                                 ("true", "-.", "v_π(s0)")):
            axis.axhline(fixed_points[name][key], color="grey", linestyle=style, linewidth=1,
                         label=text)
        axis.legend(fontsize=7)
        curves.extend(panel)
    rows = {label: f"{v['mean']:.3f} ± {v['stderr']:.3f} (closed form {v['fixed_point']:.3f})"
            for label, v in learned.items()}
    return finish("td-fixed-points", out, curves, figure,
                  {"runs": runs, "episodes": episodes, "seed": seed,
                   "critic_learning_rate": critic_learning_rate,
                   "fixed_points": fixed_points, "learned": learned}, extra_rows=rows)
