"""What the trainer needs of a runner (pgax.training.trainer.Trainer drives any of them).

A runner holds the state of every run it trains (the runs of a seed × sweep grid) and:

- `compile()`: compiles what it can ahead of time (the trainer times it apart from training);
- `train_and_evaluate(index, report)`: trains chunk `index` of the schedule and evaluates;
  returns (metrics {name: [iterations, runs]}, returns [runs, episodes]); it may call
  `report(steps_per_run)` inside the chunk, for progress;
- `state_arrays()` / `load_state(arrays, meta, first_chunk)`: its state as named pytrees of
  arrays (and a JSON-able `state_meta()`), for checkpoints;
- `agent_states()`: every run's agent state, stacked over runs, on the host;
- `final_state()`: what `Run.final_state` holds (has `.agent`);
- `compile_seconds`: compilation done so far, including any inside training;
- `untimed_seconds`: other time spent inside `train_and_evaluate` that is not training (a
  host runner's evaluation episodes), excluded from the training time as compilation is;
- `runs`, `kind` ("compiled", "host", ...), `env_name`, `agent`, and `close()`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Protocol

import numpy as np


class TrainingRunner(Protocol):
    kind: str
    runs: int
    env_name: str
    agent: object
    compile_seconds: float
    untimed_seconds: float

    def compile(self) -> None: ...

    def train_and_evaluate(self, index: int, report: Callable[[float], None]
                           ) -> tuple[dict[str, np.ndarray], np.ndarray]: ...

    def state_arrays(self) -> dict: ...

    def state_meta(self) -> dict: ...

    def load_state(self, arrays: dict, meta: dict, first_chunk: int) -> None: ...

    def agent_states(self): ...

    def final_state(self): ...

    def close(self) -> None: ...


def check_rollouts_fit(runs: int, config, observation_size: int | None) -> None:
    """ConfigError, before anything is built, when one iteration's rollouts of every run
    cannot fit in memory: each transition holds at least the observation and the next one, a
    reset observation drawn ahead for it (the compiled runner), and eight scalars (action,
    log-probability, value, reward, end flags, head output), in float32. A host run checks
    before its environments exist, so without the observations (`observation_size` None)."""
    from pgax._checks import check_fits_in_memory

    transitions = runs * config.num_envs * config.rollout_length
    values = 8 if observation_size is None else 3 * observation_size + 8
    each = ("at least 8 values each" if observation_size is None else
            f"{values:,} values each with the observations")
    check_fits_in_memory(
        transitions * values * 4,
        f"{runs:,} runs × num_envs {config.num_envs:,} × rollout_length "
        f"{config.rollout_length:,} are {transitions:.3g} transitions in every rollout, of "
        f"{each}", "lower num_envs, rollout_length or the number of runs (seeds × sweep "
        "points)")


def episode_metrics(return_sum, episodes, length_sum, xp=np) -> dict:
    """The mean return and length of the episodes that ended in an iteration (NaN if none),
    and how many ended: the one definition both runners report."""
    return {
        "episode_return": xp.where(episodes > 0, return_sum / xp.maximum(episodes, 1), xp.nan),
        "episode_length": xp.where(episodes > 0, length_sum / xp.maximum(episodes, 1), xp.nan),
        "episodes": episodes,
    }


@dataclasses.dataclass
class FinalStates:
    """The final agent states of a run's runs, stacked over runs (`Run.final_state` of a
    runner whose whole state is not one pytree)."""

    agent: object
