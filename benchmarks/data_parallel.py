"""One PPO or TRPO seed split over the CPU's devices against the same seed unsplit.

    python benchmarks/data_parallel.py [--seeds 12] [--json FILE]
    python benchmarks/data_parallel.py --speed [--json FILE]

`--speed`: the wall clock of the second and third `pgax.train` calls of one seed (300k
steps): PPO with 4 × 4 minibatches of 128-step rollouts from 8 and from 16 environments, and
TRPO's defaults, each in a fresh process, three ways: split over the devices (forced,
whatever `MIN_SPLIT_MINIBATCH` says), unsplit on the same devices (PGAX_DATA_PARALLEL=0),
and unsplit with XLA on one core (PGAX_XLA_CORES=1, what `pgax train` chooses for a run it
does not split). Written to
results/data_parallel_speed.json by default.

Without it:

A split run (pgax.core.data_parallel) draws other random numbers than an unsplit one, and
each device shuffles its own samples into minibatches, so single runs differ; what must not
differ is how well it learns. Each mode trains `--seeds` seeds one after another on
CartPole-v1 (PPO in the configuration of benchmarks/cartpole_ppo.py for 81,920 steps, and
TRPO's defaults for 163,840; 4 greedy evaluations of 16 episodes), each mode in a fresh
process (PGAX_DATA_PARALLEL=0 for the unsplit one), and the mean greedy return at each
evaluation is compared, with its standard error over the seeds.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent

CHILD = """
import json, sys
import pgax
pgax.process.configure(compilation_cache=False)
algo, steps, config = sys.argv[2], int(sys.argv[3]), json.loads(sys.argv[4])
curves = []
for seed in range(int(sys.argv[1])):
    run = pgax.train(algo, "CartPole-v1", steps, seeds=1, seed=seed, evals=4, progress=False,
                     **config)
    curves.append(run.eval_returns[:, 0].mean(-1).tolist())
print(json.dumps({"steps": run.eval_steps.tolist(), "curves": curves}))
"""


SPEED_CHILD = """
import json, sys, time
import pgax
pgax.process.configure(compilation_cache=False)
import pgax.runners.devices
pgax.runners.devices.MIN_SPLIT_MINIBATCH = 1  # split whenever the shapes allow
algo, config = sys.argv[1], json.loads(sys.argv[2])
walls = []
for seed in range(3):
    began = time.perf_counter()
    run = pgax.train(algo, "CartPole-v1", 300_000, seeds=1, seed=seed, evals=1,
                     progress=False, **config)
    walls.append(time.perf_counter() - began)
print(json.dumps({"first_call_s": walls[0], "later_calls_s": walls[1:],
                  "return": run.eval_return_per_seed[0]}))
"""


def speed(results: dict) -> None:
    modes = {"split": {}, "unsplit": {"PGAX_DATA_PARALLEL": "0"},
             "one_core": {"PGAX_DATA_PARALLEL": "0", "PGAX_XLA_CORES": "1"}}
    ppo = dict(rollout_length=128, epochs=4, minibatches=4, learning_rate=2.5e-4)
    cases = {"8_envs": ("ppo", dict(ppo, num_envs=8)), "16_envs": ("ppo", dict(ppo, num_envs=16)),
             "trpo_defaults": ("trpo", {})}
    for case, (algo, config) in cases.items():
        for mode, variables in modes.items():
            done = subprocess.run([sys.executable, "-c", SPEED_CHILD, algo, json.dumps(config)],
                                  check=True, capture_output=True, text=True,
                                  env=dict(os.environ, **variables))
            found = json.loads(done.stdout.strip().splitlines()[-1])
            results[f"{case}_{mode}"] = dict(found, algo=algo, config=config)
            print(f"{case:14s} {mode:8s}: later calls "
                  + " / ".join(f"{w:.2f}" for w in found["later_calls_s"]) + " s")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=12, help="seeds per mode (learning)")
    parser.add_argument("--speed", action="store_true", help="the wall clocks instead")
    parser.add_argument("--json", default=None, help="where to write (default "
                        "results/data_parallel_learning.json, or _speed.json with --speed)")
    args = parser.parse_args()
    path = args.json or str(HERE / "results" / (
        "data_parallel_speed.json" if args.speed else "data_parallel_learning.json"))
    results = {"date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
               "machine": f"{platform.machine()}, {os.cpu_count()} cores",
               "command": "python benchmarks/data_parallel.py "
                          + ("--speed" if args.speed else f"--seeds {args.seeds}")}
    if args.speed:
        speed(results)
        Path(path).write_text(json.dumps(results, indent=1) + "\n")
        print(f"wrote {path}")
        return 0
    ppo = dict(num_envs=16, rollout_length=128, epochs=4, minibatches=4, learning_rate=2.5e-4,
               hidden_sizes=(64, 64), activation="tanh", gamma=0.99, gae_lambda=0.95,
               clip_eps=0.2, entropy_coef=0.01, value_coef=0.5, max_grad_norm=0.5,
               normalize_advantages=True, anneal_lr=True)
    for algo, steps, config in (("ppo", 81920, ppo), ("trpo", 163840, {})):
        for mode, flag in (("split", "1"), ("unsplit", "0")):
            done = subprocess.run([sys.executable, "-c", CHILD, str(args.seeds), algo,
                                   str(steps), json.dumps(config)], check=True,
                                  capture_output=True, text=True,
                                  env=dict(os.environ, PGAX_DATA_PARALLEL=flag))
            found = json.loads(done.stdout.strip().splitlines()[-1])
            curves = found["curves"]
            count = len(curves)
            means = [sum(c[i] for c in curves) / count for i in range(len(curves[0]))]
            errors = [(sum((c[i] - m) ** 2 for c in curves) / (count - 1) / count) ** 0.5
                      for i, m in enumerate(means)]
            key = mode if algo == "ppo" else f"{algo}_{mode}"
            results[key] = dict(found, algo=algo, config=config, mean_per_evaluation=means,
                                standard_error=errors)
            print(f"{algo} {mode:8s} mean greedy return at steps {found['steps']}: "
                  + " / ".join(f"{m:.1f} ± {e:.1f}" for m, e in zip(means, errors, strict=True)))
    Path(path).write_text(json.dumps(results, indent=1) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
