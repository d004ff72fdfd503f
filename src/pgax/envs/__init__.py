"""JAX-native environments with gymnax's interface and, where one exists, an exact model.

    env, params = pgax.envs.make("ShortCorridor")
    obs, state = env.reset(key, params)
    obs, state, reward, terminated, truncated, info = env.step(key, state, action, params)
    model = env.tabular_mdp(params)          # a pgax.mdp.TabularMDP
"""

from __future__ import annotations

from collections.abc import Callable

from pgax.envs.bandits import (
    ContextualBandit,
    ContextualBanditParams,
    ContinuousBandit,
    ContinuousBanditParams,
    GaussianBandit,
    GaussianBanditParams,
    testbed_params,
)
from pgax.envs.base import TabularEnvironment
from pgax.envs.corridor import ShortCorridor
from pgax.envs.games import PAYOFF, GameParams, RockPaperScissors, best_response
from pgax.envs.gridworld import AliasedGridworld
from pgax.envs.memory import MemoryChain
from pgax.envs.spec import action_spec, gymnax_ids, make_gymnax, observation_shape
from pgax.errors import ConfigError

REGISTRY: dict[str, Callable[..., object]] = {
    "GaussianBandit": GaussianBandit,
    "ContextualBandit": ContextualBandit,
    "ShortCorridor": ShortCorridor,
    "ShortCorridor-observed": lambda: ShortCorridor(fully_observed=True),
    "AliasedGridworld": AliasedGridworld,
    "AliasedGridworld-observed": lambda: AliasedGridworld(fully_observed=True),
    "RockPaperScissors": RockPaperScissors,
    "RockPaperScissors-exploiter": lambda: RockPaperScissors(opponent="exploiter"),
    "RockPaperScissors-self_play": lambda: RockPaperScissors(opponent="self_play"),
    "ContinuousBandit": ContinuousBandit,
    "MemoryChain": MemoryChain,
}
# pgax.env_ids.PGAX_IDS lists these ids for routing before JAX starts (pgax.env_ids.parse);
# tests/test_env_ids.py keeps the two in step.


def make(name: str, **kwargs):
    """Create an environment by name; returns (env, env.default_params).

    pgax's own environments come first, then every id in gymnax's registry.
    """
    if name in REGISTRY:
        env = REGISTRY[name](**kwargs)
        return env, env.default_params
    if name in gymnax_ids():
        return make_gymnax(name, **kwargs)
    raise ConfigError(
        f"environment {name!r} is not known; choose a pgax environment "
        f"({', '.join(sorted(REGISTRY))}) or a gymnax one ({', '.join(gymnax_ids())})."
    )


__all__ = [
    "PAYOFF",
    "REGISTRY",
    "AliasedGridworld",
    "ContextualBandit",
    "ContextualBanditParams",
    "ContinuousBandit",
    "ContinuousBanditParams",
    "GameParams",
    "GaussianBandit",
    "GaussianBanditParams",
    "MemoryChain",
    "RockPaperScissors",
    "ShortCorridor",
    "TabularEnvironment",
    "action_spec",
    "best_response",
    "gymnax_ids",
    "make",
    "observation_shape",
    "testbed_params",
]
