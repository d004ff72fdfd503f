"""Throughput of TRPO, recurrent A2C/PPO and CACLA: pgax against sb3-contrib, same run.

    python benchmarks/agents_throughput.py [--quick] [--skip-setup] [--json PATH]

Rows (configurations in anchors/pgax_agents.py and anchors/sb3_contrib_agents.py):
- TRPO, CartPole-v1: pgax (1 and 8 seeds vmapped) vs sb3-contrib TRPO (1 seed);
- recurrent A2C (GRU 64; separate torsos, and one shared torso and cell) and recurrent PPO
  (LSTM 64), CartPole-v1: pgax against its own
  feed-forward run of the same size (the cost of the agent state; the target is ≤ 2×), and
  PPO-LSTM (whole 128-step rollouts as sequences, and cut into 16-step sequences that start
  from the stored carry) against sb3-contrib RecurrentPPO (and SB3's PPO, for SB3's own ratio);
- CACLA, Pendulum-v1: pgax only (no other library ships it).
Each measurement runs in a fresh process; pgax's steps/s exclude compilation (reported apart).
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
    parser.add_argument("--json", default=str(HERE / "results" / "agents_throughput.json"))
    args = parser.parse_args()
    sb3 = sb3_python(args.skip_setup)
    pgax_steps = "50000" if args.quick else "300000"
    sb3_steps = "10000" if args.quick else "50000"
    results: dict = run_stamp()
    for case in ("trpo", "a2c", "a2c_gru", "a2c_shared", "a2c_gru_shared", "ppo", "ppo_lstm",
                 "ppo_lstm16", "cacla"):
        for seeds in (1, 8):
            results[f"pgax_{case}_{seeds}"] = run(sys.executable, "pgax_agents.py", "--case",
                                                  case, "--seeds", str(seeds), "--steps",
                                                  pgax_steps)
    for case in ("trpo", "ppo", "ppo_lstm"):
        results[f"sb3_{case}"] = run(sb3, "sb3_contrib_agents.py", "--case", case, "--steps",
                                     sb3_steps)

    def sps(key):
        return results.get(key, {}).get("steps_per_s")

    rows = {}
    for case in ("trpo", "a2c", "a2c_gru", "a2c_shared", "a2c_gru_shared", "ppo", "ppo_lstm",
                 "ppo_lstm16", "cacla"):
        rows[case] = {"pgax_1": sps(f"pgax_{case}_1"), "pgax_8": sps(f"pgax_{case}_8"),
                      "sb3": sps(f"sb3_{case}"),
                      "pgax_1_over_sb3": ratio(sps(f"pgax_{case}_1"), sps(f"sb3_{case}"))}
    for rec, ff in (("a2c_gru", "a2c"), ("a2c_gru_shared", "a2c_shared"), ("ppo_lstm", "ppo"),
                    ("ppo_lstm16", "ppo")):
        for seeds in (1, 8):
            rows[rec][f"feed_forward_over_recurrent_{seeds}"] = ratio(
                sps(f"pgax_{ff}_{seeds}"), sps(f"pgax_{rec}_{seeds}"))
    rows["ppo_lstm"]["sb3_feed_forward_over_recurrent"] = ratio(sps("sb3_ppo"),
                                                                sps("sb3_ppo_lstm"))
    results["summary"] = rows
    print(f"{'case':10} {'pgax 1 seed':>12} {'pgax 8 seeds':>13} {'sb3-contrib':>12} "
          f"{'pgax/sb3':>9} {'FF/rec (1)':>11} {'FF/rec (8)':>11}")

    def fmt(x, digits=0):
        return "—" if x is None else f"{x:,.{digits}f}"

    for case, row in rows.items():
        print(f"{case:10} {fmt(row['pgax_1']):>12} {fmt(row['pgax_8']):>13} "
              f"{fmt(row['sb3']):>12} {fmt(row['pgax_1_over_sb3'], 1):>9} "
              f"{fmt(row.get('feed_forward_over_recurrent_1'), 2):>11} "
              f"{fmt(row.get('feed_forward_over_recurrent_8'), 2):>11}")
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(results, indent=2) + "\n")
    print("sb3 feed-forward/recurrent PPO:",
          fmt(rows["ppo_lstm"]["sb3_feed_forward_over_recurrent"], 2))
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
