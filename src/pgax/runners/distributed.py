"""IMPALA on Ray: actors act, one learner learns (Espeholt et al. 2018, arXiv 1802.01561).

    run = pgax.train("impala", "CartPole-v1", 500_000, actors=4)    # an embedded local Ray
    pgax train impala --env CartPole-v1 --actors 4 [--address auto|HOST:PORT]

Each actor is a Ray actor process stepping its own batch of a JAX environment with the
compiled runner's rollout (`num_envs` × `rollout_length` steps, one XLA program), acting with
the parameters it last received, and returning the trajectory with its behaviour
log-probabilities and the version of the parameters that produced it. The learner (this
process) takes whichever trajectory arrives first (`ray.wait`), updates on it with IMPALA's
V-trace learner (pgax.agents.impala, compiled), puts the new parameters in Ray's object store
once and sends them with that actor's next request. The policy lag of each batch, learner
updates between the parameters that acted and the ones that learn, is logged (`policy_lag`).

An actor that dies (its process killed) is restarted by Ray (`max_restarts=-1`) with fresh
environments; the trajectory it was computing is lost, counted in `lost_trajectories`, and its
request is sent again. The trainer's checkpoints hold the learner's state; on resume the
actors start fresh episodes.

Observation and reward normalisation are refused here: their statistics would live in each
actor apart from the learner's.
"""

from __future__ import annotations

import os
import time

import jax
import jax.numpy as jnp
import numpy as np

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


class RolloutActor:
    """One actor: its own environments, stepped by the compiled runner's rollout."""

    def __init__(self, env, config, seed: int):
        from pgax.runners.build import make_runner

        self.runner, _ = make_runner(env, config)
        self.state = self.runner.init(jax.random.PRNGKey(seed), 1)
        self._rollout = jax.jit(self.runner.rollout)

    def rollout(self, params, version: int):
        """(the rollout's Batch on the host, (return sum, episodes, length sum), version)."""
        state = self.state._replace(agent=self.state.agent._replace(params=params))
        state, batch, tally = self._rollout(state)
        self.state = state
        return jax.device_get(batch), tuple(float(x) for x in jax.device_get(tally)), version

    def pid(self) -> int:
        return os.getpid()


class DistributedTraining:
    """IMPALA's actors and learner on Ray, as the trainer drives them (runners.protocol)."""

    kind = "distributed"

    def __init__(self, env, config, env_name: str, schedule, seed: int, eval_episodes: int,
                 greedy_eval: bool, actors: int, address: str | None = None):
        ray = require_ray()
        started = time.perf_counter()
        from pgax.runners.build import make_runner

        self.own_ray = not ray.is_initialized()
        cores = os.cpu_count() or 2
        if self.own_ray:  # before this process's JAX work, which the raylet need not inherit
            ray.init(address=address, include_dashboard=False, log_to_driver=False,
                     configure_logging=False, **({} if address else {"num_cpus": cores}))
        # More actors than cores share them (an actor waits on the learner much of the time);
        # one CPU each would leave the rest unscheduled for ever.
        cpus_per_actor = 1.0 if address else min(1.0, max(cores - 1, 1) / actors)

        if config.normalize_observations or config.normalize_rewards:
            raise ConfigError("normalize_observations and normalize_rewards are not supported "
                              "with actors: their statistics would live in each actor apart "
                              "from the learner's; set both to False.")
        if getattr(config, "policy_lag", 0):
            raise ConfigError("policy_lag simulates actors' lag in a compiled run; with actors "
                              "the lag is real (and logged), so set policy_lag=0.")
        self.ray, self.schedule, self.runs = ray, schedule, 1
        self.env_name, self.greedy_eval = env_name, greedy_eval
        self.runner, _ = make_runner(env, config)
        self.agent = self.runner.agent
        key = jax.random.PRNGKey(seed)
        self.state = self.runner.init(key, schedule.iterations)
        self.key = jax.random.fold_in(key, 1)
        self._update = jax.jit(self.agent.update)
        self._evaluate = jax.jit(lambda agent_state, k: self.runner.evaluate(
            agent_state, k, eval_episodes, greedy=greedy_eval))
        remote = ray.remote(num_cpus=cpus_per_actor, max_restarts=-1)(RolloutActor)
        self.actors = [remote.remote(env, config, seed * 1_000 + 1 + index)
                       for index in range(actors)]
        self.version = 0
        self.lost = 0
        self.pending = {}
        self.compile_seconds = time.perf_counter() - started
        self.untimed_seconds = 0.0

    # ---- the protocol --------------------------------------------------------------------

    def compile(self) -> None:
        """Start every actor on the first parameters and wait for their first trajectories:
        starting an actor process, its JAX and its compiled rollout take seconds, which are
        compilation, not training. The learner's update compiles on a ready batch too."""
        began = time.perf_counter()
        params = self.ray.put(jax.device_get(self.state.agent.params))
        for actor in self.actors:
            self._ask(actor, params)
        ready, _ = self.ray.wait(list(self.pending), num_returns=len(self.pending))
        batch = self.ray.get(ready[0])[0]
        self._update = self._update.lower(self.state.agent, batch, self.key).compile()
        self.compile_seconds += time.perf_counter() - began

    def _next_batch(self):
        """The first trajectory to arrive. When an actor has died, the trajectory it owed is
        lost (counted once); the actor is probed until Ray has restarted it, then asked
        again, while the other actors' trajectories go on arriving."""
        errors = (self.ray.exceptions.RayActorError, self.ray.exceptions.ActorDiedError,
                  self.ray.exceptions.ActorUnavailableError)
        while True:
            ready, _ = self.ray.wait(list(self.pending), num_returns=1)
            actor, kind = self.pending.pop(ready[0])
            try:
                result = self.ray.get(ready[0])
            except errors:
                if kind == "rollout":
                    self.lost += 1
                time.sleep(0.05 if kind == "probe" else 0.0)
                self.pending[actor.pid.remote()] = (actor, "probe")
                continue
            if kind == "rollout":
                return actor, result
            self._ask(actor)  # restarted: back to work with the current parameters

    def _ask(self, actor, params=None) -> None:
        if params is None:
            params = self.ray.put(jax.device_get(self.state.agent.params))
        self.pending[actor.rollout.remote(params, self.version)] = (actor, "rollout")

    def train_and_evaluate(self, index: int, report=None):
        schedule = self.schedule
        rows = []
        for offset in range(schedule.chunk):
            actor, (batch, tally, version) = self._next_batch()
            update_key = jax.random.fold_in(self.key, index * schedule.chunk + offset)
            agent_state, metrics = self._update(self.state.agent, batch, update_key)
            self.state = self.state._replace(agent=agent_state)
            self.version += 1
            self._ask(actor)
            metrics = {k: float(v) for k, v in jax.device_get(metrics).items()}
            metrics["policy_lag"] = float(self.version - 1 - version)
            metrics["lost_trajectories"] = float(self.lost)
            metrics.update({k: float(v) for k, v in episode_metrics(
                np.float64(tally[0]), np.float64(tally[1]), np.float64(tally[2])).items()})
            rows.append(metrics)
            if report is not None:
                report(index * schedule.steps_per_chunk
                       + (offset + 1) * schedule.steps_per_iteration)
        table = {name: np.asarray([[row[name]] for row in rows]) for name in rows[0]}
        returns = self._evaluate(self.state.agent, jax.random.fold_in(self.key, 10**6 + index))
        return table, np.asarray(returns)[None]

    def state_arrays(self) -> dict:
        return {"agent": jax.device_get(self.state.agent), "key": np.asarray(self.key)}

    def state_meta(self) -> dict:
        return {"version": self.version, "lost": self.lost}

    def load_state(self, arrays: dict, meta: dict, first_chunk: int) -> None:
        self.state = self.state._replace(agent=jax.tree.map(jnp.asarray, arrays["agent"]))
        self.key = jnp.asarray(arrays["key"])
        self.version, self.lost = int(meta.get("version", 0)), int(meta.get("lost", 0))

    def agent_states(self):
        return jax.tree.map(lambda x: np.asarray(x)[None], jax.device_get(self.state.agent))

    def final_state(self):
        from pgax.runners.protocol import FinalStates

        return FinalStates(jax.tree.map(lambda x: jnp.asarray(x)[None], self.state.agent))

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

    def close(self) -> None:
        for actor in getattr(self, "actors", []):
            self.ray.kill(actor)
        self.actors, self.pending = [], {}
        if getattr(self, "own_ray", False) and self.ray.is_initialized():
            self.ray.shutdown()
