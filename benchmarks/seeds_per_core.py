"""What vmapping seeds buys on one core: CartPole-v1 PPO (the second-call benchmark's work, 16
envs × 128 steps, 4 epochs × 4 minibatches, 64×64 tanh) with XLA on one core, one seed
against K vmapped seeds, alternating in one process so that both see the same machine.

    python benchmarks/seeds_per_core.py [--seeds 4] [--rounds 3] [--steps 500000] [--json F]

Each call is `pgax.train` with one evaluation at the end; the figure is its training-only
`steps_per_second` over all seeds (compilation excluded, and the programs are cached after
the first round). With 8 seeds on the 2-core machine each core holds 4 vmapped seeds, so
`--seeds 4` is the per-core work of the 8-seed benchmark.
"""

import os

os.environ["PGAX_XLA_CORES"] = "1"  # before pgax configures XLA

import argparse
import statistics
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "anchors"))

import jax  # noqa: E402
from _report import save, stamp  # noqa: E402
from pgax_ppo import CONFIG  # noqa: E402  (configures pgax's process: XLA on one core)

import pgax  # noqa: E402


def steps_per_second(seeds: int, steps: int, seed: int) -> float:
    run = pgax.train("ppo", "CartPole-v1", steps, seeds=seeds, seed=seed, evals=1,
                     eval_episodes=2, progress=False, learning_rate=2.5e-4, **CONFIG)
    return float(run.steps_per_second)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=4, help="the vmapped seeds against one")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=500_000, help="env steps per seed")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    counts = (1, args.seeds)
    for count in counts:  # compile both programs before any timed round
        steps_per_second(count, 20_480, 0)
    rounds = {str(count): [] for count in counts}
    for r in range(args.rounds):
        for count in counts:
            rounds[str(count)].append(steps_per_second(count, args.steps, r + 1))
        print(f"round {r + 1}: " + ", ".join(f"{c} seed(s) {rounds[str(c)][-1]:,.0f} steps/s"
                                             for c in counts), flush=True)
    medians = {c: statistics.median(v) for c, v in rounds.items()}
    result = {
        **stamp("benchmarks/seeds_per_core.py", sys.argv[1:]),
        "steps_per_seed": args.steps, "xla_cores": 1, "devices": len(jax.devices()),
        "steps_per_second_over_all_seeds": rounds, "median": medians,
        "vmapped_over_one": medians[str(args.seeds)] / medians["1"],
    }
    print(f"{args.seeds} vmapped seeds ÷ one seed, steps/s over all seeds (medians): "
          f"{result['vmapped_over_one']:.3f}")
    save(result, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
