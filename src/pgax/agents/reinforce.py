"""REINFORCE with a learned baseline, on the deep actor-critic path (Williams 1992).

    θ ← θ + α mean_t( (G_t − v_w(S_t)) ∇ ln π_θ(A_t|S_t) ),   w ← w − β ∇ ½ (G_t − v_w(S_t))²,

with G_t the Monte-Carlo return of the rest of the episode. Only steps whose episode ends
inside the rollout enter the update (so every G_t is a full return); a time-limit cut is not a
terminal state, so there G_t bootstraps from v of the true final observation (the one place a
value estimate enters the target). The baseline changes the variance, not the expectation
(Sutton & Barto §13.4; Lecture 6); `value_coef = 0` leaves v at its initial value, which is
REINFORCE with a (near-)zero baseline.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

from pgax.agents import terms
from pgax.agents.base import ActorCriticAgent, RecurrentAgentConfig, check_entropy, gae_advantages
from pgax.agents.registry import register


@dataclasses.dataclass(frozen=True)
class ReinforceConfig(RecurrentAgentConfig):
    """Monte-Carlo returns minus a learned baseline, one gradient step per batch of episodes."""

    num_envs: int = 4
    rollout_length: int = 500
    """steps per environment in each rollout; must cover the episode limit (CartPole-v1,
    Acrobot-v1: 500) so that every episode can end inside one; left unset, pgax.train raises
    it to a longer limit (pgax.presets.whole_episode_rollouts)"""
    epochs: int = 1
    minibatches: int = 1
    learning_rate: float = 5e-3
    normalize_advantages: bool = True
    """standardise G_t − v(S_t) over the batch"""
    entropy_coef: float = 0.0
    """weight c_H of the entropy bonus"""

    SWEEPABLE: ClassVar[tuple[str, ...]] = ("learning_rate", "gamma", "entropy_coef",
                                            "value_coef")
    EPISODIC: ClassVar[bool] = True  # rollouts must hold whole episodes

    def check(self):
        super().check()
        check_entropy(self)


@dataclasses.dataclass(frozen=True)
class ReinforceAgent(ActorCriticAgent):
    config: ReinforceConfig

    def advantages(self, state, batch):
        """G_t − v(S_t) with G_t the whole Monte-Carlo return (λ = 1), on complete episodes."""
        return gae_advantages(self, state, batch, 1.0, complete_episodes=True)

    def loss_terms(self, outputs, values, state, minibatch, params):
        return terms.policy_gradient_objective(self, outputs, values, state, minibatch,
                                               self.config.normalize_advantages)


register("reinforce", ReinforceConfig, ReinforceAgent,
         "REINFORCE: Monte-Carlo returns with a learned baseline (Williams 1992)")
