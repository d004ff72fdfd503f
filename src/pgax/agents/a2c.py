"""A2C: synchronous advantage actor-critic over many parallel environments (Mnih et al. 2016).

One gradient step per rollout of n = `rollout_length` steps from each of `num_envs`
environments on

    L(θ, w) = −mean( sg(G_t − v_w(S_t)) ln π_θ(A_t|S_t) ) + c_v ½ mean( (G_t − v_w(S_t))² )
              − c_H mean( H[π_θ(·|S_t)] ),

where G_t is the n-step return bootstrapped at the end of the rollout (λ = 1 over the rollout:
each step looks ahead to the rollout's end, the "n-step" of A3C), and time-limit cuts bootstrap
from v of the true final observation. RMSProp by default, as in the paper; `optimizer="adam"`
is allowed. Lecture 6: "advantage actor-critic" and "many parallel simulators". A2C is PPO with
one epoch, one minibatch and no clipping (Huang et al. 2022), so the maths is in
`actor_critic.py` and this file is A2C's defaults.
"""

from __future__ import annotations

import dataclasses

from pgax.agents.actor_critic import ActorCriticConfig


@dataclasses.dataclass(frozen=True)
class A2CConfig(ActorCriticConfig):
    """A2C defaults for classic control (Stable-Baselines3 zoo-like: 8 envs × 5 steps, RMSProp)."""

    num_envs: int = 8
    rollout_length: int = 5
    epochs: int = 1
    minibatches: int = 1
    surrogate: str = "log_prob"
    clip_eps: float | None = None
    normalize_advantages: bool = False
    learning_rate: float = 7e-4
    anneal_lr: bool = False
    optimizer: str = "rmsprop"
    gae_lambda: float = 1.0
    entropy_coef: float = 0.0
    value_coef: float = 0.5
    max_grad_norm: float | None = 0.5
