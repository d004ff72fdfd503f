"""Run a compiled loop in chunks so the host can show a progress bar between them."""

from __future__ import annotations

from collections.abc import Callable

import jax
import numpy as np


def run_in_chunks(step: Callable, state, total: int, chunk: int, description: str,
                  on_chunk: Callable | None = None, show: bool = True):
    """Call `state, metrics = step(state, n)` until `total` iterations are done.

    `step` is a jitted function with a static `n`; at most two sizes are compiled (`chunk`
    and the remainder). Metrics are pytrees with the iteration axis at `axis=1` (runs vmapped
    first); they are concatenated along it. `on_chunk(state, done)` runs after each chunk.
    """
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    pieces = []
    done = 0
    columns = (TextColumn("{task.description}"), BarColumn(),
               TextColumn("{task.completed}/{task.total}"), TimeElapsedColumn())
    with Progress(*columns, disable=not show, transient=False) as progress:
        task = progress.add_task(description, total=total)
        while done < total:
            n = min(chunk, total - done)
            state, metrics = step(state, n)
            jax.block_until_ready(metrics)
            pieces.append(jax.tree.map(np.asarray, metrics))
            done += n
            if on_chunk is not None:
                on_chunk(state, done)
            progress.update(task, completed=done)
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
