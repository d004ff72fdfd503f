"""`pgax.train`: one call from an algorithm name and an environment id to a trained, evaluated run.

    run = pgax.train("ppo", "CartPole-v1", steps=300_000, seeds=3)
    run.eval_return_mean, run.steps_per_second
    run.save("runs/ppo-cartpole")        # results.json, metrics.csv, learning_curve.png

Seeds (and, with `sweep`, hyper-parameter values) are vmapped: every run is one lane of one
compiled program. Training proceeds in `evals` chunks, each one compiled call that trains and
then evaluates (pgax.training.trainer). Process-wide speed-ups (XLA's flags and cores, the
persistent compilation cache) are not applied here: call `pgax.configure_process()` first, as
the `pgax` command does.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from pgax import env_ids, presets
from pgax._checks import check_choice
from pgax.agents import make_config, with_overrides
from pgax.envs.host import VECTORIZATION
from pgax.errors import ConfigError
from pgax.training import callbacks as cb
from pgax.training import setup
from pgax.training.results import Run
from pgax.training.schedule import Schedule
from pgax.training.schedule import schedule as make_schedule
from pgax.training.setup import check_counts, check_sweep, host_env_name, training_runner
from pgax.training.trainer import CHECKPOINT_NAME, Trainer, refuse_to_overwrite, resume_ignores

__all__ = ["CHECKPOINT_NAME", "MAX_STEPS", "Run", "load_agent", "make_runner", "train"]

MAX_STEPS = 2**31 - 1  # the compiled loop's counters are int32


def train(algo: str, env, steps: int, seeds: int = 1, *, seed: int = 0, sweep=None,
          evals: int = 10, eval_episodes: int = 16, progress: bool = True,
          stop_at_return: float | None = None, config=None, callbacks=(), on_eval=None,
          greedy_eval: bool = True, initial_params=None, reference_params=None,
          preset: str | None = None, vectorization: str = "serial", checkpoint=None,
          resume: bool = False, tensorboard=None, actors: int | None = None,
          address: str | None = None, stop_on_divergence: bool = True,
          overwrite: bool = False, **overrides) -> Run:
    """Train `algo` (any name in `pgax.agents.algorithms()`) on `env` for `steps` environment
    steps per run; returns a `Run`.

    `seeds` independent runs (keys split from `seed`) are vmapped; `sweep={"learning_rate":
    [1e-3, 3e-4]}` adds a hyper-parameter axis (values zipped), giving len × seeds runs.
    `overrides` are the algorithm's config fields and the network's (num_envs, learning_rate,
    hidden_sizes, ...); a field it does not have is a ConfigError listing those it has.
    `preset` ("classic", "mujoco", "atari", "minatar", "none") picks a family's published
    hyper-parameters, recognised from the id by default; `overrides` win over it.
    After each of the `evals` chunks, `eval_episodes` episodes are played per run, greedily
    unless `greedy_eval=False`. `stop_at_return` stops at the first evaluation whose mean
    over runs and episodes reaches it; `callbacks` (pgax.training.Callback) see every
    evaluation, with the parameters, and may stop the run; `on_eval(steps, returns[runs,
    episodes])` is a plain function called after each. `reference_params` (one run's network
    parameters, e.g. `run.params(0)`) is kl_pg's fixed reference; training starts from it,
    or from `initial_params` when given.

    `env` may be a pgax or gymnax id (compiled end to end), any Gymnasium id, "envpool:TASK",
    "gymnasium:ID", a function returning a gymnasium.Env (stepped on the host, with
    `vectorization` "serial", "sync" or "async"), or an (env, params) pair of a JAX
    environment (pgax.env_ids.parse). `checkpoint` (a directory) gets checkpoint.safetensors
    and agent.safetensors (what `load_agent` reads) after every evaluation; `resume=True`
    carries on from it (a compiled run bit for bit; a host run with fresh episodes),
    refusing a checkpoint of other arguments. `tensorboard` (a directory) gets TensorBoard
    event files as training goes. `actors=N` runs an algorithm
    with a distributed form (impala) as N Ray actors and one learner, on an embedded local
    Ray instance, or on the cluster at `address` ("auto", "HOST:PORT";
    pgax.runners.distributed). A loss that becomes NaN stops training with a TrainingError,
    unless `stop_on_divergence=False` (every run goes on; `run.metrics` shows which diverged).
    """
    started = time.perf_counter()
    check_counts(seeds=seeds, evals=evals, eval_episodes=eval_episodes)
    # Checked for every environment, though only host environments use it: a typo should not
    # pass silently because this run happened to be compiled.
    check_choice("vectorization", vectorization, VECTORIZATION)
    if stop_at_return is not None and (isinstance(stop_at_return, bool) or not isinstance(
            stop_at_return, int | float) or not math.isfinite(stop_at_return)):
        raise ConfigError(f"stop_at_return is {stop_at_return!r}; it must be a finite number "
                          "(a mean evaluation return), or None.")
    if isinstance(steps, int) and not isinstance(steps, bool) and steps > MAX_STEPS:
        raise ConfigError(f"steps is {steps:.3g}; pgax counts steps and updates in 32-bit "
                          f"integers, so it must be at most {MAX_STEPS:,} per run.")
    if resume and checkpoint is None:
        raise ConfigError("resume=True needs checkpoint=DIR, the directory a run checkpointed "
                          "into.")
    if checkpoint is not None:
        check_output_directory(checkpoint, "checkpoint")
    checkpoint_path = None if checkpoint is None else Path(checkpoint) / CHECKPOINT_NAME
    if not resume:
        refuse_to_overwrite(checkpoint_path, overwrite)
    if config is None:
        config = make_config(algo, **presets.overrides_for(env, algo, preset, overrides))
    elif overrides:
        config = with_overrides(config, **overrides)
    if config is not None and config.name != algo:
        raise ConfigError(f"config is a {config.name} config ({type(config).__name__}), but "
                          f"algo is {algo!r}; pass the config of {algo}, or algo="
                          f"{config.name!r}.")
    sweep = check_sweep(sweep, config)
    plan = make_schedule(steps, evals, config.steps_per_iteration)
    extended_from = extension_of(checkpoint_path, steps, config) if resume else None
    if extended_from is not None:  # the finished run's chunks, and more of the same length
        plan = Schedule(extended_from.chunk, math.ceil(plan.iterations / extended_from.chunk),
                        plan.steps_per_iteration)
    # What the run is, apart from its runner's kind and environment name: a checkpoint of
    # another run is refused by it before anything is built or compiled.
    identity = dict(actors=actors, algo=algo, steps=steps, evals=evals, seeds=seeds,
                    seed=seed, sweep=sweep, eval_episodes=eval_episodes,
                    greedy_eval=greedy_eval, iterations=plan.iterations, chunk=plan.chunk,
                    config=dataclasses.asdict(config))
    if resume:
        from pgax.io.checkpoint import check_training_checkpoint

        check_training_checkpoint(checkpoint_path, identity, resume_ignores(extended_from))
    runner = training_runner(env, config, plan, seeds=seeds, seed=seed, sweep=sweep,
                             eval_episodes=eval_episodes, greedy_eval=greedy_eval,
                             initial_params=initial_params, reference_params=reference_params,
                             vectorization=vectorization, actors=actors, address=address)
    identity = dict(runner=runner.kind,
                    env=host_env_name(env) if env_ids.parse(env).on_host else runner.env_name,
                    **identity)
    chosen = [cb.StopAtReturn(stop_at_return)] if stop_at_return is not None else []
    chosen += [cb.OnEval(on_eval)] if on_eval is not None else []
    chosen += [cb.ProgressBar(f"{algo} {runner.env_name}")] if progress else []
    chosen += [cb.TensorBoard(tensorboard)] if tensorboard is not None else []
    chosen += [cb.Checkpoint(checkpoint_path)] if checkpoint_path is not None else []
    trainer = Trainer(runner, plan, identity, [*chosen, *callbacks], started,
                      stop_on_divergence=stop_on_divergence)
    try:
        if resume:
            trainer.resume(checkpoint_path, extended_from)
        history = trainer.fit()
    finally:
        runner.close()
    return Run(algo=algo, env=runner.env_name, config=config, seeds=seeds, sweep=sweep,
               steps=history.eval_steps[-1], metrics=history.metrics(),
               eval_steps=np.asarray(history.eval_steps),
               eval_returns=np.stack(history.eval_returns),
               wall_clock_s=time.perf_counter() - started, compile_s=trainer.compile_s,
               train_s=trainer.train_seconds(), final_state=runner.final_state(),
               solved_at_s=trainer.solved_at_s, greedy_eval=greedy_eval, runner=runner.kind,
               agent=runner.agent, options=dict(
                   env=env if isinstance(env, str) else runner.env_name, steps=steps,
                   seeds=seeds, seed=seed, sweep=sweep, evals=evals,
                   eval_episodes=eval_episodes, greedy_eval=greedy_eval,
                   stop_at_return=stop_at_return, vectorization=vectorization,
                   actors=actors, address=address))


def check_output_directory(directory, name: str = "out") -> None:
    """`directory` must be a directory pgax can write in, or one it can make, checked before
    anything is compiled: not a file, not an empty name, not read-only."""
    import os
    import tempfile

    if str(directory) == "":
        raise ConfigError(f"{name} is empty; give a directory to write the run to.")
    path = Path(directory)
    if path.exists() and not path.is_dir():
        raise ConfigError(f"{name} is {path}, which is a file; give a directory.")
    existing = path.absolute()
    while not existing.exists():  # nothing is made here: a later refusal leaves no trace
        existing = existing.parent
    if not existing.is_dir():
        raise ConfigError(f"{name} is {path}, but {existing} is a file; give a directory.")
    try:
        descriptor, probe = tempfile.mkstemp(prefix=".pgax-write-test-", dir=existing)
        os.close(descriptor)
        os.unlink(probe)
    except OSError as error:
        reason = error.strerror or str(error)
        raise ConfigError(f"{name} is {path}, where pgax cannot write ({reason}); give a "
                          "writable directory.") from error


def extension_of(checkpoint_path, steps: int, config) -> Schedule | None:
    """The schedule of the finished run in `checkpoint_path` when `steps` asks for more than
    it did (resume then extends it), else None (resume carries on or refuses as usual)."""
    from pgax.errors import CheckpointError
    from pgax.io.checkpoint import TRAINING_FORMAT, read_metadata

    if checkpoint_path is None or not Path(checkpoint_path).is_file():
        return None
    try:
        saved = read_metadata(checkpoint_path, TRAINING_FORMAT)
        identity, progress = saved["identity"], saved["progress"]
        before = int(identity["steps"])
        chunk, iterations = int(identity["chunk"]), int(identity["iterations"])
    except (CheckpointError, KeyError, TypeError, ValueError):
        return None  # resume names what is wrong with it
    if isinstance(steps, bool) or not isinstance(steps, int) or steps <= before:
        return None
    if not progress.get("finished"):
        raise CheckpointError(
            f"{checkpoint_path} holds an unfinished run of {before} steps; resume it with "
            f"steps={before} first, then extend the finished run to {steps}.")
    if config.steps_per_iteration * iterations < before:
        return None
    return Schedule(chunk, math.ceil(iterations / chunk), config.steps_per_iteration)


def make_runner(algo: str, env, config=None, **overrides):
    """(CompiledRunner, env name) of `algo` on a JAX environment (a pgax or gymnax id, or an
    (env, params) pair), with `config` or the algorithm's defaults and `overrides`: the
    pieces `pgax.train` compiles, for stepping a runner by hand."""
    config = config if config is not None else make_config(algo, **overrides)
    return setup.make_runner(env, config)


def load_agent(path):
    """The agent a `Run.save(directory)` wrote, from the directory or its agent.safetensors: a
    TrainedAgent, which unpacks as (agent, final AgentState stacked over runs, normalisation
    statistics included) and acts.

        trained = pgax.load_agent("runs/ppo-CartPole-v1")
        action = trained.act(observation)                  # greedy, normalisation applied
        agent, state = trained                             # the pieces
        params_of_run_0 = trained.params(0)
    """
    from pgax.agents import config_from_dict, make_agent
    from pgax.errors import CheckpointError
    from pgax.io.checkpoint import load_agent_state, read_metadata
    from pgax.spaces import ActionSpec
    from pgax.training.evaluation import TrainedAgent

    path = Path(path)
    path = path / "agent.safetensors" if path.is_dir() else path
    saved = read_metadata(path)
    try:
        config = config_from_dict(saved["algo"], dict(saved["config"]))
        spec = ActionSpec(**{k: tuple(v) if isinstance(v, list) else v
                             for k, v in saved["action_spec"].items()})
        agent = make_agent(config, spec, tuple(saved["observation_shape"]))
        runs = int(saved["runs"])
        if "env" not in saved:
            raise KeyError("env")
    except (KeyError, TypeError, ValueError) as error:
        raise CheckpointError(f"{path} has no usable agent description ({error}); it was not "
                              "written by Run.save.") from error
    one = agent.init(jax.random.PRNGKey(0), 1)
    template = jax.tree.map(lambda x: jnp.broadcast_to(x, (runs, *jnp.shape(x))), one)
    return TrainedAgent(agent, load_agent_state(path, template), dict(saved))


def evaluate(agent, episodes: int = 16, env=None, greedy: bool = True, run: int = 0,
             seed: int = 0, video=None, video_episodes: int = 1) -> dict:
    """Returns and lengths of `episodes` fresh episodes of a saved agent (a run directory,
    its agent.safetensors, or a `load_agent` result) on `env` (default: the one it trained
    on), compiled on JAX environments; their mean, std and IQM. `video="out.gif"` (or .mp4)
    also renders `video_episodes` episodes with Gymnasium's environment of that id.

        report = pgax.evaluate("runs/ppo-CartPole-v1", episodes=32)
        report["return_mean"], report["returns"], report["lengths"]
    """
    from pgax.training.evaluation import TrainedAgent, record_video
    from pgax.training.evaluation import evaluate as evaluate_episodes

    trained = agent if isinstance(agent, TrainedAgent) else load_agent(agent)
    report = evaluate_episodes(trained, episodes, env, greedy, run, seed)
    if video is not None:
        report["video"] = record_video(trained, video, env, video_episodes, greedy, run, seed)
    return report
