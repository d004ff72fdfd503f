"""Policy gradient with a KL penalty toward a fixed, known-safe reference policy.

    L(θ) = −mean( sg(Â_t) ln π_θ(A_t|S_t) ) + β · mean( KL(π_ref(·|S_t) ‖ π_θ(·|S_t)) ),

the lecture's "regularise towards a policy we trust" (a safe controller): the learner may
improve on π_ref but pays for every step away from it, measured on the states it visits. β
is fixed (`kl_coef`), or adapted towards a target divergence (`kl_target`, PPO's rule:
halve below d/1.5, double above 1.5·d). `kl_reference="old"` penalises the step from π_old
instead. Pass the reference as `pgax.train(..., reference_params=params)`; training starts
from it unless `initial_params` says otherwise. Lecture 6, "careful updates"; Schulman et
al. (2017) §4 for the adaptive coefficient.
"""

from __future__ import annotations

import dataclasses

from pgax.agents.actor_critic import ActorCriticConfig


@dataclasses.dataclass(frozen=True)
class KLPGConfig(ActorCriticConfig):
    """A2C-style policy gradient (GAE advantages) with a KL penalty toward a fixed policy."""

    surrogate: str = "log_prob"
    clip_eps: float | None = None
    kl_reference: str = "fixed"
    kl_coef: float = 1.0
    num_envs: int = 8
    rollout_length: int = 128
    epochs: int = 1
    minibatches: int = 1
    learning_rate: float = 1e-3
    anneal_lr: bool = True
