"""PPO's adaptive-KL-penalty variant (Schulman et al. 2017, §4, eq. 8; arXiv 1707.06347).

    L^KLPEN(θ) = −E_t[ r_t(θ) Â_t − β KL(π_old(·|S_t) ‖ π_θ(·|S_t)) ],

no clipping; after each update d = E_t[KL(π_old‖π_θ)] over the whole batch, and
β ← β/2 if d < d_targ/1.5, β ← 2β if d > 1.5·d_targ (β₀ = 1, d_targ = 0.01 as in the paper;
`kl_target=None` keeps β fixed). β is this algorithm's own state: it changes between updates
and differs between runs.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar, NamedTuple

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
from pgax.core.losses import adaptive_kl_coefficient
from pgax.nets.action_distributions import distribution_for


def check_kl_fields(config) -> None:
    """kl_coef > 0 (the penalty is the point) and an optional positive target."""
    check_step_size("kl_coef", config.kl_coef)
    check_step_size("kl_target", config.kl_target, allow_none=True)


@dataclasses.dataclass(frozen=True)
class PPOKLConfig(RecurrentAgentConfig):
    """PPO's defaults (8 envs × 128 steps, 4 epochs × 4 minibatches, Adam 1e-3 annealed) with
    the KL penalty in place of the clip."""

    num_envs: int = 8
    learning_rate: float = 1e-3
    gae_lambda: float = 0.95
    """GAE λ"""
    value_clip_eps: float | None = None
    """clip the value update to v_old ± ε (None: the plain squared error)"""
    normalize_advantages: bool = True
    """standardise the advantages in every minibatch"""
    entropy_coef: float = 0.01
    """weight c_H of the entropy bonus"""
    kl_coef: float = 1.0
    """β, the weight of KL(π_old‖π) (its starting value when kl_target is set)"""
    kl_target: float | None = 0.01
    """d_targ of the adaptive rule (None: β stays fixed)"""

    SWEEPABLE: ClassVar[tuple[str, ...]] = GAE_SWEEPABLE

    def check(self):
        super().check()
        check_gae_and_entropy(self)
        check_step_size("value_clip_eps", self.value_clip_eps, allow_none=True)
        check_kl_fields(self)


class KLState(NamedTuple):
    kl_coef: jax.Array  # β


def adapt_kl_coefficient(agent, state, whole, reference_outputs):
    """β after PPO's rule, from d = mean KL(reference‖π_new) over the whole batch."""
    outputs, _ = agent.minibatch_outputs(state.params, whole)
    d = jnp.mean(distribution_for(agent.action_spec).kl(reference_outputs, outputs))
    own = state.own._replace(kl_coef=adaptive_kl_coefficient(state.own.kl_coef, d,
                                                             agent.config.kl_target))
    return state._replace(own=own), {"kl_after_update": d}


@dataclasses.dataclass(frozen=True)
class PPOKLAgent(ActorCriticAgent):
    config: PPOKLConfig

    def init_own(self, params):
        return KLState(jnp.asarray(self.config.kl_coef, jnp.float32))

    def loss_terms(self, outputs, values, state, minibatch, params):
        config = self.config
        s = terms.samples(self, outputs, values, minibatch, config.normalize_advantages)
        policy_loss = -jnp.mean(s.weights * s.ratio * jax.lax.stop_gradient(s.advantages))
        value_loss = terms.value_loss(s, config.value_clip_eps)
        entropies = terms.entropies(self, s)
        divergence = terms.kl(self, s)
        total = terms.actor_critic_loss(policy_loss, value_loss, entropies, s, state.hyper)
        total = total + state.own.kl_coef * divergence
        return total, terms.metrics(s, policy_loss, value_loss, entropies, divergence)

    def after_epochs(self, state, whole):
        metrics = {}
        if self.config.kl_target is not None:
            # d = KL(π_old‖π_new) over the whole batch, after all epochs (PPO §4).
            reference = whole.policy_outputs
            if self.recurrent:
                reference = reference.reshape((-1, *reference.shape[2:]))
            state, metrics = adapt_kl_coefficient(self, state, whole, reference)
        return state, dict(metrics, kl_coef=state.own.kl_coef)


__all__ = ["KLState", "PPOKLAgent", "PPOKLConfig", "adapt_kl_coefficient",
           "check_kl_fields"]


register("ppo_kl", PPOKLConfig, PPOKLAgent,
         "PPO's adaptive KL penalty in place of the clip (Schulman et al. 2017, §4)")
