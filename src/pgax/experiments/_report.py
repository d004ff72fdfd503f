"""What every experiment writes: a PNG of its curves, a CSV of every curve, summary.json."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from pgax.io.files import save_figure, write_csv, write_json


@dataclasses.dataclass
class Curve:
    label: str
    x: np.ndarray
    y: np.ndarray  # the mean over runs
    stderr: np.ndarray | None = None  # standard error over runs, for the band

    @classmethod
    def over_runs(cls, label, x, per_run) -> Curve:
        """Mean and standard error of `per_run` [runs, points] at each x."""
        per_run = np.asarray(per_run, dtype=np.float64)
        stderr = per_run.std(axis=0, ddof=1) / np.sqrt(per_run.shape[0]) if per_run.shape[0] > 1 \
            else None
        return cls(label, np.asarray(x), per_run.mean(axis=0), stderr)

    def summary(self) -> dict:
        """{"first": mean of the first 10 % of the curve, "final": mean of the last 10 %}."""
        tenth = max(1, len(self.y) // 10)
        return {"first": float(np.mean(self.y[:tenth])), "final": float(np.mean(self.y[-tenth:]))}


def moving_average(values, window: int):
    """Mean of the last `window` values at each point (shorter at the start), along axis −1."""
    values = np.asarray(values, dtype=np.float64)
    cumulative = np.cumsum(values, axis=-1)
    shifted = np.concatenate([np.zeros_like(cumulative[..., :window]),
                              cumulative[..., :-window]], axis=-1)[..., : values.shape[-1]]
    counts = np.minimum(np.arange(1, values.shape[-1] + 1), window)
    return (cumulative - shifted) / counts


def plot_curves(axis, curves: list[Curve], xlabel: str, ylabel: str, title: str) -> None:
    for curve in curves:
        (line,) = axis.plot(curve.x, curve.y, label=curve.label, linewidth=1.2)
        if curve.stderr is not None:
            axis.fill_between(curve.x, curve.y - 2 * curve.stderr, curve.y + 2 * curve.stderr,
                              color=line.get_color(), alpha=0.2, linewidth=0)
    axis.set_xlabel(xlabel)
    axis.set_ylabel(ylabel)
    axis.set_title(title)
    axis.legend(fontsize=8)


def new_figure(columns: int = 1, width: float = 6.4, height: float = 4.2):
    """A Figure (Agg canvas, outside pyplot) with `columns` axes side by side."""
    from pgax.io import plots

    figure = plots.new_figure((width * columns, height))
    axes = figure.subplots(1, columns, squeeze=False)
    return figure, list(axes[0])


def finish(name: str, out: Path | None, curves: list[Curve], figure, extras: dict,
           console=None, extra_rows: dict | None = None) -> dict:
    """Write `NAME.png`, `curves.csv` and `summary.json` to `out`; print a table; return the
    summary. `extra_rows` are printed below the curves table."""
    from rich.console import Console
    from rich.table import Table

    console = console or Console()
    summary = {"experiment": name, "curves": {c.label: c.summary() for c in curves}, **extras}
    table = Table(title=name)
    table.add_column("curve")
    table.add_column("first 10 %", justify="right")
    table.add_column("final 10 %", justify="right")
    for label, values in summary["curves"].items():
        table.add_row(label, f"{values['first']:.4g}", f"{values['final']:.4g}")
    console.print(table)
    if extra_rows:
        for key, value in extra_rows.items():
            console.print(f"  {key}: {value:.4g}" if isinstance(value, float)
                          else f"  {key}: {value}")
    if out is not None:
        out = Path(out)
        rows = [(c.label, x, y, "" if c.stderr is None else se)
                for c in curves
                for x, y, se in zip(c.x, c.y, c.stderr if c.stderr is not None else c.y,
                                    strict=True)]
        write_csv(out / "curves.csv", ("curve", "x", "mean", "stderr"), rows)
        write_json(out / "summary.json", summary)
        save_figure(figure, out / f"{name}.png")
        console.print(f"wrote {out / (name + '.png')}, {out / 'curves.csv'}, "
                      f"{out / 'summary.json'}")
    return summary
