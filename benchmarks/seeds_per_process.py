"""8 CartPole PPO seeds on a 2-core machine: one process with a CPU device per core (what
`pgax.train` does) against two processes of 4 seeds, each pinned to a core of its own with
XLA on that core, started together. The same work either way (the second-call benchmark's
configuration, `benchmarks/anchors/pgax_ppo.py --mode throughput`); the two alternate from
round to round.

    python benchmarks/seeds_per_process.py [--rounds 3] [--json F]

Reports each arrangement's second-call wall clock (for the pair: the later of the two to
finish) and training-only steps/s over all 8 seeds. It measures what one process gives away
to running its two devices' programs side by side, not a mode pgax has.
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
sys.path.insert(0, str(HERE / "anchors"))
from _report import save, stamp  # noqa: E402

ANCHOR = str(HERE / "anchors" / "pgax_ppo.py")


def launch(seeds: int, out: str, core: int | None):
    env = dict(os.environ)
    if core is not None:
        env["PGAX_XLA_CORES"] = "1"
    command = [sys.executable, ANCHOR, "--mode", "throughput", "--seeds", str(seeds),
               "--json", out]
    if core is not None:
        command = ["taskset", "-c", str(core), *command]
    return subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, cwd=HERE / "anchors")


def arrangement(pair: bool) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        outs = [f"{tmp}/{i}.json" for i in range(2 if pair else 1)]
        runs = ([launch(4, outs[0], 0), launch(4, outs[1], 1)] if pair
                else [launch(8, outs[0], None)])
        for run in runs:
            if run.wait() != 0:
                raise SystemExit("a pgax_ppo.py run failed")
        results = [json.loads(Path(out).read_text()) for out in outs]
    return {"second_call_s": max(r["second_call_s"] for r in results),
            "agg_steps_per_s": sum(r["agg_steps_per_s"] for r in results),
            "runs": results}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    rounds = {"one process, 2 devices": [], "two pinned processes": []}
    for index in range(args.rounds):
        order = [False, True] if index % 2 == 0 else [True, False]
        for pair in order:
            name = "two pinned processes" if pair else "one process, 2 devices"
            rounds[name].append(arrangement(pair))
        print(f"round {index + 1}: " + "; ".join(
            f"{name} {r[-1]['second_call_s']:.2f} s, {r[-1]['agg_steps_per_s']:,.0f} steps/s"
            for name, r in rounds.items()), flush=True)
    medians = {name: {"second_call_s": statistics.median(r["second_call_s"] for r in rs),
                      "agg_steps_per_s": statistics.median(r["agg_steps_per_s"] for r in rs)}
               for name, rs in rounds.items()}
    result = {**stamp("benchmarks/seeds_per_process.py", sys.argv[1:]),
              "medians": medians, "rounds": rounds}
    for name, m in medians.items():
        print(f"{name}: second call {m['second_call_s']:.2f} s, "
              f"{m['agg_steps_per_s']:,.0f} steps/s over 8 seeds (medians)")
    save(result, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
