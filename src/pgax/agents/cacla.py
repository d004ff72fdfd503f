"""CACLA and CACLA+Var: continuous actor-critic learning automata (van Hasselt & Wiering 2007).

A TD(0) critic, δ_t = R_{t+1} + γ v(S_{t+1}) − v(S_t), and an actor Ac(s) (the Gaussian's
mean) that moves towards the action taken only when it did better than expected:

    if δ_t > 0:  θ ← θ + α (A_t − Ac(S_t)) ∇_θ Ac(S_t);   no actor update when δ_t ≤ 0.

Exploration is Gaussian around Ac(s) with a fixed σ. CACLA+Var (`cacla_variance=True`)
tracks var ← (1 − β) var + β δ² and repeats the actor update ⌈δ_t/√var⌉ times. Because only
the sign of δ gates the plain update, CACLA is unchanged by a positive rescaling of the
rewards once the critic has rescaled. Lecture 6, "continuous actions"; REFERENCES.md §2.
The maths is on the shared path (`surrogate="cacla"` in actor_critic.py); this file holds
its defaults. Box action spaces only.
"""

from __future__ import annotations

import dataclasses

from pgax.agents.actor_critic import ActorCriticConfig


@dataclasses.dataclass(frozen=True)
class CACLAConfig(ActorCriticConfig):
    """CACLA with TD(0) errors (λ = 0); δ is computed once per rollout and gates 4 epochs of
    4 minibatch steps. With one step per batch (the online algorithm's count) it did not
    learn Pendulum-v1 in 500k steps; with these it reached −169 / −135 (BENCHMARKS.md)."""

    surrogate: str = "cacla"
    clip_eps: float | None = None
    normalize_advantages: bool = False
    gae_lambda: float = 0.0
    epochs: int = 4
    minibatches: int = 4
    num_envs: int = 32
    rollout_length: int = 32
    learning_rate: float = 1e-3
    anneal_lr: bool = False
    entropy_coef: float = 0.0
    std: str = "fixed"
    initial_log_std: float = 0.0  # σ = 1 (Pendulum's torque lies in [−2, 2])
