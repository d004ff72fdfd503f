"""REINFORCE with a learned baseline, on the deep actor-critic path (Williams 1992).

    θ ← θ + α mean_t( (G_t − v_w(S_t)) ∇ ln π_θ(A_t|S_t) ),   w ← w − β ∇ ½ (G_t − v_w(S_t))²,

with G_t the Monte-Carlo return of the rest of the episode. Only steps whose episode ends
inside the rollout enter the update (so every G_t is a full return); a time-limit cut is not a
terminal state, so there G_t bootstraps from v of the true final observation (the one place a
value estimate enters the target). The baseline changes the variance, not the expectation
(Sutton & Barto §13.4; Lecture 6); `value_coef = 0` leaves v at its initial value, which is
REINFORCE with a (near-)zero baseline. The maths is in `actor_critic.py`: REINFORCE is λ = 1
with no bootstrapping at the rollout end.
"""

from __future__ import annotations

import dataclasses

from pgax.agents.actor_critic import ActorCriticConfig


@dataclasses.dataclass(frozen=True)
class ReinforceConfig(ActorCriticConfig):
    """Monte-Carlo returns minus a learned baseline, one gradient step per batch of episodes."""

    returns: str = "monte_carlo"
    surrogate: str = "log_prob"
    clip_eps: float | None = None
    num_envs: int = 4
    rollout_length: int = 500  # must cover the episode limit (CartPole-v1, Acrobot-v1: 500)
    epochs: int = 1
    minibatches: int = 1
    normalize_advantages: bool = True
    learning_rate: float = 5e-3
    anneal_lr: bool = True
    gae_lambda: float = 1.0
    entropy_coef: float = 0.0
