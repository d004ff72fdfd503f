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
}


def make(name: str, **kwargs):
    """Create a pgax environment by name; returns (env, env.default_params)."""
    if name not in REGISTRY:
        raise ConfigError(
            f"environment {name!r} is not a pgax environment; choose one of "
            f"{', '.join(sorted(REGISTRY))}."
        )
    env = REGISTRY[name](**kwargs)
    return env, env.default_params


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
    "RockPaperScissors",
    "ShortCorridor",
    "TabularEnvironment",
    "best_response",
    "make",
    "testbed_params",
]
