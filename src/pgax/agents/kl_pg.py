"""Policy gradient with a KL penalty toward a fixed, known-safe reference policy.

    L(θ) = −mean( sg(Â_t) ln π_θ(A_t|S_t) ) + β · mean( KL(π_ref(·|S_t) ‖ π_θ(·|S_t)) ),

the lecture's "regularise towards a policy we trust" (a safe controller): the learner may
improve on π_ref but pays for every step away from it, measured on the states it visits. β
is fixed (`kl_coef`), or adapted towards a target divergence (`kl_target`, PPO's rule:
halve below d/1.5, double above 1.5·d). `kl_reference="old"` penalises the step from π_old
instead. Pass the reference as `pgax.train(..., reference_params=params)` (from the command
line, `pgax train kl_pg --reference RUN_DIR`); training starts from it unless
`initial_params` says otherwise. Without a reference, the penalty is toward the initial
policy. Lecture 6, "careful updates"; Schulman et al. (2017) §4 for the adaptive coefficient.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar, Literal, NamedTuple

import jax
import jax.numpy as jnp

from pgax._checks import check_choice
from pgax.agents import terms
from pgax.agents.base import (
    GAE_SWEEPABLE,
    ActorCriticAgent,
    RecurrentAgentConfig,
    check_gae_and_entropy,
)
from pgax.agents.ppo_kl import adapt_kl_coefficient, check_kl_fields
from pgax.agents.registry import register
from pgax.errors import ConfigError


@dataclasses.dataclass(frozen=True)
class KLPGConfig(RecurrentAgentConfig):
    """A2C-style policy gradient (GAE advantages) with a KL penalty toward a fixed policy."""

    num_envs: int = 8
    rollout_length: int = 128
    epochs: int = 1
    minibatches: int = 1
    learning_rate: float = 1e-3
    gae_lambda: float = 0.95
    """GAE λ"""
    normalize_advantages: bool = True
    """standardise the advantages of every minibatch"""
    entropy_coef: float = 0.01
    """weight c_H of the entropy bonus"""
    kl_coef: float = 1.0
    """β, the weight of the KL penalty (its starting value when kl_target is set)"""
    kl_target: float | None = None
    """d_targ of PPO's adaptive rule for β (None: β stays fixed)"""
    kl_reference: Literal["fixed", "old"] = "fixed"
    """the policy the KL is measured to: a fixed reference, or π_old of each update"""

    SWEEPABLE: ClassVar[tuple[str, ...]] = GAE_SWEEPABLE

    def check(self):
        super().check()
        check_gae_and_entropy(self)
        check_kl_fields(self)
        check_choice("kl_reference", self.kl_reference, ("fixed", "old"))


class KLPGState(NamedTuple):
    kl_coef: jax.Array  # β
    reference_params: object  # π_ref's network parameters; () with kl_reference="old"


@dataclasses.dataclass(frozen=True)
class KLPGAgent(ActorCriticAgent):
    config: KLPGConfig

    def init_own(self, params):
        reference = params if self.config.kl_reference == "fixed" else ()
        return KLPGState(jnp.asarray(self.config.kl_coef, jnp.float32), reference)

    def with_reference(self, state, reference_params):
        if self.config.kl_reference != "fixed":
            raise ConfigError(
                "reference_params was given but kl_reference is "
                f"{self.config.kl_reference!r}; set kl_reference='fixed' to penalise the KL to "
                "that policy.")
        return state._replace(own=state.own._replace(reference_params=reference_params))

    def reference_outputs(self, state, minibatch):
        """The head output the penalty compares with: the fixed reference's, or π_old's."""
        if self.config.kl_reference == "fixed":
            return jax.lax.stop_gradient(
                self.minibatch_outputs(state.own.reference_params, minibatch)[0])
        outputs = minibatch.policy_outputs
        return outputs.reshape((-1, *outputs.shape[2:])) if self.recurrent else outputs

    def loss_terms(self, outputs, values, state, minibatch, params):
        s, policy_loss, value_loss, entropies, total = terms.policy_gradient_terms(
            self, outputs, values, state, minibatch, self.config.normalize_advantages,
            self.reference_outputs(state, minibatch))
        divergence = terms.kl(self, s)
        total = total + state.own.kl_coef * divergence
        return total, terms.metrics(s, policy_loss, value_loss, entropies, divergence)

    def after_epochs(self, state, whole):
        metrics = {}
        if self.config.kl_target is not None:
            state, metrics = adapt_kl_coefficient(self, state, whole,
                                                  self.reference_outputs(state, whole))
        return state, dict(metrics, kl_coef=state.own.kl_coef)


register("kl_pg", KLPGConfig, KLPGAgent,
         "policy gradient with a KL penalty toward a fixed reference policy (--reference RUN)")
