"""The host runner as the trainer drives it (pgax.runners.protocol): each run (seed) has its
own environments, agent, key and noise generator, and in every chunk the runs take their
iterations in turn, then each is evaluated on its own evaluation environments.

Resuming restores every run's agent state (parameters, optimiser, normalisation), key and
noise generator, and starts fresh episodes: Gymnasium environments cannot be saved without
pickle, so the environments are made anew, seeded apart from the ones the run began with.
"""

from __future__ import annotations

import time

import jax
import numpy as np

from pgax.runners.protocol import episode_metrics


class HostTraining:
    kind = "host"

    def __init__(self, make_runner, env_factory, schedule, seeds: int, seed: int,
                 eval_episodes: int, greedy_eval: bool, vectorization: str):
        """`make_runner(train_envs)` builds a HostRunner on a run's environments (the agent
        is made there, from the environments' spaces); `env_factory(count, seed,
        vectorization)` makes a HostVectorEnv."""
        self.make_runner, self.env_factory = make_runner, env_factory
        self.schedule, self.runs, self.seed = schedule, seeds, seed
        self.eval_episodes, self.greedy_eval = eval_episodes, greedy_eval
        self.vectorization = vectorization
        self.compile_seconds = 0.0
        self.untimed_seconds = 0.0  # evaluation: not training, so not in steps/s
        self.runners, self.states, self.eval_envs = [], [], []
        try:
            self._open(first_iteration=0)
            for run, runner in enumerate(self.runners):
                key = jax.random.fold_in(jax.random.PRNGKey(seed), run)
                self.states.append(runner.init(key, schedule.iterations))
        except BaseException:
            self.close()
            raise
        self.agent = self.runners[0].agent
        self.env_name = self.runners[0].envs.name

    def _open(self, first_iteration: int) -> None:
        """Every run's training and evaluation environments, seeded by run and by the
        iteration the run starts at."""
        self.close()
        for run in range(self.runs):
            env_seed = self.seed * 100_003 + run * 1_009 + first_iteration * 7_919
            train_envs = self.env_factory(None, env_seed, self.vectorization)
            self.runners.append(self.make_runner(train_envs))
            self.eval_envs.append(self.env_factory(self.eval_episodes, env_seed + 500,
                                                   self.vectorization))

    def compile(self) -> None:
        """Nothing ahead of time: the update compiles on the first rollout's shapes."""

    def _update(self, runner, state, data, key):
        shared = next((r.compiled_update for r in self.runners if r.compiled_update), None)
        if shared is None:  # the first update of the run compiles the one program
            began = time.perf_counter()
            runner.compile(state.agent, data, key)
            self.compile_seconds += time.perf_counter() - began
        else:
            runner.compiled_update = shared
        return runner.update(state.agent, data, key)

    def train_and_evaluate(self, index: int, report=None):
        schedule = self.schedule
        chunk, per_iteration = schedule.chunk, schedule.steps_per_iteration
        rows = [[] for _ in range(self.runs)]
        for run, (runner, state) in enumerate(zip(self.runners, self.states, strict=True)):
            for offset in range(chunk):
                iteration = index * chunk + offset
                data, finished = runner.rollout(state)
                update_key = jax.random.fold_in(state.key, iteration)
                state.agent, metrics = self._update(runner, state, data, update_key)
                metrics = {k: float(v) for k, v in jax.device_get(metrics).items()}
                returns = np.asarray([r for _, r, _ in finished], np.float64)
                lengths = np.asarray([n for _, _, n in finished], np.float64)
                episodes = float(len(finished))
                metrics.update({k: float(v) for k, v in episode_metrics(
                    returns.sum(), episodes, lengths.sum()).items()})
                rows[run].append(metrics)
                if report is not None:
                    done = run * chunk + offset + 1
                    report(index * schedule.steps_per_chunk
                           + done * per_iteration / self.runs)
        names = list(rows[0][0])
        table = {name: np.asarray([[rows[r][i][name] for r in range(self.runs)]
                                   for i in range(chunk)]) for name in names}
        last = index * chunk + chunk - 1
        returns, began = [], time.perf_counter()
        for run, (runner, state) in enumerate(zip(self.runners, self.states, strict=True)):
            rng = np.random.default_rng(self.seed * 7_919 + run * 31 + last)
            returns.append(runner.evaluate(state.agent, self.eval_envs[run],
                                           greedy=self.greedy_eval, rng=rng))
        self.untimed_seconds += time.perf_counter() - began
        return table, np.stack(returns)

    def state_arrays(self) -> dict:
        arrays = {}
        for run, state in enumerate(self.states):
            arrays[f"run/{run}"] = jax.device_get(state.agent)
            arrays[f"key/{run}"] = np.asarray(state.key)
        return arrays

    def state_meta(self) -> dict:
        return {"rng": [state.rng.bit_generator.state for state in self.states]}

    def load_state(self, arrays: dict, meta: dict, first_chunk: int) -> None:
        first_iteration = first_chunk * self.schedule.chunk
        self._open(first_iteration)
        states = []
        for run, runner in enumerate(self.runners):
            key = jax.random.fold_in(jax.random.PRNGKey(self.seed), run)
            state = runner.init(key, self.schedule.iterations)
            state.agent = arrays[f"run/{run}"]
            state.key = arrays[f"key/{run}"]
            if meta.get("rng"):
                state.rng.bit_generator.state = meta["rng"][run]
            states.append(state)
        self.states = states

    def agent_states(self):
        return jax.tree.map(lambda *x: np.stack([np.asarray(v) for v in x]),
                            *[jax.device_get(s.agent) for s in self.states])

    def final_state(self):
        from pgax.runners.protocol import FinalStates

        return FinalStates(jax.tree.map(lambda *x: jax.numpy.stack(x),
                                        *[s.agent for s in self.states]))

    def close(self) -> None:
        for envs in [r.envs for r in self.runners] + self.eval_envs:
            try:
                envs.close()
            except Exception:
                pass
        self.runners, self.eval_envs = [], []
