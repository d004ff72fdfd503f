"""What a recurrent agent costs against a feed-forward one: same widths, and same parameters.

    python benchmarks/recurrent_cost.py [--rounds 2] [--steps 200000]

For A2C (8 envs × 5 steps) and PPO (8 envs × 128 steps, 16-step sequences) on CartPole-v1,
one seed each, XLA on one core (PGAX_XLA_CORES=1, what `pgax train` picks for one MLP seed),
each round runs, one process after another in a rotating order:
- the feed-forward agent with 64×64 torsos (the same widths as the recurrent one);
- the recurrent agent: the same torsos, then a 64-unit GRU (A2C) or LSTM (PPO) per torso;
- a feed-forward agent with as many parameters as the recurrent one (an extra 192- or
  256-unit layer where the cell would be).
It prints each round's steps/s and the median of the two ratios over rounds. This machine's
speed drifts within minutes, so every ratio divides numbers of the same round.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
PAIRS = {"a2c": ("a2c", "a2c_gru", "a2c_same_params"),
         "ppo": ("ppo", "ppo_lstm16", "ppo_same_params")}


def measure(case: str, steps: int) -> dict:
    with tempfile.TemporaryDirectory() as directory:
        out = Path(directory) / "result.json"
        subprocess.run([sys.executable, str(HERE / "anchors" / "pgax_agents.py"), "--case",
                        case, "--seeds", "1", "--steps", str(steps), "--json", str(out)],
                       check=True, capture_output=True,
                       env=dict(os.environ, PGAX_XLA_CORES="1"))
        return json.loads(out.read_text())


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--steps", type=int, default=200_000)
    parser.add_argument("--json", default=str(HERE / "results" / "recurrent_cost.json"))
    args = parser.parse_args()
    results = {"rounds": [], "summary": {}}
    for index in range(args.rounds):
        round_ = {}
        for cases in PAIRS.values():
            order = cases[index % 3:] + cases[:index % 3]
            for case in order:
                result = measure(case, args.steps)
                round_[case] = {"steps_per_s": result["steps_per_s"],
                                "parameters": result["parameters"],
                                "eval_return": result["eval_return"]}
                print(f"round {index}: {case:16} {result['steps_per_s']:>10,.0f} steps/s, "
                      f"{result['parameters']:,} parameters", flush=True)
        results["rounds"].append(round_)
    for family, (same_width, recurrent, same_params) in PAIRS.items():
        widths = [r[same_width]["steps_per_s"] / r[recurrent]["steps_per_s"]
                  for r in results["rounds"]]
        params = [r[same_params]["steps_per_s"] / r[recurrent]["steps_per_s"]
                  for r in results["rounds"]]
        results["summary"][family] = {
            "same_widths_over_recurrent": widths,
            "same_parameters_over_recurrent": params,
            "median_same_widths": statistics.median(widths),
            "median_same_parameters": statistics.median(params)}
        print(f"{family}: a recurrent run costs {statistics.median(widths):.1f}× a feed-forward "
              f"run of the same widths, {statistics.median(params):.2f}× one with the same "
              "number of parameters")
    Path(args.json).write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
