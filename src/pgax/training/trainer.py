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
                 started: float | None = None, stop_on_divergence: bool = True):
        self.runner, self.schedule, self.identity = runner, schedule, identity
        # False: a run whose losses became NaN goes on (its lane is harmless in a vmapped
        # program), for a caller that judges each run itself, like pgax.tune's trials.
        self.stop_on_divergence = stop_on_divergence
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

    def save_agent(self, path) -> None:
        """Every run's agent as it is now, in the agent.safetensors form `Run.save` writes: a
        run that has not finished (or was killed) can be loaded (`pgax.load_agent`) and
        evaluated (`pgax eval`) at its last evaluation."""
        import dataclasses

        from pgax.io.checkpoint import save_agent_state

        agent = self.runner.agent
        save_agent_state(path, self.runner.agent_states(), {
            "algo": self.identity["algo"], "env": self.runner.env_name,
            "runs": self.runner.runs, "config": self.identity["config"],
            "action_spec": dataclasses.asdict(agent.action_spec),
            "observation_shape": list(agent.observation_shape)})

    def resume(self, path, extended_from: Schedule | None = None) -> None:
        """Carry on from the checkpoint at `path`; CheckpointError if another run wrote it.
        Checked before anything is compiled, so a wrong checkpoint is refused at once.
        `extended_from` (the finished run's schedule) extends a finished run to this
        trainer's schedule: its steps and iterations may differ, and every run's step-size
        annealing is stretched to the new number of iterations."""
        from pgax.io.checkpoint import load_training_state

        ignored = resume_ignores(extended_from)
        loaded, arrays, description = load_training_state(path, self.runner.state_arrays(),
                                                          self.identity, ignored)
        saved = description["progress"]
        check_progress(path, saved, arrays)
        self.first_chunk = self.schedule.chunks if saved.get("finished") else int(
            saved["chunks"])
        if extended_from is not None:
            self.first_chunk = int(saved["chunks"])
            loaded = stretch_annealing(loaded, self.schedule.iterations
                                       / extended_from.iterations)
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
                if self.stop_on_divergence:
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


def resume_ignores(extended_from: Schedule | None) -> tuple[str, ...]:
    """What of a run's identity may differ from its checkpoint's: when a finished run is
    extended, its steps and iterations."""
    return ("steps", "iterations") if extended_from is not None else ()


def check_progress(path, progress, arrays: dict) -> None:
    """A checkpoint's progress and history, validated as a whole before anything is loaded:
    CheckpointError naming the first field that is missing or does not agree."""
    try:
        chunks = progress["chunks"]
        steps = progress["steps"]
        if isinstance(chunks, bool) or not isinstance(chunks, int) or chunks < 1:
            raise ValueError(f"chunks is {chunks!r}")
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
            raise ValueError(f"steps is {steps!r}")
        for name in ("finished",):
            if not isinstance(progress.get(name, False), bool):
                raise ValueError(f"{name} is {progress[name]!r}")
        eval_steps = np.asarray(arrays["eval_steps"])
        eval_returns = np.asarray(arrays["eval_returns"])
        if len(eval_steps) != chunks or len(eval_returns) != chunks:
            raise ValueError(f"{chunks} chunks but {len(eval_steps)} evaluation steps and "
                             f"{len(eval_returns)} evaluations")
        if int(eval_steps[-1]) != steps or np.any(np.diff(eval_steps) <= 0):
            raise ValueError("the evaluation steps do not end at the steps done")
    except (KeyError, TypeError, ValueError, IndexError) as error:
        raise CheckpointError(f"checkpoint {path} has an inconsistent description of its run "
                              f"({error}); nothing was loaded.") from error


def stretch_annealing(tree, factor: float):
    """`tree` with every AgentState's total_updates multiplied by `factor`: the linear
    annealing α₀·max(0, 1 − updates/total_updates) of a run extended to `factor` times its
    iterations."""
    import jax

    from pgax.agents.base import AgentState

    def stretch(node):
        if isinstance(node, AgentState) and "total_updates" in node.hyper:
            total = np.asarray(node.hyper["total_updates"], np.float64)
            return node._replace(hyper=dict(node.hyper, total_updates=np.asarray(
                np.round(total * factor), np.float32)))
        return node

    return jax.tree.map(stretch, tree, is_leaf=lambda node: isinstance(node, AgentState))


def refuse_to_overwrite(path, overwrite: bool = False) -> None:
    """A run that does not resume may replace a finished pgax training checkpoint only with
    `overwrite`; an unfinished one never (resume it, or train elsewhere)."""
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
            f"{path} holds an unfinished run ({progress.get('steps')} steps done); carry it "
            "on with --resume (pgax.train's resume argument), or train into another "
            "directory.")
    if not overwrite:
        raise CheckpointError(
            f"{path} holds a finished run ({progress.get('steps')} steps); replace it with "
            "--overwrite (pgax.train's overwrite argument), extend it with --resume and more "
            "steps, or train into another directory.")


__all__ = ["CHECKPOINT_NAME", "History", "Trainer", "check_finite",
           "refuse_to_overwrite"]
