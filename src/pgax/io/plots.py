"""Plots of training runs, drawn on matplotlib `Figure` objects with the Agg canvas and written
atomically; matplotlib's global backend and pyplot's figure list are left alone."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np


def mean_and_band(values: np.ndarray):
    """Mean over runs (axis 1) and a 95 % normal confidence band, mean ± 1.96 SE."""
    mean = np.nanmean(values, axis=1)
    runs = np.sum(np.isfinite(values), axis=1)
    se = np.nanstd(values, axis=1) / np.sqrt(np.maximum(runs, 1))
    return mean, mean - 1.96 * se, mean + 1.96 * se


def new_figure(figsize: tuple[float, float] = (6.4, 4.0)):
    """A matplotlib Figure drawn by the Agg canvas, outside pyplot (nothing global changes,
    and nothing needs closing: the figure is freed with its last reference)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=figsize)
    FigureCanvasAgg(figure)
    return figure


def learning_curve(run, path: Path) -> None:
    """Evaluation return (mean over seeds, 95 % band) and training episode return vs steps."""
    from pgax.io.files import save_figure

    figure = new_figure((6.4, 4.0))
    axis = figure.subplots()
    per_run_eval = run.eval_returns.mean(axis=-1)  # [evals, runs]
    mean, low, high = mean_and_band(per_run_eval)
    policy = "greedy" if run.greedy_eval else "stochastic"
    axis.plot(run.eval_steps, mean, marker="o", label=f"evaluation ({policy}), {run.runs} runs")
    axis.fill_between(run.eval_steps, low, high, alpha=0.25)
    train = run.metrics.get("episode_return")
    if train is not None and np.isfinite(train).any():
        steps = np.arange(1, train.shape[0] + 1) * run.config.steps_per_iteration
        with warnings.catch_warnings():  # an iteration in which no episode ended is NaN
            warnings.simplefilter("ignore", RuntimeWarning)
            per_iteration = np.nanmean(train, axis=1)
        axis.plot(steps, per_iteration, lw=1, alpha=0.7,
                  label="training episodes (sampled actions)")
    axis.set_xlabel("environment steps per run")
    axis.set_ylabel("episode return")
    axis.set_title(f"{run.algo} on {run.env}")
    axis.grid(alpha=0.3)
    axis.legend(loc="lower right")
    save_figure(figure, Path(path))
