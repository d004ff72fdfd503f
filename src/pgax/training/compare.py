"""Comparing runs: learning curves and final scores with bootstrap confidence intervals.

    pgax compare runs/ppo-CartPole-v1 runs/a2c-CartPole-v1 [--out DIR]

Each run directory's results.json gives, per run (seed × sweep point), its evaluation curve
and final return; runs are grouped by label (algorithm, environment, and the sweep values
where there are any). For each group: the interquartile mean, median and mean of the final
returns over runs, each with a 95 % percentile-bootstrap interval over runs, and the IQM's
curve over evaluations with its band; and between every two groups of one environment the
probability of improvement P(X > Y) with its interval — the aggregate statistics of Agarwal et
al. 2021 (arXiv 2108.13264, rliable), for one task, where their stratified bootstrap is the
bootstrap over runs.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from pgax.errors import ConfigError

STATISTICS = ("iqm", "median", "mean")


def iqm(values, axis=-1):
    """The interquartile mean along `axis`: the mean of the middle 50 % (the 25 % trimmed
    mean), as rliable defines it (scipy.stats.trim_mean(x, 0.25))."""
    values = np.sort(np.asarray(values, np.float64), axis=axis)
    n = values.shape[axis]
    cut = int(0.25 * n)
    return np.take(values, np.arange(cut, n - cut), axis=axis).mean(axis=axis)


def statistic(name: str, values, axis=-1):
    if name == "iqm":
        return iqm(values, axis)
    if name == "median":
        return np.median(values, axis=axis)
    return np.mean(values, axis=axis)


def bootstrap_interval(values, name: str, samples: int = 2_000, seed: int = 0,
                       level: float = 0.95) -> tuple[float, float, float]:
    """(point estimate, low, high): the statistic of `values` (one per run) and its
    percentile-bootstrap interval, resampling runs with replacement."""
    values = np.asarray(values, np.float64)
    rng = np.random.default_rng(seed)
    resampled = values[rng.integers(0, len(values), (samples, len(values)))]
    estimates = statistic(name, resampled, axis=1)
    tail = (1.0 - level) / 2
    low, high = np.quantile(estimates, [tail, 1.0 - tail])
    return float(statistic(name, values)), float(low), float(high)


def probability_of_improvement(x, y) -> float:
    """P(X > Y) for a run X of one group and a run Y of another, ties counting half: the
    Mann-Whitney U statistic over n·m (Agarwal et al. 2021's probability of improvement, for
    one task)."""
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    greater = (x[..., :, None] > y[..., None, :]).mean(axis=(-2, -1))
    equal = (x[..., :, None] == y[..., None, :]).mean(axis=(-2, -1))
    return greater + 0.5 * equal


def improvement_interval(x, y, samples: int = 2_000, seed: int = 0,
                         level: float = 0.95) -> tuple[float, float, float]:
    """(P(X > Y), low, high): its percentile-bootstrap interval, each group's runs resampled
    with replacement on their own."""
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    rng = np.random.default_rng(seed)
    resampled = probability_of_improvement(x[rng.integers(0, len(x), (samples, len(x)))],
                                           y[rng.integers(0, len(y), (samples, len(y)))])
    tail = (1.0 - level) / 2
    low, high = np.quantile(resampled, [tail, 1.0 - tail])
    return float(probability_of_improvement(x, y)), float(low), float(high)


def load_groups(directories) -> dict[str, dict]:
    """{label: {"steps": [...], "curves": [runs][evals], "final": [runs]}} from run dirs."""
    groups: dict[str, dict] = {}
    for directory in directories:
        path = Path(directory) / "results.json"
        if not path.is_file():
            raise ConfigError(f"{directory} has no results.json; give directories that "
                              "pgax train (or Run.save) wrote.")
        try:
            results = json.loads(path.read_text())
            curve = results["eval_curve"]
            settings = results["run_settings"]
        except (ValueError, KeyError) as error:
            raise ConfigError(f"{path} has no evaluation curve ({error}); it was written by "
                              "an older pgax; train it again to compare it.") from error
        per_run = np.asarray(curve["return_per_run"], np.float64).T  # [runs, evals]
        for run, setting in enumerate(settings):
            label = f"{results['algo']} {results['env']}" + "".join(
                f" {k}={v:g}" for k, v in setting["sweep"].items())
            group = groups.setdefault(label, {"steps": curve["steps"], "curves": [],
                                              "final": [], "env": results["env"]})
            if group["steps"] != curve["steps"]:
                raise ConfigError(f"{directory}'s evaluations fall at other steps than the "
                                  f"earlier runs labelled {label!r}; compare runs of the "
                                  "same --steps and --evals.")
            group["curves"].append(per_run[run].tolist())
            group["final"].append(float(per_run[run, -1]))
    return groups


def compare(directories, out=None, samples: int = 2_000, seed: int = 0) -> dict:
    """The table and figure of `directories`' runs; writes compare.json and compare.png to
    `out` when given."""
    groups = load_groups(directories)
    table = {}
    for label, group in groups.items():
        final = group["final"]
        table[label] = {"runs": len(final), **{
            name: dict(zip(("estimate", "low", "high"),
                           bootstrap_interval(final, name, samples, seed), strict=True))
            for name in STATISTICS}}
    # Between every two groups of one environment (returns of different tasks are not
    # comparable without a normalisation).
    labels = list(groups)
    improvements = [
        {"group": a, "over": b, **dict(zip(("estimate", "low", "high"), improvement_interval(
            groups[a]["final"], groups[b]["final"], samples, seed), strict=True))}
        for i, a in enumerate(labels) for b in labels[i + 1:]
        if groups[a]["env"] == groups[b]["env"]]
    report = {"groups": table, "probability_of_improvement": improvements,
              "bootstrap_samples": samples, "level": 0.95}
    if out is not None:
        from pgax.io.files import save_figure, write_json
        from pgax.io.plots import new_figure

        out = Path(out)
        write_json(out / "compare.json", report)
        figure = new_figure((7.0, 4.2))
        axis = figure.subplots()
        for label, group in groups.items():
            curves = np.asarray(group["curves"])  # [runs, evals]
            bands = [bootstrap_interval(curves[:, e], "iqm", samples, seed)
                     for e in range(curves.shape[1])]
            point, low, high = (np.asarray(x) for x in zip(*bands, strict=True))
            axis.plot(group["steps"], point, marker="o", label=f"{label} ({len(curves)} runs)")
            axis.fill_between(group["steps"], low, high, alpha=0.2)
        axis.set_xlabel("environment steps per run")
        axis.set_ylabel("evaluation return (IQM over runs, 95 % bootstrap band)")
        axis.grid(alpha=0.3)
        axis.legend(loc="lower right", fontsize=8)
        save_figure(figure, out / "compare.png")
    return report
