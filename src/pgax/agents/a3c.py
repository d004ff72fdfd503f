"""A3C: asynchronous advantage actor-critic (Mnih et al. 2016, arXiv 1602.01783, Algorithm S3).

Workers, each with its own environments and its own copy θ' of the parameters, compute the
n-step advantage actor-critic gradient

    g = ∇_θ' [ −mean( sg(G_t − v(S_t)) ln π_θ'(A_t|S_t) ) + c_v ½ mean( (G_t − v(S_t))² )
               − c_H mean( H[π_θ'(·|S_t)] ) ],

G_t the return bootstrapped at the end of the worker's rollout of n = `rollout_length` steps,
and send it to a parameter server, which applies each gradient as it arrives, θ ← θ − α·d(g)
(RMSProp by default, its statistics shared by every worker's gradients, as in the paper's
"shared RMSProp"), and sends the worker back the fresh θ. A gradient was taken at a θ' some
updates older than the θ it is applied to: its staleness, which the lecture's asynchronous
scheme accepts instead of waiting (Lecture 6, "asynchronous updates").

With Ray (`actors=N`, pgax.runners.distributed) the workers are Ray actors and the server is
the learner process. In one compiled program, `staleness=k` takes every gradient at the
parameters of k updates before (pgax.agents.lag), so the effect of asynchrony is exact and
repeatable; `staleness=0` is synchronous A2C with one gradient step per rollout.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar, Literal

import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree

from pgax._checks import check_count_or_zero
from pgax.agents import sgd, terms
from pgax.agents.base import (
    GAE_SWEEPABLE,
    ActorCriticAgent,
    AgentConfig,
    AgentState,
    Batch,
    check_gae_and_entropy,
    check_one_step_per_batch,
    explained_variance,
)
from pgax.agents.lag import LaggedActing
from pgax.agents.registry import register


@dataclasses.dataclass(frozen=True)
class A3CConfig(AgentConfig):
    """A3C on 16 envs × 8 steps per worker gradient, RMSProp 1e-3 annealed, entropy 0.01."""

    num_envs: int = 16
    rollout_length: int = 8
    epochs: int = 1
    minibatches: int = 1
    learning_rate: float = 1e-3
    anneal_lr: bool = True
    optimizer: Literal["adam", "rmsprop", "rmsprop_tf", "sgd"] = "rmsprop"
    gae_lambda: float = 1.0
    """λ of the advantages: 1 is the n-step return to the rollout's end, < 1 is GAE(λ)"""
    entropy_coef: float = 0.01
    """weight c_H of the entropy bonus"""
    staleness: int = 0
    """take every gradient at the parameters of this many updates before (compiled runs: the
    ablation of asynchronous workers' staleness; with actors it is real, and logged)"""

    SWEEPABLE: ClassVar[tuple[str, ...]] = GAE_SWEEPABLE
    DISTRIBUTED: ClassVar[str | None] = "gradients"

    def check(self):
        super().check()
        check_gae_and_entropy(self)
        check_count_or_zero("staleness", self.staleness)
        check_one_step_per_batch(self, "an A3C worker sends one gradient per rollout")


@dataclasses.dataclass(frozen=True)
class A3CAgent(LaggedActing, ActorCriticAgent):
    config: A3CConfig

    LAG_FIELD = "staleness"  # a worker acts and differentiates with θ' = θ_{n−k}

    def loss_terms(self, outputs, values, state, minibatch, params):
        return terms.policy_gradient_objective(self, outputs, values, state, minibatch, False)

    def gradient(self, state: AgentState, batch: Batch):
        """(flat g, metrics): a worker's gradient of the loss on its rollout, taken at
        `state.params` (the worker's copy θ'), its returns bootstrapped from v_θ'."""
        _, whole, targets = self.learning_batch(state, batch)
        grads, metrics = jax.grad(self.loss, has_aux=True)(state.params, state, whole)
        metrics["explained_variance"] = explained_variance(batch.values, targets)
        return ravel_pytree(grads)[0], metrics

    def apply(self, state: AgentState, flat_grads):
        """(state, metrics): the parameter server's step θ ← θ − α·d(clip(g))."""
        state, grad_norm = sgd.apply_gradient(state, flat_grads, self.config)
        return state, {"grad_norm": grad_norm, "learning_rate": self.learning_rate(state)}

    def update(self, state, batch, key, unroll: bool = False):
        """One worker's gradient, taken at θ' = the parameters of `staleness` updates before,
        applied to the current θ; θ joins the ring of past parameters."""
        worker = state._replace(params=self.acting_params(state))
        grads, metrics = self.gradient(worker, batch)
        updated, applied = self.apply(state, grads)
        metrics = dict(jax.tree.map(jnp.mean, metrics), **applied)
        metrics["gradient_staleness"] = jnp.asarray(float(self.lag))
        return self.remember(updated, state.params), metrics


register("a3c", A3CConfig, A3CAgent,
         "A3C: asynchronous n-step advantage actor-critic, workers' gradients applied as they "
         "arrive (Mnih et al. 2016)")
