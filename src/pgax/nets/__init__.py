"""Parameterised policies and value functions that every pgax learner accepts."""

from pgax.nets.policies import (
    ActionFeatureSoftmax,
    GaussianPolicy,
    LinearSoftmax,
    MLPSoftmax,
    Policy,
    TabularSoftmax,
    action_probabilities,
    argmax_index,
    binary_index,
    log_prob,
    score,
)
from pgax.nets.values import LinearValue, MLPValue, TabularValue

__all__ = [
    "ActionFeatureSoftmax",
    "GaussianPolicy",
    "LinearSoftmax",
    "LinearValue",
    "MLPSoftmax",
    "MLPValue",
    "Policy",
    "TabularSoftmax",
    "TabularValue",
    "action_probabilities",
    "argmax_index",
    "binary_index",
    "log_prob",
    "score",
]
