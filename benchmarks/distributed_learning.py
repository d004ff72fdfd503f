"""IMPALA and A3C on Ray learning from the command line, several seeds, greedy evaluation.

    unshare -n sh -c 'ip link set lo up; exec python benchmarks/distributed_learning.py'

Run it inside a network namespace with only loopback (Ray must use 127.0.0.1 here). Each case
is `pgax train ALGO --env ENV --actors N --steps S --seed K --out DIR` in a fresh process,
exactly as a user types it (no other flags), and reads the run's results.json: the final
greedy evaluation (16 episodes), training steps/s, wall clock, and the training seconds at
which an evaluation first reached the threshold. Cases: IMPALA and A3C on CartPole-v1 (JAX
actors), IMPALA on gymnasium:CartPole-v1 (Gymnasium actors on the host path), IMPALA on
Breakout-MinAtar.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CASES = {
    "impala-cartpole": ("impala", "CartPole-v1", 1_000_000, 475.0),
    "a3c-cartpole": ("a3c", "CartPole-v1", 1_000_000, 475.0),
    "impala-gymnasium-cartpole": ("impala", "gymnasium:CartPole-v1", 1_000_000, 475.0),
    "impala-breakout-minatar": ("impala", "Breakout-MinAtar", 2_000_000, None),
}


def run_case(algo: str, env: str, steps: int, seed: int, actors: int, out: Path) -> dict:
    pgax = str(Path(sys.executable).with_name("pgax"))
    command = [pgax, "train", algo, "--env", env, "--actors", str(actors), "--steps",
               str(steps), "--seed", str(seed), "--out", str(out), "--no-progress"]
    began = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True)
    wall = time.perf_counter() - began
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed:\n{done.stderr[-3000:]}")
    results = json.loads((out / "results.json").read_text())
    return {"command": " ".join(["pgax", *command[1:-2]]), "seed": seed,
            "eval_return": results["eval_return_mean"], "steps": results["steps"],
            "steps_per_second": results["steps_per_second"], "train_s": results["train_s"],
            "wall_clock_s": wall, "solved_at_s": results["solved_at_s"]}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--cases", nargs="*", default=list(CASES), choices=list(CASES))
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--actors", type=int, default=2)
    parser.add_argument("--json", default=str(Path(__file__).parent / "results" /
                                              "distributed_learning.json"))
    args = parser.parse_args()
    path = Path(args.json)
    found = json.loads(path.read_text()) if path.exists() else {"cases": {}}
    found.update(date=time.strftime("%Y-%m-%d"), machine=f"{os.cpu_count()} CPU cores",
                 actors=args.actors)
    with tempfile.TemporaryDirectory() as scratch:
        for name in args.cases:
            algo, env, steps, threshold = CASES[name]
            runs = [run_case(algo, env, steps, seed, args.actors, Path(scratch) / name /
                             str(seed)) for seed in range(args.seeds)]
            returns = [r["eval_return"] for r in runs]
            found["cases"][name] = {"threshold": threshold, "runs": runs,
                                    "eval_returns": returns,
                                    "solved": (None if threshold is None else
                                               all(r >= threshold for r in returns))}
            print(name, [round(r, 1) for r in returns],
                  [round(r["steps_per_second"]) for r in runs], flush=True)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(found, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
