"""The one list of algorithms: the CLI, `pgax.train`, the docs' tables and the tests read it.

    register("ppo", PPOConfig, PPOAgent, "clipped surrogate (Schulman et al. 2017)")
    config = make_config("ppo", learning_rate=3e-4, hidden_sizes=(32, 32))
    agent = make_agent(config, action_spec, observation_shape)

An algorithm is a config class (a frozen dataclass deriving from `AgentConfig`) and an agent
class (deriving from `ActorCriticAgent`); registering a new pair makes it trainable by
`pgax.train(name, ...)` and `pgax train NAME`, with nothing else to edit.
"""

from __future__ import annotations

import dataclasses

from pgax.agents.base import ActorCriticAgent, AgentConfig
from pgax.errors import ConfigError
from pgax.nets.networks import NetworkConfig

NETWORK_FIELDS = tuple(f.name for f in dataclasses.fields(NetworkConfig))


@dataclasses.dataclass(frozen=True)
class Algorithm:
    name: str
    config: type  # a subclass of AgentConfig
    agent: type  # a subclass of ActorCriticAgent
    summary: str  # one line, for --help and the docs


_ALGORITHMS: dict[str, Algorithm] = {}


def register(name: str, config: type, agent: type, summary: str) -> Algorithm:
    """Make `name` trainable; registering a name again replaces it."""
    if not (isinstance(config, type) and issubclass(config, AgentConfig)
            and dataclasses.is_dataclass(config)):
        raise ConfigError(f"{name}'s config {config!r} must be a dataclass deriving from "
                          "pgax.agents.AgentConfig.")
    if not (isinstance(agent, type) and issubclass(agent, ActorCriticAgent)):
        raise ConfigError(f"{name}'s agent {agent!r} must derive from "
                          "pgax.agents.ActorCriticAgent.")
    algorithm = Algorithm(name, config, agent, summary)
    config.REGISTERED_NAME = name  # what config.name reports
    _ALGORITHMS[name] = algorithm
    return algorithm


def unregister(name: str) -> None:
    """Remove `name` from the registry (a test's or a notebook's own algorithm)."""
    get(name)
    del _ALGORITHMS[name]


def algorithms() -> dict[str, Algorithm]:
    """Every registered algorithm, by name, in the order registered."""
    return dict(_ALGORITHMS)


def get(name: str) -> Algorithm:
    if name not in _ALGORITHMS:
        raise ConfigError(
            f"algorithm {name!r} is not known; choose one of {', '.join(sorted(_ALGORITHMS))}.")
    return _ALGORITHMS[name]


def name_of(config_class: type) -> str:
    for algorithm in _ALGORITHMS.values():
        if algorithm.config is config_class:
            return algorithm.name
    return config_class.__name__


def fields_of(name: str) -> list[str]:
    """Every field `make_config(name, ...)` accepts: the config's and the network's."""
    own = [f.name for f in dataclasses.fields(get(name).config) if f.name != "network"]
    return own + list(NETWORK_FIELDS)


def make_config(name: str, **overrides):
    """The config of `name` with `overrides` applied. The network's fields (torso,
    hidden_sizes, core, ...) may be given flat, or as `network=NetworkConfig(...)`; a field the
    algorithm does not have raises ConfigError naming the algorithm and listing its fields."""
    config_class = get(name).config
    own = {f.name for f in dataclasses.fields(config_class)}
    unknown = sorted(k for k in overrides if k not in own and k not in NETWORK_FIELDS)
    if unknown:
        raise ConfigError(
            f"{name} has no hyper-parameter {unknown[0]!r}; its hyper-parameters are "
            f"{', '.join(sorted(fields_of(name)))}.")
    network = {k: overrides.pop(k) for k in list(overrides) if k in NETWORK_FIELDS}
    if network:
        base = overrides.pop("network", None)
        if base is None:
            base = next(f for f in dataclasses.fields(config_class)
                        if f.name == "network").default_factory()
        elif isinstance(base, dict):
            base = NetworkConfig(**base)
        overrides["network"] = dataclasses.replace(base, **network)
    return config_class(**overrides)


def with_overrides(config, **overrides):
    """`config` with `overrides` (its own fields or its network's, flat), checked as
    `make_config` checks them."""
    values = {f.name: getattr(config, f.name) for f in dataclasses.fields(config)}
    return make_config(name_of(type(config)), **dict(values, **overrides))


def config_from_dict(name: str, values: dict):
    """A config back from `dataclasses.asdict(config)` (as results and checkpoints store it);
    JSON lists become tuples."""
    def tuples(d):
        return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}

    values = tuples(values)
    if isinstance(values.get("network"), dict):
        values["network"] = NetworkConfig(**tuples(values["network"]))
    return make_config(name, **values)


def make_agent(config, action_spec, observation_shape):
    """The agent of a config (or of an algorithm's name, with its defaults)."""
    if isinstance(config, str):
        config = make_config(config)
    algorithm = get(name_of(type(config)))
    network = getattr(config, "network", None)
    if network is not None and network.action_bounds == "tanh" and \
            action_spec.kind != "continuous":
        raise ConfigError(f"action_bounds is 'tanh', which squashes a Gaussian into a Box, "
                          f"but these actions are {action_spec.kind.replace('_', '-')}, where "
                          "it would do nothing; leave action_bounds at 'clip' (the default).")
    return algorithm.agent(config, action_spec, tuple(observation_shape))
