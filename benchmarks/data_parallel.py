"""One PPO seed split over the CPU's devices against the same seed unsplit.

    python benchmarks/data_parallel.py [--seeds 12] [--json FILE]
    python benchmarks/data_parallel.py --speed [--json FILE]

`--speed`: the wall clock of a second `pgax.train` call of one seed (300k steps, 4 × 4
minibatches of 128-step rollouts) with 8 and with 16 environments, each in a fresh process,
three ways: split over the devices (forced, whatever `MIN_SPLIT_MINIBATCH` says), unsplit on
the same devices (PGAX_DATA_PARALLEL=0), and unsplit with XLA on one core (PGAX_XLA_CORES=1,
what `pgax train` chooses for a run it does not split). Written to
results/data_parallel_speed.json by default.

Without it:

A split run (pgax.core.data_parallel) draws other random numbers than an unsplit one, and
each device shuffles its own samples into minibatches, so single runs differ; what must not
differ is how well it learns. Each mode trains `--seeds` seeds one after another (CartPole-v1,
the configuration of benchmarks/cartpole_ppo.py, 81,920 steps, 4 greedy evaluations of 16
episodes), each mode in a fresh process (PGAX_DATA_PARALLEL=0 for the unsplit one), and the
mean greedy return at each evaluation is compared.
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
config = dict(num_envs=16, rollout_length=128, epochs=4, minibatches=4, hidden_sizes=(64, 64),
              activation="tanh", gamma=0.99, gae_lambda=0.95, clip_eps=0.2, entropy_coef=0.01,
              value_coef=0.5, max_grad_norm=0.5, normalize_advantages=True, anneal_lr=True,
              learning_rate=2.5e-4)
curves = []
for seed in range(int(sys.argv[1])):
    run = pgax.train("ppo", "CartPole-v1", 81920, seeds=1, seed=seed, evals=4, progress=False,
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
config = dict(num_envs=int(sys.argv[1]), rollout_length=128, epochs=4, minibatches=4,
              learning_rate=2.5e-4)
walls = []
for seed in range(3):
    began = time.perf_counter()
    run = pgax.train("ppo", "CartPole-v1", 300_000, seeds=1, seed=seed, evals=1,
                     progress=False, **config)
    walls.append(time.perf_counter() - began)
print(json.dumps({"first_call_s": walls[0], "later_calls_s": walls[1:],
                  "return": run.eval_return_per_seed[0]}))
"""


def speed(results: dict) -> None:
    modes = {"split": {}, "unsplit": {"PGAX_DATA_PARALLEL": "0"},
             "one_core": {"PGAX_DATA_PARALLEL": "0", "PGAX_XLA_CORES": "1"}}
    for envs in (8, 16):
        for mode, variables in modes.items():
            done = subprocess.run([sys.executable, "-c", SPEED_CHILD, str(envs)], check=True,
                                  capture_output=True, text=True,
                                  env=dict(os.environ, **variables))
            found = json.loads(done.stdout.strip().splitlines()[-1])
            results[f"{envs}_envs_{mode}"] = found
            print(f"{envs:2d} envs, {mode:8s}: later calls "
                  + " / ".join(f"{w:.2f}" for w in found["later_calls_s"]) + " s")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=12)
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
    for mode, flag in (("split", "1"), ("unsplit", "0")):
        done = subprocess.run([sys.executable, "-c", CHILD, str(args.seeds)], check=True,
                              capture_output=True, text=True,
                              env=dict(os.environ, PGAX_DATA_PARALLEL=flag))
        found = json.loads(done.stdout.strip().splitlines()[-1])
        curves = found["curves"]
        means = [sum(c[i] for c in curves) / len(curves) for i in range(len(curves[0]))]
        results[mode] = dict(found, mean_per_evaluation=means)
        print(f"{mode:8s} mean greedy return at steps {found['steps']}: "
              + " / ".join(f"{m:.1f}" for m in means))
    Path(path).write_text(json.dumps(results, indent=1) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
