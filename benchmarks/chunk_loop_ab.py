"""The compiled chunk's loop: a static lax.scan (`CompiledRunner.run`) against the loop whose
length is an argument (`CompiledRunner.run_for`), on CartPole-v1 with an algorithm's defaults,
one run, the two interleaved in one process so that the machine's drift falls on both alike.

    python benchmarks/chunk_loop_ab.py ALGO ITERATIONS [--rounds 20] [--json PATH]
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform
import time


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("algo")
    parser.add_argument("iterations", type=int)
    parser.add_argument("--rounds", type=int, default=20)
    parser.add_argument("--json")
    args = parser.parse_args()

    import pgax

    pgax.process.configure(compilation_cache=False)
    import jax
    import numpy as np

    from pgax.agents import make_config
    from pgax.runners.compiled import chunk_capacity
    from pgax.training.schedule import schedule
    from pgax.training.setup import training_runner

    config, n = make_config(args.algo), args.iterations
    per_iteration = config.num_envs * config.rollout_length
    training = training_runner("CartPole-v1", config, schedule(per_iteration * n, 1, per_iteration),
                               seeds=1, seed=0, sweep={}, eval_episodes=2, greedy_eval=True)
    if training._chunk_compiling is not None:  # let the background compile finish first
        training._chunk_compiling.result()
    runner, capacity = training.runner, chunk_capacity(n)
    start = jax.tree.map(lambda x: np.asarray(x)[0], training.state)
    programs = {
        "scan": jax.jit(lambda s, c: runner.run(s, n)).lower(start, np.int32(n)).compile(),
        "run_for": jax.jit(lambda s, c: runner.run_for(s, c, capacity)).lower(
            start, np.int32(n)).compile()}
    seconds: dict = {name: [] for name in programs}
    for r in range(args.rounds):
        for name in sorted(programs, reverse=r % 2 == 1):
            state = jax.tree.map(np.copy, start)
            began = time.perf_counter()
            jax.block_until_ready(programs[name](state, np.int32(n)))
            seconds[name].append(time.perf_counter() - began)
    medians = {name: float(np.median(v) * 1e3) for name, v in seconds.items()}
    for name, median in medians.items():
        print(f"{args.algo} {name:8s} median {median:.1f} ms over {args.rounds} calls")
    if args.json:
        record = {"command": f"python benchmarks/chunk_loop_ab.py {args.algo} {n} "
                             f"--rounds {args.rounds}",
                  "date": datetime.date.today().isoformat(),
                  "machine": f"{platform.machine()}, {jax.device_count()} CPU devices",
                  "algo": args.algo, "iterations": n, "capacity": capacity,
                  "median_ms": medians, "seconds": seconds}
        with open(args.json, "w") as f:
            json.dump(record, f, indent=2)


if __name__ == "__main__":
    main()
