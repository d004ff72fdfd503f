"""Parameterised stochastic policies: softmax over preferences and (squashed) diagonal Gaussians.

The constructors return distrax distributions, which give sampling, log-probabilities, entropy
and closed-form KL divergences under `jit`, `vmap` and `grad`. The closed-form score functions
next to them are the textbook's equations; tests check them against autodiff of `log_prob`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from pgax._lazy import lazy_module
from pgax.errors import ConfigError

distrax = lazy_module("distrax")


def softmax_policy(preferences, temperature: float = 1.0) -> distrax.Softmax:
    """π(a|s) = exp(h(s,a)/τ) / Σ_b exp(h(s,b)/τ) over the last axis of `preferences`.

    The preferences h may be a table θ[s, a], linear θᵀx(s, a), or a network's output.
    Source: Sutton & Barto (2018) eq. 13.2; Lecture 6 (softmax / Boltzmann policy).
    """
    if not temperature > 0:
        raise ConfigError(f"temperature is {temperature!r}; it must be a positive number.")
    return distrax.Softmax(logits=jnp.asarray(preferences), temperature=temperature)


def softmax_score(features, probs):
    """Closed-form score of a linear softmax policy, for every action.

        ∇_θ ln π(a|s) = x(s,a) − Σ_b π(b|s) x(s,b)          (Sutton & Barto eq. 13.9)

    Args:
      features: x(s, ·), shape [..., A, d].
      probs: π(·|s), shape [..., A].
    Returns:
      [..., A, d]: row a is the score of action a.
    """
    features, probs = jnp.asarray(features), jnp.asarray(probs)
    if features.shape[:-1] != probs.shape:
        raise ConfigError(
            f"features has shape {features.shape} and probs {probs.shape}; features must be "
            "[..., A, d] with probs [..., A]."
        )
    mean_feature = jnp.einsum("...a,...ad->...d", probs, features)
    return features - mean_feature[..., None, :]


def diag_gaussian(mean, log_std, *, learn_std: bool = True) -> distrax.MultivariateNormalDiag:
    """π(a|s) = N(a; μ(s), diag σ²) with σ = exp(log_std).

    `log_std` may be state-independent (shape [A], one learned vector broadcast over the batch),
    state-dependent (same shape as `mean`, a network output), or fixed (`learn_std=False`: no
    gradient reaches it, the lecture's "fixed variance" Gaussian).
    Source: Sutton & Barto (2018) §13.7, eq. 13.18; Lecture 6 (Gaussian policies).
    """
    mean = jnp.asarray(mean)
    log_std = jnp.asarray(log_std, dtype=mean.dtype)
    try:
        log_std = jnp.broadcast_to(log_std, mean.shape)
    except ValueError:
        raise ConfigError(
            f"log_std has shape {log_std.shape}; it must be a scalar, [A] (state-independent) "
            f"or the mean's shape {mean.shape} (state-dependent)."
        ) from None
    if not learn_std:
        log_std = jax.lax.stop_gradient(log_std)
    return distrax.MultivariateNormalDiag(loc=mean, scale_diag=jnp.exp(log_std))


def gaussian_score(action, mean, std):
    """Closed-form scores of a Gaussian policy with respect to μ and to ln σ.

        ∂ ln π / ∂μ = (a − μ) / σ²,     ∂ ln π / ∂ ln σ = (a − μ)² / σ² − 1,

    which, for μ = θ_μᵀx(s) and σ = exp(θ_σᵀx(s)), give S&B eqs. 13.19–13.20 after multiplying
    by x(s). Returns (score_mean, score_log_std), each with the shape of `action`.
    """
    action, mean, std = jnp.asarray(action), jnp.asarray(mean), jnp.asarray(std)
    z = (action - mean) / std
    return z / std, z**2 - 1.0


def tanh_squashed_gaussian(mean, log_std, low=-1.0, high=1.0, *, learn_std: bool = True):
    """a = c + s·tanh(u), u ~ N(μ, diag σ²), with c = (high + low)/2 and s = (high − low)/2.

    The log-density carries the change-of-variables correction
        ln π(a) = ln N(u; μ, σ²) − Σ_i [ ln s_i + ln(1 − tanh²(u_i)) ],
    evaluated stably (distrax's Tanh bijector uses 2(ln 2 − u − softplus(−2u))). Prefer
    `sample_and_log_prob`, which keeps u; `log_prob(a)` inverts tanh and loses accuracy next to
    the bounds. Source: Haarnoja et al. (2018), arXiv 1801.01290, appendix C.
    """
    low = jnp.asarray(low, dtype=jnp.result_type(float, mean))
    high = jnp.asarray(high, dtype=low.dtype)
    if not isinstance(high - low, jax.core.Tracer) and not bool(jnp.all(high > low)):
        raise ConfigError(f"action bounds low={low} and high={high}; every high must exceed low.")
    base = diag_gaussian(mean, log_std, learn_std=learn_std)
    shift = jnp.broadcast_to((high + low) / 2.0, base.event_shape)
    scale = jnp.broadcast_to((high - low) / 2.0, base.event_shape)
    squash = distrax.Chain([distrax.ScalarAffine(shift=shift, scale=scale), distrax.Tanh()])
    return distrax.Transformed(base, distrax.Block(squash, ndims=1))


def kl_divergence(p: distrax.Distribution, q: distrax.Distribution):
    """KL(p‖q) = E_p[ln p − ln q], closed form where distrax has one (softmax, Gaussian)."""
    return p.kl_divergence(q)
