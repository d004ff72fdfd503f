"""The compiled runner: rollout and update of a JAX-native environment in one XLA program.

    runner = CompiledRunner(agent, env, env_params)
    state = runner.init(key, total_iterations)            # vmap over seeds / hyper-parameters
    state, metrics = runner.run(state, iterations)         # one lax.scan over iterations
    returns = runner.evaluate(state.agent, key, episodes)  # greedy episodes, compiled too

A recurrent agent's state s_t rides along with the environments: the carry is reset where an
episode starts, carried across rollout boundaries, and stored with each rollout (its carry at
the first step and the start flags) so the update replays exactly the sequences it acted on.

One iteration = a rollout of `rollout_length` steps from `num_envs` environments (a lax.scan
over time, vmapped over environments) followed by the agent's update. Three things keep the
rollout cheap on a CPU, where every XLA op costs microseconds whatever its size:
- the action noise (Gumbel or Gaussian) of the whole rollout is drawn in one call;
- the reset states for the whole rollout are drawn in one batched call, and an environment
  whose episode ends takes the next one by a select, instead of a reset per step;
- the environment is stepped with `step_env` (gymnax's step without its auto-reset), so the true
  final observation of an ended episode is kept: a time-limit cut bootstraps from v of that
  observation, never from the reset one (Pardo et al. 2018, "Time limits in RL").
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from pgax._xla import compiler_options
from pgax.agents.base import ActorCriticAgent, AgentState, Batch
from pgax.core import data_parallel
from pgax.core.normalization import normalize, scale_reward, update_running_mean_std
from pgax.nets.action_distributions import distribution_for
from pgax.runners import devices, programs
from pgax.runners.protocol import check_rollouts_fit, episode_metrics


class RunnerState(NamedTuple):
    agent: AgentState
    env_state: object
    observations: jax.Array  # what the agent sees now: normalised if the config says so
    episode_return: jax.Array  # undiscounted, unscaled return of each running episode
    episode_length: jax.Array
    discounted_return: jax.Array  # for reward scaling
    key: jax.Array
    carry: object = ()  # a recurrent agent's state s_t for each environment; () if none
    starts: jax.Array | None = None  # [B] the current observation begins an episode


def environment_fault(batch: Batch) -> jax.Array:
    """Where the environment first returned a non-finite observation or reward in a rollout:
    2·(t·B + b) + kind for step t of environment b (kind 0 an observation, 1 a reward), or -1.

    Only a step whose own input was finite counts (the observation the agent saw and the action
    it took), so a learner whose NaN parameters made NaN actions is not blamed on the
    environment; the learner's divergence is then reported by the trainer as such. Once a
    non-finite value reaches the running normalisation statistics every later observation or
    reward is non-finite too, which is why the first one is the one named."""
    steps, envs = batch.rewards.shape

    def finite(x):
        return jnp.all(jnp.isfinite(jnp.reshape(x, (steps, envs, -1))), axis=-1)

    fed = finite(batch.observations) & finite(batch.actions)
    faults = jnp.stack([~finite(batch.next_observations) & fed,
                        ~jnp.isfinite(batch.rewards) & fed], axis=-1).reshape(-1)
    return jnp.where(jnp.any(faults), jnp.argmax(faults), -1).astype(jnp.int32)


def first_fault_over_devices(fault, envs_per_device: int):
    """The `environment_fault` code of a run whose environments are split over devices, each
    holding `envs_per_device` of them in order: the earliest fault of any device, numbered
    among all the run's environments."""
    t, env = jnp.divmod(fault // 2, envs_per_device)
    env = data_parallel.index() * envs_per_device + env
    code = 2 * (t * envs_per_device * data_parallel.size() + env) + fault % 2
    never = jnp.iinfo(jnp.int32).max
    first = data_parallel.minimum(jnp.where(fault >= 0, code, never))
    return jnp.where(first == never, -1, first).astype(jnp.int32)


def describe_environment_fault(code: int, iteration: int, rollout_length: int, envs: int,
                               run: int, runs: int) -> str:
    """The sentence for an `environment_fault` code found in `iteration` (0-based, of the
    whole run) of run `run`."""
    kind = ("observation", "reward")[code % 2]
    t, env = divmod(code // 2, envs)
    step = iteration * rollout_length + t + 1
    where = f"environment {env} of {envs}" + (f", run {run} of {runs}" if runs > 1 else "")
    return (f"the environment returned a non-finite {kind} at its step {step} ({where}); "
            "the environment is at fault, not the learner.")


def _select(done, new, old):
    """Per environment: `new` where done, else `old`, leaf by leaf."""
    def pick(a, b):
        return jnp.where(done.reshape(done.shape + (1,) * (a.ndim - done.ndim)), a, b)

    return jax.tree.map(pick, new, old)


@dataclasses.dataclass(frozen=True)
class CompiledRunner:
    agent: ActorCriticAgent
    env: object
    env_params: object

    @property
    def config(self):
        return self.agent.config

    def _reset(self, keys):
        return jax.vmap(self.env.reset_env, in_axes=(0, None))(keys, self.env_params)

    def _observe(self, agent_state: AgentState, raw):
        if not self.config.normalize_observations:
            return jnp.asarray(raw, jnp.float32)
        return normalize(agent_state.observation_stats, raw)

    def init(self, key, total_iterations: int, hyper: dict | None = None) -> RunnerState:
        agent_key, reset_key, key = jax.random.split(key, 3)
        agent_state = self.agent.init(agent_key, total_iterations, hyper)
        reset_key = data_parallel.own_key(reset_key)  # the same parameters, its own envs
        raw, env_state = self._reset(jax.random.split(reset_key, self.config.num_envs))
        if self.config.normalize_observations:
            agent_state = agent_state._replace(
                observation_stats=update_running_mean_std(agent_state.observation_stats, raw))
        envs = self.config.num_envs
        zeros = jnp.zeros(envs, jnp.float32)
        return RunnerState(agent_state, env_state, self._observe(agent_state, raw), zeros,
                           zeros.astype(jnp.int32), zeros, key, self.agent.initial_carry(envs),
                           jnp.ones(envs, bool))

    def rollout(self, state: RunnerState, keys=None):
        """`rollout_length` steps of every environment; returns (state, Batch, episode stats).

        `keys` are the action noise's, the steps' and the resets' (`iteration` draws them with
        the update's); by default they are split from `state.key`, which then moves on."""
        config, env, params = self.config, self.env, self.env_params
        steps, envs = config.rollout_length, config.num_envs
        if keys is None:
            key, *keys = jax.random.split(state.key, 4)
            state = state._replace(key=key)
        noise_key, step_key, reset_key = keys
        # The key itself is the same on every device sharing the run; what it draws is not.
        noise_key, step_key, reset_key = map(data_parallel.own_key,
                                             (noise_key, step_key, reset_key))
        noise = self.agent.action_noise(noise_key, (steps, envs))
        step_keys = jax.random.split(step_key, steps * envs).reshape(steps, envs, -1)
        reset_raw, reset_states = jax.vmap(self._reset)(
            jax.random.split(reset_key, steps * envs).reshape(steps, envs, -1))
        step_env = jax.vmap(env.step_env, in_axes=(0, 0, 0, None))
        is_truncated = jax.vmap(env.is_truncated, in_axes=(0, None))
        spec = self.agent.action_spec

        recurrent = self.agent.recurrent

        def step(carry, xs):
            (agent_state, env_state, obs, ep_return, ep_length, disc_return, tally, core,
             starts) = carry
            noise_t, keys_t, reset_raw_t, reset_state_t = xs
            core_after, (actions, log_probs, values, outputs) = self.agent.act_step(
                agent_state, core, obs, starts, noise_t)
            raw_next, next_state, reward, terminated, _ = step_env(
                keys_t, env_state, distribution_for(spec).env_action(actions), params)
            reward = jnp.asarray(reward, jnp.float32)
            terminated = jnp.asarray(terminated, bool)
            truncated = jnp.logical_and(is_truncated(next_state, params), ~terminated)
            done = jnp.logical_or(terminated, truncated)

            raw_obs = _select(done, reset_raw_t, raw_next)
            env_state = _select(done, reset_state_t, next_state)
            if config.normalize_observations:
                agent_state = agent_state._replace(observation_stats=update_running_mean_std(
                    agent_state.observation_stats, raw_obs))
            next_obs = self._observe(agent_state, raw_next)
            obs_after = self._observe(agent_state, raw_obs)

            if config.normalize_rewards:
                disc_return = agent_state.hyper["gamma"] * disc_return + reward
                agent_state = agent_state._replace(return_stats=update_running_mean_std(
                    agent_state.return_stats, disc_return))
                train_reward = scale_reward(agent_state.return_stats, reward)
                disc_return = jnp.where(done, 0.0, disc_return)
            else:
                train_reward = reward

            ep_return = ep_return + reward
            ep_length = ep_length + 1
            done_f = done.astype(jnp.float32)
            tally = (tally[0] + jnp.sum(done_f * ep_return), tally[1] + jnp.sum(done_f),
                     tally[2] + jnp.sum(done_f * ep_length))
            ep_return = jnp.where(done, 0.0, ep_return)
            ep_length = jnp.where(done, 0, ep_length)
            transition = Batch(obs, actions, log_probs, values, train_reward, terminated,
                               truncated, next_obs, outputs,
                               starts=starts if recurrent else None, carries=core_after)
            return (agent_state, env_state, obs_after, ep_return, ep_length, disc_return,
                    tally, core_after, done), transition

        zero = jnp.zeros((), jnp.float32)
        carry = (state.agent, state.env_state, state.observations, state.episode_return,
                 state.episode_length, state.discounted_return, (zero, zero, zero), state.carry,
                 state.starts)
        carry, batch = jax.lax.scan(step, carry, (noise, step_keys, reset_raw, reset_states))
        (agent_state, env_state, obs, ep_return, ep_length, disc_return, tally, core,
         starts) = carry
        if recurrent:
            batch = batch._replace(initial_carry=state.carry)
        state = RunnerState(agent_state, env_state, obs, ep_return, ep_length, disc_return,
                            state.key, core, starts)
        return state, batch, tally

    def iteration(self, state: RunnerState, unroll: bool = False):
        """One rollout and one agent update; returns (state, metrics). `unroll` writes the
        update's epochs and minibatches out (ActorCriticAgent.update)."""
        # One split for the whole iteration: each random call is a threefry expansion of its
        # own in the compiled program, and a warm start spends its time loading that program.
        key, noise_key, step_key, reset_key, update_key = jax.random.split(state.key, 5)
        state, batch, tally = self.rollout(state, (noise_key, step_key, reset_key))
        agent_state, metrics = self.agent.update(state.agent, batch,
                                                 data_parallel.own_key(update_key), unroll=unroll)
        fault = environment_fault(batch)
        if data_parallel.active():  # every device reports the whole run
            metrics = data_parallel.mean(metrics)
            tally = data_parallel.total(tally)
            fault = first_fault_over_devices(fault, self.config.num_envs)
        metrics = dict(metrics, **episode_metrics(*tally, jnp), environment_fault=fault)
        return state._replace(agent=agent_state, key=key), metrics

    def run(self, state: RunnerState, iterations: int):
        """`iterations` (static) rollout-and-update iterations as one lax.scan."""
        return jax.lax.scan(lambda state, _: self.iteration(state), state, None,
                            length=iterations)

    def run_for(self, state: RunnerState, count, capacity: int):
        """`count` iterations (traced, at most the static `capacity`) as one lax.while_loop:
        (state, metrics), each metric [capacity, ...] with iteration i's in row i and zeros
        after row count − 1. One program then serves every chunk length up to `capacity`."""
        shapes = jax.eval_shape(self.iteration, state)[1]
        rows = jax.tree.map(lambda s: jnp.zeros((capacity, *s.shape), s.dtype), shapes)

        def body(i, carry):
            state, rows = carry
            state, metrics = self.iteration(state)
            return state, jax.tree.map(lambda row, m: row.at[i].set(m), rows, metrics)

        return jax.lax.fori_loop(0, count, body, (state, rows))

    def evaluate(self, agent_state: AgentState, key, episodes: int, greedy: bool = True,
                 max_steps: int | None = None, lengths: bool = False):
        """Undiscounted returns of `episodes` fresh episodes, acting greedily by default
        (with `lengths`, (returns, episode lengths))."""
        env, params, spec = self.env, self.env_params, self.agent.action_spec
        if max_steps is None:
            max_steps = int(getattr(params, "max_steps_in_episode", 1000))
        keys = jax.random.split(key, episodes + 1)  # one call: see `iteration`
        key, reset_keys = keys[0], keys[1:]
        raw, env_state = self._reset(reset_keys)
        step_env = jax.vmap(env.step_env, in_axes=(0, 0, 0, None))
        is_truncated = jax.vmap(env.is_truncated, in_axes=(0, None))

        def cond(carry):
            t, _, _, _, done, *_ = carry
            return jnp.logical_and(t < max_steps, ~jnp.all(done))

        def body(carry):
            t, env_state, raw, total, done, core, *counted = carry
            step_keys = jax.random.split(jax.random.fold_in(key, t), episodes + 1)
            starts = jnp.broadcast_to(t == 0, (episodes,))
            core, (outputs, values) = self.agent.step_outputs(
                agent_state.params, core, self._observe(agent_state, raw), starts)
            if greedy:
                actions = distribution_for(spec).greedy(outputs)
            else:
                noise = self.agent.action_noise(step_keys[0], (episodes,))
                actions = self.agent.sample_actions(outputs, values, noise)[0]
            raw, env_state, reward, terminated, _ = step_env(
                step_keys[1:], env_state, distribution_for(spec).env_action(actions), params)
            total = total + jnp.where(done, 0.0, reward)
            counted = [c + (~done).astype(jnp.int32) for c in counted]  # this step's, if live
            ended = jnp.logical_or(terminated, is_truncated(env_state, params))
            return (t + 1, env_state, raw, total, jnp.logical_or(done, ended), core, *counted)

        init = (jnp.zeros((), jnp.int32), env_state, raw, jnp.zeros(episodes, jnp.float32),
                jnp.zeros(episodes, bool), self.agent.initial_carry(episodes))
        if lengths:
            init = (*init, jnp.zeros(episodes, jnp.int32))
        final = jax.lax.while_loop(cond, body, init)
        return (final[3], final[6]) if lengths else final[3]


def _map_environment_axis(per_environment, shared, state: RunnerState) -> RunnerState:
    """`state` with `per_environment` applied to every leaf indexed by environment and
    `shared` to the rest (the agent and the key, which every device of a split run holds)."""
    return RunnerState(**{
        name: jax.tree.map(shared if name in ("agent", "key") else per_environment, value)
        for name, value in state._asdict().items()})


def host_key(seed: int) -> np.ndarray:
    """`jax.random.PRNGKey(seed)`, made on the host: with the default threefry2x32 keys and
    32-bit integers it is [0, seed mod 2³²]. Nothing is compiled for it, where the JAX call
    is one more small program to lower and load in a fresh process."""
    if jax.config.jax_default_prng_impl != "threefry2x32" or jax.config.jax_enable_x64:
        return np.asarray(jax.random.PRNGKey(seed))
    return np.array([0, seed & 0xFFFFFFFF], np.uint32)


@functools.partial(jax.jit, static_argnums=(2, 3, 4, 5, 6))
def _run_keys(key, eval_key, seeds: int, points: int, split: int, lanes: int, chunks: int):
    keys = jnp.tile(jax.random.split(key, seeds), (points, 1))
    if split > 1:
        keys = jnp.repeat(keys, split, axis=0)
    eval_keys = jax.random.split(eval_key, seeds * points)
    keys, eval_keys = devices.pad_runs(keys, lanes), devices.pad_runs(eval_keys, lanes)
    per_chunk = jax.vmap(lambda index: jax.vmap(jax.random.fold_in, in_axes=(0, None))(
        eval_keys, index))(jnp.arange(chunks))
    return keys, eval_keys, per_chunk


def run_keys(key, eval_key, seeds: int, points: int, split: int, lanes: int, chunks: int):
    """(initialisation keys [lanes, 2], evaluation keys [lanes, 2], the evaluation keys of
    every chunk [chunks, lanes, 2] as NumPy) for `seeds` seeds at each of `points` sweep
    points, each run's key repeated over its `split` device shares, padded to `lanes`: one
    program, where computing them call by call lowered and loaded about ten small ones
    before a fresh process's first step."""
    keys, eval_keys, per_chunk = _run_keys(key, eval_key, seeds, points, split, lanes, chunks)
    return keys, eval_keys, np.asarray(per_chunk)


def check_fits(params, template, name: str) -> None:
    """ConfigError unless `params` has the structure and shapes of the network's `template`."""
    from pgax.errors import ConfigError

    def shapes(tree):
        return jax.tree.map(lambda x: tuple(jnp.shape(x)), tree)

    if jax.tree.structure(params) != jax.tree.structure(template) or \
            shapes(params) != shapes(template):
        raise ConfigError(
            f"{name} do not fit this run's network: they were trained with other layers, "
            "observations or actions; give parameters of the same network on the same "
            "environment.")


def chunk_capacity(chunk: int, smallest: int = 64) -> int:
    """The static number of iterations a compiled chunk program has room for: `smallest`, or
    the power of two at or above `chunk` where that is more. Programs are shared by every
    chunk length up to it; its cost is a metrics buffer of that many rows, a few kilobytes."""
    return max(smallest, 1 << max(0, chunk - 1).bit_length())


def _compiled_or_none(build):
    """build(), or None where jax.export cannot serialise the program or the saved one does
    not compile here; pgax's own errors (a config refused while tracing) propagate."""
    from pgax.errors import PgaxError

    try:
        return build()
    except PgaxError:
        raise
    except Exception:  # the caller compiles the program as it is, which reports real faults
        return None


class IteratedChunk:
    """A chunk's length (`counts`, one per lane) of calls of a compiled iteration and then a
    compiled evaluation, with the interface of the one-program chunk (`lower(...).compile()`,
    then call); its metrics have just that many rows."""

    def __init__(self, iteration, evaluate):
        self.iteration, self.evaluate = iteration, evaluate

    def lower(self, state, eval_keys, counts):
        self.iteration = self.iteration.lower(state).compile()
        self.evaluate = self.evaluate.lower(state, eval_keys).compile()
        return self

    def compile(self):
        return self

    def __call__(self, state, eval_keys, counts):
        metrics = []
        for _ in range(int(np.asarray(counts).flat[0])):
            state, iteration_metrics = self.iteration(state)
            metrics.append(iteration_metrics)
        returns = self.evaluate(state, eval_keys)
        stacked = jax.tree.map(lambda *values: jnp.stack(values, axis=1), *metrics)
        return state, stacked, returns


class CompiledTraining:
    """The compiled runner as the trainer drives it (pgax.runners.protocol): every run (seeds
    × sweep points) a lane of one program, spread over the CPU devices; each chunk one
    compiled call that trains `chunk` iterations and then evaluates.

    For CNN torsos a chunk is instead `IteratedChunk`: a Python loop of one compiled
    iteration, its update unrolled, then the compiled evaluation, because XLA's CPU backend
    computes a convolution's gradient ~10× slower inside a loop (MinAtar Breakout PPO, one
    seed: 1,028 → 7,565 steps/s)."""

    kind = "compiled"

    def __init__(self, runner: CompiledRunner, env_name: str, schedule, seeds: int, seed: int,
                 sweep: dict, eval_episodes: int, greedy_eval: bool, initial_params=None,
                 reference_params=None):
        import time

        started = time.perf_counter()
        self.runner, self.env_name, self.agent = runner, env_name, runner.agent
        self.schedule = schedule
        points = len(next(iter(sweep.values()))) if sweep else 1
        from pgax import envs

        check_rollouts_fit(points * seeds, runner.config, math.prod(
            envs.observation_shape(runner.env, runner.env_params)))
        hyper = {name: np.repeat(np.asarray(values, np.float32), seeds)
                 for name, values in sweep.items()}
        iterations = schedule.iterations
        # A single run may be split over the devices, each stepping its share of the
        # environments with the same parameters (pgax.core.data_parallel); its lanes are then
        # those shares, and lane 0 reports for the run.
        self._chunk_compiling = None  # the chunk compiling on another thread, if it is
        self.split = split = devices.data_parallel_split(runner.config, points * seeds)
        if split > 1:
            local_config = dataclasses.replace(runner.config,
                                               num_envs=runner.config.num_envs // split)
            runner = dataclasses.replace(
                runner, agent=dataclasses.replace(runner.agent, config=local_config))
            # run_keys gives every share the run's key, so the same parameters; runner.init
            # folds each device's index into its environments' keys.
            hyper = {name: np.repeat(values, split) for name, values in hyper.items()}

        def init(keys, hyper, iterations):
            # lax.map, not vmap: a vmapped orthogonal initialiser becomes a batched LAPACK
            # QR, whose parallel batch map deadlocked in jaxlib 0.10 when the runs were
            # spread over several CPU devices (seen with 8 seeds on 2 devices).
            return jax.lax.map(lambda args: runner.init(args[0], args[2], args[1]),
                               (keys, hyper, iterations))

        def evaluate(state, eval_key):
            return runner.evaluate(state.agent, eval_key, eval_episodes, greedy=greedy_eval)

        # One program for every chunk length up to the capacity (and every run length): the
        # length is an argument, so changing --steps or --evals compiles nothing new.
        capacity = chunk_capacity(schedule.chunk)

        def train_chunk(state, eval_key, count):
            state, metrics = runner.run_for(state, count, capacity)
            return state, metrics, evaluate(state, eval_key)

        def train_iteration(state):
            return runner.iteration(state, unroll=True)

        self.runs = runs = points * seeds
        # Runs that do not divide over the devices are padded with copies of the last run
        # (its results dropped), so that every core works: 3 CartPole PPO seeds on 2 cores
        # ran at 162k steps/s on one device, 4 at 404k on two.
        self.lanes = lanes = split if split > 1 else devices.lanes(runs)
        hyper = {name: devices.pad_runs(values, lanes) for name, values in hyper.items()}
        self.sharding = sharding = devices.run_sharding(lanes)

        def over_runs(fn, inputs: int, shared: int = 0):
            if split > 1:
                fn = data_parallel.traced_over(fn, "runs")
            return devices.over_device_runs(fn, lanes, sharding, inputs, shared)

        if split > 1:  # each device initialises its own share, knowing its index
            init = over_runs(lambda key, hyper, iterations: runner.init(key, iterations, hyper),
                             3, shared=1)

        # Everything the compiled programs depend on; inputs (keys, swept values, the
        # parameters given) are arguments, so they may differ between runs that share them.
        self.program_key = programs.program_key(
            "compiled", runner.agent, runner.env, runner.env_params, env_name,
            capacity, eval_episodes, greedy_eval, lanes,
            None if sharding is None else [d.id for d in sharding.mesh.devices.flat],
            sorted(hyper), reference_params is not None, split)
        known = programs.lookup(self.program_key)
        self._exportable = runner.config.network.torso == "mlp" and self.program_key is not None
        # The chunk as a function (MLP torsos), before jit: what is exported and inspected.
        self._chunk_function = over_runs(train_chunk, 3, shared=1)
        if known is not None:
            compiled_init, self.step_chunk = known
        else:
            compiled_init = None
            if runner.config.network.torso == "mlp":
                self.step_chunk = jax.jit(self._chunk_function, donate_argnums=0,
                                          **devices.jit_kwargs(sharding, 3))
            else:
                options = compiler_options(runner.config.network)
                self.step_chunk = IteratedChunk(
                    jax.jit(over_runs(train_iteration, 1), donate_argnums=0,
                            compiler_options=options, **devices.jit_kwargs(sharding, 1)),
                    jax.jit(over_runs(evaluate, 2), compiler_options=options,
                            **devices.jit_kwargs(sharding, 2)))
        # The starting point (initial state and evaluation keys) of this seed and these swept
        # values, kept on disk beside the programs: a fresh process with a warm cache then
        # loads neither the key program nor the initialisation program (nor traces the
        # latter to learn the state's structure), about 0.4 s of its start.
        start_name = "start-" + hashlib.sha256(repr(programs.describe(
            (seed, seeds, points, schedule.chunks, iterations, hyper))).encode()).hexdigest()[:16]
        # Within a process the initialisation program is at hand and runs in milliseconds,
        # so the file is read only where that program would have to be loaded.
        read_start = self._exportable and compiled_init is None
        saved_start = programs.load_arrays(self.program_key, start_name) if read_start else None
        if saved_start is not None:
            state, eval_keys, self._eval_key_table = saved_start
            state, eval_keys = jax.device_put((state, eval_keys), sharding)
        else:
            if compiled_init is None and initial_params is None and reference_params is None:
                self._compile_chunk_meanwhile(init, host_key(seed), lanes, hyper)
            keys, eval_keys, self._eval_key_table = run_keys(
                host_key(seed), host_key(seed + 1), seeds, points, split, lanes,
                schedule.chunks)
            per_lane = np.full(lanes, iterations, np.int32)  # the run's length, for annealing
            if sharding is not None:
                keys, hyper, eval_keys, per_lane = jax.device_put(
                    (keys, hyper, eval_keys, per_lane), sharding)
            if compiled_init is None:
                compiled_init = self._init_program(init, keys, hyper, per_lane)
            state = compiled_init(keys, hyper, per_lane)
            kept = programs.path_of(self.program_key, start_name, ".arrays")
            # Written when it was read and missing or damaged, or never seen in this process.
            if read_start or (self._exportable and kept is not None and not kept.exists()):
                programs.save_arrays(self.program_key, start_name,
                                     (state, eval_keys, self._eval_key_table))
        if known is not None and known[0] is None and compiled_init is not None:
            programs.store(self.program_key, (compiled_init, self.step_chunk))
        self._compiled_init = compiled_init
        self.eval_keys = eval_keys
        lengths = np.full(lanes, schedule.chunk, np.int32)  # one per lane; every lane's the same
        self._chunk_lengths = lengths if sharding is None else jax.device_put(lengths, sharding)
        start = initial_params if initial_params is not None else reference_params
        if start is not None or reference_params is not None:
            agent_state = state.agent
            one_run = jax.tree.map(lambda x: x[0], agent_state.params)
            if reference_params is not None:
                check_fits(reference_params, one_run, "reference_params")
                agent_state = self.agent.with_reference(agent_state,
                                                        self._every_run(reference_params))
            if start is not None:
                check_fits(start, one_run, "initial_params")
                agent_state = agent_state._replace(params=self._every_run(start))
            state = state._replace(agent=agent_state)
        self.state = state
        self.compile_seconds = time.perf_counter() - started
        self.untimed_seconds = 0.0  # evaluation runs inside the chunk program, so it is timed
        self._compiled = known is not None

    def _init_program(self, init, keys, hyper, iterations):
        """The compiled initialisation: from the disk cache, else exported and saved there,
        else (a program jax.export cannot serialise) compiled as it is."""
        sharding = self.sharding
        init_jit = jax.jit(init) if sharding is None else jax.jit(init, out_shardings=sharding)
        if self._exportable:
            saved = programs.load(self.program_key, "init")
            if saved is not None:
                out_tree = jax.tree.structure(jax.eval_shape(init_jit, keys, hyper, iterations))
                program = _compiled_or_none(lambda: programs.compile_exported(
                    saved[0], (keys, hyper, iterations), out_tree))
                if program is not None:
                    return program

            def export():
                exported, out_tree = programs.export_flat(init, (keys, hyper, iterations),
                                                          sharding)
                program = programs.compile_exported(exported, (keys, hyper, iterations),
                                                    out_tree)
                programs.save(self.program_key, "init", exported, {})
                return program

            program = _compiled_or_none(export)
            if program is not None:
                return program
        return init_jit.lower(keys, hyper, iterations).compile()

    def _compile_chunk_meanwhile(self, init, key, lanes: int, hyper) -> None:
        """Start exporting and compiling the chunk on another thread while this one derives the
        keys and compiles and runs the initialisation: XLA compiles without holding the GIL,
        and in a fresh process with an empty cache these compilations are most of the time
        before training (CartPole PPO's time to solve, cold: 4.0–4.3 s → 3.9 s,
        BENCHMARKS.md). The chunk is traced for the initial state's shapes (`jax.eval_shape`
        of `init` on keys like `key`, one per lane, and a run length); `compile` collects it,
        and compiles in this thread instead if anything failed."""
        if not self._exportable:
            return
        from concurrent.futures import ThreadPoolExecutor

        keys = jax.ShapeDtypeStruct((lanes, *np.shape(key)), np.asarray(key).dtype)
        counts = jax.ShapeDtypeStruct((lanes,), np.int32)  # a run's length, a chunk's too

        def chunk():
            state = jax.eval_shape(init, keys, hyper, counts)
            return self._chunk_program((state, keys, counts))  # evaluation keys: one per lane

        pool = ThreadPoolExecutor(1, thread_name_prefix="pgax-compile")
        self._chunk_compiling = pool.submit(chunk)
        pool.shutdown(wait=False)

    def _chunk_program(self, args=None):
        """The compiled chunk from the disk cache, or exported and saved there; None where
        jax.export cannot serialise it. `args`: what it is compiled for (default: the runner's
        state, evaluation keys and chunk lengths; shapes alone will do)."""
        args = (self.state, self.eval_keys, self._chunk_lengths) if args is None else args
        # Compiled for shapes, shardings and dtypes alone, whether from the state itself or its
        # shapes on the other thread, so that XLA's cache key is the same either way.
        args = jax.tree.map(lambda x: jax.ShapeDtypeStruct(
            x.shape, x.dtype, sharding=self.sharding), args)
        saved = programs.load(self.program_key, "chunk")
        if saved is not None:
            exported, header = saved
            out_tree = jax.tree.structure((args[0], dict.fromkeys(header["metrics"], 0), 0))
            program = _compiled_or_none(lambda: programs.compile_exported(
                exported, args, out_tree, donate_first=True,
                needs_lapack=header.get("lapack", True)))
            if program is not None:
                return program

        def export():
            exported, out_tree = programs.export_flat(self._chunk_function, args,
                                                      self.sharding, donate_first=True)
            program = programs.compile_exported(exported, args, out_tree, donate_first=True)
            _, metrics, _ = jax.tree.unflatten(out_tree, range(out_tree.num_leaves))
            if all(isinstance(v, int) for v in metrics.values()):  # a flat dict of arrays
                programs.save(self.program_key, "chunk", exported, {
                    "metrics": sorted(metrics), "lapack": programs.uses_lapack(exported)})
            return program

        return _compiled_or_none(export)

    def _every_run(self, params):
        stacked = jax.tree.map(lambda x: jnp.broadcast_to(x, (self.lanes, *jnp.shape(x))),
                               params)
        return stacked if self.sharding is None else jax.device_put(stacked, self.sharding)

    def compile(self) -> None:
        import time

        if not self._compiled:
            began = time.perf_counter()
            compiling, self._chunk_compiling = self._chunk_compiling, None
            try:  # None from the thread: jax.export cannot serialise it, compiled as it is below
                program = compiling.result() if compiling is not None else (
                    self._chunk_program() if self._exportable else None)
            except Exception:  # on the thread: traced again here, where an error reaches the user
                program = self._chunk_program()
            self.step_chunk = program or self.step_chunk.lower(
                self.state, self.eval_keys, self._chunk_lengths).compile()
            self.compile_seconds += time.perf_counter() - began
            self._compiled = True
            programs.store(self.program_key, (self._compiled_init, self.step_chunk))

    def train_and_evaluate(self, index: int, report=None):
        keys_now = self._eval_key_table[index]
        if self.sharding is not None:
            keys_now = jax.device_put(keys_now, self.sharding)
        self.state, metrics, returns = self.step_chunk(self.state, keys_now, self._chunk_lengths)
        runs, chunk = self.runs, self.schedule.chunk
        # [chunk, runs]: the program's rows past the chunk's length are unused
        metrics = {k: np.asarray(v).T[:chunk, :runs] for k, v in metrics.items()}
        self._check_environment(metrics.pop("environment_fault"), index)
        return metrics, np.asarray(returns)[:runs]

    def _check_environment(self, faults: np.ndarray, index: int) -> None:
        """TrainingError for the first non-finite observation or reward of this chunk."""
        from pgax.errors import TrainingError

        found = np.argwhere(faults >= 0)  # [chunk, runs], iteration-major
        if len(found):
            i, run = (int(x) for x in found[0])
            config = self.runner.config
            raise TrainingError(describe_environment_fault(
                int(faults[i, run]), index * self.schedule.chunk + i, config.rollout_length,
                config.num_envs, run, self.runs))

    def _real_runs(self):
        """The state of the real runs on the host; a run split over devices (`split` lanes)
        as one run, its lanes' environments joined in order."""
        # To the host first: slicing the sharded device arrays compiled and ran a gather per
        # leaf, ~0.5 s of a 5 s CartPole run.
        state = jax.tree.map(np.asarray, self.state)
        if self.split == 1:
            return jax.tree.map(lambda x: x[:self.runs], state)

        def join(x):  # [split, envs / split, ...] → [1, envs, ...]
            return x.reshape((1, -1, *x.shape[2:]))

        return _map_environment_axis(join, lambda x: x[:1], state)

    def state_arrays(self) -> dict:
        return {"state": self._real_runs()}

    def state_meta(self) -> dict:
        return {}

    def load_state(self, arrays: dict, meta: dict, first_chunk: int) -> None:
        state = jax.tree.map(jnp.asarray, arrays["state"])
        if self.split == 1:
            state = jax.tree.map(lambda x: devices.pad_runs(x, self.lanes), state)
        else:
            split = self.split

            def share(x):  # [1, envs, ...] → [split, envs / split, ...]
                return x.reshape((split, -1, *x.shape[2:]))

            state = _map_environment_axis(
                share, lambda x: jnp.broadcast_to(x, (split, *x.shape[1:])), state)
        if self.sharding is not None:
            state = jax.device_put(state, self.sharding)
        self.state = state

    def agent_states(self):
        return jax.tree.map(lambda x: np.asarray(x)[:self.runs], self.state.agent)

    def final_state(self):
        if self.lanes > self.runs:  # on the host: slicing sharded arrays compiles a gather each
            return self._real_runs()
        return self.state

    def close(self) -> None:
        pass
