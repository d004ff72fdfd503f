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
    """Writes a run's metrics to `directory` as they arrive; `close()` flushes them.

    Each step's scalars go out as one event (one Summary holding every tag): a
    `SummaryWriter.add_scalar` per tag, per run, per update cost a CartPole PPO run of three
    seeds 45 % of its training time."""

    def __init__(self, directory, steps_per_iteration: int, runs: int):
        from tensorboardX.writer import FileWriter

        self.directory = Path(directory)
        self.writer = FileWriter(str(self.directory), max_queue=1000)
        self.steps_per_iteration = steps_per_iteration
        self.runs = runs

    def _write(self, step: int, scalars: list[tuple[str, float]]) -> None:
        from tensorboardX.proto.summary_pb2 import Summary

        values = [Summary.Value(tag=tag, simple_value=value) for tag, value in scalars
                  if math.isfinite(value)]  # NaN: an iteration in which no episode ended
        if values:
            self.writer.add_summary(Summary(value=values), step)

    def iterations(self, first: int, metrics: dict) -> None:
        """Metrics [iterations, runs] of iterations first, first + 1, ..."""
        names = list(metrics)
        table = np.stack([np.asarray(metrics[n], np.float64).reshape(len(metrics[n]), -1)
                          for n in names], axis=1)  # [iterations, metrics, runs]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            means = np.nanmean(table, axis=2).tolist()
        rows = table.tolist()
        for offset in range(len(rows)):
            scalars = [(f"train/{name}", means[offset][i]) for i, name in enumerate(names)]
            if self.runs > 1:
                scalars += [(f"train_runs/{name}/run_{run}", value)
                            for i, name in enumerate(names)
                            for run, value in enumerate(rows[offset][i])]
            self._write((first + offset + 1) * self.steps_per_iteration, scalars)

    def evaluation(self, step: int, returns) -> None:
        """Evaluation returns [runs, episodes] after `step` environment steps per run."""
        per_run = np.asarray(returns, np.float64).reshape(self.runs, -1).mean(axis=1)
        self._write(step, [("eval/return_mean", float(per_run.mean())),
                           ("eval/return_std", float(per_run.std()))]
                    + [(f"eval/return_run_{run}", float(v)) for run, v in enumerate(per_run)])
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
