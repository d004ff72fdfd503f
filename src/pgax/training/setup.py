"""From (algorithm, environment, config) to a runner the trainer can drive, with the checks
every runner makes before it builds an agent."""

from __future__ import annotations

import functools

from pgax import env_ids
from pgax.errors import ConfigError
from pgax.runners.build import host_runner_on, make_runner


def check_counts(**counts) -> None:
    for name, value in counts.items():
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ConfigError(f"{name} is {value!r}; it must be an integer >= 1.")


def check_sweep(sweep, config) -> dict[str, list[float]]:
    """`sweep` as {field: [values]}: fields the config's algorithm can vary between vmapped
    runs, equal-length lists (zipped, not crossed)."""
    sweep = dict(sweep or {})
    allowed = type(config).SWEEPABLE
    for name, values in sweep.items():
        if name not in allowed:
            raise ConfigError(
                f"sweep names {name!r}; the hyper-parameters of {config.name} that can be "
                f"swept in one compiled run are {', '.join(allowed)}.")
        if not list(values):
            raise ConfigError(f"sweep gives no values for {name!r}; give at least one.")
    if len({len(v) for v in sweep.values()}) > 1:
        raise ConfigError("sweep lists have different lengths; give the same number of values "
                          "for every swept hyper-parameter (they are zipped, not crossed).")
    from pgax.agents import with_overrides

    for name, values in sweep.items():
        for index, value in enumerate(values):
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ConfigError(f"sweep value {index} of {name!r} is {value!r}; swept values "
                                  "must be numbers.")
            try:  # each value checked exactly as the same override would be
                with_overrides(config, **{name: float(value)})
            except ConfigError as error:
                raise ConfigError(f"sweep value {index} of {name!r} is refused: {error}") \
                    from error
    return {k: [float(v) for v in vs] for k, vs in sweep.items()}


def distributed_runner(env, config, schedule, *, seeds, seed, sweep, eval_episodes, greedy_eval,
                       initial_params, reference_params, actors, address):
    """Ray actors and a learner (pgax.runners.distributed), after the checks of its options."""
    if not type(config).DISTRIBUTED:
        from pgax.agents import algorithms

        able = [a.name for a in algorithms().values() if a.config.DISTRIBUTED]
        raise ConfigError(f"actors= runs an algorithm's actors and learner on Ray; {config.name} "
                          f"has none; use one of {', '.join(able)}.")
    actors = 2 if actors is None else actors
    check_counts(actors=actors)
    if seeds != 1 or sweep or initial_params is not None or reference_params is not None:
        raise ConfigError("with actors, a run is one learner: seeds must be 1, and sweep, "
                          "initial_params and reference_params are not taken.")
    from pgax.runners.distributed import DistributedTraining, require_ray

    require_ray()
    return DistributedTraining(env, config, schedule, seed, eval_episodes, greedy_eval, actors,
                               address)


def host_env_name(env) -> str:
    """The environment as a checkpoint's identity names it: the id, or the factory's module
    and qualified name (a lambda is '<lambda>', so two lambdas are not told apart)."""
    if isinstance(env, str):
        return env
    factory = env.func if isinstance(env, functools.partial) else env
    module = getattr(factory, "__module__", None) or type(factory).__module__
    name = getattr(factory, "__qualname__", None) or type(factory).__qualname__
    return f"{module}.{name}"


def training_runner(env, config, schedule, *, seeds: int, seed: int, sweep: dict,
                    eval_episodes: int, greedy_eval: bool, initial_params=None,
                    reference_params=None, vectorization: str = "serial", actors=None,
                    address=None):
    """The runner for `env`: compiled for pgax and gymnax ids and (env, params) pairs, host
    for Gymnasium and envpool ids and environment factories (pgax.env_ids.parse); with
    `actors`, the distributed runner (Ray actors and a learner, algorithms that have one)."""
    if actors is not None or address is not None:
        return distributed_runner(env, config, schedule, seeds=seeds, seed=seed, sweep=sweep,
                                  eval_episodes=eval_episodes, greedy_eval=greedy_eval,
                                  initial_params=initial_params,
                                  reference_params=reference_params, actors=actors,
                                  address=address)
    if not env_ids.parse(env).on_host:
        from pgax.runners.compiled import CompiledTraining

        runner, name = make_runner(env, config)
        return CompiledTraining(runner, name, schedule, seeds, seed, sweep, eval_episodes,
                                greedy_eval, initial_params, reference_params)
    if sweep or initial_params is not None or reference_params is not None:
        raise ConfigError(
            "sweep, initial_params and reference_params need the compiled runner; "
            f"{env!r} is stepped on the host, one run at a time.")
    from pgax.envs.host import make_host
    from pgax.runners.host_training import HostTraining
    from pgax.runners.protocol import check_rollouts_fit

    check_rollouts_fit(seeds, config, None)

    def env_factory(count, env_seed, vectorization):
        return make_host(env, config.num_envs if count is None else count, seed=env_seed,
                         vectorization=vectorization)

    return HostTraining(functools.partial(host_runner_on, config), env_factory, schedule,
                        seeds, seed, eval_episodes, greedy_eval, vectorization)
