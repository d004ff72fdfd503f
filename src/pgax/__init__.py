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

Importing pgax changes nothing global, and its submodules load on first use.
`pgax.process.configure()` (also `pgax.configure_process`) applies pgax's tuned XLA flags,
core choice, compilation cache and deferred imports, when a program asks for them.
"""

from __future__ import annotations

import importlib
from importlib.metadata import PackageNotFoundError, version
from typing import TYPE_CHECKING

# Everything but the errors is imported on first use (PEP 562): importing gymnax starts JAX's
# backend, and a program may first choose XLA's flags and cores (pgax.process.configure).
from pgax import errors
from pgax.errors import CheckpointError, ConfigError, TrainingError

if TYPE_CHECKING:
    from pgax import agents, core, env_ids, envs, learners, mdp, nets, process, runners
    from pgax.api import Run, load_agent, train
    from pgax.process import configure as configure_process
    from pgax.tuning import tune

_SUBMODULES = ("agents", "api", "core", "env_ids", "envs", "experiments", "export", "io",
               "learners", "mdp", "nets", "presets", "process", "runners", "training", "tuning")
_FROM_API = ("Run", "evaluate", "load_agent", "train")

try:
    __version__ = version("pgax")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0.0.0+unknown"

__all__ = ["CheckpointError", "ConfigError", "Run", "TrainingError", "__version__", "agents",
           "configure_process", "core", "env_ids", "envs", "errors", "evaluate", "learners",
           "load_agent", "mdp", "nets", "process", "runners", "train", "tune"]


def __getattr__(name: str):
    if name in _SUBMODULES:
        return importlib.import_module(f"pgax.{name}")
    if name in _FROM_API:
        return getattr(importlib.import_module("pgax.api"), name)
    if name == "tune":
        return importlib.import_module("pgax.tuning").tune
    if name == "configure_process":
        return importlib.import_module("pgax.process").configure
    raise AttributeError(f"module 'pgax' has no attribute {name!r}")


def __dir__():
    return sorted(__all__)
