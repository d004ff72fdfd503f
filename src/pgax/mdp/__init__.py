"""Exact tabular MDP tools: values, the three objectives and the exact policy gradient.

This is the ground truth every estimator in pgax is tested against.
"""

from pgax.mdp.examples import (
    random_mdp,
    short_corridor,
    short_corridor_policy,
    short_corridor_start_value,
)
from pgax.mdp.sampling import Episodes, sample_episodes
from pgax.mdp.tabular import (
    OBJECTIVE_KINDS,
    ExactPolicyGradient,
    GradientBias,
    TabularMDP,
    check_policy,
    differential_values,
    discounted_state_visitation,
    evaluate,
    expected_rewards,
    gradient_bias,
    objective,
    policy_gradient,
    state_transition_matrix,
    stationary_distribution,
)

__all__ = [
    "OBJECTIVE_KINDS",
    "Episodes",
    "ExactPolicyGradient",
    "GradientBias",
    "TabularMDP",
    "check_policy",
    "differential_values",
    "discounted_state_visitation",
    "evaluate",
    "expected_rewards",
    "gradient_bias",
    "objective",
    "policy_gradient",
    "random_mdp",
    "sample_episodes",
    "short_corridor",
    "short_corridor_policy",
    "short_corridor_start_value",
    "state_transition_matrix",
    "stationary_distribution",
]
