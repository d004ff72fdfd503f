"""One PPO seed split over the CPU's devices against the same seed unsplit: learning, not speed.

    python benchmarks/data_parallel.py [--seeds 12] [--json FILE]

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


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=12)
    parser.add_argument("--json", default=str(HERE / "results" / "data_parallel_learning.json"),
                        help="where to write (default results/data_parallel_learning.json)")
    args = parser.parse_args()
    results = {"date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
               "machine": f"{platform.machine()}, {os.cpu_count()} cores",
               "command": f"python benchmarks/data_parallel.py --seeds {args.seeds}"}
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
    Path(args.json).write_text(json.dumps(results, indent=1) + "\n")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
