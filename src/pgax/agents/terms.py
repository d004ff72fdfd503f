"""The pieces every deep agent's loss is written from, on one minibatch of samples.

    s = terms.samples(agent, outputs, values, minibatch, normalize_advantages=True)
    policy_loss = core.losses.ppo_clip_loss(s.ratio, s.advantages, 0.2, s.weights)
    value_loss = terms.value_loss(s)

`samples` flattens a minibatch (flat, or replayed sequences), computes ln π(A|S) under the
current parameters and the ratio r = π/π_old, scales the sample weights to sum to the
minibatch size (so every weighted mean is a mean over the samples used), and optionally
normalises the advantages per minibatch (Huang et al. 2022, detail 7).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from pgax.agents.model import flat
from pgax.core import data_parallel
from pgax.core.losses import entropy_loss, policy_gradient_loss, td_value_loss
from pgax.nets.action_distributions import distribution_for


class Samples(NamedTuple):
    outputs: jax.Array  # the policy head's output under the current parameters [N, ...]
    values: jax.Array  # v(S) under the current parameters [N]
    actions: jax.Array
    old_log_probs: jax.Array
    old_values: jax.Array
    old_outputs: jax.Array  # what the KL compares with: π_old's head output, or a reference's
    advantages: jax.Array
    targets: jax.Array
    weights: jax.Array
    log_probs: jax.Array  # ln π(A|S)
    log_ratio: jax.Array
    ratio: jax.Array  # π(A|S)/π_old(A|S)
    residual: bool = False  # the targets depend on the parameters (critic_loss='residual')


def samples(agent, outputs, values, minibatch, normalize_advantages: bool,
            reference_outputs=None) -> Samples:
    recurrent = agent.recurrent
    actions, old_log_probs, old_values, advantages, targets, weights = (
        flat(x, recurrent) for x in (minibatch.actions, minibatch.log_probs, minibatch.values,
                                     minibatch.advantages, minibatch.targets, minibatch.weights))
    old_outputs = (flat(minibatch.policy_outputs, recurrent) if reference_outputs is None
                   else reference_outputs)
    log_probs = distribution_for(agent.action_spec).log_prob(outputs, actions)
    if data_parallel.active():
        weights, advantages = whole_minibatch_weights_and_advantages(
            weights, advantages, normalize_advantages, minibatch.sums)
    else:
        weights = weights * weights.size / jnp.maximum(jnp.sum(weights), 1.0)
        if normalize_advantages:
            mean = jnp.mean(advantages * weights)
            std = jnp.sqrt(jnp.mean(weights * (advantages - mean) ** 2))
            advantages = (advantages - mean) / (std + 1e-8)
    log_ratio = log_probs - old_log_probs
    return Samples(outputs, values, actions, old_log_probs, old_values, old_outputs, advantages,
                   targets, weights, log_probs, log_ratio, jnp.exp(log_ratio),
                   agent.config.critic_loss == "residual")


def whole_minibatch_weights_and_advantages(weights, advantages, normalize_advantages: bool,
                                           sums=None):
    """`samples`' weights w·N/Σw and standardised advantages (Â − mean)/(std + 1e-8) of a
    minibatch split over devices (pgax.core.data_parallel), with N, Σw, the weighted mean
    and variance those of the whole minibatch, from the sums (Σw, Σw·Â, Σw·Â²) over the
    devices: given (sgd.minibatch_sums), else exchanged here."""
    count = weights.size * data_parallel.size()
    if sums is None:
        sums = data_parallel.total(jnp.stack([jnp.sum(weights), jnp.sum(weights * advantages),
                                              jnp.sum(weights * advantages**2)]))
    scale = count / jnp.maximum(sums[0], 1.0)
    weights = weights * scale
    if normalize_advantages:
        mean = sums[1] * scale / count
        variance = jnp.maximum(sums[2] * scale / count - mean**2, 0.0)
        advantages = (advantages - mean) / (jnp.sqrt(variance) + 1e-8)
    return weights, advantages


def value_loss(s: Samples, clip_eps: float | None = None):
    """½ mean((G − v)²), or PPO's clipped form ½ mean(max((v − G)², (v_clip − G)²)) with
    v_clip = v_old + clip(v − v_old, ±ε) (Huang et al. 2022, detail 9). With residual
    targets (ActorCriticAgent.residual_targets) the gradient flows through G too."""
    if clip_eps is None:
        return td_value_loss(s.values, s.targets, s.weights, residual_gradient=s.residual)
    clipped = s.old_values + jnp.clip(s.values - s.old_values, -clip_eps, clip_eps)
    return 0.5 * jnp.mean(s.weights * jnp.maximum(
        (s.values - s.targets) ** 2, (clipped - jax.lax.stop_gradient(s.targets)) ** 2))


def entropies(agent, s: Samples):
    """H[π(·|S)] of every sample."""
    return distribution_for(agent.action_spec).entropy(s.outputs)


def kl(agent, s: Samples):
    """mean KL(π_old(·|S) ‖ π(·|S)), exact, with π_old (or the reference) held constant."""
    divergence = distribution_for(agent.action_spec).kl
    return jnp.mean(s.weights * divergence(jax.lax.stop_gradient(s.old_outputs), s.outputs))


def actor_critic_loss(policy_loss, value, sample_entropies, s: Samples, hyper):
    """L = L_π + c_v L_v − c_H H[π]."""
    return (policy_loss + hyper["value_coef"] * value
            + hyper["entropy_coef"] * entropy_loss(sample_entropies, s.weights))


def metrics(s: Samples, policy_loss, value, sample_entropies, divergence) -> dict:
    return {
        "policy_loss": policy_loss,
        "value_loss": value,
        "entropy": jnp.mean(s.weights * sample_entropies),
        # KL(π_old‖π) ≈ E[(r − 1) − ln r] (Schulman's unbiased, non-negative estimator).
        "approx_kl": jnp.mean(s.weights * ((s.ratio - 1.0) - s.log_ratio)),
        "kl": divergence,
    }


def policy_gradient_objective(agent, outputs, values, state, minibatch,
                              normalize_advantages) -> tuple:
    """(L, metrics) of the score-function loss −mean(sg(A) ln π) with the value loss and
    the entropy bonus: A2C's and REINFORCE's whole loss."""
    s, policy_loss, value, sample_entropies, total = policy_gradient_terms(
        agent, outputs, values, state, minibatch, normalize_advantages)
    return total, metrics(s, policy_loss, value, sample_entropies, kl(agent, s))


def policy_gradient_terms(agent, outputs, values, state, minibatch, normalize_advantages,
                          reference_outputs=None):
    """(samples, L_π, L_v, entropies, L) of the score-function loss −mean(sg(A) ln π)."""
    s = samples(agent, outputs, values, minibatch, normalize_advantages, reference_outputs)
    policy_loss = policy_gradient_loss(s.log_probs, s.advantages, s.weights)
    value = value_loss(s)
    sample_entropies = entropies(agent, s)
    total = actor_critic_loss(policy_loss, value, sample_entropies, s, state.hyper)
    return s, policy_loss, value, sample_entropies, total
