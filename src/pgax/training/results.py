"""`Run`: what a finished `pgax.train` returns, and what it writes to disk."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax
import numpy as np

from pgax.agents.base import ActorCriticAgent, AgentConfig
from pgax.runners.protocol import FinalStates  # noqa: F401  (what Run.final_state holds)


@dataclasses.dataclass
class Run:
    """A finished training run: per-iteration metrics and evaluations for every seed."""

    algo: str
    env: str
    config: AgentConfig
    seeds: int
    sweep: dict[str, list[float]]
    steps: int  # environment steps per run
    metrics: dict[str, np.ndarray]  # name -> [iterations, runs]
    eval_steps: np.ndarray  # [evals]
    eval_returns: np.ndarray  # [evals, runs, episodes]
    wall_clock_s: float
    compile_s: float
    train_s: float
    final_state: object = dataclasses.field(repr=False, default=None)  # .agent: stacked
    solved_at_s: float | None = None
    greedy_eval: bool = True
    runner: str = "compiled"  # or "host": environments stepped in Python
    agent: ActorCriticAgent | None = dataclasses.field(repr=False, default=None)
    # How `pgax.train` was called, apart from the algorithm and its config: the rest of what
    # config.yaml needs to repeat the run (steps, seed, evals, ...).
    options: dict = dataclasses.field(default_factory=dict)

    @property
    def runs(self) -> int:
        return self.eval_returns.shape[1]

    @property
    def steps_per_second(self) -> float:
        """Environment steps of all runs per second of training (compilation excluded)."""
        done = self.eval_steps[-1] if len(self.eval_steps) else 0
        return float(done * self.runs / self.train_s) if self.train_s > 0 else float("nan")

    def params(self, run: int = 0):
        """The network parameters of one run at the end (e.g. a reference for kl_pg)."""
        return jax.tree.map(lambda x: x[run], self.final_state.agent.params)

    @property
    def eval_return_per_seed(self) -> list[float]:
        return [float(x) for x in self.eval_returns[-1].mean(axis=-1)]

    @property
    def eval_return_mean(self) -> float:
        return float(np.mean(self.eval_return_per_seed))

    @property
    def eval_return_iqm(self) -> float:
        """Interquartile mean of the last evaluation's episode returns over all runs: the
        mean of the middle 50 % (Agarwal et al. 2021, arXiv 2108.13264)."""
        values = np.sort(self.eval_returns[-1].ravel())
        cut = len(values) // 4
        return float(np.mean(values[cut:len(values) - cut]))

    @property
    def eval_return_std(self) -> float:
        return float(np.std(self.eval_return_per_seed))

    def run_settings(self) -> list[dict]:
        """What each run (each entry of eval_return_per_seed) had (`run_settings`)."""
        return run_settings(self.runs, self.seeds, self.sweep)

    def summary(self) -> dict:
        return {
            "algo": self.algo,
            "env": self.env,
            "steps": int(self.eval_steps[-1]) if len(self.eval_steps) else 0,
            "seeds": self.seeds,
            "sweep": self.sweep,
            "eval_return_per_seed": self.eval_return_per_seed,
            "run_settings": self.run_settings(),
            # Every evaluation's mean return per run: the learning curves `pgax compare` draws.
            "eval_curve": {"steps": [int(x) for x in self.eval_steps],
                           "return_per_run": [[float(v) for v in row] for row in
                                              self.eval_returns.mean(axis=-1)]},
            "eval_episode_returns": [[float(x) for x in run] for run in self.eval_returns[-1]],
            "eval_return_iqm": self.eval_return_iqm,
            "eval_return_mean": self.eval_return_mean,
            "eval_return_std": self.eval_return_std,
            "eval_episodes": int(self.eval_returns.shape[-1]),
            "eval_policy": "greedy" if self.greedy_eval else "stochastic",
            "wall_clock_s": self.wall_clock_s,
            "compile_s": self.compile_s,
            "train_s": self.train_s,
            "steps_per_second": self.steps_per_second,
            "solved_at_s": self.solved_at_s,
            "runner": self.runner,
            "config": dataclasses.asdict(self.config),
        }

    def save(self, out) -> Path:
        """Write results.json, config.yaml (what `pgax train --config` repeats the run from),
        metrics.csv, learning_curve.png and agent.safetensors (every
        run's final agent state: parameters, normalisation statistics, optimiser state) to
        `out`, each atomically; `load_agent(out)` reads the last back."""
        from pgax.io.checkpoint import save_agent_state
        from pgax.io.files import write_json
        from pgax.io.plots import learning_curve

        out = Path(out)
        write_json(out / "results.json", self.summary())
        write_run_config(out / "config.yaml", self)
        if self.final_state is not None and self.agent is not None:
            save_agent_state(out / "agent.safetensors", self.final_state.agent, {
                "algo": self.algo, "env": self.env, "runs": self.runs,
                "config": dataclasses.asdict(self.config),
                "action_spec": dataclasses.asdict(self.agent.action_spec),
                "observation_shape": list(self.agent.observation_shape)})
        write_metrics_csv(out / "metrics.csv", self.metrics,
                          self.config.steps_per_iteration)
        learning_curve(self, out / "learning_curve.png")
        return out


def run_settings(runs: int, seeds: int, sweep: dict) -> list[dict]:
    """Each run's seed index and sweep values. Runs are sweep point-major: run r is seed
    r mod seeds of point r // seeds."""
    return [{"run": r, "seed_index": r % seeds,
             "sweep": {name: values[r // seeds] for name, values in (sweep or {}).items()}}
            for r in range(runs)]


def write_metrics_csv(path, metrics: dict, steps_per_iteration: int) -> None:
    """metrics [iterations, runs] as rows (steps, run, metric...), written atomically."""
    from pgax.io.files import write_csv

    names = sorted(metrics)
    if not names:
        return
    iterations, runs = np.shape(metrics[names[0]])
    table = np.stack([np.asarray(metrics[n], np.float64) for n in names], axis=-1).tolist()
    rows = [[(i + 1) * steps_per_iteration, r, *table[i][r]]
            for i in range(iterations) for r in range(runs)]
    write_csv(path, ["steps", "run", *names], rows)


RUN_CONFIG_KEYS = ("env", "steps", "seeds", "seed", "sweep", "evals", "eval_episodes",
                   "greedy_eval", "stop_at_return", "vectorization", "actors", "address")


def run_config(run: Run) -> dict:
    """The fully resolved description of a run: pgax's version, the algorithm, every
    hyper-parameter, the environment id, seeds, sweep and the training options."""
    return describe_run(run.algo, run.config, **dict(
        {"env": run.env}, **{k: run.options[k] for k in RUN_CONFIG_KEYS if k in run.options}))


def describe_run(algo: str, config: AgentConfig, **options) -> dict:
    """What config.yaml holds for `algo` with `config` and the training `options` (keys of
    RUN_CONFIG_KEYS): the file `pgax train --config` reads."""
    from pgax import __version__

    unknown = sorted(set(options) - set(RUN_CONFIG_KEYS))
    if unknown:
        raise ValueError(f"not run options: {', '.join(unknown)}")
    described = {"pgax_version": __version__, "algo": algo}
    described.update({k: options[k] for k in RUN_CONFIG_KEYS if k in options})
    described["config"] = _plain(dataclasses.asdict(config))
    return described


def _plain(value):
    """Tuples as lists, recursively: what YAML's safe dumper writes as plain sequences."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def write_run_config(path, run: Run | dict) -> None:
    """config.yaml of a Run, or of a `describe_run` description, written atomically."""
    import yaml

    from pgax.io.files import write_atomic

    described = run_config(run) if isinstance(run, Run) else run
    text = yaml.safe_dump(described, sort_keys=False, default_flow_style=None)
    write_atomic(Path(path), text.encode())


def read_run_config(path) -> dict:
    """A config.yaml (or a run directory holding one) as `run_config` wrote it; ConfigError
    naming what is wrong with it."""
    import yaml

    from pgax.agents import algorithms
    from pgax.errors import ConfigError

    path = Path(path)
    path = path / "config.yaml" if path.is_dir() else path
    if not path.is_file():
        raise ConfigError(f"{path} does not exist; give a config.yaml (as every run writes) "
                          "or the run directory that holds one.")
    try:
        described = yaml.safe_load(path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as error:
        raise ConfigError(f"{path} is not readable YAML ({error}).") from error
    if not isinstance(described, dict) or not isinstance(described.get("config", {}), dict):
        raise ConfigError(f"{path} is not a pgax run config: it must be a mapping with algo, "
                          "env and config.")
    algo = described.get("algo")
    if algo not in algorithms():
        raise ConfigError(f"{path} names algo {algo!r}; it must be one of "
                          f"{', '.join(algorithms())}.")
    unknown = sorted(set(described) - {"pgax_version", "algo", "config", *RUN_CONFIG_KEYS})
    if "eval_curve" in unknown and (path.parent / "config.yaml").is_file():
        raise ConfigError(f"{path} is a run's results, not its config; give "
                          f"{path.parent / 'config.yaml'}, or the run directory.")
    if unknown:
        raise ConfigError(f"{path} has keys pgax does not know: {', '.join(unknown)}; allowed "
                          f"are algo, env, config, {', '.join(RUN_CONFIG_KEYS[1:])}.")
    return described
