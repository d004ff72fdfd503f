"""TensorBoard event files of a training run, written while it trains (tensorboardX).

    tensorboard --logdir runs/ppo-CartPole-v1/tensorboard

Scalars, all against environment steps per run:
- `train/NAME`: every update's metric (policy_loss, value_loss, entropy, approx_kl,
  episode_return of the training episodes that ended, ...), the mean over runs; and, with
  several runs, `train_runs/NAME/run_R` for each run;
- `eval/return_mean`, `eval/return_std` (over runs), `eval/return_run_R`.
A resumed run appends a new event file to the same directory.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np


class TensorBoardLog:
    """Writes a run's metrics to `directory` as they arrive; `close()` flushes them."""

    def __init__(self, directory, steps_per_iteration: int, runs: int):
        from tensorboardX import SummaryWriter

        self.directory = Path(directory)
        self.writer = SummaryWriter(str(self.directory))
        self.steps_per_iteration = steps_per_iteration
        self.runs = runs

    def iterations(self, first: int, metrics: dict) -> None:
        """Metrics [iterations, runs] of iterations first, first + 1, ...; NaN (an iteration
        in which no episode ended) is skipped."""
        for name, values in metrics.items():
            values = np.asarray(values, np.float64).reshape(len(values), -1)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                means = np.nanmean(values, axis=1)
            for offset, row in enumerate(values):
                step = (first + offset + 1) * self.steps_per_iteration
                if math.isfinite(means[offset]):
                    self.writer.add_scalar(f"train/{name}", means[offset], step)
                if self.runs > 1:
                    for run, value in enumerate(row):
                        if math.isfinite(value):
                            self.writer.add_scalar(f"train_runs/{name}/run_{run}", value, step)

    def evaluation(self, step: int, returns) -> None:
        """Evaluation returns [runs, episodes] after `step` environment steps per run."""
        per_run = np.asarray(returns, np.float64).reshape(self.runs, -1).mean(axis=1)
        self.writer.add_scalar("eval/return_mean", per_run.mean(), step)
        self.writer.add_scalar("eval/return_std", per_run.std(), step)
        for run, value in enumerate(per_run):
            self.writer.add_scalar(f"eval/return_run_{run}", value, step)
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def read_scalars(directory) -> dict[str, list[tuple[int, float]]]:
    """{tag: [(step, value), ...]} of every event file in `directory`, in file order: the
    TFRecord framing read directly, so that reading needs no TensorFlow or TensorBoard."""
    from tensorboardX.proto import event_pb2

    scalars: dict[str, list[tuple[int, float]]] = {}
    for path in sorted(Path(directory).glob("events.out.tfevents.*")):
        data = path.read_bytes()
        position = 0
        while position + 12 <= len(data):
            length = int.from_bytes(data[position:position + 8], "little")
            record = data[position + 12:position + 12 + length]
            position += 12 + length + 4  # length, its CRC, the record, the record's CRC
            event = event_pb2.Event.FromString(record)
            for value in event.summary.value:
                scalars.setdefault(value.tag, []).append((event.step, value.simple_value))
    return scalars
