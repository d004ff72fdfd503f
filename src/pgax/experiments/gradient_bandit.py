"""Sutton & Barto (2018) Figure 2.5: the gradient bandit on the 10-armed testbed, q* ~ N(4, 1).

With the running-mean baseline the algorithm is indifferent to the +4 shift of all rewards;
without it, every reward is positive, so every pulled arm is reinforced and learning is slow.
"""

from __future__ import annotations

import jax
import numpy as np

from pgax.envs import GaussianBandit, testbed_params
from pgax.experiments._report import Curve, finish, new_figure, plot_curves
from pgax.io.progress import run_vmapped
from pgax.learners import BanditConfig, BanditLearner
from pgax.nets import TabularSoftmax

VARIANTS = ((0.1, True), (0.4, True), (0.1, False), (0.4, False))


def label(alpha: float, baseline: bool) -> str:
    return f"α = {alpha}, {'with' if baseline else 'without'} baseline"


def run(runs: int = 2000, steps: int = 1000, seed: int = 0, out=None, show_progress=True):
    env = GaussianBandit(num_arms=10)
    policy = TabularSoftmax(num_states=1, num_actions=10, state_of=lambda obs: 0)
    run_keys = jax.random.split(jax.random.PRNGKey(seed), runs)
    # One testbed per run, shared by the four variants (common random numbers).
    testbeds = jax.vmap(lambda k: testbed_params(k, 10, mean=4.0))(
        jax.random.split(jax.random.PRNGKey(seed + 1), runs))
    best_arm = np.asarray(testbeds.means).argmax(axis=1)
    curves = []
    for alpha, baseline in VARIANTS:
        learner = BanditLearner(env, policy, BanditConfig(
            learning_rate=alpha, baseline="average" if baseline else "none"))
        state = jax.vmap(learner.init)(run_keys, testbeds)
        _, pulls = run_vmapped(learner.run, state, testbeds, steps, 4, label(alpha, baseline),
                               params_axis=0, show=show_progress)
        optimal = np.asarray(pulls.actions) == best_arm[:, None]
        curves.append(Curve.over_runs(label(alpha, baseline), np.arange(1, steps + 1),
                                      100.0 * optimal))
    figure, (axis,) = new_figure()
    plot_curves(axis, curves, "steps", "% optimal action",
                f"Gradient bandit, q* ~ N(4, 1) (S&B Fig 2.5), {runs} runs")
    axis.set_ylim(0, 100)
    return finish("gradient-bandit", out, curves, figure,
                  {"runs": runs, "steps": steps, "seed": seed})
