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
    """PPO with the clip objective. Defaults: PureJaxRL's CartPole settings with 16 envs and
    a larger step size (1e-3, annealed), which solved CartPole-v1 in 300k steps for 3 of 3
    seeds where 2.5e-4 reached 468-489 (BENCHMARKS.md)."""

    learning_rate: float = 1e-3
    surrogate: str = "ratio"
    clip_eps: float | None = 0.2
    epochs: int = 4
    minibatches: int = 4
    normalize_advantages: bool = True
