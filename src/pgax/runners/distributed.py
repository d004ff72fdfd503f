"""IMPALA and A3C on Ray: actors act, one learner learns (Espeholt et al. 2018, arXiv
1802.01561; Mnih et al. 2016, arXiv 1602.01783).

    run = pgax.train("impala", "CartPole-v1", 500_000, actors=4)    # an embedded local Ray
    pgax train a3c --env CartPole-v1 --actors 4 [--address auto|HOST:PORT]

Each actor is a Ray actor process with its own batch of environments: a JAX environment
stepped by the compiled runner's rollout (`num_envs` × `rollout_length` steps, one XLA
program), or Gymnasium/envpool environments stepped by the host runner. It acts with the
parameters it last received and returns, with the version of the parameters that produced it,

- for IMPALA (config.DISTRIBUTED == "trajectories"), the trajectory with its behaviour
  log-probabilities; the learner (this process) updates on it with the V-trace learner
  (pgax.agents.impala, compiled), and the lag of each batch, learner updates between the
  parameters that acted and the ones that learn, is logged as `policy_lag`;
- for A3C ("gradients"), the gradient of its n-step actor-critic loss at its copy of the
  parameters (pgax.agents.a3c, compiled on the actor); this process is the parameter server,
  applies each gradient as it arrives, and logs its staleness (`gradient_staleness`).

The learner takes whichever result arrives first (`ray.wait`), puts the new parameters in
Ray's object store once per update, and sends them with that actor's next request.

An actor that dies (its process killed) is restarted by Ray (`max_restarts=-1`) with fresh
environments; the result it was computing is lost, counted in `lost_trajectories` (A3C:
`lost_gradients`), and its request is sent again. The trainer's checkpoints hold the
learner's state; on resume the actors start fresh episodes.

Observation and reward normalisation are refused here: their statistics would live in each
actor apart from the learner's.
"""

from __future__ import annotations

import os
import time
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from pgax import env_ids
from pgax._xla import compiler_options
from pgax.errors import ConfigError
from pgax.runners.protocol import episode_metrics

EXTRA = "pip install 'pgax[distributed]'"


def require_ray():
    """The `ray` module, or a ConfigError naming the extra that installs it."""
    try:
        import ray
    except ImportError as error:
        raise ConfigError(f"distributed training (actors=...) needs Ray; install it with "
                          f"{EXTRA}.") from error
    return ray


class CompiledSource:
    """An actor's JAX environments, stepped by the compiled runner's rollout."""

    def __init__(self, env, config, seed: int):
        from pgax.runners.build import make_runner

        runner, _ = make_runner(env, config)
        self.agent = runner.agent
        self.state = runner.init(jax.random.PRNGKey(seed), 1)
        self._rollout = jax.jit(runner.rollout,
                                compiler_options=compiler_options(config.network))

    def collect(self, params):
        """(agent state acting with `params`, its rollout's Batch, (return sum, episodes,
        length sum) of the episodes that ended in it)."""
        state = self.state._replace(agent=self.state.agent._replace(params=params))
        self.state, batch, tally = self._rollout(state)
        return self.state.agent, batch, tuple(float(x) for x in jax.device_get(tally))

    def close(self) -> None:
        pass


class HostSource:
    """An actor's Gymnasium or envpool environments, stepped by the host runner."""

    def __init__(self, env, config, seed: int):
        from pgax.runners.build import make_host_runner

        self.runner = make_host_runner(env, config, seed=seed)
        self.agent = self.runner.agent
        self.state = self.runner.init(jax.random.PRNGKey(seed), 1)
        self._batch = jax.jit(self.runner.batch,
                              compiler_options=compiler_options(config.network))

    def collect(self, params):
        self.state.agent = self.state.agent._replace(params=params)
        data, finished = self.runner.rollout(self.state)
        _, batch = self._batch(self.state.agent, data)
        tally = (float(sum(r for _, r, _ in finished)), float(len(finished)),
                 float(sum(n for _, _, n in finished)))
        return self.state.agent, batch, tally

    def close(self) -> None:
        self.runner.envs.close()


def experience_source(env, config, seed: int):
    """Where an actor's experience comes from: compiled for JAX environments, else host."""
    on_host = env_ids.parse(env).on_host
    return (HostSource if on_host else CompiledSource)(env, config, seed)


def configure_actor_process(compilation_cache) -> None:
    """pgax's process settings in an actor's own process, before it compiles anything:
    XLA's flags and the learner's choice of compilation cache (a directory, True for this
    machine's default, or False), so that actors started again, or by a later run of the
    same configuration, load their programs instead of compiling them."""
    from pgax import process

    with warnings.catch_warnings():  # a reused worker process may have started JAX already
        warnings.simplefilter("ignore", RuntimeWarning)
        process.configure(compilation_cache=compilation_cache)


class RolloutActor:
    """IMPALA's actor: trajectories of the behaviour policy, with their log-probabilities."""

    def __init__(self, env, config, seed: int, compilation_cache=False):
        configure_actor_process(compilation_cache)
        self.source = experience_source(env, config, seed)

    def work(self, params, version: int):
        """(the trajectory on the host, {}, episode tally, version of `params`)."""
        _, batch, tally = self.source.collect(params)
        return jax.device_get(batch), {}, tally, version

    def pid(self) -> int:
        return os.getpid()

    def node_id(self) -> str:
        """The Ray node this actor runs on."""
        import ray

        return ray.get_runtime_context().get_node_id()


class GradientWorker(RolloutActor):
    """A3C's worker: the gradient of its rollout's loss at its copy of the parameters."""

    def __init__(self, env, config, seed: int, compilation_cache=False):
        super().__init__(env, config, seed, compilation_cache)
        self._gradient = jax.jit(self.source.agent.gradient, compiler_options=compiler_options(
            self.source.agent.config.network))

    def work(self, params, version: int):
        """(flat gradient, the loss's metrics, episode tally, version of `params`)."""
        agent_state, batch, tally = self.source.collect(params)
        grads, metrics = jax.device_get(self._gradient(agent_state, batch))
        return np.asarray(grads), {k: float(v) for k, v in metrics.items()}, tally, version


class DistributedTraining:
    """Ray actors and one learner, as the trainer drives them (runners.protocol)."""

    kind = "distributed"

    def __init__(self, env, config, schedule, seed: int, eval_episodes: int, greedy_eval: bool,
                 actors: int, address: str | None = None):
        ray = require_ray()
        started = time.perf_counter()
        if config.normalize_observations or config.normalize_rewards:
            raise ConfigError("normalize_observations and normalize_rewards are not supported "
                              "with actors: their statistics would live in each actor apart "
                              "from the learner's; set both to False.")
        for lag in ("policy_lag", "staleness"):
            if getattr(config, lag, 0):
                raise ConfigError(f"{lag} simulates asynchrony in a compiled run; with actors "
                                  f"it is real (and logged), so set {lag}=0.")
        self.ray, self.schedule, self.runs, self.greedy_eval = ray, schedule, 1, greedy_eval
        self.sends = config.DISTRIBUTED
        gradients = self.sends == "gradients"
        self.lag_name = "gradient_staleness" if gradients else "policy_lag"
        self.lost_name = "lost_gradients" if gradients else "lost_trajectories"
        self.actors, self.pending, self.eval_envs = [], {}, None
        self.own_ray = not ray.is_initialized()
        cores = os.cpu_count() or 2
        if self.own_ray:
            with warnings.catch_warnings():
                # Ray starts its daemons with subprocess (fork, then exec at once), which
                # JAX's at-fork hook warns about when its threads are running; an exec'd
                # child inherits none of them.
                warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called",
                                        category=RuntimeWarning)
                ray.init(address=address, include_dashboard=False, log_to_driver=False,
                         configure_logging=False, **({} if address else {"num_cpus": cores}))
        try:
            self._open_learner(env, config, seed, eval_episodes)
            key = jax.random.PRNGKey(seed)
            self.agent_state = self.agent.init(jax.random.fold_in(key, 0), schedule.iterations)
            self.key = jax.random.fold_in(key, 1)
            # More actors than cores share them (an actor waits on the learner much of the
            # time); one CPU each would leave the rest unscheduled for ever.
            cpus_per_actor = 1.0 if address else min(1.0, max(cores - 1, 1) / actors)
            worker = GradientWorker if self.sends == "gradients" else RolloutActor
            remote = ray.remote(num_cpus=cpus_per_actor, max_restarts=-1)(worker)
            # The learner's compilation cache: its directory on this machine, each
            # machine's own default on a cluster, none if the learner has none.
            cache = jax.config.jax_compilation_cache_dir
            cache = False if cache is None else (True if address else cache)
            self.actors = [remote.remote(env, config, seed * 1_000 + 1 + index, cache)
                           for index in range(actors)]
        except BaseException:
            self.close()
            raise
        self.version = 0
        self.lost = 0
        self.compile_seconds = time.perf_counter() - started
        self.untimed_seconds = 0.0

    def _open_learner(self, env, config, seed: int, eval_episodes: int) -> None:
        """The learner's agent, its compiled step and its evaluation, on the same kind of
        environment the actors step."""
        if env_ids.parse(env).on_host:
            from pgax.runners.build import make_host_runner

            runner = make_host_runner(env, config, count=eval_episodes, seed=seed * 7_919 + 5)
            self.eval_envs, self.env_name = runner.envs, runner.envs.name

            def evaluate(agent_state, key):
                rng = np.random.default_rng(np.asarray(key).ravel())
                return runner.evaluate(agent_state, runner.envs, greedy=self.greedy_eval,
                                       rng=rng)
        else:
            from pgax.runners.build import make_runner

            runner, self.env_name = make_runner(env, config)
            evaluate = jax.jit(lambda agent_state, key: runner.evaluate(
                agent_state, key, eval_episodes, greedy=self.greedy_eval),
                compiler_options=compiler_options(config.network))
        self.agent, self._evaluate = runner.agent, evaluate
        options = compiler_options(self.agent.config.network)
        if self.sends == "gradients":
            self._learn = jax.jit(lambda state, payload, key: self.agent.apply(state, payload),
                                  compiler_options=options)
        else:
            self._learn = jax.jit(self.agent.update, compiler_options=options)

    # ---- the protocol --------------------------------------------------------------------

    def compile(self) -> None:
        """Start every actor on the first parameters and wait for their first results:
        starting an actor process, its JAX and its compiled rollout take seconds, which are
        compilation, not training. The learner's step compiles on a ready result too."""
        began = time.perf_counter()
        params = self.ray.put(jax.device_get(self.agent_state.params))
        for actor in self.actors:
            self._ask(actor, params)
        ready, _ = self.ray.wait(list(self.pending), num_returns=len(self.pending))
        payload = self.ray.get(ready[0])[0]
        self._learn = self._learn.lower(self.agent_state, payload, self.key).compile()
        self.compile_seconds += time.perf_counter() - began

    def _next_result(self):
        """The first result to arrive. When an actor has died, the result it owed is lost
        (counted once); the actor is probed until Ray has restarted it, then asked again,
        while the other actors' results go on arriving."""
        errors = (self.ray.exceptions.RayActorError, self.ray.exceptions.ActorDiedError,
                  self.ray.exceptions.ActorUnavailableError)
        while True:
            ready, _ = self.ray.wait(list(self.pending), num_returns=1)
            actor, kind = self.pending.pop(ready[0])
            try:
                result = self.ray.get(ready[0])
            except errors:
                if kind == "work":
                    self.lost += 1
                time.sleep(0.05 if kind == "probe" else 0.0)
                self.pending[actor.pid.remote()] = (actor, "probe")
                continue
            if kind == "work":
                return actor, result
            self._ask(actor)  # restarted: back to work with the current parameters

    def _ask(self, actor, params=None) -> None:
        if params is None:
            params = self.ray.put(jax.device_get(self.agent_state.params))
        self.pending[actor.work.remote(params, self.version)] = (actor, "work")

    def train_and_evaluate(self, index: int, report=None):
        schedule = self.schedule
        rows = []
        for offset in range(schedule.chunk):
            actor, (payload, actor_metrics, tally, version) = self._next_result()
            update_key = jax.random.fold_in(self.key, index * schedule.chunk + offset)
            self.agent_state, metrics = self._learn(self.agent_state, payload, update_key)
            self.version += 1
            self._ask(actor)
            metrics = dict(actor_metrics, **{k: float(v) for k, v in
                                            jax.device_get(metrics).items()})
            metrics[self.lag_name] = float(self.version - 1 - version)
            metrics[self.lost_name] = float(self.lost)
            metrics.update({k: float(v) for k, v in episode_metrics(
                np.float64(tally[0]), np.float64(tally[1]), np.float64(tally[2])).items()})
            rows.append(metrics)
            if report is not None:
                report(index * schedule.steps_per_chunk
                       + (offset + 1) * schedule.steps_per_iteration)
        table = {name: np.asarray([[row[name]] for row in rows]) for name in rows[0]}
        began = time.perf_counter()
        returns = self._evaluate(self.agent_state, jax.random.fold_in(self.key, 10**6 + index))
        if self.eval_envs is not None:  # host evaluation: not training, so not in steps/s
            self.untimed_seconds += time.perf_counter() - began
        return table, np.asarray(returns)[None]

    def state_arrays(self) -> dict:
        return {"agent": jax.device_get(self.agent_state), "key": np.asarray(self.key)}

    def state_meta(self) -> dict:
        return {"version": self.version, "lost": self.lost}

    def load_state(self, arrays: dict, meta: dict, first_chunk: int) -> None:
        self.agent_state = jax.tree.map(jnp.asarray, arrays["agent"])
        self.key = jnp.asarray(arrays["key"])
        self.version, self.lost = int(meta.get("version", 0)), int(meta.get("lost", 0))

    def agent_states(self):
        return jax.tree.map(lambda x: np.asarray(x)[None], jax.device_get(self.agent_state))

    def final_state(self):
        from pgax.runners.protocol import FinalStates

        return FinalStates(jax.tree.map(lambda x: jnp.asarray(x)[None], self.agent_state))

    def actor_pids(self) -> list[int]:
        """Each actor's process id, waiting for any that Ray is restarting."""
        pids = []
        for actor in self.actors:
            while True:
                try:
                    pids.append(self.ray.get(actor.pid.remote()))
                    break
                except self.ray.exceptions.ActorUnavailableError:
                    time.sleep(0.1)
        return pids

    def actor_nodes(self) -> list[str]:
        """The Ray node each actor runs on."""
        return self.ray.get([actor.node_id.remote() for actor in self.actors])

    def close(self) -> None:
        for actor in getattr(self, "actors", []):
            self.ray.kill(actor)
        self.actors, self.pending = [], {}
        if getattr(self, "eval_envs", None) is not None:
            self.eval_envs.close()
            self.eval_envs = None
        if getattr(self, "own_ray", False) and self.ray.is_initialized():
            self.ray.shutdown()
