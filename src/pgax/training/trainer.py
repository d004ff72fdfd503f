"""The one training loop, for every runner.

    trainer = Trainer(runner, schedule, identity, callbacks=[ProgressBar("ppo CartPole-v1")])
    trainer.resume(path)          # optional: carry on from a checkpoint
    history = trainer.fit()

A runner (pgax.runners.protocol.TrainingRunner: the compiled one, the host one, or any other)
trains a chunk of iterations and evaluates. The trainer owns what every run needs around
that: chunking (pgax.training.schedule), the finiteness check, the history, stopping,
checkpoint and resume, and the times (compilation apart from training); everything that
only observes a run is a callback (pgax.training.callbacks).
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from pgax.errors import CheckpointError, TrainingError
from pgax.training.callbacks import Callback, Evaluation
from pgax.training.schedule import Schedule

CHECKPOINT_NAME = "checkpoint.safetensors"


@dataclasses.dataclass
class History:
    """Metrics of every iteration [iterations, runs] and every evaluation so far."""

    pieces: list = dataclasses.field(default_factory=list)  # per chunk: name -> [chunk, runs]
    eval_steps: list = dataclasses.field(default_factory=list)
    eval_returns: list = dataclasses.field(default_factory=list)  # [runs, episodes] each

    def metrics(self) -> dict:
        if not self.pieces:
            return {}
        return {k: np.concatenate([p[k] for p in self.pieces]) for k in self.pieces[0]}

    def arrays(self) -> dict:
        arrays = {f"metrics/{k}": v for k, v in self.metrics().items()}
        arrays["eval_steps"] = np.asarray(self.eval_steps, np.int64)
        arrays["eval_returns"] = np.stack(self.eval_returns)
        return arrays

    @classmethod
    def from_arrays(cls, arrays: dict, metric_names) -> History:
        names = metric_names or [k[len("metrics/"):] for k in arrays if k.startswith("metrics/")]
        return cls([{name: arrays[f"metrics/{name}"] for name in names}],
                   [int(x) for x in arrays["eval_steps"]], list(arrays["eval_returns"]))


def check_finite(metrics: dict, steps: int) -> None:
    for name in ("policy_loss", "value_loss"):
        values = metrics.get(name)
        if values is not None and not np.all(np.isfinite(values)):
            raise TrainingError(
                f"training diverged: {name} became NaN or infinite by step {steps}; lower "
                "learning_rate, keep max_grad_norm set, or normalise observations/rewards.")


class Trainer:
    def __init__(self, runner, schedule: Schedule, identity: dict, callbacks=(),
                 started: float | None = None):
        self.runner, self.schedule, self.identity = runner, schedule, identity
        self.callbacks: list[Callback] = sorted(callbacks, key=lambda c: c.order)
        self.started = time.perf_counter() if started is None else started
        self.history = History()
        self.first_chunk = 0
        self.stopping = False
        self.solved_at_s: float | None = None
        self.compile_s = 0.0
        self._earlier_train_s = 0.0
        self._train_started: float | None = None
        self._compile_at_start = 0.0
        self._untimed_at_start = 0.0
        self._callback_seconds = 0.0  # in callbacks (checkpoints, logs, the user's): not training

    # ---- time ----------------------------------------------------------------------------

    def train_seconds(self) -> float:
        """Training time so far, compilation excluded, over every session of the run."""
        if self._train_started is None:
            return self._earlier_train_s
        untimed = self._untimed() - self._untimed_at_start + self._callback_seconds
        return time.perf_counter() - self._train_started - untimed + self._earlier_train_s

    def _untimed(self) -> float:
        return self.runner.compile_seconds + getattr(self.runner, "untimed_seconds", 0.0)

    def mark_solved(self) -> None:
        if self.solved_at_s is None:
            self.solved_at_s = time.perf_counter() - self.started

    # ---- checkpoints -----------------------------------------------------------------------

    def save_checkpoint(self, path, finished: bool) -> None:
        from pgax.io.checkpoint import save_training_state

        progress = {"chunks": len(self.history.eval_steps), "steps": self.history.eval_steps[-1],
                    "finished": bool(finished), "solved_at_s": self.solved_at_s,
                    "compile_s": self.compile_s + self.runner.compile_seconds
                    - self._compile_at_start, "train_s": self.train_seconds(),
                    "metric_names": list(self.history.pieces[-1]),
                    "runner": self.runner.state_meta()}
        save_training_state(path, self.runner.state_arrays(), self.history.arrays(),
                            {"identity": self.identity, "progress": progress})

    def resume(self, path) -> None:
        """Carry on from the checkpoint at `path`; CheckpointError if another run wrote it.
        Checked before anything is compiled, so a wrong checkpoint is refused at once."""
        from pgax.io.checkpoint import load_training_state

        loaded, arrays, description = load_training_state(path, self.runner.state_arrays(),
                                                          self.identity)
        saved = description["progress"]
        self.first_chunk = self.schedule.chunks if saved.get("finished") else int(
            saved["chunks"])
        self.runner.load_state(loaded, saved.get("runner", {}), self.first_chunk)
        self.history = History.from_arrays(arrays, saved.get("metric_names"))
        self.compile_s = float(saved.get("compile_s", 0.0))
        self._earlier_train_s = float(saved.get("train_s", 0.0))
        self.solved_at_s = saved.get("solved_at_s")

    # ---- the loop --------------------------------------------------------------------------

    def fit(self) -> History:
        """Train the remaining chunks, evaluating after each; returns the history."""
        runner, schedule = self.runner, self.schedule
        if self.first_chunk < schedule.chunks:
            runner.compile()
        # The runner's compilation so far (building its programs, initialising the runs,
        # compiling ahead of time) is compile_s; what it compiles while training is added.
        self.compile_s += runner.compile_seconds - self._compile_at_start
        self._compile_at_start = runner.compile_seconds
        self._untimed_at_start = self._untimed()
        self._callback_seconds = 0.0
        self._train_started = time.perf_counter()
        for callback in self.callbacks:
            callback.on_start(self)
        try:
            for index in range(self.first_chunk, schedule.chunks):
                metrics, returns = runner.train_and_evaluate(index, self._report)
                steps = (index + 1) * schedule.steps_per_chunk
                check_finite(metrics, steps)
                self.history.pieces.append(metrics)
                self.history.eval_steps.append(steps)
                self.history.eval_returns.append(returns)
                event = Evaluation(self, index, steps, metrics, returns)
                began = time.perf_counter()
                try:
                    for callback in self.callbacks:
                        callback.on_evaluation(event)
                finally:
                    self._callback_seconds += time.perf_counter() - began
                if self.stopping:
                    break
        finally:
            self._earlier_train_s = self.train_seconds()
            self.compile_s += runner.compile_seconds - self._compile_at_start
            self._compile_at_start = runner.compile_seconds
            self._train_started = None
            for callback in self.callbacks:
                callback.on_end(self)
        return self.history

    def _report(self, steps: float) -> None:
        began = time.perf_counter()
        for callback in self.callbacks:
            callback.on_iterations(self, steps)
        self._callback_seconds += time.perf_counter() - began


def refuse_to_overwrite(path) -> None:
    """A run that does not resume may replace only a finished pgax training checkpoint."""
    from pgax.io.checkpoint import TRAINING_FORMAT, read_metadata

    if path is None or not Path(path).exists():
        return
    try:
        progress = read_metadata(path, TRAINING_FORMAT)["progress"]
    except (CheckpointError, KeyError, ValueError, TypeError) as error:
        raise CheckpointError(f"{path} exists and is not a finished pgax training checkpoint "
                              f"({error}); move it, or train into another directory.") from error
    if not progress.get("finished"):
        raise CheckpointError(
            f"{path} holds an unfinished run ({progress.get('steps')} steps done); pass "
            "resume=True (--resume) to carry it on, or train into another directory.")


__all__ = ["CHECKPOINT_NAME", "History", "Trainer", "check_finite",
           "refuse_to_overwrite"]
