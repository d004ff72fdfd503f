"""What a user waits for besides training: the README's main job and a second call, timed whole.

    python benchmarks/startup.py [--rounds 2] [--json benchmarks/results/startup.json]

Measured, each in fresh processes with a compilation cache of their own (PGAX_CACHE_DIR):

- the README's main job, `pgax train ppo --env CartPole-v1 --steps 300000 --seeds 3`, from a
  process start with an empty cache (cold) and again with the cache the cold run left (warm):
  the process's wall clock, and from its results.json the seconds inside `pgax.train`,
  compiling (tracing, lowering, loading programs) and training;
- `pgax.train` called twice in one process with that configuration: the second call's
  seconds before training (its wall clock minus its training time) and in all;
- the time-to-solve measure of benchmarks/cartpole_ppo.py (`anchors/pgax_ppo.py --mode
  solve`: seconds from process start to the first greedy evaluation >= 475), cold and warm,
  with pgax's program cache and without it (PGAX_PROGRAM_CACHE=0: JAX's compilation cache
  only, which still traces and lowers every program).

`--against DIR` (a directory holding another pgax package, e.g. `git worktree add /tmp/old
COMMIT` then `/tmp/old/src`) also times the time-to-solve measure, cold and warm, with that
pgax on PYTHONPATH, alternating which source goes first from round to round.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
PGAX = Path(sys.executable).with_name("pgax")
MAIN_JOB = ["train", "ppo", "--env", "CartPole-v1", "--steps", "300000", "--seeds", "3"]

SECOND_CALL = r"""
import json, sys, time
import pgax
pgax.process.configure()
calls = []
for _ in range(2):
    began = time.perf_counter()
    run = pgax.train("ppo", "CartPole-v1", 300_000, seeds=3, progress=False)
    wall = time.perf_counter() - began
    calls.append(dict(wall_s=wall, train_s=run.train_s, compile_s=run.compile_s,
                      before_training_s=wall - run.train_s))
print(json.dumps(calls))
"""


def main_job(cache: str, out: str) -> dict:
    began = time.time()
    subprocess.run([str(PGAX), *MAIN_JOB, "--out", out, "--overwrite"], check=True,
                   capture_output=True, env=dict(os.environ, PGAX_CACHE_DIR=cache))
    wall = time.time() - began
    results = json.loads((Path(out) / "results.json").read_text())
    return dict(process_wall_s=wall, train_call_s=results["wall_clock_s"],
                compile_s=results["compile_s"], train_s=results["train_s"],
                outside_train_call_s=wall - results["wall_clock_s"])


def solve(cache: str, program_cache: bool = True, source: str | None = None) -> dict:
    with tempfile.NamedTemporaryFile(suffix=".json", delete=False) as handle:
        path = handle.name
    began = time.time()
    subprocess.run([sys.executable, str(HERE / "anchors" / "pgax_ppo.py"), "--mode", "solve",
                    "--t0", repr(began), "--json", path], check=True, capture_output=True,
                   cwd=HERE / "anchors", env=dict(os.environ, PGAX_CACHE_DIR=cache,
                                                  PGAX_PROGRAM_CACHE="1" if program_cache
                                                  else "0",
                                                  **({"PYTHONPATH": source} if source else {})))
    result = json.loads(Path(path).read_text())
    Path(path).unlink()
    return dict(solve_s=result["solve_s"], process_s=result["process_s"],
                solve_step=result["solve_step"])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--json", default=str(HERE / "results" / "startup.json"))
    parser.add_argument("--against", default=None, metavar="DIR",
                        help="another pgax source tree to time the solve measure against")
    args = parser.parse_args()
    sys.path.insert(0, str(HERE / "anchors"))
    from _report import cpu
    results = {"date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
               "machine": f"{platform.machine()}, {os.cpu_count()} cores", "cpu": cpu(),
               "python": platform.python_version(), "main_job": " ".join(MAIN_JOB),
               "against": args.against, "rounds": []}
    for index in range(args.rounds):
        with tempfile.TemporaryDirectory() as cache, tempfile.TemporaryDirectory() as out:
            round_ = {"main_job_cold": main_job(cache, out), "main_job_warm": main_job(cache, out)}
            done = subprocess.run([sys.executable, "-c", SECOND_CALL], check=True,
                                  capture_output=True, text=True,
                                  env=dict(os.environ, PGAX_CACHE_DIR=cache))
            round_["in_process_calls"] = json.loads(done.stdout.strip().splitlines()[-1])
        sources = [None, args.against] if args.against else [None]
        for source in sources[::-1] if index % 2 else sources:
            with tempfile.TemporaryDirectory() as cache:
                name = "solve_{}" + ("_against" if source else "")
                round_[name.format("cold")] = solve(cache, source=source)
                round_[name.format("warm")] = solve(cache, source=source)
        with tempfile.TemporaryDirectory() as cache:
            round_["solve_cold_no_program_cache"] = solve(cache, False)
            round_["solve_warm_no_program_cache"] = solve(cache, False)
        results["rounds"].append(round_)
        print(f"round {index}: main job cold {round_['main_job_cold']['process_wall_s']:.1f} s, "
              f"warm {round_['main_job_warm']['process_wall_s']:.1f} s; second call "
              f"{round_['in_process_calls'][1]['before_training_s']:.2f} s before training; "
              f"solve cold {round_['solve_cold']['solve_s']:.2f} s, warm "
              f"{round_['solve_warm']['solve_s']:.2f} s (without the program cache "
              f"{round_['solve_cold_no_program_cache']['solve_s']:.2f} / "
              f"{round_['solve_warm_no_program_cache']['solve_s']:.2f} s)", flush=True)
        if args.against:
            print(f"  against {args.against}: solve cold "
                  f"{round_['solve_cold_against']['solve_s']:.2f} s, warm "
                  f"{round_['solve_warm_against']['solve_s']:.2f} s", flush=True)
    Path(args.json).write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
