"""`pgax.train`: one call from an algorithm name and an environment id to a trained, evaluated run.

    run = pgax.train("ppo", "CartPole-v1", steps=300_000, seeds=3)
    run.eval_return_mean, run.steps_per_second
    run.save("runs/ppo-cartpole")        # results.json, metrics.csv, learning_curve.png

Seeds (and, with `sweep`, hyper-parameter values) are vmapped: every run is one lane of one
compiled program. Training proceeds in `evals` chunks, each one compiled call that trains and
then evaluates; between chunks the host streams the metrics and updates the progress bar.
A persistent XLA compilation cache (PGAX_CACHE_DIR, default ~/.cache/pgax/xla; set it to an
empty string to switch it off) lets a second run of the same configuration skip compilation.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import time
from collections.abc import Callable
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from pgax import _env_ids, envs, presets
from pgax.agents import SWEEPABLE, ActorCriticAgent, ActorCriticConfig, make_config
from pgax.errors import ConfigError, TrainingError
from pgax.runners.compiled import CompiledRunner

_CACHE_READY = False


def enable_compilation_cache() -> str | None:
    """Point JAX's persistent compilation cache at PGAX_CACHE_DIR (default ~/.cache/pgax/xla)."""
    global _CACHE_READY
    directory = os.environ.get("PGAX_CACHE_DIR", str(Path.home() / ".cache" / "pgax" / "xla"))
    if not directory:
        return None
    if not _CACHE_READY:
        if jax.config.jax_compilation_cache_dir is None:
            jax.config.update("jax_compilation_cache_dir", directory)
        # Small programs compile in about a second: cache all of them.
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
        _CACHE_READY = True
    return jax.config.jax_compilation_cache_dir


@dataclasses.dataclass
class Run:
    """A finished training run: per-iteration metrics and evaluations for every seed."""

    algo: str
    env: str
    config: ActorCriticConfig
    seeds: int
    sweep: dict[str, list[float]]
    steps: int  # environment steps per run
    metrics: dict[str, np.ndarray]  # name -> [iterations, runs]
    eval_steps: np.ndarray  # [evals]
    eval_returns: np.ndarray  # [evals, runs, episodes]
    wall_clock_s: float
    compile_s: float
    train_s: float
    final_state: object = dataclasses.field(repr=False, default=None)
    solved_at_s: float | None = None
    greedy_eval: bool = True
    runner: str = "compiled"  # or "host": environments stepped in Python
    agent: ActorCriticAgent | None = dataclasses.field(repr=False, default=None)

    @property
    def runs(self) -> int:
        return self.eval_returns.shape[1]

    @property
    def steps_per_second(self) -> float:
        """Environment steps of all runs per second of training (compilation excluded)."""
        done = self.eval_steps[-1] if len(self.eval_steps) else 0
        return float(done * self.runs / self.train_s) if self.train_s > 0 else float("nan")

    def params(self, run: int = 0):
        """The network parameters of one run at the end (e.g. a reference for kl_pg)."""
        return jax.tree.map(lambda x: x[run], self.final_state.agent.params)

    @property
    def eval_return_per_seed(self) -> list[float]:
        return [float(x) for x in self.eval_returns[-1].mean(axis=-1)]

    @property
    def eval_return_mean(self) -> float:
        return float(np.mean(self.eval_return_per_seed))

    @property
    def eval_return_iqm(self) -> float:
        """Interquartile mean of the last evaluation's episode returns over all runs: the
        mean of the middle 50 % (Agarwal et al. 2021, arXiv 2108.13264)."""
        values = np.sort(self.eval_returns[-1].ravel())
        cut = len(values) // 4
        return float(np.mean(values[cut:len(values) - cut]))

    @property
    def eval_return_std(self) -> float:
        return float(np.std(self.eval_return_per_seed))

    def summary(self) -> dict:
        return {
            "algo": self.algo,
            "env": self.env,
            "steps": int(self.eval_steps[-1]) if len(self.eval_steps) else 0,
            "seeds": self.seeds,
            "sweep": self.sweep,
            "eval_return_per_seed": self.eval_return_per_seed,
            "eval_episode_returns": [[float(x) for x in run] for run in self.eval_returns[-1]],
            "eval_return_iqm": self.eval_return_iqm,
            "eval_return_mean": self.eval_return_mean,
            "eval_return_std": self.eval_return_std,
            "eval_episodes": int(self.eval_returns.shape[-1]),
            "eval_policy": "greedy" if self.greedy_eval else "stochastic",
            "wall_clock_s": self.wall_clock_s,
            "compile_s": self.compile_s,
            "train_s": self.train_s,
            "steps_per_second": self.steps_per_second,
            "solved_at_s": self.solved_at_s,
            "runner": self.runner,
            "config": dataclasses.asdict(self.config),
        }

    def save(self, out) -> Path:
        """Write results.json, metrics.csv, learning_curve.png and agent.safetensors (every
        run's final agent state: parameters, normalisation statistics, optimiser state) to
        `out`, each atomically; `load_agent(out)` reads the last back."""
        from pgax.io.checkpoint import save_agent_state
        from pgax.io.files import write_csv, write_json
        from pgax.io.plots import learning_curve

        out = Path(out)
        write_json(out / "results.json", self.summary())
        if self.final_state is not None and self.agent is not None:
            save_agent_state(out / "agent.safetensors", self.final_state.agent, {
                "algo": self.algo, "env": self.env, "runs": self.runs,
                "config": dataclasses.asdict(self.config),
                "action_spec": dataclasses.asdict(self.agent.action_spec),
                "observation_shape": list(self.agent.observation_shape)})
        names = sorted(self.metrics)
        per_iteration = self.config.steps_per_iteration
        rows = []
        for i in range(next(iter(self.metrics.values())).shape[0]):
            for r in range(self.runs):
                rows.append([(i + 1) * per_iteration, r] + [float(self.metrics[n][i, r])
                                                            for n in names])
        write_csv(out / "metrics.csv", ["steps", "run", *names], rows)
        learning_curve(self, out / "learning_curve.png")
        return out


def load_agent(directory):
    """(agent, state) of the runs a `Run.save(directory)` wrote: the ActorCriticAgent and its
    final AgentState stacked over runs, normalisation statistics included.

        agent, state = pgax.load_agent("runs/ppo-HalfCheetah-v5")
        params_of_run_0 = jax.tree.map(lambda x: x[0], state.params)
    """
    from pgax.agents import CONFIGS
    from pgax.errors import CheckpointError
    from pgax.io.checkpoint import load_agent_state, read_metadata
    from pgax.nets.networks import ActionSpec

    path = Path(directory) / "agent.safetensors"
    saved = read_metadata(path)
    try:
        config = dict(saved["config"])
        config = {k: tuple(v) if isinstance(v, list) else v for k, v in config.items()}
        agent = ActorCriticAgent(CONFIGS[saved["algo"]](**config),
                                 ActionSpec(**{k: tuple(v) if isinstance(v, list) else v
                                               for k, v in saved["action_spec"].items()}),
                                 tuple(saved["observation_shape"]))
        runs = int(saved["runs"])
    except (KeyError, TypeError, ValueError) as error:
        raise CheckpointError(f"{path} has no usable agent description ({error}); it was not "
                              "written by Run.save.") from error
    one = agent.init(jax.random.PRNGKey(0), 1)
    template = jax.tree.map(lambda x: jnp.broadcast_to(x, (runs, *jnp.shape(x))), one)
    return agent, load_agent_state(path, template)


def _check_steps(steps, per_iteration: int) -> int:
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < per_iteration:
        raise ConfigError(
            f"steps is {steps!r}; it must be an integer >= num_envs × rollout_length = "
            f"{per_iteration} (one rollout).")
    return math.ceil(steps / per_iteration)


def _check_sweep(sweep) -> dict[str, list[float]]:
    sweep = dict(sweep or {})
    for name, values in sweep.items():
        if name not in SWEEPABLE:
            raise ConfigError(
                f"sweep names {name!r}; the hyper-parameters that can be swept in one compiled "
                f"run are {', '.join(SWEEPABLE)}.")
        values = [float(v) for v in values]
        if not values:
            raise ConfigError(f"sweep gives no values for {name!r}; give at least one.")
    lengths = {len(v) for v in sweep.values()}
    if len(lengths) > 1:
        raise ConfigError("sweep lists have different lengths; give the same number of values "
                          "for every swept hyper-parameter (they are zipped, not crossed).")
    return {k: [float(v) for v in vs] for k, vs in sweep.items()}


def make_runner(algo: str, env_id, config: ActorCriticConfig | None = None, **overrides):
    """(CompiledRunner, env id) for `algo` on `env_id` (a name, or an (env, params) pair)."""
    config = config if config is not None else make_config(algo, **overrides)
    if isinstance(env_id, str):
        env, env_params = envs.make(env_id)
        name = env_id
    else:
        env, env_params = env_id
        name = getattr(env, "name", type(env).__name__)
    spec = envs.action_spec(env, env_params)
    shape = envs.observation_shape(env, env_params)
    if config.action_bounds == "tanh" and not spec.discrete:
        spec = dataclasses.replace(spec, bounds="tanh")
    _check_agent_fits(config, algo, spec, shape, name,
                      getattr(env_params, "max_steps_in_episode", None))
    agent = ActorCriticAgent(config, spec, shape)
    return CompiledRunner(agent, env, env_params), name


def train(algo: str, env, steps: int, seeds: int = 1, *, seed: int = 0, sweep=None,
          evals: int = 10, eval_episodes: int = 16, progress: bool = True,
          stop_at_return: float | None = None, config: ActorCriticConfig | None = None,
          on_eval: Callable[[int, np.ndarray], object] | None = None, greedy_eval: bool = True,
          initial_params=None, reference_params=None, preset: str | None = None,
          vectorization: str = "serial", checkpoint=None, resume: bool = False,
          tensorboard=None, **overrides) -> Run:
    """Train `algo` ("ppo", "a2c", "reinforce") on `env` for `steps` environment steps per run.

    `seeds` independent runs (keys split from `seed`) are vmapped; `sweep={"learning_rate":
    [1e-3, 3e-4]}` adds a hyper-parameter axis (values zipped), giving len × seeds runs.
    `overrides` are config fields (num_envs, rollout_length, epochs, minibatches, learning_rate,
    gamma, gae_lambda, clip_eps, entropy_coef, value_coef, hidden_sizes, ...). After each of the
    `evals` chunks, `eval_episodes` episodes are played per run, greedily unless
    `greedy_eval=False` (an aliased problem such as ShortCorridor needs the stochastic policy
    the lecture argues for: its greedy policy never reaches the goal); with `stop_at_return`,
    training stops at the first evaluation whose mean over runs reaches it. `on_eval(steps,
    returns[runs, episodes])` is called on the host after each evaluation (logging, plots).
    `reference_params` (one run's network parameters, e.g. `run.params(0)` of an earlier
    run) is the fixed policy of `kl_reference="fixed"`; training starts from it, or from
    `initial_params` when given.

    `env` may also be any Gymnasium id ("HalfCheetah-v5", "ALE/Pong-v5"), "envpool:TASK",
    "gymnasium:ID" (Gymnasium even where gymnax has the id), or a function returning a new
    gymnasium.Env: those run on the host runner (pgax.runners.host), seeds one after another,
    with `vectorization` "serial", "sync" or "async". `preset` ("classic", "mujoco", "atari",
    "minatar", or "none") picks a family's published hyper-parameters (pgax.presets); by
    default the family is recognised from the id. `overrides` win over the preset.

    `checkpoint` (a directory) gets `checkpoint.safetensors` after every evaluation, written
    atomically: the whole training state and the history so far. `resume=True` carries on
    from it: a compiled run continues exactly where it stopped (environment states, keys and
    recurrent carries included) and ends with the results an uninterrupted run would have; a
    host run keeps its agent state (parameters, optimiser, normalisation) and step count but
    starts fresh episodes, since Gymnasium environments cannot be saved without pickle. A
    checkpoint written by a run with other arguments is refused (CheckpointError).
    `tensorboard` (a directory) gets TensorBoard event files as training goes
    (pgax.io.tensorboard): a compiled run's metrics averaged over runs and per run, a host
    run's in one subdirectory per seed (run_0, run_1, ...).
    """
    started = time.perf_counter()
    if resume and checkpoint is None:
        raise ConfigError("resume=True needs checkpoint=DIR, the directory a run checkpointed "
                          "into.")
    checkpoint_path = None if checkpoint is None else Path(checkpoint) / CHECKPOINT_NAME
    if not resume:
        _refuse_to_overwrite(checkpoint_path)
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
        raise ConfigError(f"seeds is {seeds!r}; it must be an integer >= 1.")
    for name, value in (("evals", evals), ("eval_episodes", eval_episodes)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ConfigError(f"{name} is {value!r}; it must be an integer >= 1.")
    if config is None:
        config = make_config(algo, **presets.overrides_for(env, algo, preset, overrides))
    if runs_on_host(env):
        if sweep or initial_params is not None or reference_params is not None:
            raise ConfigError(
                "sweep, initial_params and reference_params need the compiled runner; "
                f"{env!r} is stepped on the host, one run at a time.")
        return _train_host(algo, env, steps, seeds, seed, evals, eval_episodes, progress,
                           stop_at_return, config, on_eval, greedy_eval, vectorization,
                           started, checkpoint_path, resume, tensorboard)
    runner, env_name = make_runner(algo, env, config)
    config = runner.config
    iterations = _check_steps(steps, config.steps_per_iteration)
    sweep = _check_sweep(sweep)
    enable_compilation_cache()

    points = len(next(iter(sweep.values()))) if sweep else 1
    keys = jnp.tile(jax.random.split(jax.random.PRNGKey(seed), seeds), (points, 1))
    hyper = {name: jnp.repeat(jnp.asarray(values, jnp.float32), seeds)
             for name, values in sweep.items()}
    # Every chunk has the same length, so one program is compiled; the run does at least
    # `steps` steps (at most chunk − 1 iterations more), and the step size anneals over them.
    chunk = math.ceil(iterations / min(evals, iterations))
    chunks = math.ceil(iterations / chunk)
    iterations = chunk * chunks

    def init(keys, hyper):
        # lax.map, not vmap: a vmapped orthogonal initialiser becomes a batched LAPACK QR,
        # whose parallel batch map deadlocked in jaxlib 0.10 when the runs were spread over
        # several CPU devices (seen with 8 seeds on 2 devices, and once on 1 device).
        return jax.lax.map(lambda kh: runner.init(kh[0], iterations, kh[1]), (keys, hyper))

    def evaluate(state, eval_key):
        return runner.evaluate(state.agent, eval_key, eval_episodes, greedy=greedy_eval)

    def train_chunk(state, eval_key):
        state, metrics = runner.run(state, chunk)
        return state, metrics, evaluate(state, eval_key)

    def train_iteration(state):
        return runner.iteration(state, unroll=True)

    compile_started = time.perf_counter()
    runs = keys.shape[0]
    # Runs that do not divide over the devices are padded with copies of the last run (its
    # results dropped), so that every core works: 3 CartPole PPO seeds on 2 cores ran at
    # 162k steps/s on one device, 4 at 404k on two.
    lanes = _lanes(runs)
    eval_keys = jax.random.split(jax.random.PRNGKey(seed + 1), runs)
    keys, hyper, eval_keys = jax.tree.map(lambda x: _pad_runs(x, lanes),
                                          (keys, hyper, eval_keys))
    sharding = run_sharding(lanes)

    def shard(inputs: int) -> dict:  # every argument and result split over the runs
        if sharding is None:
            return {}
        return dict(in_shardings=(sharding,) * inputs, out_shardings=sharding)

    def over_runs(fn, inputs: int):
        return _over_device_runs(fn, lanes, sharding, inputs)

    if sharding is None:
        state = jax.jit(init)(keys, hyper)
    else:
        keys, hyper, eval_keys = jax.device_put((keys, hyper, eval_keys), sharding)
        state = jax.jit(init, out_shardings=sharding)(keys, hyper)
    if config.torso == "mlp":
        step_chunk = jax.jit(over_runs(train_chunk, 2), donate_argnums=0, **shard(2))
    else:
        # XLA's CPU backend computes a convolution's gradient ~10× slower inside a loop, so a
        # CNN agent's chunk is a Python loop of compiled iterations, each update unrolled
        # (ActorCriticAgent.update): MinAtar Breakout PPO, one seed, 1,028 → 7,565 steps/s.
        step_chunk = _IteratedChunk(
            jax.jit(over_runs(train_iteration, 1), donate_argnums=0, **shard(1)),
            jax.jit(over_runs(evaluate, 2), **shard(2)), chunk)
    start = initial_params if initial_params is not None else reference_params
    if start is not None or reference_params is not None:
        def every_run(params):
            stacked = jax.tree.map(lambda x: jnp.broadcast_to(x, (lanes, *jnp.shape(x))), params)
            return stacked if sharding is None else jax.device_put(stacked, sharding)

        agent_state = state.agent
        if start is not None:
            agent_state = agent_state._replace(params=every_run(start))
        if reference_params is not None:
            if config.kl_reference != "fixed":
                raise ConfigError(
                    "reference_params was given but kl_reference is "
                    f"{config.kl_reference!r}; set kl_reference='fixed' (as kl_pg does) to "
                    "penalise the KL to that policy.")
            agent_state = agent_state._replace(reference_params=every_run(reference_params))
        state = state._replace(agent=agent_state)
    pieces, eval_steps, eval_returns = [], [], []
    solved_at = None
    per_chunk = chunk * config.steps_per_iteration
    identity = dict(runner="compiled", algo=algo, env=env_name, steps=steps, evals=evals,
                    seeds=seeds, seed=seed, sweep=sweep, eval_episodes=eval_episodes,
                    greedy_eval=greedy_eval, iterations=iterations, chunk=chunk,
                    config=dataclasses.asdict(config))
    first, earlier = 0, {"compile_s": 0.0, "train_s": 0.0}
    if resume:  # checked before compiling, so that a wrong checkpoint is refused at once
        from pgax.io.checkpoint import load_training_state

        real_runs = jax.tree.map(lambda x: np.asarray(x)[:runs], state)  # saved unpadded
        loaded, history, description = load_training_state(
            checkpoint_path, {"state": real_runs}, identity)
        state = jax.tree.map(lambda x: _pad_runs(jnp.asarray(x), lanes), loaded["state"])
        if sharding is not None:
            state = jax.device_put(state, sharding)
        saved = description["progress"]
        first = chunks if saved.get("finished") else int(saved["chunks"])
        earlier = {"compile_s": saved.get("compile_s", 0.0), "train_s": saved.get("train_s", 0.0)}
        solved_at = saved.get("solved_at_s")
        pieces = [_metrics_in_order(history, saved)]
        eval_steps = [int(x) for x in history["eval_steps"]]
        eval_returns = list(history["eval_returns"])
    if first < chunks:
        step_chunk = step_chunk.lower(state, eval_keys).compile()
    compile_s = time.perf_counter() - compile_started + earlier["compile_s"]

    train_started = time.perf_counter()
    log = _tensorboard_log(tensorboard, config.steps_per_iteration, runs)
    with log, _TrainingProgress(chunks * per_chunk, f"{algo} {env_name}", progress) as bar:
        if first:
            bar.update(first * per_chunk, runs, float(eval_returns[-1].mean()),
                       earlier["train_s"])
        for index in range(first, chunks):
            keys_now = jax.vmap(jax.random.fold_in, in_axes=(0, None))(eval_keys, index)
            state, metrics, returns = step_chunk(state, keys_now)
            metrics = {k: np.asarray(v).T[:, :runs] for k, v in metrics.items()}  # [chunk, runs]
            returns = np.asarray(returns)[:runs]
            done = (index + 1) * per_chunk
            _check_finite(metrics, done)
            pieces.append(metrics)
            eval_steps.append(done)
            eval_returns.append(returns)
            log.iterations(index * chunk, metrics)
            log.evaluation(done, returns)
            solved = stop_at_return is not None and returns.mean() >= stop_at_return
            if solved:
                solved_at = time.perf_counter() - started
            trained = time.perf_counter() - train_started + earlier["train_s"]
            if checkpoint_path is not None:
                # To the host first: slicing the sharded device arrays compiled and ran a
                # gather per leaf, ~0.5 s of a 5 s CartPole run.
                _save_checkpoint(checkpoint_path, {"state": jax.tree.map(
                                     lambda x: np.asarray(x)[:runs], state)},
                                 pieces, eval_steps, eval_returns, identity, {
                                     "chunks": index + 1, "steps": done,
                                     "finished": solved or index + 1 == chunks,
                                     "solved_at_s": solved_at, "compile_s": compile_s,
                                     "train_s": trained})
            bar.update(done, runs, float(returns.mean()), trained)
            if on_eval is not None:
                on_eval(done, returns)
            if solved:
                break
    train_s = time.perf_counter() - train_started + earlier["train_s"]
    metrics = {k: np.concatenate([p[k] for p in pieces]) for k in pieces[0]}
    if lanes > runs:
        state = jax.tree.map(lambda x: x[:runs], state)
    return Run(algo=algo, env=env_name, config=config, seeds=seeds, sweep=sweep,
               steps=eval_steps[-1], metrics=metrics,
               eval_steps=np.asarray(eval_steps), eval_returns=np.stack(eval_returns),
               wall_clock_s=time.perf_counter() - started, compile_s=compile_s,
               train_s=train_s, final_state=state, solved_at_s=solved_at,
               greedy_eval=greedy_eval, agent=runner.agent)


CHECKPOINT_NAME = "checkpoint.safetensors"


class _NoLog:
    """What a run without `tensorboard=` logs to: nothing."""

    def iterations(self, first, metrics):
        pass

    def evaluation(self, step, returns):
        pass

    def close(self):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _tensorboard_log(directory, steps_per_iteration: int, runs: int):
    if directory is None:
        return _NoLog()
    from pgax.io.tensorboard import TensorBoardLog

    return TensorBoardLog(directory, steps_per_iteration, runs)


def _save_checkpoint(path, states: dict, pieces: list, eval_steps, eval_returns,
                     identity: dict, progress: dict) -> None:
    """The training checkpoint after an evaluation: `states`, the metrics [iterations, runs]
    and evaluations so far (see pgax.io.checkpoint.save_training_state)."""
    from pgax.io.checkpoint import save_training_state

    history = {f"metrics/{k}": np.concatenate([p[k] for p in pieces]) for k in pieces[0]}
    history["eval_steps"] = np.asarray(eval_steps, np.int64)
    history["eval_returns"] = np.stack(eval_returns)
    progress = dict(progress, metric_names=list(pieces[0]))
    save_training_state(path, states, history, {"identity": identity, "progress": progress})


def _metrics_in_order(history: dict, progress: dict, prefix: str = "metrics/") -> dict:
    """The saved metrics, in the order the run produced them (safetensors sorts its keys)."""
    names = progress.get("metric_names") or [k[len(prefix):] for k in history
                                             if k.startswith(prefix)]
    return {name: history[prefix + name] for name in names}


def _refuse_to_overwrite(path) -> None:
    """A run that does not resume may replace only a finished pgax training checkpoint."""
    from pgax.errors import CheckpointError
    from pgax.io.checkpoint import TRAINING_FORMAT, _open

    if path is None or not Path(path).exists():
        return
    try:
        progress = json.loads(_open(path, TRAINING_FORMAT)[1]["config"])["progress"]
    except (CheckpointError, KeyError, ValueError) as error:
        raise CheckpointError(f"{path} exists and is not a finished pgax training checkpoint "
                              f"({error}); move it, or train into another directory.") from error
    if not progress.get("finished"):
        raise CheckpointError(
            f"{path} holds an unfinished run ({progress.get('steps')} steps done); pass "
            "resume=True (--resume) to carry it on, or train into another directory.")


def runs_on_host(env) -> bool:
    """Whether `env` is stepped in Python (host runner) rather than compiled."""
    if isinstance(env, tuple):
        return False
    if not isinstance(env, str):
        return True
    verdict = _env_ids.runs_on_host(env)  # the same rule the CLI applies before JAX starts
    if verdict is not None:
        return verdict
    return env not in envs.REGISTRY and env not in envs.gymnax_ids()


def _check_agent_fits(config: ActorCriticConfig, algo: str, spec, shape, name: str,
                      episode_limit) -> None:
    """The checks every runner makes before building an agent for an environment."""
    if config.action_bounds == "tanh" and not spec.discrete:
        if not all(math.isfinite(b) for b in spec.low + spec.high):
            raise ConfigError(
                f"action_bounds='tanh' maps actions into a bounded box; {name}'s action space "
                f"has bounds {spec.low}..{spec.high}; use action_bounds='clip'.")
    if config.torso != "mlp" and len(shape) != 3:
        raise ConfigError(
            f"torso is {config.torso!r}, which needs image observations [H, W, C]; {name} "
            f"observes shape {shape}; use torso='mlp'.")
    if config.surrogate == "cacla" and spec.discrete:
        raise ConfigError(
            f"{algo} moves a continuous action towards better actions; {name} has a "
            f"{'MultiDiscrete' if spec.kind == 'multi_discrete' else 'Discrete'} action space. "
            "Use it on a Box action space (Pendulum-v1, MountainCarContinuous-v0), or "
            "ppo/a2c/reinforce for discrete actions.")
    if (config.returns == "monte_carlo" and episode_limit is not None
            and config.rollout_length < episode_limit):
        raise ConfigError(
            f"rollout_length is {config.rollout_length} with Monte-Carlo returns, but {name}'s "
            f"episodes last up to {episode_limit} steps; set rollout_length >= {episode_limit} "
            "so that every episode can end inside a rollout.")


def _train_host(algo, env, steps, seeds, seed, evals, eval_episodes, progress, stop_at_return,
                config, on_eval, greedy_eval, vectorization, started, checkpoint_path=None,
                resume=False, tensorboard=None) -> Run:
    """pgax.train on the host runner: each seed its own environments, one after another."""
    from pgax.envs.host import action_spec_of, make_host
    from pgax.runners.host import HostRunner

    iterations = _check_steps(steps, config.steps_per_iteration)
    chunk = math.ceil(iterations / min(evals, iterations))
    chunks = math.ceil(iterations / chunk)
    iterations = chunk * chunks
    enable_compilation_cache()
    per_chunk = chunk * config.steps_per_iteration
    all_metrics, all_returns, states = [], [], []
    compile_s = train_s = 0.0
    solved_at = None
    env_name = None
    identity = dict(runner="host", algo=algo, env=_host_env_name(env), steps=steps,
                    evals=evals, seeds=seeds, seed=seed, eval_episodes=eval_episodes,
                    greedy_eval=greedy_eval, iterations=iterations, chunk=chunk,
                    config=dataclasses.asdict(config))
    resumed = _HostResume.read(checkpoint_path, identity) if resume else None
    if resumed is not None:
        compile_s, train_s = resumed.compile_s, resumed.train_s
        solved_at = resumed.solved_at_s
    with _TrainingProgress(chunks * per_chunk * seeds, f"{algo} {env}", progress) as bar:
        for run in range(seeds):
            first = 0 if resumed is None else resumed.first_iteration(run, iterations)
            # A resumed run starts fresh episodes: seeded apart from the ones it began with.
            env_seed = seed * 100_003 + run * 1_009 + first * 7_919
            train_envs = make_host(env, config.num_envs, seed=env_seed,
                                   vectorization=vectorization)
            eval_envs = make_host(env, eval_episodes, seed=env_seed + 500,
                                  vectorization=vectorization)
            env_name = train_envs.name
            log = _tensorboard_log(None if tensorboard is None or first == iterations
                                   else Path(tensorboard) / f"run_{run}",
                                   config.steps_per_iteration, 1)
            try:
                spec = action_spec_of(train_envs.action_space, env_name)
                if config.action_bounds == "tanh" and not spec.discrete:
                    spec = dataclasses.replace(spec, bounds="tanh")
                shape = train_envs.observation_shape
                _check_agent_fits(config, algo, spec, shape, env_name,
                                  train_envs.max_episode_steps)
                runner = HostRunner(ActorCriticAgent(config, spec, shape), train_envs)
                key = jax.random.fold_in(jax.random.PRNGKey(seed), run)
                state = runner.init(key, iterations)
                rows, returns = [], []
                if first:
                    resumed.restore(run, state)
                    rows, returns = resumed.rows(run), list(resumed.returns(run))
                    bar.update(run * chunks * per_chunk + first * config.steps_per_iteration,
                               1, float(returns[-1].mean()), train_s)
                for index in range(first, iterations):
                    solved = False
                    began = time.perf_counter()
                    data, finished = runner.rollout(state)
                    update_key = jax.random.fold_in(state.key, index)
                    if index == first:
                        compiling = time.perf_counter()
                        runner.compile(state.agent, data, update_key)
                        compile_s += time.perf_counter() - compiling
                        began += time.perf_counter() - compiling
                    state.agent, metrics = runner.update(state.agent, data, update_key)
                    metrics = {k: float(v) for k, v in jax.device_get(metrics).items()}
                    ended = [r for _, r, _ in finished]
                    metrics["episode_return"] = float(np.mean(ended)) if ended else np.nan
                    metrics["episode_length"] = (float(np.mean([n for _, _, n in finished]))
                                                 if finished else np.nan)
                    metrics["episodes"] = float(len(finished))
                    rows.append(metrics)
                    log.iterations(index, {k: [v] for k, v in metrics.items()})
                    train_s += time.perf_counter() - began
                    done = (index + 1) * config.steps_per_iteration
                    if (index + 1) % chunk == 0:
                        _check_finite({k: np.asarray([m[k] for m in rows[-chunk:]])
                                       for k in ("policy_loss", "value_loss")}, done)
                        rng = np.random.default_rng(seed * 7_919 + run * 31 + index)
                        evaluated = runner.evaluate(state.agent, eval_envs, greedy=greedy_eval,
                                                    rng=rng)
                        returns.append(evaluated)
                        log.evaluation(done, evaluated[None])
                        solved = (stop_at_return is not None and seeds == 1
                                  and evaluated.mean() >= stop_at_return)
                        if solved:
                            solved_at = time.perf_counter() - started
                        if checkpoint_path is not None:
                            _HostResume.save(checkpoint_path, identity, run, index + 1, state,
                                             states, [*all_metrics, rows],
                                             [*all_returns, np.stack(returns)], {
                                                 "finished": solved or (
                                                     run + 1 == seeds
                                                     and index + 1 == iterations),
                                                 "solved_at_s": solved_at,
                                                 "compile_s": compile_s, "train_s": train_s})
                        if on_eval is not None:
                            on_eval(done, evaluated[None])
                    bar.update(run * chunks * per_chunk + done, 1,
                               float(returns[-1].mean()) if returns else float("nan"),
                               train_s)
                    if solved:
                        break
            finally:
                train_envs.close()
                eval_envs.close()
                log.close()
            all_metrics.append(rows)
            all_returns.append(np.stack(returns))
            states.append(state.agent)
    count = min(len(r) for r in all_metrics)
    metrics = {k: np.asarray([[rows[i][k] for rows in all_metrics] for i in range(count)])
               for k in all_metrics[0][0]}
    evaluated = min(len(r) for r in all_returns)
    eval_returns = np.stack([r[:evaluated] for r in all_returns], axis=1)
    eval_steps = np.arange(1, evaluated + 1) * per_chunk
    stacked = jax.tree.map(lambda *x: jnp.stack(x), *states)
    return Run(algo=algo, env=env_name, config=config, seeds=seeds, sweep={},
               steps=int(eval_steps[-1]), metrics=metrics, eval_steps=eval_steps,
               eval_returns=eval_returns, wall_clock_s=time.perf_counter() - started,
               compile_s=compile_s, train_s=train_s, final_state=HostRuns(stacked),
               solved_at_s=solved_at, greedy_eval=greedy_eval, runner="host",
               agent=runner.agent)


def _host_env_name(env) -> str:
    """The environment as a checkpoint's identity names it: the id, or the factory's module
    and qualified name (a lambda is '<lambda>', so two lambdas are not told apart)."""
    if isinstance(env, str):
        return env
    factory = env.func if isinstance(env, functools.partial) else env
    module = getattr(factory, "__module__", None) or type(factory).__module__
    name = getattr(factory, "__qualname__", None) or type(factory).__qualname__
    return f"{module}.{name}"


@dataclasses.dataclass
class _HostResume:
    """What a host run's training checkpoint holds, and how a resumed run gets it back: the
    finished runs' final agent states, the current run's agent state, key and noise
    generator, and every run's metrics and evaluations so far."""

    path: Path
    tensors: dict  # the file's tensors, read once
    progress: dict
    history: dict

    @staticmethod
    def save(path, identity, run, iterations, state, finished_states, all_rows, all_returns,
             extra: dict):
        from pgax.io.checkpoint import save_training_state

        states = {f"run/{r}": agent for r, agent in enumerate(finished_states)}
        states.update({"current": state.agent, "current_key": state.key})
        history = {}
        for r, (rows, returns) in enumerate(zip(all_rows, all_returns, strict=True)):
            for name in rows[0]:
                history[f"run/{r}/metrics/{name}"] = np.asarray([m[name] for m in rows])
            history[f"run/{r}/returns"] = returns
        save_training_state(path, states, history, {"identity": identity, "progress": dict(
            extra, run=run, iterations=iterations, rng=state.rng.bit_generator.state,
            metric_names=list(all_rows[0][0]))})

    @classmethod
    def read(cls, path, identity) -> _HostResume:
        from pgax.io.checkpoint import TRAINING_FORMAT, _open, load_training_state

        _, history, description = load_training_state(path, {}, identity)
        return cls(path, _open(path, TRAINING_FORMAT)[0], description["progress"], history)

    @property
    def compile_s(self) -> float:
        return float(self.progress.get("compile_s", 0.0))

    @property
    def train_s(self) -> float:
        return float(self.progress.get("train_s", 0.0))

    @property
    def solved_at_s(self):
        return self.progress.get("solved_at_s")

    def first_iteration(self, run: int, iterations: int) -> int:
        """The iteration `run` begins at: all of them done for a run finished before the
        checkpoint (or for the run that reached stop_at_return), none for one not begun."""
        current = int(self.progress["run"])
        if run < current or (run == current and self.progress.get("finished")):
            return iterations
        return int(self.progress["iterations"]) if run == current else 0

    def rows(self, run: int) -> list[dict]:
        columns = _metrics_in_order(self.history, self.progress, f"run/{run}/metrics/")
        count = len(next(iter(columns.values())))
        return [{name: float(values[i]) for name, values in columns.items()}
                for i in range(count)]

    def returns(self, run: int) -> np.ndarray:
        return self.history[f"run/{run}/returns"]

    def _load(self, name, template):
        from pgax.io.checkpoint import _restore

        prefix = f"{name}/"
        return _restore(self.path, {k[len(prefix):]: v for k, v in self.tensors.items()
                                    if k.startswith(prefix)}, template)

    def restore(self, run: int, state) -> None:
        """Put the checkpoint's agent state (and, for the run that was going on, its key and
        noise generator) into `state`, a fresh HostState of `run`, in place."""
        if run < int(self.progress["run"]):
            state.agent = self._load(f"run/{run}", state.agent)
            return
        state.agent = self._load("current", state.agent)
        state.key = self._load("current_key", state.key)
        state.rng.bit_generator.state = self.progress["rng"]


@dataclasses.dataclass
class HostRuns:
    """The final agent states of host runs, stacked over runs (as a compiled run's are)."""

    agent: object


def _lanes(runs: int, devices: int | None = None) -> int:
    """How many runs to compute so that they divide evenly over the devices they fill: the
    runs themselves when there are no more of them than devices (one each), else the fewest
    whole rows of `ceil(runs / devices)` per device (17 runs on 16 devices: 18)."""
    devices = len(jax.local_devices()) if devices is None else devices
    if runs <= devices:
        return runs
    per_device = math.ceil(runs / devices)
    return per_device * math.ceil(runs / per_device)


def _pad_runs(x, lanes: int):
    """x [runs, ...] with its last run repeated up to `lanes` runs."""
    extra = lanes - x.shape[0]
    return x if extra == 0 else jnp.concatenate([x, jnp.repeat(x[-1:], extra, axis=0)])


def run_sharding(runs: int):
    """Spread the runs over the host's devices when there are several (see pgax._xla).

    Each CPU device executes its share of the vmapped runs on its own thread, so several
    seeds use every core; one run stays on one device. None when nothing is to be gained.
    """
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    devices = jax.local_devices()
    count = max(d for d in range(1, len(devices) + 1) if runs % d == 0)
    if count < 2:
        return None
    return NamedSharding(Mesh(np.array(devices[:count]), ("runs",)), PartitionSpec("runs"))


def _over_runs(fn, runs: int):
    """`fn` over a leading axis of runs: vmapped, or for a single run applied to it unbatched.

    A vmapped network whose parameters differ per run multiplies by batched dot products,
    which XLA's CPU backend runs far slower than plain ones when the matrices are small: a
    recurrent PPO's loop over time trained at 3.8k steps/s vmapped over one run, 9.6k unbatched.
    """
    if runs > 1:
        return jax.vmap(fn)

    def single(*arguments):
        outputs = fn(*jax.tree.map(lambda x: x[0], arguments))
        return jax.tree.map(lambda x: jnp.expand_dims(x, 0), outputs)

    return single


def _over_device_runs(fn, runs: int, sharding, inputs: int):
    """`fn` over a leading axis of runs split over `sharding`'s devices: each device applies
    `_over_runs` to its own block, so with one run per device it runs that run unbatched.

    Left to jit, a vmapped program over 2 runs on 2 devices is partitioned as one batched
    program, with the batched dots and convolutions `_over_runs` avoids: 2 seeds of CartPole
    PPO trained at 1.5× one seed's steps/s, and of MinAtar PPO at 1.0×."""
    if sharding is None:
        return _over_runs(fn, runs)
    from jax.sharding import PartitionSpec

    mesh = sharding.mesh
    specs = dict(mesh=mesh, in_specs=(PartitionSpec("runs"),) * inputs,
                 out_specs=PartitionSpec("runs"))
    if hasattr(jax, "shard_map"):  # JAX ≥ 0.7
        return jax.shard_map(_over_runs(fn, runs // mesh.size), check_vma=False, **specs)
    from jax.experimental.shard_map import shard_map

    return shard_map(_over_runs(fn, runs // mesh.size), check_rep=False, **specs)


class _IteratedChunk:
    """`chunk` calls of a compiled iteration and then a compiled evaluation, with the
    interface of the one-program chunk (`lower(...).compile()`, then call)."""

    def __init__(self, iteration, evaluate, chunk: int):
        self.iteration, self.evaluate, self.chunk = iteration, evaluate, chunk

    def lower(self, state, eval_keys):
        self.iteration = self.iteration.lower(state).compile()
        self.evaluate = self.evaluate.lower(state, eval_keys).compile()
        return self

    def compile(self):
        return self

    def __call__(self, state, eval_keys):
        metrics = []
        for _ in range(self.chunk):
            state, iteration_metrics = self.iteration(state)
            metrics.append(iteration_metrics)
        returns = self.evaluate(state, eval_keys)
        stacked = jax.tree.map(lambda *values: jnp.stack(values, axis=1), *metrics)
        return state, stacked, returns


def _check_finite(metrics: dict, steps: int) -> None:
    for name in ("policy_loss", "value_loss"):
        values = metrics.get(name)
        if values is not None and not np.all(np.isfinite(values)):
            raise TrainingError(
                f"training diverged: {name} became NaN or infinite by step {steps}; lower "
                "learning_rate, keep max_grad_norm set, or normalise observations/rewards.")


class _TrainingProgress:
    """A rich progress bar showing steps, steps/s and the latest evaluation return."""

    def __init__(self, total: int, description: str, show: bool):
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        self.progress = Progress(
            TextColumn("{task.description}"), BarColumn(),
            TextColumn("{task.completed:,.0f}/{task.total:,.0f} steps"),
            TextColumn("{task.fields[rate]}"), TextColumn("{task.fields[ret]}"),
            TimeElapsedColumn(), disable=not show)
        self.total, self.description = total, description

    def __enter__(self):
        self.progress.__enter__()
        self.task = self.progress.add_task(self.description, total=self.total, rate="",
                                           ret="")
        return self

    def update(self, steps: int, runs: int, eval_return: float, elapsed: float):
        rate = steps * runs / elapsed if elapsed > 0 else float("nan")
        self.progress.update(self.task, completed=steps, rate=f"{rate:,.0f} steps/s",
                             ret=f"eval return {eval_return:.1f}")

    def __exit__(self, *exc):
        return self.progress.__exit__(*exc)
