"""pgax: policy-gradient and actor-critic reinforcement learning on JAX.

Layers (arrows point down only): `pgax.core` holds the lecture's mathematics as small pure
functions; `pgax.mdp` computes exact objectives and exact policy gradients of tabular MDPs,
the ground truth every estimator is tested against; `pgax.envs` holds JAX-native environments
with gymnax's interface and, where one exists, their exact `TabularMDP`; `pgax.nets` holds the
policy and value parameterisations; `pgax.learners` the classic learners (gradient bandit,
REINFORCE, one-step actor-critic, hill climbing, ES); `pgax.agents` the deep agents (PPO, A2C,
REINFORCE with a learned baseline) on one shared actor-critic path; `pgax.runners` the compiled
runner; `pgax.train` the one-call entry point; `pgax.experiments` the lecture's and the
textbook's figures, reproducible by name.
"""

from __future__ import annotations

import importlib
from importlib.metadata import PackageNotFoundError, version
from typing import TYPE_CHECKING

# First: XLA's flags (read when JAX starts its backend) and a deferred import of seaborn,
# which gymnax loads for its Pong renderer only (~0.7 s). Everything else is imported on first
# use, because importing gymnax starts JAX's backend: `pgax.cli` parses its arguments, and may
# choose how many cores XLA gets (pgax._xla.use_cores), before that happens.
from pgax import (
    _lazy,  # noqa: F401
    _xla,  # noqa: F401
    errors,
)
from pgax.errors import CheckpointError, ConfigError, TrainingError

if TYPE_CHECKING:
    from pgax import agents, core, envs, learners, mdp, nets, runners
    from pgax.api import Run, load_agent, train

_SUBMODULES = ("agents", "api", "core", "envs", "experiments", "io", "learners", "mdp", "nets",
               "presets", "runners")
_FROM_API = ("Run", "load_agent", "train")

try:
    __version__ = version("pgax")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0.0.0+unknown"

__all__ = ["CheckpointError", "ConfigError", "Run", "TrainingError", "__version__", "agents",
           "core", "envs", "errors", "learners", "load_agent", "mdp", "nets", "runners",
           "train"]


def __getattr__(name: str):
    if name in _SUBMODULES:
        return importlib.import_module(f"pgax.{name}")
    if name in _FROM_API:
        return getattr(importlib.import_module("pgax.api"), name)
    raise AttributeError(f"module 'pgax' has no attribute {name!r}")


def __dir__():
    return sorted(__all__)
