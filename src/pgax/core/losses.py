"""Losses to *minimise* whose gradients are the lecture's updates.

Optimisers minimise, so the policy-gradient "loss" is the negated surrogate: its gradient is
−E[A ∇ln π], and a descent step ascends J. Getting this sign wrong is the error the lecture
warns about ("try putting a minus sign"). Advantages and targets enter through
`stop_gradient`, which is what turns a formula for an update into a loss whose gradient is
that update. `weights` (optional, same shape) mask or weight individual samples; every loss
is the plain mean over all elements, as in rlax.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from pgax.core._common import same_shape
from pgax.errors import ConfigError


def _weighted_mean(x, weights):
    if weights is None:
        return jnp.mean(x)
    same_shape(loss_terms=x, weights=weights)
    return jnp.mean(x * weights)


def policy_gradient_loss(log_probs, advantages, weights=None):
    """L(θ) = −mean( sg(A_t) · ln π_θ(A_t|S_t) ),   so −∇L = E[A ∇ln π] (the PG theorem).

    `advantages` may be returns G_t (REINFORCE), G_t − b(S_t) (with a baseline), TD errors
    (one-step actor-critic) or GAE. Source: Williams (1992); Sutton & Barto eq. 13.8;
    Lecture 6 ("multi-step REINFORCE loss").
    """
    same_shape(log_probs=log_probs, advantages=advantages)
    terms = -jax.lax.stop_gradient(advantages) * log_probs
    return _weighted_mean(terms, weights)


def td_value_loss(values, targets, weights=None, *, residual_gradient: bool = False):
    """L(w) = ½ mean( (sg(G_t) − v_w(S_t))² ), the semi-gradient TD loss.

    `targets` are any bootstrapped returns (n-step, λ, V-trace) built from the same critic.
    The stop-gradient on the target makes −∇L = (G − v)∇v, TD learning (Sutton & Barto eq.
    9.7, "semi-gradient"). With `residual_gradient=True` the gradient also flows through the
    bootstrapped part of the target: the residual-gradient / Bellman-residual method (Baird
    1995; S&B §11.5) that the lecture contrasts TD with.
    """
    same_shape(values=values, targets=targets)
    if not residual_gradient:
        targets = jax.lax.stop_gradient(targets)
    return _weighted_mean(0.5 * (targets - values) ** 2, weights)


def entropy_loss(entropy, weights=None):
    """L = −mean(H[π(·|S_t)]): minimising it raises the entropy (an exploration bonus).

    Source: Williams & Peng (1991); Mnih et al. (2016), arXiv 1602.01783, eq. in §4.
    """
    return _weighted_mean(-jnp.asarray(entropy), weights)


def kl_penalty(old_policy, policy, weights=None):
    """L = mean( KL(π_old(·|S_t) ‖ π_θ(·|S_t)) ), a penalty that keeps π_θ near π_old.

    π_old may be the policy before the update, or a fixed, known-safe reference policy
    (Lecture 6, "regularise the policy"). It is treated as a constant: no gradient reaches it.
    Both arguments are distrax distributions with a closed-form KL.
    Source: Schulman et al. (2017), arXiv 1707.06347, eq. 8.
    """
    old_policy = jax.tree_util.tree_map(jax.lax.stop_gradient, old_policy)
    return _weighted_mean(old_policy.kl_divergence(policy), weights)


def ppo_clip_loss(ratios, advantages, clip_eps: float = 0.2, weights=None):
    """L = −mean( min( r_t A_t, clip(r_t, 1 − ε, 1 + ε) A_t ) ),  r_t = π_θ(A_t|S_t)/π_old(A_t|S_t).

    Source: Schulman et al. (2017), arXiv 1707.06347, eq. 7.
    """
    if not clip_eps > 0:
        raise ConfigError(f"clip_eps is {clip_eps!r}; it must be a positive number.")
    same_shape(ratios=ratios, advantages=advantages)
    advantages = jax.lax.stop_gradient(advantages)
    unclipped = ratios * advantages
    clipped = jnp.clip(ratios, 1.0 - clip_eps, 1.0 + clip_eps) * advantages
    return _weighted_mean(-jnp.minimum(unclipped, clipped), weights)


def adaptive_kl_coefficient(beta, kl, target):
    """PPO's adaptive KL penalty: β/2 if d < d_targ/1.5, 2β if d > 1.5·d_targ, else β.

    d is the mean KL(π_old‖π) measured after the update; the penalised objective is
    E[r_t A_t] − β KL(π_old‖π). Source: Schulman et al. (2017), arXiv 1707.06347, §4.
    """
    beta = jnp.asarray(beta)
    return jnp.where(kl < target / 1.5, beta / 2.0,
                     jnp.where(kl > 1.5 * target, beta * 2.0, beta))
