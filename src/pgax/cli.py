"""The `pgax` command line.

    pgax train ALGO [--env ID] [--steps N] [--seeds K] [--out DIR] [--learning-rate A] ...
    pgax solve [short-corridor] [--steps N] [--learning-rate A] [--out DIR]
    pgax experiment NAME [--runs N] [--out DIR] [--seed S]

Errors a user can cause print one sentence and exit with status 2, without a traceback.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path
from typing import Literal

import tyro

from pgax.errors import ConfigError, PgaxError
from pgax.io.files import write_atomic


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


@dataclasses.dataclass(frozen=True)
class Train:
    """Train a deep agent: on a JAX-native environment the whole loop is compiled and seeds are
    vmapped; on a Gymnasium/envpool environment only its stepping runs in Python. Writes
    results.json, metrics.csv, learning_curve.png, agent.safetensors and TensorBoard events
    (tensorboard/) to --out and prints a table; checkpoint.safetensors there after every
    evaluation lets --resume carry on. XLA
    runs on one core for an MLP agent that is one program at a time (a host run, or one
    compiled seed), and on every core when compiled seeds are vmapped, one device each, or
    the torso is a CNN: the faster choice each way (PGAX_XLA_CORES=N decides instead).
    Hyper-parameters left unset take the algorithm's defaults (see docs/agents.md)."""

    algo: tyro.conf.Positional[Literal["ppo", "ppo_kl", "trpo", "kl_pg", "a2c", "reinforce",
                                       "cacla"]]
    """the algorithm: ppo (clipped surrogate), ppo_kl (PPO's adaptive KL penalty), trpo
    (natural gradient in a KL trust region), kl_pg (policy gradient with a KL penalty; from the
    CLI toward the initial policy, from pgax.train toward any reference_params), a2c (n-step
    advantage actor-critic), reinforce (Monte-Carlo returns with a learned baseline), cacla
    (continuous actor-critic learning automaton; Box actions)"""
    env: str = "CartPole-v1"
    """environment id: a pgax or gymnax id (CartPole-v1, Pendulum-v1, Breakout-MinAtar, ...),
    compiled end to end; or any Gymnasium id (HalfCheetah-v5 with pgax[mujoco], ALE/Pong-v5
    with pgax[atari]), 'envpool:TASK' or 'gymnasium:ID', stepped on the host"""
    preset: Literal["auto", "classic", "mujoco", "atari", "minatar", "none"] = "auto"
    """published hyper-parameters of a family (docs/host.md), under any flags given here;
    auto recognises the family from --env, none applies nothing"""
    vectorization: Literal["serial", "sync", "async"] = "serial"
    """host environments: an in-process loop, Gymnasium's SyncVectorEnv, or AsyncVectorEnv"""
    steps: int = 300_000
    """environment steps per seed"""
    seeds: int = 3
    """independent runs: vmapped in one compiled program, or one after another on the host"""
    seed: int = 0
    """seed of the first run's key; the same seed gives the same parameters"""
    out: Path | None = None
    """output directory (default: runs/ALGO-ENV); checkpoint.safetensors is written there
    after every evaluation"""
    resume: bool = False
    """carry on from --out's checkpoint.safetensors, with the same arguments: a compiled run
    ends exactly as an uninterrupted one; a host run keeps its agent and step count and starts
    fresh episodes"""
    tensorboard: bool = True
    """write TensorBoard event files to --out/tensorboard as training goes
    (tensorboard --logdir DIR)"""
    evals: int = 10
    """evaluations during training (each after a compiled chunk of training)"""
    eval_episodes: int = 16
    """evaluation episodes per seed at each evaluation"""
    greedy_eval: bool = True
    """evaluate the greedy policy (argmax / mean action); --no-greedy-eval samples from π"""
    num_envs: int | None = None
    """parallel environments per seed"""
    rollout_length: int | None = None
    """steps per environment in each rollout"""
    epochs: int | None = None
    """passes over each rollout"""
    minibatches: int | None = None
    """minibatches per epoch"""
    learning_rate: float | None = None
    """optimiser step size"""
    gamma: float | None = None
    """discount factor γ"""
    gae_lambda: float | None = None
    """GAE λ (1 gives n-step / Monte-Carlo advantages)"""
    clip_eps: float | None = None
    """PPO clip ε"""
    entropy_coef: float | None = None
    """entropy bonus coefficient"""
    value_coef: float | None = None
    """value-loss coefficient"""
    hidden_sizes: tuple[int, ...] | None = None
    """hidden layer sizes of the MLP torso(s)"""
    normalize_observations: bool | None = None
    """keep running observation statistics in the agent state and normalise with them"""
    normalize_rewards: bool | None = None
    """scale rewards by the running std of the discounted return"""
    torso: Literal["mlp", "nature_cnn", "minatar_cnn"] | None = None
    """network torso (CNNs need image observations)"""
    shared_torso: bool | None = None
    """one torso under both the policy and the value head (default: separate torsos)"""
    std: Literal["fixed", "state_independent", "state_dependent"] | None = None
    """Gaussian σ: fixed, one learned σ per action dimension, or a learned function σ(s)"""
    action_bounds: Literal["clip", "tanh"] | None = None
    """continuous actions: clip the Gaussian sample to the box, or squash it by tanh"""
    core: Literal["none", "gru", "lstm"] | None = None
    """recurrent agent state after the torso (ppo, ppo_kl, a2c, reinforce, kl_pg)"""
    core_size: int | None = None
    """units of the GRU/LSTM core"""
    sequence_length: int | None = None
    """recurrent training sequences of this many steps (default: whole rollouts)"""
    auxiliary: tuple[Literal["reward", "next_observation"], ...] | None = None
    """auxiliary predictions from the policy torso (feed-forward agents)"""
    auxiliary_coef: float | None = None
    """weight of the auxiliary losses"""
    progress: bool = True
    """show a progress bar"""

    def overrides(self) -> dict:
        names = ("num_envs", "rollout_length", "epochs", "minibatches", "learning_rate", "gamma",
                 "gae_lambda", "clip_eps", "entropy_coef", "value_coef", "hidden_sizes",
                 "normalize_observations", "normalize_rewards", "torso", "shared_torso", "std",
                 "action_bounds", "core", "core_size", "sequence_length", "auxiliary",
                 "auxiliary_coef")
        return {name: getattr(self, name) for name in names if getattr(self, name) is not None}


def train_out(config: Train) -> Path:
    """--out, or runs/ALGO-ENV."""
    default = Path("runs") / f"{config.algo}-{config.env.replace('/', '-').replace(':', '-')}"
    return config.out if config.out is not None else default


def run_train(config: Train) -> dict:
    from rich.console import Console
    from rich.table import Table

    from pgax.api import train

    out = train_out(config)
    run = train(config.algo, config.env, config.steps, config.seeds, seed=config.seed,
                evals=config.evals, eval_episodes=config.eval_episodes,
                greedy_eval=config.greedy_eval,
                preset=None if config.preset == "auto" else config.preset,
                vectorization=config.vectorization, checkpoint=out, resume=config.resume,
                tensorboard=out / "tensorboard" if config.tensorboard else None,
                progress=config.progress, **config.overrides())
    run.save(out)
    summary = run.summary()
    table = Table(title=f"{config.algo} on {run.env}: {summary['steps']:,} steps × {run.runs} runs")
    table.add_column("seed", justify="right")
    table.add_column(f"eval return ({summary['eval_policy']})", justify="right")
    for index, value in enumerate(summary["eval_return_per_seed"]):
        table.add_row(str(index), f"{value:.1f}")
    table.add_row("mean ± std",
                  f"{summary['eval_return_mean']:.1f} ± {summary['eval_return_std']:.1f}")
    console = Console()
    console.print(table)
    console.print(
        f"compile {summary['compile_s']:.1f} s, train {summary['train_s']:.1f} s, "
        f"{summary['steps_per_second']:,.0f} steps/s over all runs, wall clock "
        f"{summary['wall_clock_s']:.1f} s; wrote {out}/results.json, metrics.csv, "
        "learning_curve.png, agent.safetensors, checkpoint.safetensors"
        + (", tensorboard/" if config.tensorboard else ""))
    return summary


EXPERIMENT_NAMES = Literal[
    "gradient-bandit", "short-corridor-reinforce", "short-corridor-baseline",
    "aliased-gridworld", "rock-paper-scissors", "gradient-free",
]


@dataclasses.dataclass(frozen=True)
class Experiment:
    """Reproduce a figure of the lecture or the textbook: gradient-bandit (S&B Fig 2.5),
    short-corridor-reinforce (Fig 13.1), short-corridor-baseline (Fig 13.2), aliased-gridworld,
    rock-paper-scissors, gradient-free (hill climbing and ES vs REINFORCE). Writes NAME.png,
    curves.csv and summary.json to --out and prints a table."""

    name: tyro.conf.Positional[EXPERIMENT_NAMES]
    """which experiment to run"""
    runs: int | None = None
    """independent runs, vmapped (default: 2000 for gradient-bandit, 100 for the others)"""
    out: Path | None = None
    """output directory (default: runs/NAME)"""
    seed: int = 0
    """seed of the first run's key; the same seed gives the same numbers"""

    def __post_init__(self):
        if self.runs is not None and self.runs < 2:
            raise ConfigError(f"--runs is {self.runs}; it must be an integer >= 2.")


def run_experiment(config: Experiment) -> dict:
    from pgax import experiments

    out = config.out if config.out is not None else Path("runs") / config.name
    return experiments.run(config.name, runs=config.runs, out=out, seed=config.seed)


def run_solve(config: Solve) -> dict:
    """Ascend the exact start value of the short corridor and compare with the closed form."""
    import jax
    import jax.numpy as jnp
    import numpy as np
    import optax
    from rich.console import Console
    from rich.table import Table

    from pgax import mdp

    console = Console()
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
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from pgax.mdp import short_corridor_start_value

    grid = np.linspace(0.01, 0.99, 491)
    figure, axis = plt.subplots(figsize=(6.4, 4.0))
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
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=120, bbox_inches="tight")
    plt.close(figure)
    write_atomic(path, buffer.getvalue())


COMMANDS = {"train": Train, "solve": Solve, "experiment": Experiment}


def choose_xla_cores(config: Train) -> int | None:
    """Start XLA on one core for an MLP agent that runs one program at a time; returns the
    cores chosen (None: left to XLA, to PGAX_XLA_CORES, or to a backend already running).

    One core is the faster choice for small networks one program at a time: a host-runner
    run (its seeds go one after another) and a single compiled seed (docs/agents.md, "XLA
    settings"). Several compiled seeds run side by side on one device per core, and a CNN's
    convolutions are large enough to gain from every core."""
    from pgax import _env_ids, _xla, presets

    name = presets.family(config.env) if config.preset == "auto" else config.preset
    torso = config.torso or presets.preset(name, config.algo).get("torso", "mlp")
    if torso != "mlp":
        return None
    on_host = _env_ids.runs_on_host(config.env)
    if on_host is None or (not on_host and config.seeds > 1):
        return None
    # An automatic choice: when JAX is already running (pgax.cli.main called from Python),
    # it quietly stays as it is.
    return 1 if _xla.use_cores(1, warn=False) else None


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `pgax` command; returns the process exit status."""
    config = None
    try:
        config = tyro.extras.subcommand_cli_from_dict(
            COMMANDS, args=argv, prog="pgax",
            description="pgax: policy-gradient and actor-critic reinforcement learning on JAX.",
        )
        if isinstance(config, Train):
            choose_xla_cores(config)
            run_train(config)
        elif isinstance(config, Solve):
            run_solve(config)
        elif isinstance(config, Experiment):
            run_experiment(config)
    except PgaxError as error:
        print(f"pgax: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        where = ""
        if isinstance(config, Train):
            out = train_out(config)
            where = (f"; the last checkpoint is in {out}, and the same command with --resume "
                     "carries on from it" if (out / "checkpoint.safetensors").is_file() else
                     "; no checkpoint had been written yet (the first comes with the first "
                     "evaluation)")
        print(f"pgax: interrupted{where}.", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
