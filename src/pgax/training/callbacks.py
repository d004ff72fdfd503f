"""Callbacks on the training loop: everything that observes a run, or may stop it.

    class Watch(pgax.training.Callback):
        def on_evaluation(self, event):
            print(event.steps, event.returns.mean())    # returns [runs, episodes]
            if event.returns.mean() >= 475:
                event.stop()

    pgax.train("ppo", "CartPole-v1", 300_000, callbacks=[Watch()])

A callback overrides any of `on_start(trainer)`, `on_iterations(trainer, steps)` (a host
runner reports inside a chunk, for a smooth progress bar), `on_evaluation(event)` and
`on_end(trainer)`. Callbacks run in the order of their `order` (lower first; equal orders
keep the order given): stopping rules first (−100), TensorBoard (−75, its events flushed
before the checkpoint of the same evaluation), then the checkpoint (−50, so that it is written
before any user code runs), the user's at 0, the progress bar at 50.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np


@dataclasses.dataclass
class Evaluation:
    """What a callback sees after each chunk: the chunk's index, the steps done per run, the
    chunk's metrics [iterations, runs] and the evaluation's returns [runs, episodes]."""

    trainer: object
    index: int
    steps: int
    metrics: dict
    returns: np.ndarray

    @property
    def params(self):
        """Every run's network parameters now, stacked over runs (on the host)."""
        return self.trainer.runner.agent_states().params

    @property
    def agent_states(self):
        return self.trainer.runner.agent_states()

    @property
    def mean_return(self) -> float:
        return float(np.mean(self.returns))

    def stop(self) -> None:
        """End training after this evaluation (the checkpoint marks the run finished)."""
        self.trainer.stopping = True

    @property
    def stopping(self) -> bool:
        """Whether this is the last evaluation: asked to stop, or the last chunk."""
        return self.trainer.stopping or self.index + 1 == self.trainer.schedule.chunks


class Callback:
    order = 0

    def on_start(self, trainer) -> None:
        pass

    def on_iterations(self, trainer, steps: float) -> None:
        pass

    def on_evaluation(self, event: Evaluation) -> None:
        pass

    def on_end(self, trainer) -> None:
        pass


class StopAtReturn(Callback):
    """Stop at the first evaluation whose mean return over runs and episodes reaches
    `threshold`; the trainer records the wall-clock time (`solved_at_s`)."""

    order = -100

    def __init__(self, threshold: float):
        self.threshold = float(threshold)

    def on_evaluation(self, event: Evaluation) -> None:
        if event.mean_return >= self.threshold:
            event.trainer.mark_solved()
            event.stop()


class OnEval(Callback):
    """Calls `function(steps, returns[runs, episodes])` after every evaluation."""

    def __init__(self, function):
        self.function = function

    def on_evaluation(self, event: Evaluation) -> None:
        self.function(event.steps, event.returns)


class ProgressBar(Callback):
    """pgax's progress bar (pgax.io.progress): steps per run, steps/s over all runs, the
    latest evaluation's mean return."""

    order = 50

    def __init__(self, description: str):
        self.description = description
        self.bar = None

    def on_start(self, trainer) -> None:
        from pgax.io.progress import ProgressBar as Bar

        self.bar = Bar(self.description, trainer.schedule.total_steps, "steps",
                       fields=("rate", "ret"))
        self.last_return = float("nan")
        if trainer.history.eval_returns:
            self.last_return = float(np.mean(trainer.history.eval_returns[-1]))
            self._show(trainer, trainer.history.eval_steps[-1])

    def _show(self, trainer, steps: float) -> None:
        elapsed = trainer.train_seconds()
        rate = steps * trainer.runner.runs / elapsed if elapsed > 0 else float("nan")
        self.bar.update(steps, rate=f"{rate:,.0f} steps/s",
                        ret=f"eval return {self.last_return:.1f}")

    def on_iterations(self, trainer, steps: float) -> None:
        self._show(trainer, steps)

    def on_evaluation(self, event: Evaluation) -> None:
        self.last_return = event.mean_return
        self._show(event.trainer, event.steps)

    def on_end(self, trainer) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


class TensorBoard(Callback):
    """TensorBoard event files in `directory` as training goes (pgax.io.tensorboard):
    `train/NAME` averaged over runs, `train_runs/NAME/run_R` per run, `eval/...`. A resumed
    run rewrites them from the checkpoint's history, so every point is there exactly once.

    Nothing is opened, and no earlier event file removed, until the first evaluation: a run
    that fails before it leaves the directory as it was."""

    order = -75

    def __init__(self, directory):
        self.directory = Path(directory)
        self.log = None

    def _open(self, trainer) -> None:
        from pgax.io.tensorboard import TensorBoardLog

        if self.directory.is_dir():
            # Written afresh: a replaced run's events would show as a second run, and a
            # resumed run's file may hold an evaluation the checkpoint never reached (this
            # callback flushes before the checkpoint is written) or lack one.
            for old in self.directory.glob("events.out.tfevents.*"):
                old.unlink()
        self.log = TensorBoardLog(self.directory, trainer.schedule.steps_per_iteration,
                                  trainer.runner.runs)
        earlier = trainer.history.eval_steps[:-1]  # the evaluation being handled is logged next
        if earlier:  # resumed: every point before it, from the checkpoint, once
            chunk = trainer.schedule.chunk
            metrics = {name: values[:len(earlier) * chunk]
                       for name, values in trainer.history.metrics().items()}
            self.log.iterations(0, metrics)
            for steps, returns in zip(earlier, trainer.history.eval_returns, strict=False):
                self.log.evaluation(steps, returns)

    def on_evaluation(self, event: Evaluation) -> None:
        if self.log is None:
            self._open(event.trainer)
        self.log.iterations(event.index * event.trainer.schedule.chunk, event.metrics)
        self.log.evaluation(event.steps, event.returns)

    def on_end(self, trainer) -> None:
        if self.log is not None:
            self.log.close()
            self.log = None


class MetricsCSV(Callback):
    """`path` (metrics.csv) rewritten atomically after every evaluation with every iteration
    so far: steps, run, and each metric."""

    def __init__(self, path):
        self.path = Path(path)

    def on_evaluation(self, event: Evaluation) -> None:
        from pgax.training.results import write_metrics_csv

        write_metrics_csv(self.path, event.trainer.history.metrics(),
                          event.trainer.schedule.steps_per_iteration)


class RunConfigFile(Callback):
    """config.yaml (a `describe_run` description) at the first evaluation; `Run.save`
    rewrites it at the end. A run killed before its end can then be resumed with `pgax train
    --from RUN_DIR --out RUN_DIR --resume`; it is written only once training has begun, after
    every refusal, so that it replaces nothing a user had."""

    def __init__(self, path, described: dict):
        self.path, self.described, self.written = Path(path), described, False

    def on_evaluation(self, event: Evaluation) -> None:
        from pgax.training.results import write_run_config

        if not self.written:
            write_run_config(self.path, self.described)
            self.written = True


class Checkpoint(Callback):
    """The training checkpoint (`checkpoint.safetensors` in a directory) after every
    evaluation, written atomically: the runner's whole state and the history so far; and
    beside it agent.safetensors, every run's agent so far, which `pgax eval` and
    `pgax.load_agent` read while the run goes on or after it was killed.

    It runs after the stopping rules and before the user's callbacks, so that a callback
    that raises (or a Ctrl-C there) still finds this evaluation checkpointed; when a later
    callback stops the run, the checkpoint is marked finished at the end."""

    order = -50

    def __init__(self, path):
        self.path = Path(path)
        self.finished = False

    def on_evaluation(self, event: Evaluation) -> None:
        self.finished = event.stopping
        event.trainer.save_checkpoint(self.path, finished=self.finished)
        event.trainer.save_agent(self.path.with_name("agent.safetensors"))

    def on_end(self, trainer) -> None:
        if trainer.stopping and not self.finished and trainer.history.eval_steps:
            trainer.save_checkpoint(self.path, finished=True)
            self.finished = True


class WandB(Callback):
    """Metrics and config to Weights & Biases (https://wandb.ai) as training goes: after
    every evaluation, each metric's mean over the chunk and the runs (`train/NAME`) and the
    evaluation's mean, min and max return (`eval/...`), at the environment step;
    `config` (the run's config.yaml description) as the W&B run's config. WANDB_MODE=offline
    (or mode="offline") keeps everything on disk for a later `wandb sync`."""

    def __init__(self, project: str = "pgax", name: str | None = None, config=None,
                 directory=None, mode: str | None = None):
        self.project, self.name, self.config = project, name, config or {}
        self.directory, self.mode = directory, mode
        self.run = None

    def on_start(self, trainer) -> None:
        from pgax.errors import ConfigError

        if trainer.first_chunk >= trainer.schedule.chunks:
            return  # a finished run resumed: nothing to add
        try:
            import wandb
        except ImportError as error:
            raise ConfigError("--wandb needs wandb; install it with pip install "
                              "'pgax[wandb]'.") from error
        if self.directory is not None:
            Path(self.directory).mkdir(parents=True, exist_ok=True)
        self.run = wandb.init(project=self.project, name=self.name, config=self.config,
                              dir=None if self.directory is None else str(self.directory),
                              mode=self.mode, reinit="create_new")

    def on_evaluation(self, event: Evaluation) -> None:
        if self.run is None:
            return
        logged = {f"train/{k}": float(np.mean(v)) for k, v in event.metrics.items()}
        returns = np.asarray(event.returns, np.float64)
        logged.update({"eval/return_mean": float(returns.mean()),
                       "eval/return_min": float(returns.min()),
                       "eval/return_max": float(returns.max())})
        self.run.log(logged, step=int(event.steps))

    def on_end(self, trainer) -> None:
        if self.run is not None:
            self.run.finish()
            self.run = None
