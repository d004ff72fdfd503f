"""IMPALA on Ray on this machine: steps/s against the number of actors, and the learner's own
ceiling (trajectories per second it can consume when fed a ready batch).

    unshare -n sh -c 'ip link set lo up; exec python benchmarks/distributed.py [--actors 1 2 4]'

Run it inside a network namespace with only loopback (Ray must use 127.0.0.1 here). Each
point is one `pgax.train("impala", "CartPole-v1", STEPS, actors=N)` in this process (Ray
started and stopped by it), its `steps_per_second` (training only: compilation and the
evaluations' callbacks excluded). The learner's ceiling times the compiled update alone on a
fixed batch of num_envs × rollout_length steps: how many trajectories one learner can turn
into updates per second, hence how many actors it can feed. Not yet here: RLlib's IMPALA
side by side, and a two-node cluster.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import jax
import numpy as np

import pgax


def learner_ceiling(repeats: int = 200) -> dict:
    from pgax.api import make_runner

    runner, _ = make_runner("impala", "CartPole-v1")
    state = runner.init(jax.random.PRNGKey(0), 1000)
    state, batch, _ = jax.jit(runner.rollout)(state)
    update = jax.jit(runner.agent.update)
    agent, _ = update(state.agent, batch, jax.random.PRNGKey(1))
    jax.block_until_ready(agent)
    began = time.perf_counter()
    for i in range(repeats):
        agent, _ = update(agent, batch, jax.random.PRNGKey(i))
    jax.block_until_ready(agent)
    seconds = (time.perf_counter() - began) / repeats
    steps = runner.config.steps_per_iteration
    return {"update_ms": seconds * 1e3, "trajectories_per_s": 1.0 / seconds,
            "steps_per_s": steps / seconds, "trajectory_steps": steps}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--actors", type=int, nargs="*", default=[1, 2, 4])
    parser.add_argument("--steps", type=int, default=150_000)
    parser.add_argument("--json", default=str(Path(__file__).parent / "results" /
                                              "distributed.json"))
    args = parser.parse_args()
    pgax.configure_process(compilation_cache=False)
    points = []
    for actors in args.actors:
        run = pgax.train("impala", "CartPole-v1", args.steps, actors=actors, evals=3,
                         progress=False)
        points.append({"actors": actors, "steps_per_second": run.steps_per_second,
                       "train_s": run.train_s, "wall_clock_s": run.wall_clock_s,
                       "eval_return": run.eval_return_mean,
                       "mean_policy_lag": float(np.mean(run.metrics["policy_lag"]))})
        print(json.dumps(points[-1]), flush=True)
    ceiling = learner_ceiling()
    print(json.dumps({"learner": ceiling}), flush=True)
    Path(args.json).write_text(json.dumps({
        "command": "unshare -n (loopback only) python benchmarks/distributed.py "
                   + " ".join(f"--actors {a}" for a in args.actors),
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "machine": f"{os.cpu_count()} CPUs", "steps": args.steps, "points": points,
        "learner": ceiling}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
