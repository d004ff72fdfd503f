"""pgax's dense layers (`pgax.nets.networks.dense_dot_general`: the weight gradient as xᵀ · g
with xᵀ materialised) against plain nn.Dense, in one process, alternating from round to round.

    python benchmarks/dense_weight_gradient.py [--rounds 4] [--json F]

CartPole-v1 PPO with the second-call benchmark's work (`benchmarks/anchors/pgax_ppo.py`'s
configuration, 500k steps per seed), training-only steps/s with the program cache off so that
each call traces the layers it is given: one seed with XLA on one core, one seed split over the
2 CPU devices, and 8 vmapped seeds on both. Each case runs in a process of its own (the cores
XLA starts on are fixed per process).
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
CASES = {"1 seed, one core": (1, "1"), "1 seed, split over 2 devices": (1, None),
         "8 seeds, 2 devices": (8, None)}


def case(seeds: int, rounds: int) -> dict:
    os.environ["PGAX_PROGRAM_CACHE"] = "0"
    sys.path.insert(0, str(HERE / "anchors"))
    import flax.linen as nn
    from pgax_ppo import CONFIG  # configures pgax's process

    import pgax
    from pgax.nets import networks

    layers = {"plain nn.Dense": nn.Dense, "pgax dense": networks._dense}
    steps = {name: [] for name in layers}
    for index in range(rounds):
        for name in list(layers) if index % 2 == 0 else list(layers)[::-1]:
            networks._dense = layers[name]
            run = pgax.train("ppo", "CartPole-v1", 500_000, seeds=seeds, seed=index, evals=1,
                             eval_episodes=4, progress=False, learning_rate=2.5e-4, **CONFIG)
            steps[name].append(run.steps_per_second)
    networks._dense = layers["pgax dense"]
    ratios = [new / old for old, new in zip(steps["plain nn.Dense"], steps["pgax dense"],
                                             strict=True)]
    return {"steps_per_second": steps, "ratio_per_round": ratios,
            "median_ratio": statistics.median(ratios)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--json", default=None)
    parser.add_argument("--case", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.case is not None:
        print(json.dumps(case(CASES[args.case][0], args.rounds)))
        return 0
    sys.path.insert(0, str(HERE / "anchors"))
    from _report import save, stamp

    result = {**stamp("benchmarks/dense_weight_gradient.py", sys.argv[1:]), "cases": {}}
    for name, (_, cores) in CASES.items():
        env = dict(os.environ)
        env.pop("PGAX_XLA_CORES", None)
        if cores:
            env["PGAX_XLA_CORES"] = cores
        done = subprocess.run([sys.executable, __file__, "--case", name, "--rounds",
                               str(args.rounds)], env=env, check=True, capture_output=True,
                              text=True)
        result["cases"][name] = json.loads(done.stdout.strip().splitlines()[-1])
        ratios = result["cases"][name]["ratio_per_round"]
        print(f"{name}: pgax dense ÷ plain nn.Dense, steps/s per round "
              f"{', '.join(f'{r:.3f}' for r in ratios)} (median "
              f"{result['cases'][name]['median_ratio']:.3f})", flush=True)
    save(result, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
