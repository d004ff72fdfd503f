"""PPO: a clipped surrogate, epochs over shuffled minibatches (Schulman et al. 2017).

Source: arXiv 1707.06347.

    L^CLIP(θ) = −E_t[ min( r_t(θ) Â_t, clip(r_t(θ), 1 − ε, 1 + ε) Â_t ) ],
    r_t(θ) = π_θ(A_t|S_t) / π_θ_old(A_t|S_t),   Â_t = GAE(γ, λ)   (eq. 7 and eq. 11),

plus c_v times the (optionally clipped) value loss minus c_H times the entropy (eq. 9), with
advantage normalisation per minibatch, global gradient-norm clipping and a linearly annealed
Adam step size (the implementation details of Huang et al. 2022). The lecture's reading: PPO
is a cheap way to keep each policy update careful, so the data the new policy gathers stay
like the data it was fitted on. The maths lives in `actor_critic.py`; this file is PPO's
defaults.
"""

from __future__ import annotations

import dataclasses

from pgax.agents.actor_critic import ActorCriticConfig


@dataclasses.dataclass(frozen=True)
class PPOConfig(ActorCriticConfig):
    """PPO with the clip objective. Defaults: PureJaxRL's CartPole settings (128 steps,
    4 epochs × 4 minibatches, clip 0.2, entropy 0.01) with 8 envs and a step size of 1e-3,
    annealed: greedy return 500 on CartPole-v1 after 300k steps in 9 of 9 seeds, where 16
    envs at 2.5e-4 ended at 468-489 and 16 envs at 1e-3 failed 2 of 9 (BENCHMARKS.md)."""

    num_envs: int = 8
    learning_rate: float = 1e-3
    surrogate: str = "ratio"
    clip_eps: float | None = 0.2
    epochs: int = 4
    minibatches: int = 4
    normalize_advantages: bool = True


@dataclasses.dataclass(frozen=True)
class PPOKLConfig(PPOConfig):
    """PPO's adaptive-KL-penalty variant (Schulman et al. 2017, §4, eq. 8):

        L^KLPEN(θ) = −E_t[ r_t(θ) Â_t − β KL(π_old(·|S_t) ‖ π_θ(·|S_t)) ],

    no clipping; after each update d = E_t[KL(π_old‖π_θ)] over the whole batch, and
    β ← β/2 if d < d_targ/1.5, β ← 2β if d > 1.5·d_targ (β₀ = 1, d_targ = 0.01 as in the paper).
    """

    clip_eps: float | None = None
    kl_coef: float = 1.0
    kl_target: float | None = 0.01
