"""Import times of the modules every pgax process loads, each in fresh interpreters.

    python benchmarks/import_times.py [--repeats 5] [--json benchmarks/results/import_times.json]

Seconds of `import MODULE` (python -X importtime's cumulative figure for it), the median of
--repeats fresh processes, with the installed versions. Run it with the interpreter of the
environment to measure (another venv's python measures that venv).
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform
import statistics
import subprocess
import sys
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

MODULES = ("ml_dtypes", "numpy", "jax", "matplotlib.figure", "tensorboardX", "pgax.cli")


def import_seconds(module: str) -> float | None:
    done = subprocess.run([sys.executable, "-X", "importtime", "-c", f"import {module}"],
                          capture_output=True, text=True)
    if done.returncode != 0:
        return None
    for line in reversed(done.stderr.splitlines()):
        fields = line.split("|")
        if len(fields) == 3 and fields[2].strip() == module:
            return int(fields[1]) / 1e6
    return None


def installed(name: str) -> str | None:
    try:
        return version(name)
    except PackageNotFoundError:
        return None


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--modules", nargs="*", default=list(MODULES))
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    seconds = {}
    for module in args.modules:
        times = [import_seconds(module) for _ in range(args.repeats)]
        times = [t for t in times if t is not None]
        seconds[module] = {"median_s": statistics.median(times), "all_s": times} if times \
            else None
        shown = f"{seconds[module]['median_s']:.3f} s" if times else "not importable"
        print(f"{module:20s} {shown}", flush=True)
    result = {"date": datetime.date.today().isoformat(), "machine": platform.platform(),
              "python": sys.executable, "command": " ".join(sys.argv),
              "versions": {n: installed(n) for n in ("ml_dtypes", "numpy", "jax", "jaxlib",
                                                      "matplotlib", "tensorboardX", "pgax")},
              "import_s": seconds}
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
