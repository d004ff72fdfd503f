"""1M-step PPO on HalfCheetah-v5, Hopper-v5 and Walker2d-v5 (the mujoco preset), 3 seeds.

    python benchmarks/mujoco_returns.py [--steps N] [--seeds K] [--out DIR] [--read-only]

Runs, for each task, exactly
    pgax train ppo --env gymnasium:TASK --steps N --seeds K --evals 10 --eval-episodes 10 \
        --no-progress --out DIR/TASK
(the mujoco preset: CleanRL's ppo_continuous_action settings) unless --read-only, then prints
the final greedy evaluation (10 episodes per seed after the last chunk): per seed, mean ± std
over seeds, and the interquartile mean over all seeds' episodes, next to CleanRL's published
PPO (3 seeds, v4) and the tuned SB3-zoo figures (rl-baselines3-zoo's benchmark table).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
TASKS = {"HalfCheetah-v5": (1442.6, 5819), "Hopper-v5": (2382.9, 2410),
         "Walker2d-v5": (2288.0, 3479)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=1_000_000)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--out", default="runs/mujoco")
    parser.add_argument("--read-only", action="store_true", help="only read DIR/TASK results")
    parser.add_argument("--json", default=str(HERE / "results" / "mujoco_returns.json"))
    args = parser.parse_args()
    pgax = str(Path(sys.executable).with_name("pgax"))
    table = {}
    for task, (cleanrl, zoo) in TASKS.items():
        out = Path(args.out) / task
        if not args.read_only:
            subprocess.run([pgax, "train", "ppo", "--env", f"gymnasium:{task}", "--steps",
                            str(args.steps), "--seeds", str(args.seeds), "--evals", "10",
                            "--eval-episodes", "10", "--no-progress", "--out", str(out)],
                           check=True)
        summary = json.loads((out / "results.json").read_text())
        table[task] = dict(per_seed=summary["eval_return_per_seed"],
                           mean=summary["eval_return_mean"], std=summary["eval_return_std"],
                           iqm=summary["eval_return_iqm"], steps=summary["steps"],
                           steps_per_second=summary["steps_per_second"],
                           wall_clock_s=summary["wall_clock_s"], cleanrl=cleanrl, sb3_zoo=zoo)
    print(f"\n{'task':<16}{'per seed':<28}{'mean ± std':>18}{'IQM':>9}{'CleanRL':>9}"
          f"{'SB3 zoo':>9}{'steps/s':>9}")
    for task, row in table.items():
        seeds = " / ".join(f"{x:.0f}" for x in row["per_seed"])
        print(f"{task:<16}{seeds:<28}{row['mean']:>10.0f} ± {row['std']:<5.0f}"
              f"{row['iqm']:>9.0f}{row['cleanrl']:>9.0f}{row['sb3_zoo']:>9.0f}"
              f"{row['steps_per_second']:>9,.0f}")
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(table, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
