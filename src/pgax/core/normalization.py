"""Running statistics for observation and reward normalisation, kept in the agent's state.

Being part of the state (not a wrapper around the environment) means they are saved, restored
and vmapped with the parameters: a reloaded agent sees observations scaled exactly as in
training (the failure behind Stable-Baselines3 issue #468 and CleanRL issue #310).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from pgax.core import data_parallel


class RunningMeanStd(NamedTuple):
    mean: jax.Array
    var: jax.Array
    count: jax.Array


def running_mean_std(shape=()) -> RunningMeanStd:
    # A tiny prior count keeps the first update from dividing by zero (as SB3 does).
    return RunningMeanStd(jnp.zeros(shape, jnp.float32), jnp.ones(shape, jnp.float32),
                          jnp.asarray(1e-4, jnp.float32))


def update_running_mean_std(stats: RunningMeanStd, batch) -> RunningMeanStd:
    """Merge a batch [N, *shape] into the running mean and variance.

    Parallel-variance combination of Chan, Golub & LeVeque (1979):
        δ = m_B − m_A,  n = n_A + n_B,  m = m_A + δ n_B/n,
        M2 = var_A n_A + var_B n_B + δ² n_A n_B / n,  var = M2 / n.
    """
    batch = jnp.asarray(batch, jnp.float32).reshape((-1, *stats.mean.shape))
    # A run split over devices holds its block here; the moments are the whole batch's.
    batch_count = batch.shape[0] * data_parallel.size()
    [(batch_mean, batch_var)] = data_parallel.moments(batch, axis=0)
    delta = batch_mean - stats.mean
    total = stats.count + batch_count
    mean = stats.mean + delta * batch_count / total
    m2 = (stats.var * stats.count + batch_var * batch_count
          + delta**2 * stats.count * batch_count / total)
    return RunningMeanStd(mean, m2 / total, total)


def normalize(stats: RunningMeanStd, x, clip: float = 10.0, epsilon: float = 1e-8):
    """(x − mean)/√(var + ε), clipped to [−clip, clip]."""
    z = (jnp.asarray(x, jnp.float32) - stats.mean) / jnp.sqrt(stats.var + epsilon)
    return jnp.clip(z, -clip, clip)


def scale_reward(stats: RunningMeanStd, reward, clip: float = 10.0, epsilon: float = 1e-8):
    """r/√(var(G) + ε): rewards scaled by the running std of the discounted return G.

    The return G_t = γ G_{t−1} + r_t is tracked per environment by the caller; its statistics
    are in `stats`. The reward is not centred, so the sign of every reward is kept
    (Engstrom et al. 2020, arXiv 2005.12729, "reward scaling").
    """
    return jnp.clip(reward / jnp.sqrt(stats.var + epsilon), -clip, clip)
