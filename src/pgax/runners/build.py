"""Building an agent and a compiled runner for an environment, with the checks every runner
makes first (the distributed runner's actors build theirs the same way)."""

from __future__ import annotations

import dataclasses
import math

from pgax import env_ids
from pgax.agents import make_agent
from pgax.errors import ConfigError


def with_bounds(config, spec):
    """The action spec as the agent uses it: a Box squashed by tanh if the network says so."""
    if config.network.action_bounds == "tanh" and not spec.discrete:
        return dataclasses.replace(spec, bounds="tanh")
    return spec


def check_agent_fits(config, spec, shape, name: str, episode_limit) -> None:
    """The checks every runner makes before building an agent for an environment."""
    network, algo = config.network, config.name
    if network.action_bounds == "tanh" and not spec.discrete:
        if not all(math.isfinite(b) for b in spec.low + spec.high):
            raise ConfigError(
                f"action_bounds='tanh' maps actions into a bounded box; {name}'s action space "
                f"has bounds {spec.low}..{spec.high}; use action_bounds='clip'.")
    if network.torso != "mlp" and len(shape) != 3:
        raise ConfigError(
            f"torso is {network.torso!r}, which needs image observations [H, W, C]; {name} "
            f"observes shape {shape}; use torso='mlp'.")
    if spec.kind not in type(config).ACTIONS:
        from pgax.agents import algorithms

        kinds = {"discrete": "Discrete", "multi_discrete": "MultiDiscrete", "continuous": "Box"}
        able = [a.name for a in algorithms().values() if spec.kind in a.config.ACTIONS]
        raise ConfigError(
            f"{algo} handles {', '.join(kinds[k] for k in type(config).ACTIONS)} action spaces; "
            f"{name} has a {kinds[spec.kind]} action space. Use another environment, or one "
            f"of {', '.join(able)}.")
    if (type(config).EPISODIC and episode_limit is not None
            and config.rollout_length < episode_limit):
        raise ConfigError(
            f"rollout_length is {config.rollout_length} with Monte-Carlo returns, but {name}'s "
            f"episodes last up to {episode_limit} steps; set rollout_length >= {episode_limit} "
            "so that every episode can end inside a rollout.")


def make_runner(env, config):
    """(CompiledRunner, env name) for a JAX environment: an id, or an (env, params) pair."""
    from pgax import envs
    from pgax.runners.compiled import CompiledRunner

    parsed = env_ids.parse(env)
    if parsed.on_host:
        raise ConfigError(f"{env!r} is stepped on the host; a compiled runner needs a pgax or "
                          "gymnax id, or an (env, params) pair.")
    environment, env_params = envs.make(env) if isinstance(env, str) else env
    spec = with_bounds(config, envs.action_spec(environment, env_params))
    shape = envs.observation_shape(environment, env_params)
    check_agent_fits(config, spec, shape, parsed.name,
                     getattr(env_params, "max_steps_in_episode", None))
    return CompiledRunner(make_agent(config, spec, shape), environment, env_params), parsed.name


def host_runner_on(config, envs):
    """A HostRunner for `config`'s agent on host environments `envs` (a HostVectorEnv)."""
    from pgax.envs.host import action_spec_of
    from pgax.runners.host import HostRunner

    spec = with_bounds(config, action_spec_of(envs.action_space, envs.name))
    check_agent_fits(config, spec, envs.observation_shape, envs.name, envs.max_episode_steps)
    return HostRunner(make_agent(config, spec, envs.observation_shape), envs)


def make_host_runner(env, config, count: int | None = None, seed: int = 0,
                     vectorization: str = "serial"):
    """A HostRunner on `count` (default `config.num_envs`) new host environments of `env`."""
    from pgax.envs.host import make_host

    envs = make_host(env, config.num_envs if count is None else count, seed=seed,
                     vectorization=vectorization)
    try:
        return host_runner_on(config, envs)
    except BaseException:
        envs.close()
        raise
