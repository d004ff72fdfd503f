"""Multi-step return targets and advantages (time-major, jittable, vmappable).

Conventions for a rollout of T steps:

- ``rewards[t]`` is R_{t+1}, the reward that followed action A_t in state S_t;
- ``discounts[t]`` is γ_t = γ·(1 − terminated_t): zero when S_{t+1} is terminal;
- ``values[t]`` is v(S_t) and ``next_values[t]`` is v(S_{t+1}), where S_{t+1} is the *true*
  next observation, before any automatic reset;
- ``truncated[t]`` (optional) marks a time-limit cut after step t. A truncated step is not
  terminal: its return bootstraps from ``next_values[t]`` with the full γ, and does not run on
  into ``rewards[t+1]``, which belong to the next episode. The end of the data is treated the
  same way, so every return bootstraps from ``next_values[T−1]`` at the end.

Every target is computed by one backward recursion over time, the form the lecture writes
them in (Lecture 6, "multi-step returns", recursive definitions; Sutton & Barto ch. 7 and 12).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from pgax.core._common import (
    as_float,
    broadcast_per_step,
    continuation,
    next_or_bootstrap,
    same_shape,
    time_major,
)
from pgax.errors import ConfigError


def _per_step_next_values(next_values, shape, truncated):
    """Accept next_values as [T, ...] or, without truncation, as a final bootstrap [...]."""
    next_values = as_float(next_values)
    if next_values.shape == shape:
        return next_values
    if next_values.shape == shape[1:]:
        if truncated is not None:
            raise ConfigError(
                f"next_values has shape {next_values.shape}, a single bootstrap value; with "
                f"truncated given it must be per-step with shape {shape}, so that each "
                "truncated step can bootstrap from the value of its own final observation."
            )
        # Only the last entry is ever read when nothing is truncated.
        return jnp.broadcast_to(next_values, shape)
    raise ConfigError(
        f"next_values has shape {next_values.shape}; it must be {shape} (per step) "
        f"or {shape[1:]} (a bootstrap value for the end of the data)."
    )


def _backward(step, init, xs):
    """Run `carry, out = step(carry, x)` from t = T−1 down to 0 and return the outputs."""
    _, outs = jax.lax.scan(step, init, xs, reverse=True)
    return outs


def td_errors(rewards, discounts, values, next_values):
    """One-step TD errors δ_t = R_{t+1} + γ_t v(S_{t+1}) − v(S_t).

    Source: Sutton & Barto (2018) eq. 6.5; Lecture 6, the one-step actor-critic.
    """
    time_major("rewards", rewards)
    same_shape(rewards=rewards, discounts=discounts, values=values, next_values=next_values)
    return as_float(rewards) + as_float(discounts) * as_float(next_values) - as_float(values)


def lambda_returns(rewards, discounts, next_values, lambda_=1.0, truncated=None):
    """λ-returns with a scalar or per-step λ_t, the lecture's "bootstrap switch".

        G^λ_t = R_{t+1} + γ_t [ (1 − λ_t c_t) v(S_{t+1}) + λ_t c_t G^λ_{t+1} ],

    with c_t = 1 − truncated_t and c_{T−1} = 0. λ_t = 1 steps on, λ_t = 0 bootstraps; values in
    between mix the two. λ = 1 everywhere gives the Monte-Carlo return, λ = 0 the one-step TD
    target. Source: Lecture 6 (recursive λ-return); Sutton & Barto (2018) eq. 12.18.

    Args:
      rewards, discounts: [T, ...].
      next_values: v(S_{t+1}), [T, ...]; or [...] for a bootstrap at the end when nothing is
        truncated.
      lambda_: scalar or [T, ...].
      truncated: optional [T, ...] flags of time-limit cuts.
    Returns:
      G^λ, [T, ...].
    """
    time_major("rewards", rewards)
    shape = same_shape(rewards=rewards, discounts=discounts)
    next_values = _per_step_next_values(next_values, shape, truncated)
    lam = broadcast_per_step("lambda_", lambda_, shape)
    cont = continuation(truncated, shape)
    rewards, discounts = as_float(rewards), as_float(discounts)

    def step(g_next, x):
        r, gamma, v_next, lam_t, c = x
        follow = lam_t * c
        g = r + gamma * ((1.0 - follow) * v_next + follow * g_next)
        return g, g

    init = jnp.zeros(shape[1:], dtype=rewards.dtype)
    return _backward(step, init, (rewards, discounts, next_values, lam, cont))


def discounted_returns(rewards, discounts, next_values, truncated=None):
    """Discounted Monte-Carlo returns, bootstrapped only where the data stops.

        G_t = R_{t+1} + γ_t G_{t+1},   G_T = v(S_T) (the bootstrap value; 0 after a terminal).

    At a truncated step the return bootstraps from v of the true final observation.
    Source: Sutton & Barto (2018) eq. 3.9; Lecture 6 (Monte-Carlo return G_t).
    """
    return lambda_returns(rewards, discounts, next_values, 1.0, truncated)


def n_step_returns(rewards, discounts, next_values, n: int, truncated=None):
    """n-step bootstrapped returns, cut short at episode ends and at the end of the data.

        G^{(n)}_t = R_{t+1} + γ_t R_{t+2} + … + (Π_{k<n} γ_{t+k}) v(S_{t+n}),

    computed by the lecture's recursion G^{(n)}_t = R_{t+1} + γ_t G^{(n−1)}_{t+1},
    G^{(0)}_t = v(S_t), applied n times to the whole sequence (O(nT), no Python loop over t).
    Source: Lecture 6 (n-step return); Sutton & Barto (2018) eq. 7.1.
    """
    if not isinstance(n, int) or n < 1:
        raise ConfigError(f"n is {n!r}; it must be an integer >= 1.")
    time_major("rewards", rewards)
    shape = same_shape(rewards=rewards, discounts=discounts)
    next_values = _per_step_next_values(next_values, shape, truncated)
    cont = continuation(truncated, shape)
    rewards, discounts = as_float(rewards), as_float(discounts)

    def backup(_, g):
        # g holds G^{(k)}; one shift gives G^{(k)}_{t+1} for every t at once.
        follow = next_or_bootstrap(g, next_values, cont)
        return rewards + discounts * follow

    first = rewards + discounts * next_values
    return jax.lax.fori_loop(1, n, backup, first)


def gae(rewards, discounts, values, next_values, lambda_=0.95, truncated=None):
    """Generalised advantage estimation.

        A_t = δ_t + γ_t λ_t c_t A_{t+1},   δ_t = R_{t+1} + γ_t v(S_{t+1}) − v(S_t),

    so λ = 0 gives the TD error and λ = 1 gives G_t − v(S_t) (the Monte-Carlo return minus the
    baseline). A_t + v(S_t) is the λ-return. Source: Schulman et al. (2016), arXiv 1506.02438,
    eq. 16; Lecture 6 (advantage actor-critic).
    """
    deltas = td_errors(rewards, discounts, values, next_values)
    shape = deltas.shape
    lam = broadcast_per_step("lambda_", lambda_, shape)
    cont = continuation(truncated, shape)

    def step(a_next, x):
        delta, gamma, lam_t, c = x
        a = delta + gamma * lam_t * c * a_next
        return a, a

    init = jnp.zeros(shape[1:], dtype=deltas.dtype)
    return _backward(step, init, (deltas, as_float(discounts), lam, cont))
