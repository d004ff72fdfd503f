"""The `pgax` command line, generated from the registered algorithms' configs.

    pgax train ALGO [--env ID] [--steps N] [--seeds K] [--out DIR] [--learning-rate A] ...
    pgax solve [short-corridor] [--steps N] [--learning-rate A] [--out DIR]
    pgax experiment NAME [--runs N] [--out DIR] [--seed S]
    pgax --version

`pgax train ALGO` has a flag for every field of ALGO's config and of its network (tyro over
the dataclasses: the field's docstring is its help, its default the algorithm's, after the
preset of --env), so nothing is declared twice. Errors a user can cause print one sentence
naming the flag and exit with status 2, without a traceback.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import sys
from pathlib import Path
from typing import Annotated, Literal

import tyro

from pgax._checks import validated, validating, validation_deferred
from pgax.errors import ConfigError, PgaxError
from pgax.io.files import write_atomic


def reflow(text: str) -> str:
    """Help text as paragraphs: a docstring's lines joined with spaces, its indentation and
    single line breaks dropped, blank lines and list items ('- ', '1. ') kept."""
    import inspect

    paragraphs = re.split(r"\n\s*\n", inspect.cleandoc(text))
    out = []
    for paragraph in paragraphs:
        merged: list[str] = []
        for line in paragraph.split("\n"):
            line = line.strip()
            if merged and not re.match(r"([-*•]|\d+[.)])\s", line):
                merged[-1] += " " + line
            else:
                merged.append(line)
        out.append("\n".join(merged))
    return "\n\n".join(out)


def use_reflowed_help() -> None:
    """Have tyro reflow docstrings with `reflow`. tyro 1.0 keeps a line break before every
    continuation line that is indented or starts with a digit, which wraps help text
    mid-sentence; its one function for this is replaced (where it exists)."""
    from tyro import _strings

    if getattr(_strings, "remove_single_line_breaks", None) is not reflow and hasattr(
            _strings, "remove_single_line_breaks"):
        _strings.remove_single_line_breaks = reflow


def whole_number(text: str) -> int:
    """An integer written as 300000, 300_000, 3e5 or 1e6 (a whole number, not 2.5e5...)."""
    try:
        value = float(text.replace("_", ""))
    except ValueError as error:
        raise ValueError(f"{text!r} is not a number") from error
    if not value.is_integer():
        raise ValueError(f"{text!r} is not a whole number")
    return int(value)


Steps = Annotated[int, tyro.constructors.PrimitiveConstructorSpec(
    nargs=1, metavar="INT", instance_from_str=lambda args: whole_number(args[0]),
    is_instance=lambda value: isinstance(value, int) and not isinstance(value, bool),
    str_from_instance=lambda value: [str(value)])]


@dataclasses.dataclass(frozen=True)
class TrainOptions:
    """What a training run does, apart from the algorithm's hyper-parameters."""

    env: str = "CartPole-v1"
    """environment id: a pgax or gymnax id (CartPole-v1, Pendulum-v1, Breakout-MinAtar, ...),
    compiled end to end; or any Gymnasium id (HalfCheetah-v5 with pgax[mujoco], ALE/Pong-v5
    with pgax[atari]), 'envpool:TASK' or 'gymnasium:ID', stepped on the host"""
    preset: Literal["auto", "classic", "mujoco", "atari", "minatar", "none"] = "auto"
    """published hyper-parameters of a family (docs/host.md), under any flags given here, and
    shown as the defaults below; auto recognises the family from --env, none applies nothing"""
    vectorization: Literal["serial", "sync", "async"] = "serial"
    """host environments: an in-process loop, Gymnasium's SyncVectorEnv, or AsyncVectorEnv"""
    steps: Steps = 300_000
    """environment steps per seed (3e5 and 300_000 are accepted); the default is the
    environment's preset budget where it has one (or its family's: 10M for ppo, a2c and
    trpo on Atari), else 300,000"""
    seeds: int | None = None
    """independent runs: vmapped in one compiled program, or in turn on the host (None: 3,
    or 1 with --actors, whose run is one learner)"""
    seed: int = 0
    """seed of the first run's key; the same seed gives the same parameters"""
    out: Path | None = None
    """output directory (default: runs/ALGO-ENV); checkpoint.safetensors and agent.safetensors
    are written there after every evaluation, so that pgax eval and compare read a run that
    has not finished"""
    overwrite: bool = False
    """replace a finished run in --out (its checkpoint, results and TensorBoard events);
    without it such a run is refused"""
    resume: bool = False
    """carry on from --out's checkpoint.safetensors, with the same arguments: a compiled run
    ends exactly as an uninterrupted one; a host run keeps its agents and step count and
    starts fresh episodes; with a larger --steps, a finished run is extended (an annealed
    step size stretched over the new total)"""
    tensorboard: bool = True
    """write TensorBoard event files to --out/tensorboard as training goes
    (tensorboard --logdir DIR)"""
    evals: int = 10
    """evaluations during training (each after a compiled chunk of training)"""
    eval_episodes: int = 16
    """evaluation episodes per seed at each evaluation"""
    greedy_eval: bool = True
    """evaluate the greedy policy (argmax / mean action); --no-greedy-eval samples from π"""
    stop_at_return: float | None = None
    """stop at the first evaluation whose mean return over seeds reaches this"""
    progress: bool = True
    """show a progress bar"""
    wandb: bool = False
    """also send the metrics and config to Weights & Biases (pip install 'pgax[wandb]';
    WANDB_MODE=offline keeps them on disk under --out)"""
    wandb_project: str = "pgax"
    """the W&B project of --wandb"""


@dataclasses.dataclass(frozen=True)
class ReferenceOption:
    reference: Path | None = None
    """a trained run's directory (or its agent.safetensors): its run 0 is the fixed
    reference policy the KL is measured to, and training starts from it; None: the initial
    policy"""


@dataclasses.dataclass(frozen=True)
class DistributedOptions:
    actors: int | None = None
    """run as this many Ray actors and one learner (an embedded local Ray instance unless
    --address is given); None: one compiled program"""
    address: str | None = None
    """join this Ray cluster ('auto', or HOST:PORT) instead of starting a local instance"""


def train_command(algo: str, options=None) -> type:
    """The dataclass `pgax train ALGO` parses: TrainOptions and ALGO's config (flat flags);
    with `options` (TuneOptions), that of `pgax tune ALGO`."""
    from pgax.agents import ActorCriticAgent, get

    algorithm = get(algo)
    bases = (options or TrainOptions,)
    if options is None and algorithm.agent.with_reference is not \
            ActorCriticAgent.with_reference:
        bases = (*bases, ReferenceOption)
    if options is None and algorithm.config.DISTRIBUTED:
        bases = (*bases, DistributedOptions)
    config_type = Annotated[algorithm.config, tyro.conf.OmitArgPrefixes,
                            tyro.conf.arg(name="hyper-parameters")]
    return dataclasses.make_dataclass(
        f"{'train' if options is None else 'tune'}_{algo}", [("config", config_type,
                                                              dataclasses.field(
            default_factory=algorithm.config))],
        bases=tuple(reversed(bases)), frozen=True)


@dataclasses.dataclass(frozen=True)
class TuneOptions:
    """What a hyper-parameter search does; ALGO's flags below fix what it does not search."""

    env: str = "CartPole-v1"
    """environment id, as for pgax train: trials on a JAX environment run as lanes of one
    vmapped program, on a Gymnasium/envpool one after another"""
    preset: Literal["auto", "classic", "mujoco", "atari", "minatar", "none"] = "auto"
    """published hyper-parameters of a family under the flags given here (as pgax train)"""
    trials: int = 32
    """trials to finish (completed, pruned or diverged), counting those of a resumed study"""
    batch: int = 8
    """trials proposed at a time, and trained as one vmapped program on a JAX environment"""
    steps: Steps = 300_000
    """environment steps per trial (and per seed)"""
    seeds: int = 1
    """runs per trial; its value is the mean of their last evaluations"""
    seed: int = 0
    """seed of the sampler and of the trials' keys"""
    evals: int = 10
    """evaluations per trial: the points at which the pruner may stop it"""
    eval_episodes: int = 16
    """evaluation episodes per seed at each evaluation"""
    space: tuple[str, ...] = ()
    """searched hyper-parameters as NAME=SPEC (repeat or separate by spaces), SPEC being
    log:LOW:HIGH, LOW:HIGH, int:LOW:HIGH or A,B,C (64x64 for hidden sizes); default:
    learning_rate, gamma, gae_lambda, entropy_coef and value_coef, as far as ALGO has them"""
    sampler: Literal["tpe", "random"] = "tpe"
    """Optuna's sampler: TPE (multivariate, constant liar) or random search"""
    pruner: Literal["median", "none"] = "median"
    """stop trials below the median of earlier trials at the same evaluation, or none"""
    timeout: float | None = None
    """start no new batch after this many seconds"""
    out: Path | None = None
    """output directory (default: runs/tune-ALGO-ENV): study.db, trials.csv, tune.json,
    tune.png, best_config.yaml; the same command again resumes the study"""
    vectorization: Literal["serial", "sync", "async"] = "serial"
    """host environments: an in-process loop, Gymnasium's SyncVectorEnv, or AsyncVectorEnv"""
    progress: bool = True
    """print a line after every batch"""


def plain_console():
    """A Rich console that prints text as it is: paths and messages hold square brackets
    ('pgax[video]', an --out of "run[1]") that Rich's markup would read as tags and drop."""
    from rich.console import Console

    return Console(markup=False)


def train_out(algo: str, options) -> Path:
    """--out, or runs/ALGO-ENV."""
    default = Path("runs") / f"{algo}-{options.env.replace('/', '-').replace(':', '-')}"
    return options.out if options.out is not None else default


def _reference_params(path: Path):
    """Run 0's network parameters of a saved run (a directory or its agent.safetensors)."""
    import jax

    from pgax.api import load_agent

    directory = path.parent if path.suffix == ".safetensors" else path
    agent, state = load_agent(directory)
    if agent.config.normalize_observations:
        raise ConfigError(
            f"--reference {path} was trained with --normalize-observations; its policy needs "
            "its own observation statistics, which kl_pg does not carry yet; give a run "
            "trained without them.")
    return jax.tree.map(lambda x: x[0], state.params)


def seeds_of(options) -> int:
    """--seeds, or its default: 3 runs, or 1 learner with --actors."""
    if options.seeds is not None:
        return options.seeds
    distributed = getattr(options, "actors", None) is not None or getattr(options, "address",
                                                                          None)
    return 1 if distributed else 3


def run_train(algo: str, options) -> dict:
    from rich.table import Table

    from pgax.api import train
    from pgax.training import MetricsCSV, RunConfigFile

    out = train_out(algo, options)
    extra = {}
    if getattr(options, "reference", None) is not None:
        extra["reference_params"] = _reference_params(options.reference)
    if getattr(options, "actors", None) is not None or getattr(options, "address", None):
        extra.update(actors=options.actors, address=options.address)
    from pgax.training.results import describe_run

    described = describe_run(
        algo, options.config, env=options.env, steps=options.steps, seeds=seeds_of(options),
        seed=options.seed, evals=options.evals, eval_episodes=options.eval_episodes,
        greedy_eval=options.greedy_eval, stop_at_return=options.stop_at_return,
        vectorization=options.vectorization,
        **{k: v for k, v in extra.items() if k in ("actors", "address") and v is not None})
    callbacks = [MetricsCSV(out / "metrics.csv"), RunConfigFile(out / "config.yaml", described)]
    if options.wandb:
        from pgax.training import WandB

        callbacks.append(WandB(options.wandb_project, out.name, described, out))
    run = train(algo, options.env, options.steps, seeds_of(options), seed=options.seed,
                evals=options.evals, eval_episodes=options.eval_episodes,
                greedy_eval=options.greedy_eval, stop_at_return=options.stop_at_return,
                config=options.config, vectorization=options.vectorization, checkpoint=out,
                resume=options.resume, overwrite=options.overwrite,
                tensorboard=out / "tensorboard" if options.tensorboard else None,
                callbacks=callbacks, progress=options.progress,
                **extra)
    run.save(out)
    summary = run.summary()
    table = Table(title=f"{algo} on {run.env}: {summary['steps']:,} steps × {run.runs} runs")
    table.add_column("seed", justify="right")
    table.add_column(f"eval return ({summary['eval_policy']})", justify="right")
    for index, value in enumerate(summary["eval_return_per_seed"]):
        table.add_row(str(index), f"{value:.1f}")
    table.add_row("mean ± std",
                  f"{summary['eval_return_mean']:.1f} ± {summary['eval_return_std']:.1f}")
    console = plain_console()
    console.print(table)
    console.print(
        f"compile {summary['compile_s']:.1f} s, train {summary['train_s']:.1f} s, "
        f"{summary['steps_per_second']:,.0f} steps/s over all runs, wall clock "
        f"{summary['wall_clock_s']:.1f} s; wrote {out}/results.json, config.yaml, "
        "metrics.csv, learning_curve.png, agent.safetensors, checkpoint.safetensors"
        + (", tensorboard/" if options.tensorboard else ""))
    return summary


@dataclasses.dataclass(frozen=True)
class Solve:
    """Solve a lecture problem exactly: gradient ascent on the exact objective with the exact
    policy gradient (pgax.mdp), checked against the closed-form optimum."""

    problem: tyro.conf.Positional[Literal["short-corridor"]] = "short-corridor"
    """which problem to solve (S&B Example 13.1, the short corridor with switched actions)"""
    steps: int = 400
    """gradient-ascent steps on θ"""
    learning_rate: float = 0.1
    """Adam step size for the ascent"""
    initial_right_probability: float = 0.05
    """π(right) at the start; 0.05 is the book's ε-greedy-left policy"""
    out: Path | None = Path("runs/short-corridor")
    """directory for summary.json and value_curve.png; None writes nothing"""

    def __post_init__(self):
        if not validating():
            return
        if self.steps < 1:
            raise ConfigError(f"--steps is {self.steps}; it must be an integer >= 1.")
        if not self.learning_rate > 0:
            raise ConfigError(
                f"--learning-rate is {self.learning_rate}; it must be a positive number."
            )
        if not 0.0 < self.initial_right_probability < 1.0:
            raise ConfigError(
                f"--initial-right-probability is {self.initial_right_probability}; it must be "
                "strictly between 0 and 1."
            )


EXPERIMENT_NAMES = Literal[
    "gradient-bandit", "short-corridor-reinforce", "short-corridor-baseline",
    "aliased-gridworld", "rock-paper-scissors", "gradient-free", "off-policy-lag",
    "estimator-bias-variance", "td-fixed-points",
]


@dataclasses.dataclass(frozen=True)
class Experiment:
    """Reproduce a figure of the lecture or the textbook: gradient-bandit (S&B Fig 2.5),
    short-corridor-reinforce (Fig 13.1), short-corridor-baseline (Fig 13.2), aliased-gridworld,
    rock-paper-scissors, gradient-free (hill climbing, ES and a GA vs REINFORCE), off-policy-lag
    (IMPALA with lagging actors: V-trace, importance sampling, no correction),
    estimator-bias-variance (bias² and variance of n-step and GAE advantages against the exact
    gradient, with the exact and a wrong critic), td-fixed-points (semi-gradient TD against the
    residual gradient: each critic's closed-form fixed point). Writes NAME.png, curves.csv and
    summary.json to --out and prints a table."""

    name: tyro.conf.Positional[EXPERIMENT_NAMES]
    """which experiment to run"""
    runs: int | None = None
    """independent runs, vmapped (default: 2000 for gradient-bandit, 4 for off-policy-lag, 100
    for the others); for estimator-bias-variance, sampled episodes per estimator (20000)"""
    out: Path | None = None
    """output directory (default: runs/NAME)"""
    seed: int = 0
    """seed of the first run's key; the same seed gives the same numbers"""

    def __post_init__(self):
        if not validating():
            return
        if self.runs is not None and self.runs < 2:
            raise ConfigError(f"--runs is {self.runs}; it must be an integer >= 2.")


def check_counts_of(options, *names) -> None:
    """Each of `names` of `options` must be an integer >= 1; ConfigError names its flag."""
    for name in names:
        value = getattr(options, name)
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ConfigError(f"{flag(name)} is {value!r}; it must be an integer >= 1.")


@dataclasses.dataclass(frozen=True)
class Eval:
    """Evaluate a saved agent: fresh episodes on the environment it trained on (or on
    another with the same spaces), compiled on JAX environments; writes eval.json (each
    episode's return and length, mean ± std, IQM) beside the agent and prints a table; a
    video (.gif or .mp4) is rendered by Gymnasium's environment of the same id."""

    run: tyro.conf.Positional[Path]
    """a run directory (pgax train's --out) or its agent.safetensors"""
    episodes: int = 16
    """evaluation episodes"""
    env: str | None = None
    """evaluate on this environment id instead (same observation and action spaces)"""
    greedy: bool = True
    """act greedily (argmax / mean action); --no-greedy samples from π"""
    seed_index: int = 0
    """which of the run's seeds to evaluate (0 .. seeds − 1)"""
    seed: int = 0
    """seed of the episodes (and of the sampled actions)"""
    video: Path | None = None
    """also render episodes, in real time, to this .gif (frames shrunk to at most 320 px
    wide) or .mp4 file (mp4: pip install 'pgax[video]')"""
    video_episodes: int = 1
    """episodes in the video"""
    out: Path | None = None
    """where to write eval.json (None: beside the agent)"""

    def __post_init__(self):
        if not validating():
            return
        check_counts_of(self, "episodes", "video_episodes")


def run_eval(config: Eval) -> dict:
    from rich.table import Table

    from pgax.api import evaluate
    from pgax.io.files import write_json

    report = evaluate(config.run, episodes=config.episodes, env=config.env,
                      greedy=config.greedy, run=config.seed_index, seed=config.seed,
                      video=config.video, video_episodes=config.video_episodes)
    directory = config.run if config.run.is_dir() else config.run.parent
    out = config.out if config.out is not None else directory / "eval.json"
    write_json(out, report)
    table = Table(title=f"{report['algo']} on {report['env']}: {report['episodes']} "
                        f"{report['policy']} episodes, seed {report['run']} of the run")
    for column in ("return mean ± std", "IQM", "min", "max", "mean length"):
        table.add_column(column, justify="right")
    returns = report["returns"]
    table.add_row(f"{report['return_mean']:.1f} ± {report['return_std']:.1f}",
                  f"{report['return_iqm']:.1f}", f"{min(returns):.1f}", f"{max(returns):.1f}",
                  f"{report['length_mean']:.1f}")
    console = plain_console()
    console.print(table)
    written = f"wrote {out}"
    if "video" in report:
        written += f" and {report['video']['video']} ({report['video']['frames']} frames)"
    console.print(written)
    return report


@dataclasses.dataclass(frozen=True)
class CheckEnv:
    """Check a Gymnasium environment before training on it: Gymnasium's env checker, an
    action space pgax handles, observations in their space and finite, finite rewards,
    boolean end flags, a real final observation at a time-limit cut, seeded replay, and
    steps per second. Prints one report; the exit status is 1 if any check fails."""

    target: tyro.conf.Positional[str]
    """a Gymnasium id (CartPole-v1 as 'gymnasium:CartPole-v1', HalfCheetah-v5, ...) or
    'module:function' returning a gymnasium.Env"""
    steps: int = 2_000
    """random-action steps to check"""
    seed: int = 0
    """seed of the resets and the random actions"""

    def __post_init__(self):
        if not validating():
            return
        if isinstance(self.steps, bool) or not isinstance(self.steps, int) or self.steps < 1:
            raise ConfigError(f"--steps is {self.steps!r}; it must be an integer >= 1.")


def run_check_env(config: CheckEnv) -> int:
    from rich.console import Console
    from rich.table import Table

    from pgax.envs.check import check_environment, environment_factory

    name, make = environment_factory(config.target)
    findings = check_environment(make, config.steps, config.seed)
    table = Table(title=f"check-env {name}")
    for column in ("check", "result", "detail"):
        table.add_column(column)
    colours = {"ok": "green", "warn": "yellow", "fail": "red"}
    for finding in findings:
        table.add_row(finding.check, f"[{colours[finding.status]}]{finding.status}[/]",
                      finding.detail)
    console = Console()
    console.print(table)
    failed = [f.check for f in findings if f.status == "fail"]
    console.print(f"{len(failed)} failed: {', '.join(failed)}" if failed else
                  "every check passed")
    return 1 if failed else 0


@dataclasses.dataclass(frozen=True)
class Compare:
    """Compare runs: the final return's IQM, median and mean over each group's runs with 95 %
    bootstrap intervals (Agarwal et al. 2021), the probability of improvement between every
    two groups of one environment, and their learning curves on one figure. Runs are grouped
    by algorithm, environment and sweep value. Runs of two environments or more are also
    aggregated across tasks: scores normalised per task (by --reference, or the range of the
    compared runs), IQM / median / mean over all of a method's runs with the stratified
    bootstrap, and the probability of improvement averaged over tasks. Writes compare.json and
    compare.png to --out and prints the tables."""

    runs: tyro.conf.Positional[tuple[Path, ...]]
    """run directories (pgax train's --out); a run still training, or stopped before its end, is
    compared at its checkpoint's last evaluation"""
    out: Path = Path("runs/compare")
    """where to write compare.json and compare.png"""
    samples: int = 2_000
    """bootstrap resamples"""
    seed: int = 0
    """seed of the bootstrap"""
    reference: tuple[str, ...] = ()
    """ENV=LOW:HIGH reference scores of a task for the across-task normalisation
    (e.g. CartPole-v1=22:500, a random and the best return); default: the compared runs'
    lowest and highest final return on that task"""

    def __post_init__(self):
        if not validating():
            return
        if isinstance(self.samples, bool) or not isinstance(self.samples, int) \
                or self.samples < 100:
            raise ConfigError(f"--samples is {self.samples!r}; it must be an integer >= 100.")
        self.references()

    def references(self) -> dict[str, tuple[float, float]]:
        """--reference as {env: (low, high)}, or a ConfigError naming the bad entry."""
        found = {}
        for entry in self.reference:
            env, _, scores = entry.rpartition("=")
            low, _, high = scores.partition(":")
            try:
                found[env] = (float(low), float(high))
            except ValueError:
                env = ""
            if not env:
                raise ConfigError(f"--reference {entry!r} is not ENV=LOW:HIGH; give e.g. "
                                  "CartPole-v1=22:500.")
        return found


def run_compare(config: Compare) -> dict:
    from rich.table import Table

    from pgax.api import check_output_directory
    from pgax.training.compare import STATISTICS, compare

    check_output_directory(config.out, "--out")
    report = compare(config.runs, config.out, config.samples, config.seed,
                     config.references())
    table = Table(title="final evaluation return over runs (95 % bootstrap intervals)")
    table.add_column("group")
    table.add_column("runs", justify="right")
    for name in STATISTICS:
        table.add_column(name.upper() if name == "iqm" else name, justify="right")
    for label, row in report["groups"].items():
        table.add_row(label, str(row["runs"]), *(
            f"{row[n]['estimate']:.1f} [{row[n]['low']:.1f}, {row[n]['high']:.1f}]"
            for n in STATISTICS))
    console = plain_console()
    console.print(table)
    if report["probability_of_improvement"]:
        pairs = Table(title="probability of improvement P(X > Y) over runs (95 % intervals)")
        for column in ("X", "Y", "P(X > Y)"):
            pairs.add_column(column, justify="right" if column.startswith("P") else "left")
        for row in report["probability_of_improvement"]:
            pairs.add_row(row["group"], row["over"], f"{row['estimate']:.2f} "
                          f"[{row['low']:.2f}, {row['high']:.2f}]")
        console.print(pairs)
    across = report["aggregate"]
    if across and across["methods"]:
        table = Table(title="across tasks: normalised final score (stratified bootstrap, 95 %)")
        table.add_column("method")
        table.add_column("tasks", justify="right")
        table.add_column("runs", justify="right")
        for name in STATISTICS:
            table.add_column(name.upper() if name == "iqm" else name, justify="right")
        for method, row in across["methods"].items():
            table.add_row(method, str(len(row["tasks"])), str(row["runs"]), *(
                f"{row[n]['estimate']:.2f} [{row[n]['low']:.2f}, {row[n]['high']:.2f}]"
                for n in STATISTICS))
        console.print(table)
        for row in across["probability_of_improvement"]:
            console.print(f"  P({row['method']} > {row['over']}) over {len(row['tasks'])} "
                          f"tasks: {row['estimate']:.2f} [{row['low']:.2f}, {row['high']:.2f}]")
        console.print("  normalised by: " + ", ".join(
            f"{env} {n['low']:g}..{n['high']:g} ({n['from']})"
            for env, n in across["normalisation"].items()))
    console.print(f"wrote {config.out / 'compare.json'} and {config.out / 'compare.png'}")
    return report


@dataclasses.dataclass(frozen=True)
class Export:
    """Export a trained run as a Hugging Face Hub model folder: agent.safetensors,
    config.yaml, results.json, eval.json (fresh episodes), a replay video and README.md, a
    model card with the metrics, the hyper-parameters and how to load it (pgax.load_agent
    reads the folder); --push uploads it."""

    run: tyro.conf.Positional[Path]
    """a run directory (pgax train's --out)"""
    out: tyro.conf.Positional[Path]
    """the folder to write"""
    episodes: int = 16
    """evaluation episodes for the card's metrics"""
    video: bool = True
    """render a replay (replay.mp4, or replay.gif without imageio-ffmpeg) where Gymnasium
    can draw the environment"""
    video_episodes: int = 1
    """episodes in the replay"""
    seed: int = 0
    """seed of the evaluation episodes"""
    overwrite: bool = False
    """replace the files of a folder that is not empty"""
    push: str | None = None
    """upload the folder to this Hub model repository (USER/NAME) with huggingface_hub
    (pip install 'pgax[hub]'; the token of hf auth login or HF_TOKEN)"""
    private: bool = False
    """make a repository that --push creates private"""

    def __post_init__(self):
        if not validating():
            return
        check_counts_of(self, "episodes", "video_episodes")


def run_export(config: Export) -> dict:

    from pgax.export import export, push

    written = export(config.run, config.out, episodes=config.episodes, video=config.video,
                     video_episodes=config.video_episodes, seed=config.seed,
                     overwrite=config.overwrite)
    console = plain_console()
    report = written["eval"]
    console.print(f"wrote {config.out}: {', '.join(written['files'])}; {report['episodes']} "
                  f"episodes: {report['return_mean']:.1f} ± {report['return_std']:.1f}")
    if written["video_note"]:
        console.print(f"no replay video: {written['video_note']}")
    if config.push is not None:
        url = push(config.out, config.push, config.private)
        console.print(f"pushed to {url}")
        written["url"] = url
    return written


def run_experiment(config: Experiment) -> dict:
    from pgax import experiments
    from pgax.api import check_output_directory

    out = config.out if config.out is not None else Path("runs") / config.name
    check_output_directory(out, "--out")  # before the computing, not after it
    return experiments.run(config.name, runs=config.runs, out=out, seed=config.seed)


def run_solve(config: Solve) -> dict:
    """Ascend the exact start value of the short corridor and compare with the closed form."""
    import jax
    import jax.numpy as jnp
    import numpy as np
    import optax
    from rich.table import Table

    from pgax import mdp

    console = plain_console()
    with jax.enable_x64(True):
        corridor = mdp.short_corridor()

        def start_value(theta):
            return mdp.objective(corridor, mdp.short_corridor_policy(theta), "start")

        p0 = config.initial_right_probability
        theta = jnp.array([np.log(p0), np.log1p(-p0)])
        optimiser = optax.adam(config.learning_rate)
        opt_state = optimiser.init(theta)

        @jax.jit
        def ascend(theta, opt_state):
            value, gradient = jax.value_and_grad(start_value)(theta)
            updates, opt_state = optimiser.update(-gradient, opt_state)
            return optax.apply_updates(theta, updates), opt_state, value

        history = []
        for step in range(config.steps):
            p = float(jax.nn.softmax(theta)[0])
            theta, opt_state, value = ascend(theta, opt_state)
            history.append((step, p, float(value)))
        final_p = float(jax.nn.softmax(theta)[0])
        final_value = float(start_value(theta))
        exact = mdp.policy_gradient(corridor, mdp.short_corridor_policy, theta, "start")
        disagreement = float(jnp.max(jnp.abs(exact.autodiff - exact.theorem)))

    best_p = 2.0 - np.sqrt(2.0)
    best_value = float(mdp.short_corridor_start_value(best_p))
    epsilon_values = {
        "epsilon_greedy_right": float(mdp.short_corridor_start_value(0.95)),
        "epsilon_greedy_left": float(mdp.short_corridor_start_value(0.05)),
    }
    table = Table(title="Short corridor (S&B Example 13.1): exact gradient ascent on v_π(s0)")
    table.add_column("step", justify="right")
    table.add_column("π(right)", justify="right")
    table.add_column("v_π(s0) exact", justify="right")
    table.add_column("closed form", justify="right")
    shown = sorted({0, 1, 5, 10, 25, 50, 100, 200, config.steps - 1} & set(range(config.steps)))
    for step in shown:
        _, p, value = history[step]
        table.add_row(str(step), f"{p:.6f}", f"{value:.6f}",
                      f"{float(mdp.short_corridor_start_value(p)):.6f}")
    console.print(table)
    console.print(
        f"reached π(right) = {final_p:.6f}, v(s0) = {final_value:.6f}; the optimum is "
        f"p* = 2 − √2 = {best_p:.6f}, v* = {best_value:.6f}.\n"
        f"ε-greedy (ε = 0.1) values: right {epsilon_values['epsilon_greedy_right']:.2f}, "
        f"left {epsilon_values['epsilon_greedy_left']:.2f}.  "
        f"Policy-gradient theorem vs autodiff at the end: max |Δ| = {disagreement:.2e}."
    )
    summary = {
        "problem": config.problem,
        "steps": config.steps,
        "final_right_probability": final_p,
        "final_start_value": final_value,
        "optimal_right_probability": best_p,
        "optimal_start_value": best_value,
        "theorem_autodiff_max_abs_difference": disagreement,
        **epsilon_values,
    }
    if config.out is not None:
        write_atomic(config.out / "summary.json", json.dumps(summary, indent=2).encode())
        _plot_corridor(config.out / "value_curve.png", history, best_p, best_value)
        console.print(f"wrote {config.out / 'summary.json'} and {config.out / 'value_curve.png'}")
    return summary


def _plot_corridor(path: Path, history, best_p: float, best_value: float) -> None:
    import numpy as np

    from pgax.io.files import save_figure
    from pgax.io.plots import new_figure
    from pgax.mdp import short_corridor_start_value

    grid = np.linspace(0.01, 0.99, 491)
    figure = new_figure((6.4, 4.0))
    axis = figure.subplots()
    axis.plot(grid, short_corridor_start_value(grid), label="v_π(s0), closed form")
    path_p = np.array([p for _, p, _ in history])
    path_v = np.array([v for _, _, v in history])
    axis.plot(path_p, path_v, ".", markersize=3, label="exact gradient ascent")
    axis.axhline(best_value, linestyle="--", color="grey", linewidth=0.8)
    axis.plot([best_p], [best_value], "k*", markersize=10, label=f"optimum p* = {best_p:.3f}")
    axis.set_ylim(-100, 0)
    axis.set_xlabel("probability of right, π(right)")
    axis.set_ylabel("value of the start state")
    axis.set_title("Short corridor with switched actions (S&B Example 13.1)")
    axis.legend(loc="lower center")
    save_figure(figure, path)



def choose_xla_cores(algo: str, options) -> int | None:
    """pgax's process settings for this run (pgax.process.configure): XLA on one core for an
    MLP agent that runs one program at a time, every core otherwise; returns the cores
    chosen (None: every core, PGAX_XLA_CORES's choice, or a backend already running).

    One core is the faster choice for small networks one program at a time: a host-runner
    run and a single compiled seed. Several compiled seeds run side by side on one device per
    core, a single seed that splits its environments over the devices
    (pgax.runners.devices.data_parallel_split) does too, and a CNN's convolutions are large
    enough to gain from every core."""
    from pgax import _xla, env_ids, process
    from pgax.runners.devices import data_parallel_split

    if _xla.backend_running():  # pgax.cli.main called from Python: leave JAX as it is
        return None
    on_host = env_ids.parse(options.env).on_host
    one_program = on_host or seeds_of(options) == 1
    if not on_host and data_parallel_split(options.config, 1, _xla.usable_cores()) > 1:
        one_program = False
    cores = 1 if options.config.network.torso == "mlp" and one_program else None
    applied = process.configure(cores=cores)
    return applied["cores"] if applied["cores_from"] == "cores" else None


def flag(name: str) -> str:
    return "--" + name.replace("_", "-")


FLAG_OF = {"reference_params": "--reference", "checkpoint": "--out"}  # Python name → flag


def name_flags(message: str, fields) -> str:
    """A ConfigError's sentence with the field names it mentions written as flags:
    'learning_rate is -1.0; ...' → '--learning-rate is -1.0; ...', "use core='none'" →
    'use --core none'. A one-word field is rewritten where it is the subject ('X is', 'its
    X is') or assigned, not in prose."""
    for name in sorted([*fields, *FLAG_OF], key=len, reverse=True):
        option = FLAG_OF.get(name, flag(name))
        name_ = re.escape(name)
        message = re.sub(rf"(?<![\w.-]){name_}=(['\"]?)([^'\",;) ]+)\1", rf"{option} \2",
                         message)
        pattern = rf"(?<![\w-]){name_}(?![\w-])" if "_" in name else \
            rf"(?:^|(?<=; )|(?<=its )){name_}(?= is )"
        message = re.sub(pattern, option, message)
    return message


def _preset_defaults(algo: str, rest: list[str]):
    """ALGO's default config under the preset of the --env and --preset in `rest`."""
    from pgax import presets
    from pgax.agents import make_config

    env, preset = _env_and_preset(rest)
    return make_config(algo, **presets.overrides_for(env, algo, preset, {}))


def _preset_steps(algo: str, rest: list[str]) -> int:
    """The default --steps for the --env and --preset in `rest`: the environment's budget."""
    from pgax import presets

    env, preset = _env_and_preset(rest)
    return presets.steps_for(env, algo, preset)


def _env_and_preset(rest: list[str]) -> tuple[str, str | None]:
    peek = argparse.ArgumentParser(add_help=False)
    peek.add_argument("--env", default=TrainOptions.env)
    peek.add_argument("--preset", default=TrainOptions.preset)
    known, _ = peek.parse_known_args(rest)
    return known.env, None if known.preset == "auto" else known.preset


def _train_help() -> str:
    from pgax.agents import algorithms

    lines = ["usage: pgax train ALGO [--env ID] [--steps N] [--seeds K] [flags]",
             "       pgax train [ALGO] --config FILE.yaml [flags]   (a run's config.yaml, "
             "flags over it; ALGO, if named, must be the file's)",
             "       pgax train [ALGO] --from RUN_DIR [flags]       (repeat the run in RUN_DIR)",
             "",
             "Train a deep agent: on a JAX-native environment the whole loop is compiled and "
             "seeds are vmapped; on a Gymnasium/envpool environment only its stepping runs in "
             "Python. 'pgax train ALGO --help' lists ALGO's flags and their defaults.", "",
             "algorithms:"]
    for name, algorithm in algorithms().items():
        lines.append(f"  {name:10s} {algorithm.summary}")
    return "\n".join(lines)


def _fields_of_command(command) -> list[str]:
    from pgax.agents.registry import NETWORK_FIELDS

    names = [f.name for f in dataclasses.fields(command) if f.name != "config"]
    config = next(f for f in dataclasses.fields(command) if f.name == "config")
    config_type = config.type.__origin__ if hasattr(config.type, "__origin__") else config.type
    names += [f.name for f in dataclasses.fields(config_type) if f.name != "network"]
    return names + list(NETWORK_FIELDS)


def _run_file_first(argv: list[str]) -> tuple[str | None, list[str]]:
    """(the algorithm named before it, `argv` with `--config FILE` / `--from DIR` moved to the
    front): `pgax train ppo --env X --config F` is read as `pgax train --config F --env X`, the
    algorithm then having to be the file's. `argv` unchanged, with None, without either flag."""
    for i, arg in enumerate(argv):
        flag, equals, value = arg.partition("=")
        if flag not in ("--config", "--from"):
            continue
        if equals:
            path, rest = value, argv[:i] + argv[i + 1:]
        elif i + 1 < len(argv):
            path, rest = argv[i + 1], argv[:i] + argv[i + 2:]
        else:
            raise ConfigError(f"{flag} needs a path: a config.yaml, or a run directory.")
        named = rest[0] if rest and not rest[0].startswith("-") else None
        return named, [flag, path, *(rest[1:] if named is not None else rest)]
    return None, argv


def parse_train(argv: list[str]):
    """(algo, options) of `pgax train ALGO ...`'s arguments `argv` (ALGO first), or of
    `pgax train --config FILE.yaml ...` / `--from RUN_DIR ...` (the file's run, under the
    flags given): the run's options and ALGO's config, every field checked; ConfigError
    names the first bad one."""
    from pgax.agents import algorithms

    base = None
    named, argv = _run_file_first(argv)  # a path follows the flag, or it raised
    if argv[:1] in (["--config"], ["--from"]):
        from pgax.training.results import read_run_config

        base = read_run_config(argv[1])
        if base.get("sweep"):
            raise ConfigError(f"{argv[1]} is a sweep over {', '.join(base['sweep'])}; the "
                              "command line runs one configuration, so repeat it from Python "
                              "with pgax.train(..., sweep=...).")
        if named is not None and named != base["algo"]:
            raise ConfigError(f"{argv[1]} is a run of {base['algo']}, but the command names "
                              f"{named}; drop {named}, or give a config of {named}.")
        argv = [base["algo"], *argv[2:]]
    algo, rest = argv[0], argv[1:]
    if algo not in algorithms():
        raise ConfigError(f"algorithm {algo!r} is not known; choose one of "
                          f"{', '.join(algorithms())}.")
    refuse_empty_out(rest)
    distributed_flags = [a for a in rest if a.split("=")[0] in ("--actors", "--address")]
    if distributed_flags and not algorithms()[algo].config.DISTRIBUTED:
        able = [name for name, a in algorithms().items() if a.config.DISTRIBUTED]
        raise ConfigError(f"{distributed_flags[0].split('=')[0]} runs an algorithm's actors "
                          f"and learner on Ray; {algo} has none; use one of {', '.join(able)}.")
    command = train_command(algo)
    if base is None:
        default = command(config=_preset_defaults(algo, rest),
                          steps=_preset_steps(algo, rest))
    else:  # the file's resolved config: no preset is applied over it
        from pgax.agents import config_from_dict

        names = {f.name for f in dataclasses.fields(command)} - {"config", "out", "resume",
                                                                  "overwrite"}
        default = command(config=config_from_dict(algo, base["config"]),
                          **{k: v for k, v in base.items() if k in names and k != "sweep"})
    with validation_deferred():  # checked below, so that an error names its flag
        options = tyro.cli(command, args=rest, prog=f"pgax train {algo}", default=default,
                           description=f"{algorithms()[algo].summary}. Trains on --env and "
                           "writes results.json, config.yaml (pgax train --config repeats it), "
                           "metrics.csv, learning_curve.png, agent.safetensors, "
                           "checkpoint.safetensors and tensorboard/ to --out.")
    return algo, validated(options)


def shortfall_note(algo: str, options, argv: list[str]) -> str | None:
    """What the shipped settings of ALGO on --env are known to lack (pgax.presets.shortfall),
    for a run that uses them: not for a run of a config file (--config, --from) or one whose
    flags change a hyper-parameter, whose settings are its own."""
    from pgax import presets

    if _run_file_first(argv)[1][:1] in (["--config"], ["--from"]):
        return None
    if options.config != _preset_defaults(algo, argv):
        return None
    return presets.shortfall(options.env, algo, None if options.preset == "auto"
                             else options.preset)


def refuse_empty_out(rest: list[str]) -> None:
    """`--out ""` (which a Path would read as the current directory) is refused."""
    for index, argument in enumerate(rest):
        if argument == "--out=" or (argument == "--out" and index + 1 < len(rest)
                                    and rest[index + 1] == ""):
            raise ConfigError("--out is empty; give a directory to write the run to.")


class Terminated(KeyboardInterrupt):
    """SIGTERM (what schedulers and preemptible machines send), handled as Ctrl-C is."""


def _on_sigterm(signum, frame):
    raise Terminated


def parse_tune(argv: list[str]):
    """(algo, options) of `pgax tune ALGO ...`'s arguments (ALGO first), every field checked."""
    from pgax.agents import algorithms

    algo, rest = argv[0], argv[1:]
    if algo not in algorithms():
        raise ConfigError(f"algorithm {algo!r} is not known; choose one of "
                          f"{', '.join(algorithms())}.")
    command = train_command(algo, TuneOptions)
    with validation_deferred():
        options = tyro.cli(command, args=rest, prog=f"pgax tune {algo}",
                           default=command(config=_preset_defaults(algo, rest)),
                           description=f"Search {algo}'s hyper-parameters with Optuna on --env "
                           "(pgax.tune). Writes study.db, trials.csv, tune.json, tune.png and "
                           "best_config.yaml (pgax train --config trains it) to --out.")
    return algo, validated(options)


def run_tune(algo: str, options) -> dict:
    from rich.table import Table

    from pgax.tuning import default_out, tune

    out = options.out if options.out is not None else default_out(algo, options.env)
    from pgax.api import check_output_directory

    check_output_directory(out, "--out")
    report = tune(algo, options.env, options.trials, batch=options.batch, steps=options.steps,
                  seeds=options.seeds, seed=options.seed, evals=options.evals,
                  eval_episodes=options.eval_episodes,
                  space=list(options.space) if options.space else None,
                  sampler=options.sampler, pruner=options.pruner, out=out,
                  timeout=options.timeout, config=options.config,
                  progress=options.progress, vectorization=options.vectorization)
    console = plain_console()
    if report["best_params"] is None:
        console.print(f"no trial completed; see {out / 'trials.csv'}")
        return report
    table = Table(title=f"best trial: {report['best_trial']} of {report['finished']}, "
                        f"return {report['best_value']:.1f}")
    table.add_column("hyper-parameter")
    table.add_column("value", justify="right")
    for name, value in report["best_params"].items():
        table.add_row(name, f"{value:.4g}" if isinstance(value, float) else str(value))
    console.print(table)
    console.print(f"{report['complete']} complete, {report['pruned']} pruned, "
                  f"{report['diverged']} diverged; {report['trials_per_hour']:,.0f} trials/hour "
                  f"this session. Wrote {out}/study.db, trials.csv, tune.json, tune.png, "
                  "best_config.yaml.")
    print(f"confirm with: pgax train --config {out}/best_config.yaml")
    return report


TOP_HELP = """usage: pgax COMMAND [ARGS]   (pgax COMMAND --help for its flags)

pgax: policy-gradient and actor-critic reinforcement learning on JAX.

commands:
  train ALGO       train an agent on an environment (pgax train --help lists the algorithms)
  eval RUN         episodes, statistics and a video of a trained agent (eval.json)
  compare RUN ...  final-return IQM / median / mean with bootstrap intervals, learning curves
  tune ALGO        search hyper-parameters with Optuna, a vmapped batch of trials at a time
  export RUN DIR   a Hugging Face Hub model folder (card, agent, config, video); --push
  check-env ID     check a Gymnasium environment (or module:factory) before training on it
  experiment NAME  reproduce a figure of the lecture or the textbook
  solve            solve a lecture problem exactly with the exact policy gradient
  --version        print pgax's version"""


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `pgax` command; returns the process exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    algo, options, fields = None, None, ()
    use_reflowed_help()
    import signal
    import threading

    if threading.current_thread() is threading.main_thread():
        previous_sigterm = signal.signal(signal.SIGTERM, _on_sigterm)
    else:
        previous_sigterm = None
    try:
        if argv in ([], ["-h"], ["--help"]):
            print(TOP_HELP, file=sys.stdout if argv else sys.stderr)
            return 0 if argv else 2
        if argv[:1] in (["--version"], ["-V"]):
            from pgax import __version__

            print(f"pgax {__version__}")
            return 0
        if argv[:1] in (["train"], ["tune"]):
            from pgax.agents import algorithms  # (JAX: not for `pgax --help` and the rest)
        if argv[:1] == ["train"]:
            if len(argv) >= 2 and argv[1] in ("-h", "--help"):
                print(_train_help())
                return 0
            if len(argv) < 2:
                print(_train_help(), file=sys.stderr)
                raise ConfigError("pgax train needs an algorithm; choose one of "
                                  f"{', '.join(algorithms())}.")
            if argv[1] in algorithms():
                fields = _fields_of_command(train_command(argv[1]))
            algo, options = parse_train(argv[1:])
            fields = _fields_of_command(train_command(algo))
            note = shortfall_note(algo, options, argv[1:])
            if note:
                print(f"pgax: note: {note}", file=sys.stderr)
            choose_xla_cores(algo, options)
            run_train(algo, options)
            return 0
        if argv[:1] == ["tune"]:
            if len(argv) < 2 or argv[1] in ("-h", "--help"):
                print("usage: pgax tune ALGO [--env ID] [--trials N] [--space NAME=SPEC ...] "
                      "[flags]\n\n'pgax tune ALGO --help' lists the flags; algorithms: "
                      f"{', '.join(algorithms())}.", file=sys.stdout if len(argv) >= 2 else
                      sys.stderr)
                if len(argv) >= 2:
                    return 0
                raise ConfigError("pgax tune needs an algorithm; choose one of "
                                  f"{', '.join(algorithms())}.")
            if argv[1] in algorithms():
                fields = _fields_of_command(train_command(argv[1], TuneOptions))
            algo, tune_options = parse_tune(argv[1:])
            # From here on, errors name --space entries as written (NAME=SPEC), so only the
            # search's own options are rewritten as flags.
            fields = [f.name for f in dataclasses.fields(TuneOptions)]
            from pgax import process

            process.configure()
            run_tune(algo, tune_options)
            return 0
        with validation_deferred():
            config = tyro.extras.subcommand_cli_from_dict(
                {"solve": Solve, "experiment": Experiment, "eval": Eval,
                 "compare": Compare, "check-env": CheckEnv, "export": Export}, args=argv,
                prog="pgax",
                description="pgax: policy-gradient and actor-critic reinforcement learning on "
                "JAX. Commands: train ALGO (pgax train --help lists the algorithms), eval RUN "
                "(episodes and videos of a trained agent), compare RUN ..., tune ALGO, export RUN "
                "DIR, check-env ID, solve, experiment; pgax --version.")
        config = validated(config)
        fields = [f.name for f in dataclasses.fields(config)]
        from pgax import process

        process.configure()
        if isinstance(config, Solve):
            run_solve(config)
        elif isinstance(config, Experiment):
            run_experiment(config)
        elif isinstance(config, Eval):
            run_eval(config)
        elif isinstance(config, Compare):
            run_compare(config)
        elif isinstance(config, Export):
            run_export(config)
        elif isinstance(config, CheckEnv):
            return run_check_env(config)
    except PgaxError as error:
        print(f"pgax: error: {name_flags(str(error), fields)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as interrupt:
        where = ""
        if options is not None:
            out = train_out(algo, options)
            where = (f"; the last checkpoint is in {out}, and the same command with --resume "
                     "carries on from it" if (out / "checkpoint.safetensors").is_file() else
                     "; no checkpoint had been written yet (the first comes with the first "
                     "evaluation)")
        terminated = isinstance(interrupt, Terminated)
        print(f"pgax: {'terminated (SIGTERM)' if terminated else 'interrupted'}{where}.",
              file=sys.stderr)
        return 143 if terminated else 130
    finally:
        if previous_sigterm is not None:
            signal.signal(signal.SIGTERM, previous_sigterm)
    return 0


if __name__ == "__main__":
    sys.exit(main())
