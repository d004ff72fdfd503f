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

from importlib.metadata import PackageNotFoundError, version

# First: XLA's flags (read when JAX starts its backend) and a deferred import of seaborn,
# which gymnax loads for its Pong renderer only (~0.7 s).
from pgax import (
    _lazy,  # noqa: F401
    _xla,  # noqa: F401
    agents,
    core,
    envs,
    errors,
    learners,
    mdp,
    nets,
    runners,
)
from pgax.api import Run, load_agent, train
from pgax.errors import CheckpointError, ConfigError, TrainingError

try:
    __version__ = version("pgax")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0.0.0+unknown"

__all__ = ["CheckpointError", "ConfigError", "Run", "TrainingError", "__version__", "agents",
           "core", "envs", "errors", "learners", "load_agent", "mdp", "nets", "runners",
           "train"]
