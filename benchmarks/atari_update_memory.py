"""Memory and time of one update of each Atari preset (ppo, a2c, trpo) on host Pong, this
checkout against an earlier one, each update in a fresh process.

    git worktree add /tmp/old COMMIT
    python benchmarks/atari_update_memory.py [--old /tmp/old] [--algos ppo a2c trpo] \
        [--calls 3] [--json F]

Each process builds the algorithm's `pgax train ALGO --env ALE/Pong-v5` configuration with no
flags (the atari preset), collects one rollout on the host, compiles the update and reports
XLA's own accounting of the compiled program (`memory_analysis()`: scratch, arguments), the
process's peak resident memory after `--calls` updates, and the median seconds of an update
after the first. The peak includes the emulators and the rollout's buffers, as a user's run
does. Needs `pip install 'pgax[atari]'`.
"""

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "anchors"))
from _report import save, stamp  # noqa: E402

CHILD = """
import json, resource, statistics, time
import jax
import pgax.process
pgax.process.configure(compilation_cache=False)
from pgax import presets
from pgax.agents import make_config
from pgax.runners.build import make_host_runner

config = make_config({algo!r}, **presets.overrides_for("ALE/Pong-v5", {algo!r}, None, {{}}))
runner = make_host_runner("ALE/Pong-v5", config)
state = runner.init(jax.random.key(0), 10)
data, _ = runner.rollout(state)
began = time.perf_counter()
compiled = runner._update.lower(state.agent, data, jax.random.key(1)).compile()
compile_s = time.perf_counter() - began
analysis = compiled.memory_analysis()
seconds = []
for call in range({calls}):
    began = time.perf_counter()
    jax.block_until_ready(compiled(state.agent, data, jax.random.key(call)))
    seconds.append(time.perf_counter() - began)
print(json.dumps(dict(
    batch=config.num_envs * config.rollout_length, compile_s=compile_s,
    scratch_gb=analysis.temp_size_in_bytes / 1e9,
    arguments_gb=analysis.argument_size_in_bytes / 1e9,
    peak_rss_gb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6,
    update_s=statistics.median(seconds[1:] or seconds), update_s_all=seconds)))
"""


def measure(source: Path, algo: str, calls: int) -> dict:
    environment = dict(os.environ, PYTHONPATH=str(source / "src"))
    done = subprocess.run([sys.executable, "-c", CHILD.format(algo=algo, calls=calls)],
                          capture_output=True, text=True, env=environment, timeout=1800)
    if done.returncode != 0:
        sys.exit(done.stderr[-2000:])
    return json.loads(done.stdout.strip().splitlines()[-1])


def main():
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--old", type=Path, default=None,
                        help="a checkout of an earlier pgax (git worktree add DIR COMMIT)")
    parser.add_argument("--algos", nargs="+", default=["ppo", "a2c", "trpo"])
    parser.add_argument("--calls", type=int, default=3, help="updates timed per process")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    results = dict(stamp("benchmarks/atari_update_memory.py", sys.argv[1:]),
                   loadavg_start=os.getloadavg()[0], env="ALE/Pong-v5", rows=[])
    sources = [("this", HERE.parent)] + ([("old", args.old.resolve())] if args.old else [])
    for algo in args.algos:
        for name, source in sources:
            row = dict(algo=algo, checkout=name, **measure(source, algo, args.calls))
            results["rows"].append(row)
            print(json.dumps(row), flush=True)
    results["loadavg_end"] = os.getloadavg()[0]
    save(results, args.json)


if __name__ == "__main__":
    main()
