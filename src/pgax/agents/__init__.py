"""Deep agents: one shared actor-critic path (`actor_critic.py`) and one file of defaults each.

    config = pgax.agents.CONFIGS["ppo"](learning_rate=3e-4)
    agent = pgax.agents.ActorCriticAgent(config, action_spec, observation_shape)
"""

from __future__ import annotations

import dataclasses

from pgax.agents.a2c import A2CConfig
from pgax.agents.actor_critic import (
    SWEEPABLE,
    ActorCriticAgent,
    ActorCriticConfig,
    AgentState,
    Batch,
    Hyper,
    Minibatch,
    complete_episode_mask,
    explained_variance,
)
from pgax.agents.cacla import CACLAConfig
from pgax.agents.kl_pg import KLPGConfig
from pgax.agents.ppo import PPOConfig, PPOKLConfig
from pgax.agents.reinforce import ReinforceConfig
from pgax.agents.trpo import TRPOConfig
from pgax.errors import ConfigError

CONFIGS: dict[str, type[ActorCriticConfig]] = {
    "a2c": A2CConfig,
    "cacla": CACLAConfig,
    "kl_pg": KLPGConfig,
    "ppo": PPOConfig,
    "ppo_kl": PPOKLConfig,
    "reinforce": ReinforceConfig,
    "trpo": TRPOConfig,
}


def make_config(algo: str, **overrides) -> ActorCriticConfig:
    """The config of `algo` with `overrides` applied; unknown names raise ConfigError."""
    if algo not in CONFIGS:
        raise ConfigError(
            f"algorithm {algo!r} is not known; choose one of {', '.join(sorted(CONFIGS))}.")
    cls = CONFIGS[algo]
    fields = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise ConfigError(
            f"{algo} has no hyper-parameter {unknown[0]!r}; its hyper-parameters are "
            f"{', '.join(sorted(fields))}.")
    return cls(**overrides)


__all__ = [
    "CONFIGS",
    "SWEEPABLE",
    "A2CConfig",
    "ActorCriticAgent",
    "ActorCriticConfig",
    "AgentState",
    "Batch",
    "CACLAConfig",
    "Hyper",
    "KLPGConfig",
    "Minibatch",
    "PPOConfig",
    "PPOKLConfig",
    "ReinforceConfig",
    "TRPOConfig",
    "complete_episode_mask",
    "explained_variance",
    "make_config",
]
