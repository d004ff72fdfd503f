"""pgax's one progress bar, and running a compiled loop in chunks so that it can move."""

from __future__ import annotations

from collections.abc import Callable

import jax
import numpy as np


class ProgressBar:
    """A rich progress bar of `total` units with optional text fields after the count
    (steps/s, the latest return); `show=False` draws nothing. A context manager."""

    def __init__(self, description: str, total: float, unit: str = "", fields=(),
                 show: bool = True):
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        count = "{task.completed:,.0f}/{task.total:,.0f}" + (f" {unit}" if unit else "")
        columns = [TextColumn("{task.description}"), BarColumn(), TextColumn(count)]
        columns += [TextColumn(f"{{task.fields[{name}]}}") for name in fields]
        self.progress = Progress(*columns, TimeElapsedColumn(), disable=not show)
        self.progress.__enter__()
        self.task = self.progress.add_task(description, total=total,
                                           **{name: "" for name in fields})

    def update(self, completed: float, **fields) -> None:
        self.progress.update(self.task, completed=completed, **fields)

    def close(self) -> None:
        if self.progress is not None:
            self.progress.__exit__(None, None, None)
            self.progress = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def run_in_chunks(step: Callable, state, total: int, chunk: int, description: str,
                  on_chunk: Callable | None = None, show: bool = True):
    """Call `state, metrics = step(state, n)` until `total` iterations are done.

    `step` is a jitted function with a static `n`; at most two sizes are compiled (`chunk`
    and the remainder). Metrics are pytrees with the iteration axis at `axis=1` (runs vmapped
    first); they are concatenated along it. `on_chunk(state, done)` runs after each chunk.
    """
    pieces = []
    done = 0
    with ProgressBar(description, total, show=show) as progress:
        while done < total:
            n = min(chunk, total - done)
            state, metrics = step(state, n)
            jax.block_until_ready(metrics)
            pieces.append(jax.tree.map(np.asarray, metrics))
            done += n
            if on_chunk is not None:
                on_chunk(state, done)
            progress.update(done)
    metrics = jax.tree.map(lambda *xs: np.concatenate(xs, axis=1), *pieces)
    return state, metrics


def run_vmapped(run: Callable, state, env_params, total: int, chunks: int, description: str,
                params_axis: int | None = None, on_chunk: Callable | None = None,
                show: bool = True):
    """`run_in_chunks` for a learner's `run(state, env_params, n)`, vmapped over the runs in
    `state` (and over `env_params` when `params_axis` is 0), in about `chunks` chunks."""
    step = jax.jit(jax.vmap(run, (0, params_axis, None)), static_argnums=2)
    return run_in_chunks(lambda s, n: step(s, env_params, n), state, total,
                         max(1, total // chunks), description, on_chunk=on_chunk, show=show)
