"""Steps/s of PPO on HalfCheetah-v5 with Stable-Baselines3's defaults: pgax against SB3, same run.

    python benchmarks/mujoco_ppo.py [--rounds 3] [--quick] [--skip-setup] [--json PATH]

Both run SB3's default PPO (1 env, 2048 steps, batch 64, 10 epochs; anchors/pgax_mujoco_ppo.py
lists the fields) on Gymnasium's HalfCheetah-v5, each in a fresh process. This shared machine's
speed drifts by a quarter within minutes, so the measurements are interleaved: each round runs
pgax with XLA on one core (PGAX_XLA_CORES=1, as SB3's anchor runs torch on one thread), SB3,
and pgax on all cores, in an order that rotates from round to round. A round's ratio is pgax's
training steps/s over SB3's `learn` steps/s measured minutes apart at most; the figure is the
median over rounds, and every round is kept in --json. pgax also runs once through envpool
when it is installed (the same task in C++). The target is ≥ 8×.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

from cartpole_ppo import HERE, ratio, run, run_stamp, sb3_python

RUNNERS = {  # key: (label, anchor script, environment of the process)
    "pgax": ("pgax, XLA on 1 core", "pgax_mujoco_ppo.py", {"PGAX_XLA_CORES": "1"}),
    "sb3": ("Stable-Baselines3", "sb3_mujoco_ppo.py", {}),
    "pgax_all_cores": ("pgax, XLA on all cores", "pgax_mujoco_ppo.py", {"PGAX_XLA_CORES": ""}),
}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds (default 3)")
    parser.add_argument("--quick", action="store_true", help="fewer steps, for a smoke test")
    parser.add_argument("--skip-setup", action="store_true", help="use the venvs as they are")
    parser.add_argument("--env", default="HalfCheetah-v5")
    parser.add_argument("--json", default=str(HERE / "results" / "mujoco_ppo.json"))
    args = parser.parse_args()
    if args.rounds < 1:
        parser.error("--rounds must be at least 1")
    sb3 = sb3_python(args.skip_setup)
    # About 10 s each at the usual speeds: long enough for steady state, short enough that a
    # round's three runs see the same machine.
    steps = {"pgax": "20480", "sb3": "4096"} if args.quick else {"pgax": "102400",
                                                                 "sb3": "16384"}
    results: dict = run_stamp()
    results["env"] = args.env
    rounds = []
    keys = list(RUNNERS)
    for index in range(args.rounds):
        measured = {}
        for key in keys[index % len(keys):] + keys[:index % len(keys)]:
            _, script, env = RUNNERS[key]
            python = sb3 if key == "sb3" else sys.executable
            prefix = "" if key == "sb3" else "gymnasium:"
            measured[key] = run(python, script, "--env", f"{prefix}{args.env}", "--steps",
                                steps["sb3" if key == "sb3" else "pgax"], env=env)
        rounds.append(measured)
    results["rounds"] = rounds
    try:
        import envpool  # noqa: F401

        results["pgax_envpool"] = run(sys.executable, "pgax_mujoco_ppo.py", "--env",
                                      f"envpool:{args.env}", "--steps", steps["pgax"],
                                      env={"PGAX_XLA_CORES": "1"})
    except ImportError:
        pass
    print(f"\nPPO, {args.env}, SB3 defaults (1 env, 2048 steps, batch 64, 10 epochs)")
    print(f"{'runner':<26}" + "".join(f"{f'round {i + 1}':>16}" for i in range(len(rounds)))
          + f"{'median ÷ SB3':>14}")
    for key, (label, _, _) in RUNNERS.items():
        cells, ratios = "", []
        for measured in rounds:
            sps = measured[key]["steps_per_s"]
            ratios.append(ratio(sps, measured["sb3"]["steps_per_s"]))
            cells += f"{sps:>9,.0f} {ratios[-1]:>4.1f}×"
        results[f"ratio_{key}"] = statistics.median(ratios)
        results[f"ratios_{key}"] = ratios
        print(f"{label:<26}{cells}{results[f'ratio_{key}']:>13.1f}×")
    if "pgax_envpool" in results:
        sps = results["pgax_envpool"]["steps_per_s"]
        sb3_median = statistics.median(m["sb3"]["steps_per_s"] for m in rounds)
        results["ratio_pgax_envpool"] = ratio(sps, sb3_median)
        print(f"{'pgax, envpool env':<26}{sps:>9,.0f}  (÷ median SB3: "
              f"{results['ratio_pgax_envpool']:.1f}×)")
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
