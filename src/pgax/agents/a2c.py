"""A2C: synchronous advantage actor-critic over many parallel environments (Mnih et al. 2016).

One gradient step per rollout of n = `rollout_length` steps from each of `num_envs`
environments on

    L(θ, w) = −mean( sg(G_t − v_w(S_t)) ln π_θ(A_t|S_t) ) + c_v ½ mean( (G_t − v_w(S_t))² )
              − c_H mean( H[π_θ(·|S_t)] ),

where G_t is the n-step return bootstrapped at the end of the rollout (λ = 1 over the rollout:
each step looks ahead to the rollout's end, the "n-step" of A3C), and time-limit cuts bootstrap
from v of the true final observation. RMSProp by default, as in the paper; `optimizer="adam"`
is allowed. Lecture 6: "advantage actor-critic" and "many parallel simulators".
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar, Literal

from pgax.agents import terms
from pgax.agents.base import (
    GAE_SWEEPABLE,
    ActorCriticAgent,
    RecurrentAgentConfig,
    check_gae_and_entropy,
)
from pgax.agents.registry import register


@dataclasses.dataclass(frozen=True)
class A2CConfig(RecurrentAgentConfig):
    """A2C defaults for classic control (Stable-Baselines3 zoo-like: 8 envs × 5 steps, RMSProp)."""

    num_envs: int = 8
    rollout_length: int = 5
    epochs: int = 1
    minibatches: int = 1
    learning_rate: float = 7e-4
    anneal_lr: bool = False
    optimizer: Literal["adam", "rmsprop", "rmsprop_tf", "sgd"] = "rmsprop"
    gae_lambda: float = 1.0
    """λ of the advantages: 1 is the n-step return to the rollout's end, < 1 is GAE(λ)"""
    normalize_advantages: bool = False
    """standardise the advantages of every minibatch"""
    entropy_coef: float = 0.0
    """weight c_H of the entropy bonus"""

    SWEEPABLE: ClassVar[tuple[str, ...]] = GAE_SWEEPABLE

    def check(self):
        super().check()
        check_gae_and_entropy(self)


@dataclasses.dataclass(frozen=True)
class A2CAgent(ActorCriticAgent):
    config: A2CConfig

    def loss_terms(self, outputs, values, state, minibatch, params):
        return terms.policy_gradient_objective(self, outputs, values, state, minibatch,
                                               self.config.normalize_advantages)


register("a2c", A2CConfig, A2CAgent,
         "A2C: n-step advantage actor-critic over parallel environments (Mnih et al. 2016)")
