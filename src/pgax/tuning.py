"""`pgax.tune`: hyper-parameter search with Optuna, a batch of trials per compiled program.

    result = pgax.tune("ppo", "CartPole-v1", trials=32, batch=8, steps=100_000,
                       out="runs/tune-ppo-CartPole-v1")
    result["best_value"], result["best_params"]      # and out/best_config.yaml

Optuna (Akiba et al. 2019, "Optuna: a next-generation hyperparameter optimization
framework", KDD) proposes the trials: TPE by default (Bergstra et al. 2011, "Algorithms for
hyper-parameter optimization", NeurIPS), with the constant-liar rule so that the trials of one
batch, proposed before any of them has a result, spread out. On a JAX environment the trials
of a batch that differ only in hyper-parameters the agents read at run time (the config's
SWEEPABLE fields: learning rate, γ, λ, the loss weights) are the lanes of one vmapped program,
the `sweep` axis of `pgax.train`; trials that also differ in the program's shape (num_envs,
rollout_length, hidden_sizes, ...) are grouped, one program per shape. On a host environment
the trials run one after another.

Every evaluation reports each trial's mean return to Optuna, and the pruner (the median rule
by default, as rl-baselines3-zoo's `--optimize` uses) may stop it. A pruned lane of a vmapped
program is recorded as pruned at once but computes until its batch ends, unless every lane of
the batch is pruned; a trial on the host stops at once. A trial whose losses become NaN
fails, and its batch goes on.

The study lives in Optuna's SQLite storage (out/study.db): a killed search started again with
the same arguments resumes, and redoes the trials it was running. After each batch the
directory holds trials.csv, tune.json (the best trial, trials per hour), tune.png (each
trial's value and the best so far) and best_config.yaml, a run config that `pgax train
--config` trains with three seeds.
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings
from pathlib import Path

import numpy as np

from pgax import env_ids, presets
from pgax.agents import make_config, with_overrides
from pgax.errors import ConfigError
from pgax.training.callbacks import Callback
from pgax.training.results import _plain

STUDY_NAME = "pgax"
CONFIRM_SEEDS = 3  # best_config.yaml's seeds: `pgax train --config` confirms with 3 runs


@dataclasses.dataclass(frozen=True)
class Dimension:
    """One searched hyper-parameter: `kind` "float" (uniform), "log" (log-uniform), "int"
    (uniform over integers) between `low` and `high`, or "choice" among `choices`."""

    kind: str
    low: float | None = None
    high: float | None = None
    choices: tuple = ()

    def distribution(self):
        from optuna.distributions import (
            CategoricalDistribution,
            FloatDistribution,
            IntDistribution,
        )

        if self.kind == "choice":
            return CategoricalDistribution([_choice_for_optuna(c) for c in self.choices])
        if self.kind == "int":
            return IntDistribution(int(self.low), int(self.high))
        return FloatDistribution(self.low, self.high, log=self.kind == "log")

    def values(self) -> list:
        """The values a config must accept for this dimension: its ends, or every choice."""
        if self.kind == "choice":
            return list(self.choices)
        if self.kind == "int":
            return [int(self.low), int(self.high)]
        return [self.low, self.high]

    def describe(self) -> str:
        if self.kind == "choice":
            return ",".join(_format_choice(c) for c in self.choices)
        prefix = "" if self.kind == "float" else f"{self.kind}:"
        return f"{prefix}{self.low:g}:{self.high:g}"


def _choice_for_optuna(value):
    """Optuna's categorical choices are None, bool, int, float or str: a tuple (64, 64) is
    stored as '64x64'."""
    return "x".join(str(v) for v in value) if isinstance(value, tuple) else value


def _format_choice(value) -> str:
    return str(_choice_for_optuna(value))


def _number(text: str):
    try:
        value = float(text)
    except ValueError:
        return text
    return int(value) if value.is_integer() and "." not in text and "e" not in text.lower() \
        else value


def parse_dimension(name: str, spec: str, default) -> Dimension:
    """A dimension from its text: 'log:1e-5:1e-2', '0.8:1.0' (uniform), 'int:1:10', or
    choices 'a,b,c' (numbers where they parse; '64x64' is the tuple (64, 64) for a field whose
    default is a tuple)."""
    parts = spec.split(":")
    try:
        if len(parts) == 3 and parts[0] in ("log", "int", "float"):
            low, high = float(parts[1]), float(parts[2])
            kind = parts[0]
        elif len(parts) == 2:
            low, high, kind = float(parts[0]), float(parts[1]), "float"
        else:
            choices = tuple(_parse_choice(text, default) for text in spec.split(","))
            if not spec or any(text == "" for text in spec.split(",")):
                raise ValueError("an empty choice")
            return Dimension("choice", choices=choices)
    except ValueError as error:
        raise ConfigError(
            f"space entry {name}={spec!r} is not a range or a list ({error}); write "
            "'log:LOW:HIGH', 'LOW:HIGH', 'int:LOW:HIGH' or 'A,B,C'.") from error
    if not (math.isfinite(low) and math.isfinite(high)) or not low < high:
        raise ConfigError(f"space entry {name}={spec!r} needs finite LOW < HIGH.")
    if kind == "log" and low <= 0:
        raise ConfigError(f"space entry {name}={spec!r} is log-uniform, so LOW must be > 0.")
    if kind == "int" and not (low.is_integer() and high.is_integer()):
        raise ConfigError(f"space entry {name}={spec!r} is over integers; give whole LOW and "
                          "HIGH.")
    return Dimension(kind, low, high)


def _parse_choice(text: str, default):
    if isinstance(default, tuple):
        return tuple(int(v) for v in text.split("x")) if text else ()
    if isinstance(default, bool):
        if text.lower() not in ("true", "false"):
            raise ValueError(f"{text!r} is not true or false")
        return text.lower() == "true"
    return _number(text)


def parse_space(entries, config) -> dict[str, Dimension]:
    """{name: Dimension} from 'NAME=SPEC' strings (the CLI's --space) or a {name: spec}
    mapping, whose spec is such a string, a Dimension, a (low, high) or ('log', low, high)
    tuple, or a list of choices."""
    if isinstance(entries, dict):
        items = list(entries.items())
    else:
        items = []
        for entry in entries:
            if "=" not in entry:
                raise ConfigError(f"space entry {entry!r} has no '='; write NAME=SPEC, e.g. "
                                  "learning_rate=log:1e-5:1e-2.")
            name, spec = entry.split("=", 1)
            items.append((name.strip(), spec.strip()))
    defaults = _flat_fields(config)
    space = {}
    for name, spec in items:
        if name not in defaults:
            raise ConfigError(f"space names {name!r}; {config.name} has no such hyper-parameter; "
                              f"its hyper-parameters are {', '.join(sorted(defaults))}.")
        space[name] = _dimension_of(name, spec, defaults[name])
    return space


def _dimension_of(name: str, spec, default) -> Dimension:
    if isinstance(spec, Dimension):
        return spec
    if isinstance(spec, str):
        return parse_dimension(name, spec, default)
    if isinstance(spec, list):
        if not spec:
            raise ConfigError(f"space entry {name!r} lists no choices.")
        return Dimension("choice", choices=tuple(tuple(v) if isinstance(v, list) else v
                                                 for v in spec))
    if isinstance(spec, tuple) and len(spec) in (2, 3):
        text = ":".join(str(part) for part in spec)
        return parse_dimension(name, text, default)
    raise ConfigError(f"space entry {name!r} is {spec!r}; give 'log:LOW:HIGH', (LOW, HIGH), "
                      "('log', LOW, HIGH) or a list of choices.")


def _flat_fields(config) -> dict:
    values = {f.name: getattr(config, f.name) for f in dataclasses.fields(config)
              if f.name != "network"}
    network = getattr(config, "network", None)
    if network is not None:
        values.update({f.name: getattr(network, f.name) for f in dataclasses.fields(network)})
    return values


# The default search: the hyper-parameters rl-baselines3-zoo's PPO/A2C samplers search that
# the agents read at run time, so that a batch is one vmapped program; ranges like the zoo's.
DEFAULT_SPACE = {
    "learning_rate": Dimension("log", 1e-5, 1e-2),
    "gamma": Dimension("choice", choices=(0.9, 0.95, 0.98, 0.99, 0.995, 0.999, 0.9999)),
    "gae_lambda": Dimension("choice", choices=(0.8, 0.9, 0.92, 0.95, 0.98, 0.99, 1.0)),
    "entropy_coef": Dimension("log", 1e-8, 0.1),
    "value_coef": Dimension("float", 0.1, 1.0),
}


def default_space(config) -> dict[str, Dimension]:
    """DEFAULT_SPACE's entries that `config`'s algorithm can sweep."""
    return {k: v for k, v in DEFAULT_SPACE.items() if k in type(config).SWEEPABLE}


def check_space(space: dict[str, Dimension], config) -> None:
    """Every end and choice of every dimension must be a value the config accepts, checked
    now, as an override is, rather than when a trial draws it."""
    if not space:
        raise ConfigError("the search space is empty; give at least one NAME=SPEC.")
    for name, dimension in space.items():
        for value in dimension.values():
            try:
                with_overrides(config, **{name: value})
            except ConfigError as error:
                raise ConfigError(f"space entry {name}={dimension.describe()} allows "
                                  f"{value!r}, which is refused: {error}") from error


def _from_optuna(value, dimension: Dimension):
    if dimension.kind == "choice":
        return next(c for c in dimension.choices if _choice_for_optuna(c) == value)
    return int(value) if dimension.kind == "int" else float(value)


def default_out(algo: str, env_name: str) -> Path:
    """Where a search writes without `out`: runs/tune-ALGO-ENV."""
    return Path("runs") / f"tune-{algo}-{env_name.replace('/', '-').replace(':', '-')}"


def _study(out: Path, identity: dict, sampler: str, pruner: str, seed: int, evals: int):
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        if sampler == "tpe":
            chosen_sampler = optuna.samplers.TPESampler(seed=seed, multivariate=True,
                                                        constant_liar=True)
        else:
            chosen_sampler = optuna.samplers.RandomSampler(seed=seed)
    chosen_pruner = (optuna.pruners.MedianPruner(n_startup_trials=5,
                                                 n_warmup_steps=max(1, evals // 3))
                     if pruner == "median" else optuna.pruners.NopPruner())
    out.mkdir(parents=True, exist_ok=True)
    storage = f"sqlite:///{(out / 'study.db').resolve()}"
    study = optuna.create_study(study_name=STUDY_NAME, storage=storage, direction="maximize",
                                sampler=chosen_sampler, pruner=chosen_pruner,
                                load_if_exists=True)
    saved = study.user_attrs.get("identity")
    if saved is None:
        study.set_user_attr("identity", identity)
    elif saved != identity:
        different = sorted(k for k in set(saved) | set(identity)
                           if saved.get(k) != identity.get(k))
        raise ConfigError(f"{out / 'study.db'} holds a study of other arguments (they differ "
                          f"in {', '.join(different)}); give the same arguments to resume it, "
                          "or another --out.")
    return study


def _redo_interrupted(study) -> int:
    """Trials a killed search left running: marked failed (interrupted) and queued again
    with the same parameters. Returns how many."""
    from optuna.trial import TrialState

    stale = study.get_trials(deepcopy=False, states=(TrialState.RUNNING,))
    for trial in stale:
        study._storage.set_trial_user_attr(trial._trial_id, "interrupted", True)
        study.tell(trial.number, state=TrialState.FAIL)
        study.enqueue_trial(trial.params, skip_if_exists=False)
    return len(stale)


def _finished(study) -> list:
    from optuna.trial import TrialState

    return [t for t in study.get_trials(deepcopy=False)
            if t.state in (TrialState.COMPLETE, TrialState.PRUNED)
            or (t.state == TrialState.FAIL and (t.user_attrs.get("diverged")
                                                or t.user_attrs.get("refused")))]


def refuse_invalid(study, asked: list, space: dict, config) -> tuple[list, list, list]:
    """(trials, their values, their configs) of the asked trials whose values together make
    a config (each checked as an override is); a combination the config refuses (say
    minibatches that do not divide num_envs × rollout_length) is told failed, with the
    reason in its `refused` attribute, and counts as finished."""
    from optuna.trial import TrialState

    kept, values, configs = [], [], []
    for trial in asked:
        chosen = {name: _from_optuna(trial.params[name], space[name]) for name in space}
        try:
            configs.append(with_overrides(config, **chosen))
        except ConfigError as error:
            study._storage.set_trial_user_attr(trial._trial_id, "refused", str(error))
            study.tell(trial, state=TrialState.FAIL)
            continue
        kept.append(trial)
        values.append(chosen)
    return kept, values, configs


class _TrialReports(Callback):
    """The callback of one batch: after every evaluation, each live trial's mean return
    (over its seeds and episodes) goes to Optuna, which may prune it; a trial whose losses
    are not finite is marked diverged. Stops the batch when no trial is left live."""

    order = -90

    def __init__(self, trials: list, seeds: int, diverged: set, pruned: set):
        self.trials, self.seeds, self.diverged, self.pruned = trials, seeds, diverged, pruned
        self.values = [math.nan] * len(trials)

    def on_evaluation(self, event):
        count = len(self.trials)
        per_trial = np.asarray(event.returns, np.float64).reshape(count, self.seeds, -1)
        losses = [np.asarray(v, np.float64) for k, v in event.metrics.items()
                  if k in ("policy_loss", "value_loss")]
        for index, trial in enumerate(self.trials):
            lanes = slice(index * self.seeds, (index + 1) * self.seeds)
            if any(not np.all(np.isfinite(loss[:, lanes])) for loss in losses) \
                    or not np.all(np.isfinite(per_trial[index])):
                self.diverged.add(trial.number)
            if trial.number in self.diverged or trial.number in self.pruned:
                continue
            self.values[index] = float(per_trial[index].mean())
            trial.report(self.values[index], event.steps)
            if trial.should_prune():
                self.pruned.add(trial.number)
        if all(t.number in self.diverged or t.number in self.pruned for t in self.trials):
            event.stop()


def _groups(trials: list, params: list[dict], sweepable: set, compiled: bool) -> list:
    """Trials run together: on a compiled environment those whose non-sweepable values agree
    (one program each), on the host each alone."""
    if not compiled:
        return [[i] for i in range(len(trials))]
    groups: dict = {}
    for index, values in enumerate(params):
        key = tuple(sorted((k, repr(v)) for k, v in values.items() if k not in sweepable))
        groups.setdefault(key, []).append(index)
    return list(groups.values())


def tune(algo: str, env, trials: int = 32, *, batch: int = 8, steps: int = 300_000,
         seeds: int = 1, seed: int = 0, evals: int = 10, eval_episodes: int = 16,
         space=None, sampler: str = "tpe", pruner: str = "median", out=None,
         timeout: float | None = None, preset: str | None = None, config=None,
         progress: bool = True, vectorization: str = "serial", **overrides) -> dict:
    """Search `algo`'s hyper-parameters on `env` with Optuna until `trials` trials have
    finished (completed, pruned or diverged) or `timeout` seconds have passed; each trial
    trains `seeds` runs for `steps` steps and is scored by its last evaluation's mean return.
    `batch` trials are proposed at a time and, on a JAX environment, trained as lanes of one
    vmapped program; a proposal the config refuses (values that do not go together) fails
    at once and counts as finished. `space` is {name: spec} or ['NAME=SPEC', ...]
    (parse_space; default: default_space); `overrides` (or `config`) fix the rest, over
    `preset`. The study is kept in `out`/study.db and resumed from it. Returns what
    tune.json holds."""
    from pgax._checks import check_choice
    from pgax.envs.host import VECTORIZATION
    from pgax.training.setup import check_counts

    check_counts(trials=trials, batch=batch, steps=steps, seeds=seeds, evals=evals,
                 eval_episodes=eval_episodes)
    check_choice("vectorization", vectorization, VECTORIZATION)
    if sampler not in ("tpe", "random"):
        raise ConfigError(f"sampler is {sampler!r}; choose tpe or random.")
    if pruner not in ("median", "none"):
        raise ConfigError(f"pruner is {pruner!r}; choose median or none.")
    if timeout is not None and not timeout > 0:
        raise ConfigError(f"timeout is {timeout!r}; it must be a positive number of seconds.")
    require_optuna()
    if config is None:
        config = make_config(algo, **presets.overrides_for(env, algo, preset, overrides))
    elif overrides:
        config = with_overrides(config, **overrides)
    space = default_space(config) if space is None else parse_space(space, config)
    check_space(space, config)
    compiled = not env_ids.parse(env).on_host if isinstance(env, str) else False
    env_name = env if isinstance(env, str) else repr(env)
    out = Path(out) if out is not None else default_out(algo, env_name)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"out is {out}, which is a file; give a directory.")
    identity = {"algo": algo, "env": env_name, "steps": steps, "seeds": seeds, "evals": evals,
                "eval_episodes": eval_episodes, "sampler": sampler, "pruner": pruner,
                "space": {k: v.describe() for k, v in space.items()},
                "config": _plain(dataclasses.asdict(config))}
    study = _study(out, identity, sampler, pruner, seed, evals)
    redone = _redo_interrupted(study)
    distributions = {name: d.distribution() for name, d in space.items()}
    sweepable = set(type(config).SWEEPABLE) if compiled else set()
    started = time.perf_counter()
    session_trials = 0
    if progress and redone:
        print(f"pgax tune: resuming {out / 'study.db'}; {redone} interrupted trial(s) "
              "queued again", flush=True)
    while len(_finished(study)) < trials:
        if timeout is not None and time.perf_counter() - started >= timeout:
            break
        count = min(batch if compiled else 1, trials - len(_finished(study)))
        asked = [study.ask(distributions) for _ in range(count)]
        asked, params, configs = refuse_invalid(study, asked, space, config)
        began = time.perf_counter()
        for group in _groups(asked, params, sweepable, compiled):
            _train_group(algo, env, [asked[i] for i in group], [params[i] for i in group],
                         configs[group[0]], sweepable, study, steps=steps, seeds=seeds,
                         seed=seed + asked[group[0]].number * 7919, evals=evals,
                         eval_episodes=eval_episodes, vectorization=vectorization)
        session_trials += count
        report = write_outputs(study, out, algo, env_name, config, space, steps, evals,
                               eval_episodes, time.perf_counter() - started, session_trials)
        if progress:
            best = report["best_value"]
            print(f"pgax tune: {report['finished']}/{trials} trials finished "
                  f"({count} in {time.perf_counter() - began:.1f} s); best "
                  f"{'—' if best is None else f'{best:.1f}'}", flush=True)
    return write_outputs(study, out, algo, env_name, config, space, steps, evals,
                         eval_episodes, time.perf_counter() - started, session_trials)


def _train_group(algo, env, trials, params, config, sweepable, study, *, steps, seeds, seed,
                 evals, eval_episodes, vectorization):
    from optuna.trial import TrialState

    from pgax.api import train

    swept = sorted(name for name in params[0] if name in sweepable)
    sweep = {name: [p[name] for p in params] for name in swept} if swept else None
    diverged, pruned = set(), set()
    reports = _TrialReports(trials, seeds, diverged, pruned)
    began = time.perf_counter()
    # An exception (or a kill) leaves these trials RUNNING in the study; the next tune call
    # with the same arguments redoes them (_redo_interrupted).
    train(algo, env, steps, seeds, seed=seed, sweep=sweep, config=config, evals=evals,
          eval_episodes=eval_episodes, progress=False, callbacks=[reports],
          stop_on_divergence=False, vectorization=vectorization)
    seconds = time.perf_counter() - began
    for index, trial in enumerate(trials):
        study._storage.set_trial_user_attr(trial._trial_id, "lanes", len(trials))
        study._storage.set_trial_user_attr(trial._trial_id, "program_seconds", seconds)
        if trial.number in diverged:
            study._storage.set_trial_user_attr(trial._trial_id, "diverged", True)
            study.tell(trial, state=TrialState.FAIL)
        elif trial.number in pruned:
            study.tell(trial, state=TrialState.PRUNED)
        else:
            study.tell(trial, reports.values[index])


def write_outputs(study, out: Path, algo: str, env_name: str, config, space, steps: int,
                  evals: int, eval_episodes: int, seconds: float, session_trials: int) -> dict:
    """trials.csv, tune.json, tune.png and best_config.yaml from the study as it stands."""
    from optuna.trial import TrialState

    from pgax.io.files import write_csv, write_json
    from pgax.training.results import describe_run, write_run_config

    every = study.get_trials(deepcopy=False)
    names = list(space)
    rows = [[t.number, "diverged" if t.user_attrs.get("diverged") else "refused"
             if t.user_attrs.get("refused") else t.state.name.lower(),
             t.value if t.value is not None else _last_report(t),
             *[_format_choice(_from_optuna(t.params[n], space[n])) if n in t.params else ""
               for n in names],
             t.user_attrs.get("lanes", ""),
             (t.datetime_complete - t.datetime_start).total_seconds()
             if t.datetime_complete and t.datetime_start else ""]
            for t in every]
    write_csv(out / "trials.csv", ["trial", "state", "value", *names, "lanes", "seconds"], rows)
    complete = [t for t in every if t.state == TrialState.COMPLETE]
    best = max(complete, key=lambda t: t.value) if complete else None
    finished = _finished(study)
    report = {
        "algo": algo, "env": env_name, "steps_per_trial": steps, "evals": evals,
        "eval_episodes": eval_episodes, "space": {k: v.describe() for k, v in space.items()},
        "finished": len(finished),
        "complete": len(complete),
        "pruned": sum(t.state == TrialState.PRUNED for t in every),
        "diverged": sum(bool(t.user_attrs.get("diverged")) for t in every),
        "refused": sum(bool(t.user_attrs.get("refused")) for t in every),
        "best_trial": None if best is None else best.number,
        "best_value": None if best is None else float(best.value),
        "best_params": None if best is None else {
            n: _from_optuna(best.params[n], space[n]) for n in names},
        "session_seconds": seconds, "session_trials": session_trials,
        "trials_per_hour": session_trials / seconds * 3600 if seconds > 0 else None,
        "study": str(out / "study.db"),
    }
    if best is not None:
        best_config = with_overrides(config, **report["best_params"])
        write_run_config(out / "best_config.yaml", describe_run(
            algo, best_config, env=env_name, steps=steps, seeds=CONFIRM_SEEDS, seed=0,
            evals=evals, eval_episodes=eval_episodes))
        report["best_config"] = str(out / "best_config.yaml")
    write_json(out / "tune.json", _plain(report))
    _plot(study, out / "tune.png", algo, env_name)
    return report


def _last_report(trial):
    steps = trial.intermediate_values
    return steps[max(steps)] if steps else ""


def _plot(study, path: Path, algo: str, env_name: str) -> None:
    from optuna.trial import TrialState

    from pgax.io.files import save_figure
    from pgax.io.plots import new_figure

    figure = new_figure((6.4, 4.0))
    axis = figure.subplots()
    marks = {TrialState.COMPLETE: ("o", "complete"), TrialState.PRUNED: ("x", "pruned")}
    best_so_far, best = [], -math.inf
    for state, (marker, label) in marks.items():
        chosen = [t for t in study.get_trials(deepcopy=False) if t.state == state]
        values = [t.value if t.value is not None else _last_report(t) for t in chosen]
        kept = [(t.number, v) for t, v in zip(chosen, values, strict=True) if v != ""]
        if kept:
            axis.plot(*zip(*kept, strict=True), marker, linestyle="none", label=label, alpha=0.7)
    for trial in sorted(study.get_trials(deepcopy=False), key=lambda t: t.number):
        if trial.state == TrialState.COMPLETE:
            best = max(best, trial.value)
        if best > -math.inf:
            best_so_far.append((trial.number, best))
    if best_so_far:
        axis.step(*zip(*best_so_far, strict=True), where="post", color="black", label="best so far")
    axis.set_xlabel("trial")
    axis.set_ylabel("mean evaluation return")
    axis.set_title(f"pgax tune {algo} on {env_name}")
    axis.legend(loc="lower right")
    save_figure(figure, path)


def require_optuna() -> None:
    try:
        import optuna  # noqa: F401
    except ImportError as error:
        raise ConfigError("tuning needs Optuna; install it with pip install 'pgax[tune]'.") \
            from error


__all__ = ["DEFAULT_SPACE", "Dimension", "check_space", "default_space", "parse_dimension",
           "parse_space", "tune"]
