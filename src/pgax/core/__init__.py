"""The lecture's mathematics as small pure functions: time-major, jittable, vmappable."""

from pgax.core import distributions, losses, off_policy, returns
from pgax.core.distributions import (
    diag_gaussian,
    gaussian_score,
    kl_divergence,
    softmax_policy,
    softmax_score,
    tanh_squashed_gaussian,
)
from pgax.core.losses import (
    entropy_loss,
    kl_penalty,
    policy_gradient_loss,
    ppo_clip_loss,
    td_value_loss,
)
from pgax.core.off_policy import (
    VTraceOutput,
    importance_ratios,
    importance_sampled_n_step_returns,
    vtrace,
)
from pgax.core.returns import (
    discounted_returns,
    gae,
    lambda_returns,
    n_step_returns,
    td_errors,
)

__all__ = [
    "VTraceOutput",
    "diag_gaussian",
    "discounted_returns",
    "distributions",
    "entropy_loss",
    "gae",
    "gaussian_score",
    "importance_ratios",
    "importance_sampled_n_step_returns",
    "kl_divergence",
    "kl_penalty",
    "lambda_returns",
    "losses",
    "n_step_returns",
    "off_policy",
    "policy_gradient_loss",
    "ppo_clip_loss",
    "returns",
    "softmax_policy",
    "softmax_score",
    "tanh_squashed_gaussian",
    "td_errors",
    "td_value_loss",
    "vtrace",
]
