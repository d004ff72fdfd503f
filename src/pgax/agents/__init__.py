"""Deep agents: one module per algorithm, each registered in `pgax.agents.registry`.

    config = pgax.agents.make_config("ppo", learning_rate=3e-4)
    agent = pgax.agents.make_agent(config, action_spec, observation_shape)

`algorithms()` lists the registered names in order: ppo, ppo_kl, trpo, kl_pg, a2c, reinforce,
cacla, impala, a3c, and any registered later (`register`). Shared machinery lives in `base` (config
fields, state, the update skeleton), `model` (what the network computes), `sgd` (minibatch
epochs, the optimiser) and `terms` (the pieces of a loss).
"""

from __future__ import annotations

# Importing an algorithm's module registers it: in this order, the order `algorithms()` and
# the CLI list them.
# isort: off
from pgax.agents import ppo, ppo_kl, trpo, kl_pg, a2c, reinforce, cacla, impala, a3c  # noqa: F401
# isort: on

from pgax.agents.a2c import A2CAgent, A2CConfig
from pgax.agents.a3c import A3CAgent, A3CConfig
from pgax.agents.base import (
    ActorCriticAgent,
    AgentConfig,
    AgentState,
    Batch,
    Minibatch,
    complete_episode_mask,
    explained_variance,
)
from pgax.agents.cacla import CACLAAgent, CACLAConfig
from pgax.agents.impala import IMPALAAgent, IMPALAConfig
from pgax.agents.kl_pg import KLPGAgent, KLPGConfig
from pgax.agents.ppo import PPOAgent, PPOConfig
from pgax.agents.ppo_kl import PPOKLAgent, PPOKLConfig
from pgax.agents.registry import (
    Algorithm,
    algorithms,
    config_from_dict,
    fields_of,
    get,
    make_agent,
    make_config,
    register,
    unregister,
    with_overrides,
)
from pgax.agents.reinforce import ReinforceAgent, ReinforceConfig
from pgax.agents.trpo import TRPOAgent, TRPOConfig

__all__ = [
    "A2CAgent", "A2CConfig", "A3CAgent", "A3CConfig", "ActorCriticAgent", "AgentConfig",
    "AgentState", "Algorithm",
    "Batch", "CACLAAgent", "CACLAConfig", "IMPALAAgent", "IMPALAConfig", "KLPGAgent",
    "KLPGConfig", "Minibatch", "PPOAgent",
    "PPOConfig", "PPOKLAgent", "PPOKLConfig", "ReinforceAgent", "ReinforceConfig", "TRPOAgent",
    "TRPOConfig", "algorithms", "complete_episode_mask", "config_from_dict",
    "explained_variance", "fields_of", "get", "make_agent", "make_config", "register",
    "unregister", "with_overrides",
]
