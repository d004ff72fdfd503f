"""Trials per hour: `pgax tune` against Optuna driving Stable-Baselines3 (the zoo's --optimize
loop), same search space, same trial budget, same wall-clock window, one after the other.

    python benchmarks/tune.py --timeout 300        # needs benchmarks/.venvs/sb3

Both search PPO's learning rate (log-uniform 1e-5..1e-2, annealed), γ, λ (the zoo's lists),
entropy coefficient (log-uniform 1e-8..0.1) and value coefficient (0.1..1) on CartPole-v1
with the rest fixed (8 envs × 128 steps, 4 epochs × 4 minibatches, clip 0.2, 64×64 tanh actor
and critic); a trial is `--steps` environment steps with `--evals` greedy evaluations of
`--eval-episodes` episodes, scored by the last; TPE (multivariate) and the median pruner (5
startup trials, warm-up a third of the evaluations). Neither starts a trial (pgax: a batch)
after `--timeout` seconds. pgax runs as the command a user types, in a fresh process, its
batches of `--batch` trials as vmapped programs; SB3 runs benchmarks/anchors/sb3_tune.py in
its own venv, one trial at a time, torch on one thread. The ratio is of finished trials
(complete or pruned) per hour of the whole search.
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

HERE = Path(__file__).parent


def run_pgax(args, out: Path) -> dict:
    pgax = str(Path(sys.executable).with_name("pgax"))
    command = [pgax, "tune", "ppo", "--env", "CartPole-v1", "--steps", str(args.steps),
               "--evals", str(args.evals), "--eval-episodes", str(args.eval_episodes),
               "--trials", str(args.trials), "--batch", str(args.batch), "--timeout",
               str(args.timeout), "--seed", str(args.seed), "--out", str(out)]
    began = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True)
    wall = time.perf_counter() - began
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed:\n{done.stderr[-3000:]}")
    report = json.loads((out / "tune.json").read_text())
    with open(out / "trials.csv") as file:
        import csv

        rows = list(csv.DictReader(file))
    values = [float(r["value"]) for r in rows if r["state"] == "complete"]
    return {"command": " ".join(["pgax", *command[1:-2]]), "process_s": wall,
            "search_s": report["session_seconds"], "finished": report["finished"],
            "complete": report["complete"], "pruned": report["pruned"],
            "diverged": report["diverged"],
            "trials_per_hour": report["finished"] / report["session_seconds"] * 3600,
            "best_value": report["best_value"], "best_params": report["best_params"],
            "values": values}


def run_sb3(args, path: Path) -> dict:
    python = HERE / ".venvs" / "sb3" / "bin" / "python"
    if not python.exists():
        raise SystemExit(f"{python} is missing: bash benchmarks/anchors/setup_venvs.sh sb3")
    command = [str(python), str(HERE / "anchors" / "sb3_tune.py"), "--steps", str(args.steps),
               "--evals", str(args.evals), "--eval-episodes", str(args.eval_episodes),
               "--timeout", str(args.timeout), "--trials", str(args.trials), "--seed",
               str(args.seed), "--json", str(path)]
    done = subprocess.run(command, capture_output=True, text=True, cwd=HERE / "anchors")
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed:\n{done.stderr[-3000:]}")
    return json.loads(path.read_text())


def median(values):
    values = sorted(values)
    return None if not values else values[len(values) // 2] if len(values) % 2 else \
        (values[len(values) // 2 - 1] + values[len(values) // 2]) / 2


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=100_000)
    parser.add_argument("--evals", type=int, default=5)
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument("--timeout", type=float, default=300.0)
    parser.add_argument("--trials", type=int, default=10_000)
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=str(HERE / "results" / "tune.json"))
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        pgax = run_pgax(args, Path(scratch) / "pgax")
        sb3 = run_sb3(args, Path(scratch) / "sb3.json")
    result = {
        "date": time.strftime("%Y-%m-%d"), "machine": f"{os.cpu_count()} CPU cores",
        "settings": vars(args) | {"json": None},
        "pgax": pgax | {"median_complete_value": median(pgax["values"])},
        "sb3": sb3 | {"median_complete_value": median(sb3["values"])},
        "trials_per_hour_ratio": pgax["trials_per_hour"] / sb3["trials_per_hour"],
    }
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
    for name in ("pgax", "sb3"):
        row = result[name]
        print(f"{name:5s} {row['finished']:4d} trials in {row['search_s']:.0f} s: "
              f"{row['trials_per_hour']:8.0f} trials/hour, best {row['best_value']}, median "
              f"complete {row['median_complete_value']}")
    print(f"pgax ÷ SB3 trials per hour: {result['trials_per_hour_ratio']:.1f}×")
    return 0


if __name__ == "__main__":
    sys.exit(main())
