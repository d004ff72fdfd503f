"""How a run's steps divide into chunks of iterations, each followed by an evaluation."""

from __future__ import annotations

import dataclasses
import math

from pgax.errors import ConfigError


@dataclasses.dataclass(frozen=True)
class Schedule:
    """`chunks` chunks of `chunk` iterations of `steps_per_iteration` environment steps (per
    run). Every chunk has the same length, so a compiled runner compiles one program; a run
    does at least the steps asked for (at most chunk − 1 iterations more), and a step size
    anneals over all of them."""

    chunk: int
    chunks: int
    steps_per_iteration: int

    @property
    def iterations(self) -> int:
        return self.chunk * self.chunks

    @property
    def steps_per_chunk(self) -> int:
        return self.chunk * self.steps_per_iteration

    @property
    def total_steps(self) -> int:
        return self.iterations * self.steps_per_iteration


def schedule(steps, evals: int, steps_per_iteration: int) -> Schedule:
    """The schedule of `steps` environment steps per run with `evals` evaluations."""
    if isinstance(steps, float) and steps.is_integer():
        steps = int(steps)
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < steps_per_iteration:
        raise ConfigError(
            f"steps is {steps!r}; it must be an integer >= num_envs × rollout_length = "
            f"{steps_per_iteration} (one rollout).")
    iterations = math.ceil(steps / steps_per_iteration)
    chunk = math.ceil(iterations / min(evals, iterations))
    return Schedule(chunk, math.ceil(iterations / chunk), steps_per_iteration)
