"""CACLA and CACLA+Var: continuous actor-critic learning automata (van Hasselt & Wiering 2007).

A TD(0) critic, δ_t = R_{t+1} + γ v(S_{t+1}) − v(S_t), and an actor Ac(s) (the Gaussian's
mean) that moves towards the action taken only when it did better than expected:

    if δ_t > 0:  θ ← θ + α (A_t − Ac(S_t)) ∇_θ Ac(S_t);   no actor update when δ_t ≤ 0.

Exploration is Gaussian around Ac(s) with a fixed σ. CACLA+Var (`cacla_variance=True`)
tracks var ← (1 − β) var + β δ² and repeats the actor update ⌈δ_t/√var⌉ times. Because only
the sign of δ gates the plain update, CACLA is unchanged by a positive rescaling of the
rewards once the critic has rescaled. Lecture 6, "continuous actions". Box action spaces only.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar, NamedTuple

import jax
import jax.numpy as jnp

from pgax._checks import check_step_size
from pgax.agents import terms
from pgax.agents.base import ActorCriticAgent, AgentConfig, check_advantage_fields
from pgax.agents.registry import register
from pgax.nets.networks import NetworkConfig


@dataclasses.dataclass(frozen=True)
class CACLAConfig(AgentConfig):
    """CACLA with TD(0) errors (λ = 0); δ is computed once per rollout and gates 4 epochs of
    4 minibatch steps. With one step per batch (the online algorithm's count) it did not
    learn Pendulum-v1 in 500k steps; with these it reached −169 / −135 (BENCHMARKS.md).
    The network's σ is fixed at 1 (Pendulum's torque lies in [−2, 2])."""

    network: NetworkConfig = dataclasses.field(
        default_factory=lambda: NetworkConfig(std="fixed", initial_log_std=0.0))
    num_envs: int = 32
    rollout_length: int = 32
    learning_rate: float = 1e-3
    anneal_lr: bool = False
    gae_lambda: float = 0.0
    """λ of the TD errors that gate the actor (0: one-step δ_t, as in the paper)"""
    cacla_variance: bool = False
    """CACLA+Var: repeat the actor's update ⌈δ/√var⌉ times"""
    cacla_variance_rate: float = 0.001
    """β of the running variance of δ (CACLA+Var)"""

    SWEEPABLE: ClassVar[tuple[str, ...]] = ("learning_rate", "gamma", "gae_lambda",
                                            "value_coef")
    ACTIONS: ClassVar[tuple[str, ...]] = ("continuous",)

    def check(self):
        super().check()
        check_advantage_fields(self)
        check_step_size("cacla_variance_rate", self.cacla_variance_rate)


class CACLAState(NamedTuple):
    td_variance: jax.Array  # CACLA+Var's running variance of δ


@dataclasses.dataclass(frozen=True)
class CACLAAgent(ActorCriticAgent):
    config: CACLAConfig

    def init_own(self, params):
        return CACLAState(jnp.ones((), jnp.float32))

    def shape_advantages(self, state, deltas):
        """CACLA's actor weights from the TD errors δ_t.

        CACLA: 1 where δ_t > 0, else 0 — the actor moves towards the action taken only when
        it turned out better than expected. CACLA+Var: var ← (1 − β) var + β δ², here once per
        batch with the batch's mean δ², and the update is repeated ⌈δ_t/√var⌉ times, which a
        batch gradient step does by weighting the sample by that count.
        """
        better = deltas > 0
        if not self.config.cacla_variance:
            return better.astype(jnp.float32), state
        rate = self.config.cacla_variance_rate
        variance = (1.0 - rate) * state.own.td_variance + rate * jnp.mean(deltas**2)
        repeats = jnp.ceil(deltas / jnp.sqrt(variance + 1e-8))
        return jnp.where(better, repeats, 0.0), state._replace(own=CACLAState(variance))

    def loss_terms(self, outputs, values, state, minibatch, params):
        """½ mean(gate · ‖A − Ac(S)‖²) for the actor, the TD loss for the critic."""
        s = terms.samples(self, outputs, values, minibatch, normalize_advantages=False)
        mean = jnp.split(outputs, 2, axis=-1)[0]
        squared = jnp.sum((jax.lax.stop_gradient(s.actions) - mean) ** 2, axis=-1)
        policy_loss = 0.5 * jnp.mean(s.weights * jax.lax.stop_gradient(s.advantages) * squared)
        value_loss = terms.value_loss(s)
        entropies = terms.entropies(self, s)
        total = policy_loss + state.hyper["value_coef"] * value_loss
        return total, terms.metrics(s, policy_loss, value_loss, entropies, terms.kl(self, s))


register("cacla", CACLAConfig, CACLAAgent,
         "CACLA(+Var): move the mean toward actions with δ > 0 (van Hasselt & Wiering 2007); "
         "Box actions")
