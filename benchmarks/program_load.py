"""How long a warm process takes to load the main job's compiled training chunk, and its size.

    python benchmarks/program_load.py [--rounds 5] [--json benchmarks/results/F.json]
    python benchmarks/program_load.py --sources /tmp/before/src src   # two versions of pgax

A fresh `pgax train` process with a warm cache still loads the executables XLA compiled
before (the persistent compilation cache), and that load, not tracing, is most of what it
spends before its first training step. The load grows with the program's size. For each pgax
source tree (a directory holding the `pgax` package, imported through PYTHONPATH; default this
checkout's `src`) this script fills a compilation cache of its own with one run of the
README's main job (`pgax train ppo --env CartPole-v1 --steps 300000 --seeds 3`), then runs the
job again `rounds` times from fresh processes, the trees taking turns within each round (this
VM's speed drifts by up to 2x within minutes, so only same-round comparisons mean much).
Reported per tree, as medians over rounds:

- `chunk_load_s`: XLA's "compilation" of the chunk when it is a persistent-cache hit, as
  jax._src.dispatch logs it (deserialising the executable and loading it);
- `compile_s`: results.json's seconds inside `pgax.train` before training;
- `process_wall_s`: the whole process;
the median over rounds of each tree's chunk load divided by the first tree's in the same
round, and the size of the chunk's cache entry in bytes (the largest `jit_call` entry).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
MAIN_JOB = ["train", "ppo", "--env", "CartPole-v1", "--steps", "300000", "--seeds", "3"]

# Runs the CLI with jax._src.dispatch's timing messages collected, then prints them as JSON.
WRAPPER = r"""
import json, logging, sys
loads = []

class Collect(logging.Handler):
    def emit(self, record):
        message = record.getMessage()
        if message.startswith("Finished XLA compilation of "):
            loads.append(message)

log = logging.getLogger("jax._src.dispatch")
log.setLevel(logging.DEBUG)
log.addHandler(Collect())
log.propagate = False
from pgax.cli import main
sys.argv = ["pgax", *sys.argv[1:]]
try:
    main()
except SystemExit as exit:
    if exit.code:
        raise
print("PROGRAM_LOADS " + json.dumps(loads))
"""
LOAD = re.compile(r"Finished XLA compilation of (.+) in ([0-9.e-]+) sec")


def run_main_job(source: Path, cache: Path, out: Path) -> dict:
    environment = dict(os.environ, PGAX_CACHE_DIR=str(cache), PYTHONPATH=str(source))
    began = time.time()
    done = subprocess.run([sys.executable, "-c", WRAPPER, *MAIN_JOB, "--out", str(out),
                           "--overwrite"], capture_output=True, text=True, env=environment)
    wall = time.time() - began
    if done.returncode:
        last = (done.stderr.strip().splitlines() or ["no message"])[-1]
        sys.exit(f"the main job failed with {source}: {last}")
    line = next(t for t in done.stdout.splitlines() if t.startswith("PROGRAM_LOADS "))
    loads = [LOAD.match(message).groups() for message in json.loads(line.split(" ", 1)[1])]
    calls = [float(seconds) for name, seconds in loads if name == "jit(call)"]
    results = json.loads((out / "results.json").read_text())
    return dict(chunk_load_s=max(calls), compile_s=results["compile_s"],
                process_wall_s=wall)


def chunk_entry_bytes(cache: Path) -> int:
    return max(path.stat().st_size for path in cache.glob("jit_call-*"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sources", nargs="+", type=Path, default=[HERE.parent / "src"],
                        help="directories holding the pgax package (default: this checkout's)")
    parser.add_argument("--rounds", type=int, default=5, help="warm runs per source (default 5)")
    parser.add_argument("--json", default=None, help="write the results here")
    args = parser.parse_args()
    if args.rounds < 1:
        parser.error(f"--rounds must be at least 1, not {args.rounds}")
    sources = [path.resolve() for path in args.sources]
    for source in sources:
        if not (source / "pgax" / "__init__.py").is_file():
            parser.error(f"{source} holds no pgax package (expected {source}/pgax/__init__.py)")
    work = Path(tempfile.mkdtemp(prefix="pgax-program-load-"))
    caches = {source: work / f"cache{i}" for i, source in enumerate(sources)}
    outs = {source: work / f"run{i}" for i, source in enumerate(sources)}
    cold = {source: run_main_job(source, caches[source], outs[source]) for source in sources}
    warm = {source: [] for source in sources}
    for round_index in range(args.rounds):
        for source in sources:
            warm[source].append(run_main_job(source, caches[source], outs[source]))
            print(f"round {round_index + 1} {source}: " + ", ".join(
                f"{k} {v:.3f}" for k, v in warm[source][-1].items()), flush=True)
    rows = {}
    reference = warm[sources[0]]
    for source in sources:
        row = rows[str(source)] = dict(
            {f"{key}_median": statistics.median(run[key] for run in warm[source])
             for key in warm[source][0]},
            chunk_entry_bytes=chunk_entry_bytes(caches[source]), cold=cold[source],
            warm=warm[source])
        ratios = [run["chunk_load_s"] / first["chunk_load_s"]
                  for run, first in zip(warm[source], reference, strict=True)]
        row["chunk_load_paired_ratio_median"] = statistics.median(ratios)
        print(f"{source}: chunk load {row['chunk_load_s_median']:.3f} s (paired ratio to the "
              f"first source {row['chunk_load_paired_ratio_median']:.3f}), compile_s "
              f"{row['compile_s_median']:.3f} s, wall {row['process_wall_s_median']:.2f} s, "
              f"chunk entry {row['chunk_entry_bytes']:,} bytes")
    if args.json:
        record = dict(what=__doc__.splitlines()[0], command=" ".join(["pgax", *MAIN_JOB]),
                      rounds=args.rounds, sources=rows,
                      date=datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
                      machine=f"{platform.machine()}, {os.cpu_count()} CPUs")
        with open(args.json, "w") as file:
            json.dump(record, file, indent=1)
            file.write("\n")


if __name__ == "__main__":
    main()
