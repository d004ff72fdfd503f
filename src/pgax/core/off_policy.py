"""Off-policy corrections: per-decision importance-sampled n-step returns and V-trace.

Arrays follow `pgax.core.returns`: time-major [T, ...], ``rewards[t]`` = R_{t+1},
``discounts[t]`` = γ·(1 − terminated_t), ``values[t]`` = v(S_t), ``next_values[t]`` = v(S_{t+1})
of the true next observation, optional ``truncated[t]`` time-limit flags. ``ratios[t]`` is the
importance-sampling ratio ρ_t = π(A_t|S_t) / μ(A_t|S_t) of the target policy π to the behaviour
policy μ that generated the data.
"""

from __future__ import annotations

from typing import NamedTuple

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


def importance_ratios(target_log_probs, behaviour_log_probs):
    """ρ_t = π(A_t|S_t) / μ(A_t|S_t) = exp(log π − log μ). Source: Sutton & Barto eq. 5.3."""
    same_shape(target_log_probs=target_log_probs, behaviour_log_probs=behaviour_log_probs)
    return jnp.exp(as_float(target_log_probs) - as_float(behaviour_log_probs))


def importance_sampled_n_step_returns(
    rewards, discounts, next_values, ratios, n: int, truncated=None, values=None
):
    """The lecture's recursive per-decision importance-sampled n-step return.

        G^{ρ,n}_t = ρ_t ( R_{t+1} + γ_t G^{ρ,n−1}_{t+1} ),   G^{ρ,0}_t = v(S_t),

    so the return bootstraps on v(S_{t+n}) (or earlier, at an episode end or the end of the
    data). In expectation under μ it equals the on-policy n-step return of π.
    With ``values`` given, the control-variate form of Sutton & Barto (2018) eq. 7.13 is used
    instead, G^{ρ,n}_t = ρ_t (R_{t+1} + γ_t G^{ρ,n−1}_{t+1}) + (1 − ρ_t) v(S_t), which has the
    same expectation and lower variance.
    Source: Lecture 6 ("off-policy corrections", recursive importance-sampled return);
    Precup, Sutton & Singh (2000), per-decision importance sampling.
    """
    if not isinstance(n, int) or n < 1:
        raise ConfigError(f"n is {n!r}; it must be an integer >= 1.")
    time_major("rewards", rewards)
    shape = same_shape(
        rewards=rewards, discounts=discounts, next_values=next_values, ratios=ratios
    )
    if values is not None:
        same_shape(rewards=rewards, values=values)
    cont = continuation(truncated, shape)
    rewards, discounts = as_float(rewards), as_float(discounts)
    next_values, ratios = as_float(next_values), as_float(ratios)

    def correct(target):
        g = ratios * target
        if values is not None:
            g = g + (1.0 - ratios) * as_float(values)
        return g

    def backup(_, g):
        follow = next_or_bootstrap(g, next_values, cont)
        return correct(rewards + discounts * follow)

    first = correct(rewards + discounts * next_values)
    return jax.lax.fori_loop(1, n, backup, first)


class VTraceOutput(NamedTuple):
    """V-trace value targets v_s, their errors v_s − V(x_s), and policy-gradient advantages."""

    targets: jax.Array
    errors: jax.Array
    pg_advantages: jax.Array


def vtrace(
    rewards,
    discounts,
    values,
    next_values,
    ratios,
    lambda_=1.0,
    clip_rho: float = 1.0,
    clip_c: float = 1.0,
    clip_pg_rho: float | None = None,
    truncated=None,
):
    """V-trace targets and advantages (Espeholt et al. 2018, arXiv 1802.01561, eqs. 1–2).

        v_s = V(x_s) + Σ_{t≥s} γ^{t−s} (Π_{i=s}^{t−1} c_i) δ_t V,
        δ_t V = ρ_t (r_t + γ_t V(x_{t+1}) − V(x_t)),
        ρ_t = min(ρ̄, π/μ),   c_i = λ_i · min(c̄, π/μ)        (Remark 1 for λ),

    computed by the recursion v_s − V(x_s) = δ_s + γ_s c_s (v_{s+1} − V(x_{s+1})). The
    policy-gradient advantage is ρ^{pg}_s (r_s + γ_s q_{s+1} − V(x_s)), with ρ^{pg}_s =
    min(ρ̄_pg, π/μ) (ρ̄_pg defaults to ρ̄) and q_{s+1} = λ_s v_{s+1} + (1 − λ_s) V(x_{s+1})
    (the paper's v_{s+1} when λ = 1). At the end of the data and at a truncation q_{s+1} is
    V(x_{s+1}). On-policy with c̄ ≥ 1 and λ = 1, v_s is the n-step return to the
    end of the data. Targets carry no gradient (they are regression targets).
    """
    time_major("rewards", rewards)
    shape = same_shape(
        rewards=rewards, discounts=discounts, values=values, next_values=next_values,
        ratios=ratios,
    )
    for name, threshold in (("clip_rho", clip_rho), ("clip_c", clip_c)):
        if not threshold > 0:
            raise ConfigError(f"{name} is {threshold!r}; it must be a positive number.")
    clip_pg_rho = clip_rho if clip_pg_rho is None else clip_pg_rho
    if not clip_pg_rho > 0:
        raise ConfigError(f"clip_pg_rho is {clip_pg_rho!r}; it must be a positive number.")
    lam = broadcast_per_step("lambda_", lambda_, shape)
    cont = continuation(truncated, shape)
    rewards, discounts = as_float(rewards), as_float(discounts)
    values, next_values, ratios = map(
        lambda x: jax.lax.stop_gradient(as_float(x)), (values, next_values, ratios)
    )

    rho = jnp.minimum(clip_rho, ratios)
    c = lam * jnp.minimum(clip_c, ratios)
    deltas = rho * (rewards + discounts * next_values - values)

    def step(err_next, x):
        delta, gamma, c_t, cont_t = x
        err = delta + gamma * c_t * cont_t * err_next
        return err, err

    init = jnp.zeros(shape[1:], dtype=deltas.dtype)
    _, errors = jax.lax.scan(step, init, (deltas, discounts, c, cont), reverse=True)
    targets = values + errors
    # With λ < 1 the bootstrap mixes v_{s+1} and V(x_{s+1}) as the λ-return does, so that
    # λ = 0 gives the one-step advantage ρ^{pg}_s (r_s + γ_s V(x_{s+1}) − V(x_s)), as in rlax.
    targets_next = lam * next_or_bootstrap(targets, next_values, cont) + (1.0 - lam) * next_values
    pg_rho = jnp.minimum(clip_pg_rho, ratios)
    pg_advantages = pg_rho * (rewards + discounts * targets_next - values)
    return VTraceOutput(targets=targets, errors=errors, pg_advantages=pg_advantages)
