"""Comparing runs: learning curves and final scores with bootstrap confidence intervals.

    pgax compare runs/ppo-CartPole-v1 runs/a2c-CartPole-v1 [--out DIR]

Each run directory's results.json gives, per run (seed × sweep point), its evaluation curve
and final return (for a run that has not finished, its training checkpoint gives its
evaluations so far); runs are grouped by label (algorithm, environment, and the sweep values
where there are any). For each group: the interquartile mean, median and mean of the final
returns over runs, each with a 95 % percentile-bootstrap interval over runs, and the IQM's
curve over evaluations with its band; and between every two groups of one environment the
probability of improvement P(X > Y) with its interval — the aggregate statistics of Agarwal et
al. 2021 (arXiv 2108.13264, rliable), for one task, where their stratified bootstrap is the
bootstrap over runs.

Across tasks (`aggregate`, when the runs cover two environments or more): each task's final
returns are normalised, s = (x − low) / (high − low), with the task's reference scores
(`references`, e.g. a random and an expert return) or else the lowest and highest final
return of any run of that task in the comparison; a method (the label without its
environment) is then scored by the IQM, median and mean of all its normalised scores pooled
over tasks, with the stratified bootstrap of Agarwal et al.: every resample draws each task's
runs with replacement within that task. The probability of improvement of one method over
another is the mean over their common tasks of the per-task P(X > Y), bootstrapped the same
way.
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


def results_in_progress(checkpoint) -> dict:
    """The parts of results.json that `load_groups` reads, from the training checkpoint of a
    run that has not finished (still training, stopped or killed): its evaluations so far,
    with `in_progress` (evaluations done, evaluations planned)."""
    from pgax.io.checkpoint import load_training_state
    from pgax.training.results import run_settings

    _, history, description = load_training_state(checkpoint, {}, {})
    identity = description["identity"]
    if "eval_returns" not in history:
        raise ConfigError(f"{checkpoint} holds no evaluation yet; compare the run after its "
                          "first evaluation.")
    per_run = np.asarray(history["eval_returns"], np.float64).mean(axis=-1)  # [evals, runs]
    return {"algo": identity["algo"], "env": identity["env"],
            "eval_curve": {"steps": [int(x) for x in history["eval_steps"]],
                           "return_per_run": per_run.tolist()},
            "run_settings": run_settings(per_run.shape[1], int(identity["seeds"]),
                                         identity.get("sweep")),
            "in_progress": None if description["progress"].get("finished") else
            (per_run.shape[0], int(identity["evals"]))}


def load_results(directory) -> dict:
    """results.json of a run directory, or for a run that has not finished, what its training
    checkpoint holds (`results_in_progress`)."""
    path = Path(directory) / "results.json"
    checkpoint = Path(directory) / "checkpoint.safetensors"
    # A checkpoint newer than results.json is a run training on (or extended by --resume
    # with a larger --steps) since its results were written.
    if checkpoint.is_file() and (not path.is_file()
                                 or checkpoint.stat().st_mtime > path.stat().st_mtime):
        return results_in_progress(checkpoint)
    if not path.is_file():
        raise ConfigError(f"{directory} has no results.json and no checkpoint.safetensors; "
                          "give directories that pgax train (or Run.save) wrote.")
    try:
        results = json.loads(path.read_text())
        results["eval_curve"], results["run_settings"]
    except (ValueError, KeyError) as error:
        raise ConfigError(f"{path} has no evaluation curve ({error}); it was written by "
                          "an older pgax; train it again to compare it.") from error
    return results


def load_groups(directories) -> dict[str, dict]:
    """{label: {"steps": [...], "curves": [runs][evals], "final": [runs]}} from run dirs; a
    run that has not finished is compared at its last evaluation so far, its label saying so
    ("ppo CartPole-v1 (4 of 10 evaluations)")."""
    if not directories:
        raise ConfigError("no run directories were given; name one or more directories that "
                          "pgax train (or Run.save) wrote.")
    groups: dict[str, dict] = {}
    for directory in directories:
        results = load_results(directory)
        curve, settings = results["eval_curve"], results["run_settings"]
        done = results.get("in_progress")
        per_run = np.asarray(curve["return_per_run"], np.float64).T  # [runs, evals]
        for run, setting in enumerate(settings):
            label = f"{results['algo']} {results['env']}" + "".join(
                f" {k}={v:g}" for k, v in setting["sweep"].items())
            if done is not None:
                label += f" ({done[0]} of {done[1]} evaluations)"
            group = groups.setdefault(label, {"steps": curve["steps"], "curves": [],
                                              "final": [], "env": results["env"]})
            if group["steps"] != curve["steps"]:
                raise ConfigError(f"{directory}'s evaluations fall at other steps than the "
                                  f"earlier runs labelled {label!r}; compare runs of the "
                                  "same --steps and --evals.")
            group["curves"].append(per_run[run].tolist())
            group["final"].append(float(per_run[run, -1]))
    return groups


def method_of(label: str, env: str) -> str:
    """A group's label without its environment: what is compared across tasks."""
    algo, _, rest = label.partition(f" {env}")
    return (algo + rest).strip()


def normalisers(groups: dict, references: dict | None = None) -> dict[str, dict]:
    """{env: {"low", "high", "from"}}: the task's reference scores, or the range of every run's
    final return on it (ConfigError for a reference with high <= low)."""
    references = dict(references or {})
    found = {}
    for env in dict.fromkeys(g["env"] for g in groups.values()):
        if env in references:
            low, high = (float(x) for x in references.pop(env))
            if not high > low:
                raise ConfigError(f"the reference scores of {env} are {low:g}:{high:g}; the "
                                  "high score must be above the low one.")
            found[env] = {"low": low, "high": high, "from": "reference"}
        else:
            final = np.concatenate([g["final"] for g in groups.values() if g["env"] == env])
            found[env] = {"low": float(final.min()), "high": float(final.max()),
                          "from": "runs"}
    if references:
        raise ConfigError(f"reference scores were given for {', '.join(references)}, which no "
                          f"compared run has; the environments are {', '.join(found)}.")
    return found


def _stratified(per_task: list[np.ndarray], samples: int, rng) -> np.ndarray:
    """[samples, Σ runs]: each task's scores resampled with replacement within the task."""
    return np.concatenate([scores[rng.integers(0, len(scores), (samples, len(scores)))]
                           for scores in per_task], axis=1)


def aggregate(groups: dict, samples: int = 2_000, seed: int = 0, references=None,
              level: float = 0.95) -> dict | None:
    """The across-task statistics (module docstring), or None for runs of one environment."""
    tasks = normalisers(groups, references)
    if len(tasks) < 2:
        return None
    by_method: dict[str, dict[str, np.ndarray]] = {}
    for label, group in groups.items():
        norm = tasks[group["env"]]
        scores = (np.asarray(group["final"]) - norm["low"]) / max(norm["high"] - norm["low"],
                                                                  1e-12)
        by_method.setdefault(method_of(label, group["env"]), {})[group["env"]] = scores
    tail = (1.0 - level) / 2
    methods = {}
    for method, per_task in by_method.items():
        if len(per_task) < 2:
            continue
        pooled = np.concatenate(list(per_task.values()))
        resampled = _stratified(list(per_task.values()), samples,
                                np.random.default_rng(seed))
        row = {"tasks": sorted(per_task), "runs": len(pooled)}
        for name in STATISTICS:
            low, high = np.quantile(statistic(name, resampled, axis=1), [tail, 1.0 - tail])
            row[name] = {"estimate": float(statistic(name, pooled)), "low": float(low),
                         "high": float(high)}
        methods[method] = row
    improvements = []
    names = list(methods)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            common = sorted(set(by_method[a]) & set(by_method[b]))
            if len(common) < 2:
                continue
            rng = np.random.default_rng(seed)
            point = np.mean([probability_of_improvement(by_method[a][t], by_method[b][t])
                             for t in common])
            per_sample = np.mean([probability_of_improvement(
                by_method[a][t][rng.integers(0, len(by_method[a][t]),
                                             (samples, len(by_method[a][t])))],
                by_method[b][t][rng.integers(0, len(by_method[b][t]),
                                             (samples, len(by_method[b][t])))])
                for t in common], axis=0)
            low, high = np.quantile(per_sample, [tail, 1.0 - tail])
            improvements.append({"method": a, "over": b, "tasks": common,
                                 "estimate": float(point), "low": float(low),
                                 "high": float(high)})
    return {"normalisation": tasks, "methods": methods, "probability_of_improvement":
            improvements}


def compare(directories, out=None, samples: int = 2_000, seed: int = 0,
            references: dict | None = None) -> dict:
    """The table and figure of `directories`' runs; writes compare.json and compare.png to
    `out` when given. `references` {env: (low, high)} normalise the across-task scores."""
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
              "bootstrap_samples": samples, "level": 0.95,
              "aggregate": aggregate(groups, samples, seed, references)}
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
