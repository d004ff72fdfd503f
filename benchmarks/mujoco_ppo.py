"""Steps/s of PPO on HalfCheetah-v5 with Stable-Baselines3's defaults: pgax against SB3, same run.

    python benchmarks/mujoco_ppo.py [--quick] [--skip-setup] [--json PATH]

Both run SB3's default PPO (1 env, 2048 steps, batch 64, 10 epochs; anchors/pgax_mujoco_ppo.py
lists the fields) on Gymnasium's HalfCheetah-v5, each in a fresh process, one after the other.
pgax also runs through envpool when it is installed (the same task in C++). The ratio is
pgax's training steps/s over SB3's `learn` steps/s; the target is ≥ 8×.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from cartpole_ppo import HERE, ratio, run, run_stamp, sb3_python


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer steps, for a smoke test")
    parser.add_argument("--skip-setup", action="store_true", help="use the venvs as they are")
    parser.add_argument("--env", default="HalfCheetah-v5")
    parser.add_argument("--json", default=str(HERE / "results" / "mujoco_ppo.json"))
    args = parser.parse_args()
    sb3 = sb3_python(args.skip_setup)
    pgax_steps = "20480" if args.quick else "204800"
    sb3_steps = "4096" if args.quick else "40960"
    results: dict = run_stamp()
    results["env"] = args.env
    results["pgax"] = run(sys.executable, "pgax_mujoco_ppo.py", "--env",
                          f"gymnasium:{args.env}", "--steps", pgax_steps)
    results["sb3"] = run(sb3, "sb3_mujoco_ppo.py", "--env", args.env, "--steps", sb3_steps)
    try:
        import envpool  # noqa: F401

        results["pgax_envpool"] = run(sys.executable, "pgax_mujoco_ppo.py", "--env",
                                      f"envpool:{args.env}", "--steps", pgax_steps)
    except ImportError:
        pass
    sb3_sps = results["sb3"]["steps_per_s"]
    print(f"\nPPO, {args.env}, SB3 defaults (1 env, 2048 steps, batch 64, 10 epochs)")
    print(f"{'runner':<28}{'steps/s':>10}{'÷ SB3':>8}")
    for key, label in (("pgax", "pgax, Gymnasium env"), ("pgax_envpool", "pgax, envpool env"),
                       ("sb3", "Stable-Baselines3")):
        if key in results:
            sps = results[key]["steps_per_s"]
            results[f"ratio_{key}"] = ratio(sps, sb3_sps)
            print(f"{label:<28}{sps:>10,.0f}{ratio(sps, sb3_sps):>7.1f}×")
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
