"""PPO: a clipped surrogate, epochs over shuffled minibatches (Schulman et al. 2017).

Source: arXiv 1707.06347.

    L^CLIP(θ) = −E_t[ min( r_t(θ) Â_t, clip(r_t(θ), 1 − ε, 1 + ε) Â_t ) ],
    r_t(θ) = π_θ(A_t|S_t) / π_θ_old(A_t|S_t),   Â_t = GAE(γ, λ)   (eq. 7 and eq. 11),

plus c_v times the (optionally clipped) value loss minus c_H times the entropy (eq. 9), with
advantage normalisation per minibatch, global gradient-norm clipping and a linearly annealed
Adam step size (the implementation details of Huang et al. 2022). With `clip_eps=None` the
surrogate is the plain −E_t[r_t Â_t], whose gradient at r = 1 equals the policy gradient's,
which is why PPO with one epoch, one minibatch and no clipping performs exactly A2C's update.
The lecture's reading: PPO is a cheap way to keep each policy update careful, so the data the
new policy gathers stay like the data it was fitted on.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import jax
import jax.numpy as jnp

from pgax._checks import check_step_size
from pgax.agents import terms
from pgax.agents.base import (
    GAE_SWEEPABLE,
    ActorCriticAgent,
    RecurrentAgentConfig,
    check_gae_and_entropy,
)
from pgax.agents.registry import register
from pgax.core.losses import ppo_clip_loss


@dataclasses.dataclass(frozen=True)
class PPOConfig(RecurrentAgentConfig):
    """PPO with the clip objective. Defaults: PureJaxRL's CartPole settings (128 steps,
    4 epochs × 4 minibatches, clip 0.2, entropy 0.01) with 8 envs and a step size of 1e-3,
    annealed: a greedy return ≥ 475 on CartPole-v1 after 300k steps in 73 of 80 seeds, where
    16 envs at 2.5e-4 ended at 468-489 on 9 seeds (BENCHMARKS.md). CartPole's own preset
    (environment_presets.yaml: 8 minibatches at 2e-3) reaches 500 on all of 112."""

    num_envs: int = 8
    learning_rate: float = 1e-3
    gae_lambda: float = 0.95
    """GAE λ (1: n-step returns to the rollout's end; 0: one-step TD errors)"""
    clip_eps: float | None = 0.2
    """clip range ε of the probability ratio (None: the unclipped surrogate −E[r Â])"""
    value_clip_eps: float | None = None
    """clip the value update to v_old ± ε (None: the plain squared error)"""
    normalize_advantages: bool = True
    """standardise the advantages in every minibatch"""
    entropy_coef: float = 0.01
    """weight c_H of the entropy bonus"""

    SWEEPABLE: ClassVar[tuple[str, ...]] = GAE_SWEEPABLE
    DATA_PARALLEL: ClassVar[bool] = True

    def check(self):
        super().check()
        check_gae_and_entropy(self)
        check_step_size("clip_eps", self.clip_eps, allow_none=True)
        check_step_size("value_clip_eps", self.value_clip_eps, allow_none=True)


@dataclasses.dataclass(frozen=True)
class PPOAgent(ActorCriticAgent):
    config: PPOConfig

    def loss_terms(self, outputs, values, state, minibatch, params):
        config = self.config
        s = terms.samples(self, outputs, values, minibatch, config.normalize_advantages)
        if config.clip_eps is None:
            policy_loss = -jnp.mean(s.weights * s.ratio * jax.lax.stop_gradient(s.advantages))
            clip_fraction = jnp.zeros(())
        else:
            policy_loss = ppo_clip_loss(s.ratio, s.advantages, config.clip_eps, s.weights)
            clip_fraction = jnp.mean(s.weights * (jnp.abs(s.ratio - 1.0) > config.clip_eps))
        value_loss = terms.value_loss(s, config.value_clip_eps)
        entropies = terms.entropies(self, s)
        total = terms.actor_critic_loss(policy_loss, value_loss, entropies, s, state.hyper)
        metrics = terms.metrics(s, policy_loss, value_loss, entropies, terms.kl(self, s))
        return total, dict(metrics, clip_fraction=clip_fraction)


register("ppo", PPOConfig, PPOAgent,
         "PPO: clipped surrogate, epochs over shuffled minibatches (Schulman et al. 2017)")
