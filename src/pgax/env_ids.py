"""Where an environment id goes, decided without importing gymnax or JAX.

    pgax.env_ids.parse("CartPole-v1")        # EnvId(source='gymnax', name='CartPole-v1')
    pgax.env_ids.parse("envpool:Hopper-v5")  # EnvId(source='envpool', name='Hopper-v5')
    pgax.env_ids.parse("HalfCheetah-v5").on_host   # True: stepped in Python

Importing gymnax starts JAX's backend, and a program may want to choose XLA's flags and
cores after reading the id but before that (`pgax.process.configure`), so the ids of pgax's
own environments and gymnax's built-in ones are listed here as data. Tests check that
PGAX_IDS equals `pgax.envs.REGISTRY` and GYMNAX_IDS the installed gymnax's
`registered_envs`.
"""

from __future__ import annotations

import dataclasses
import sys
from typing import Literal

from pgax.errors import ConfigError

__all__ = ["GYMNAX_IDS", "PGAX_IDS", "EnvId", "parse"]

PGAX_IDS = ("GaussianBandit", "ContextualBandit", "ShortCorridor", "ShortCorridor-observed",
            "AliasedGridworld", "AliasedGridworld-observed", "RockPaperScissors",
            "RockPaperScissors-exploiter", "RockPaperScissors-self_play", "ContinuousBandit",
            "MemoryChain")

# gymnax 1.x's built-in environments (gymnax/registration.py, `_BUILTIN_ENV_IDS`).
GYMNAX_IDS = ("CartPole-v1", "Pendulum-v1", "Acrobot-v1", "MountainCar-v0",
              "MountainCarContinuous-v0", "Snake-misc", "Asterix-MinAtar", "Breakout-MinAtar",
              "Freeway-MinAtar", "Seaquest-MinAtar", "SpaceInvaders-MinAtar", "Catch-bsuite",
              "DeepSea-bsuite", "MemoryChain-bsuite", "UmbrellaChain-bsuite",
              "DiscountingChain-bsuite", "MNISTBandit-bsuite", "SimpleBandit-bsuite",
              "FourRooms-misc", "MetaMaze-misc", "PointRobot-misc", "BernoulliBandit-misc",
              "GaussianBandit-misc", "Reacher-misc", "Swimmer-misc", "Pong-misc",
              "FrozenLake-misc")

# The time limit of each compiled id (its default params' max_steps_in_episode), read before
# gymnax is imported or JAX starts: pgax.presets sizes whole-episode rollouts from it while the
# command line is parsed. tests/test_env_ids.py keeps it in step with the environments.
EPISODE_LIMITS = {
    "GaussianBandit": 1, "ContextualBandit": 1, "ShortCorridor": 1000,
    "ShortCorridor-observed": 1000, "AliasedGridworld": 100, "AliasedGridworld-observed": 100,
    "RockPaperScissors": 1000, "RockPaperScissors-exploiter": 1000,
    "RockPaperScissors-self_play": 1000, "ContinuousBandit": 1, "MemoryChain": 10,
    "CartPole-v1": 500, "Pendulum-v1": 200, "Acrobot-v1": 500, "MountainCar-v0": 200,
    "MountainCarContinuous-v0": 999, "Snake-misc": 1000, "Asterix-MinAtar": 1000,
    "Breakout-MinAtar": 1000, "Freeway-MinAtar": 2500, "Seaquest-MinAtar": 1000,
    "SpaceInvaders-MinAtar": 1000, "Catch-bsuite": 1000, "DeepSea-bsuite": 8,
    "MemoryChain-bsuite": 1000, "UmbrellaChain-bsuite": 100, "DiscountingChain-bsuite": 100,
    "MNISTBandit-bsuite": 1, "SimpleBandit-bsuite": 100, "FourRooms-misc": 500,
    "MetaMaze-misc": 200, "PointRobot-misc": 100, "BernoulliBandit-misc": 100,
    "GaussianBandit-misc": 100, "Reacher-misc": 100, "Swimmer-misc": 500, "Pong-misc": 1000,
    "FrozenLake-misc": 100,
}

Source = Literal["pgax", "gymnax", "gymnasium", "envpool", "factory", "pair"]
_ON_HOST = frozenset({"gymnasium", "envpool", "factory"})


@dataclasses.dataclass(frozen=True)
class EnvId:
    """Where an environment comes from, and its name there.

    source: "pgax" (pgax.envs.REGISTRY), "gymnax" (gymnax's registry), "gymnasium" (a
    Gymnasium id, stepped by Gymnasium), "envpool" (an "envpool:" id), "factory" (a
    function returning a gymnasium.Env),
    "pair" (an (env, params) pair of a JAX environment). name: the id without its prefix, the
    factory's name, or the environment's `name` (else its class's name). prefixed: the id
    named its source ("envpool:X", "gymnasium:X"); a bare Gymnasium id runs on Gymnasium.
    """

    source: Source
    name: str
    prefixed: bool = False

    @property
    def on_host(self) -> bool:
        """True when the environment is stepped in Python (host runner), False when compiled."""
        return self.source in _ON_HOST


def parse(env) -> EnvId:
    """The one rule that routes an environment (an id, a factory or an (env, params) pair).

    "envpool:X" → envpool X; "gymnasium:X" → gymnasium X (even where gymnax has X); one of
    PGAX_IDS → pgax; one of gymnax's ids → gymnax; any other string → gymnasium; a callable
    → factory; a tuple (env, params) → pair. gymnax's ids are GYMNAX_IDS, and, where gymnax
    is imported already, also those registered with `gymnax.register`.
    """
    if isinstance(env, tuple):
        if len(env) != 2:
            raise ConfigError(f"an environment given as a tuple must be (env, params); got "
                              f"{len(env)} items.")
        name = getattr(env[0], "name", None)  # gymnax's environments name themselves
        return EnvId("pair", name if isinstance(name, str) else type(env[0]).__name__)
    if isinstance(env, str):
        for prefix in ("envpool", "gymnasium"):
            if env.startswith(prefix + ":"):
                name = env.split(":", 1)[1]
                if not name:
                    raise ConfigError(f"environment id {env!r} names no environment after "
                                      f"'{prefix}:'.")
                return EnvId(prefix, name, prefixed=True)
        if env in PGAX_IDS:
            return EnvId("pgax", env)
        if env in GYMNAX_IDS or env in _registered_gymnax_ids():
            return EnvId("gymnax", env)
        return EnvId("gymnasium", env)
    if callable(env):
        return EnvId("factory", getattr(env, "__name__", None) or type(env).__name__)
    raise ConfigError(f"environment is {env!r}; give an id (a string), a function returning a "
                      "gymnasium.Env, or an (env, params) pair of a JAX environment.")


def _registered_gymnax_ids() -> tuple[str, ...]:
    """gymnax's live registry when gymnax is imported already (never imports it)."""
    gymnax = sys.modules.get("gymnax")
    registered = getattr(gymnax, "__dict__", {}).get("registered_envs")
    return tuple(registered) if isinstance(registered, list | tuple) else ()


def is_envpool_atari(task: str) -> bool:
    """Whether envpool's task `task` ("Pong-v5", ...) is one of its Atari games (False when
    envpool is not installed)."""
    try:
        from envpool.registration import registry
    except ImportError:
        return False
    entry = registry.specs.get(task)
    return bool(entry) and entry[0] == "envpool.atari"
