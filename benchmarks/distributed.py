"""IMPALA and A3C on Ray on this machine: steps/s against the number of actors, the learner's
own ceiling and an actor's own rate (hence how many actors one learner can feed), a two-node
cluster, and RLlib's IMPALA side by side.

    unshare -n sh -c 'ip link set lo up; exec python benchmarks/distributed.py [--rllib]'

Run it inside a network namespace with only loopback (Ray must use 127.0.0.1 here).

- Scaling: each point is one `pgax.train(ALGO, "CartPole-v1", STEPS, actors=N)` in this
  process (Ray started and stopped by it) and its `steps_per_second` (training only: start-up,
  compilation and the evaluations excluded), with the mean policy lag / gradient staleness.
- Learner ceiling: the compiled learner step alone (IMPALA's V-trace update on a fixed
  16 × 32-step batch; A3C's application of a fixed gradient), as results per second; an
  actor's rate: its compiled rollout (IMPALA) or rollout and gradient (A3C) alone. One
  learner can feed about ceiling / actor rate actors; with M machines of C cores each, the
  steps/s is min(M·C·actor rate, ceiling) × steps per result, until Ray's per-result cost
  (measured here as the gap between the scaling points and these two) dominates.
- Two nodes: `ray.cluster_utils.Cluster` with a head and a second node on 127.0.0.1, one CPU
  each, and two IMPALA actors of one CPU, so Ray places one on each node; the run records
  each actor's node.
- RLlib (`--rllib`): benchmarks/anchors/rllib_impala.py in its own venv (setup_venvs.sh
  rllib), the same actors, batch and network, to 1M steps or 475; pgax's IMPALA on the same
  actors to 1M steps in the same run, for steps/s and the training seconds to 475.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import time
from pathlib import Path

import jax
import numpy as np

import pgax

HERE = Path(__file__).parent
LAG = {"impala": "policy_lag", "a3c": "gradient_staleness"}


def learner_and_actor_rates(algo: str, repeats: int = 200) -> dict:
    """Results per second of the learner's compiled step alone, and of one actor's work."""
    from pgax.api import make_runner

    runner, _ = make_runner(algo, "CartPole-v1")
    agent = runner.agent
    state = runner.init(jax.random.PRNGKey(0), 1000)
    rollout = jax.jit(runner.rollout)
    state, batch, _ = rollout(state)
    if algo == "a3c":
        gradient = jax.jit(agent.gradient)
        grads, _ = gradient(state.agent, batch)
        learn = jax.jit(lambda s, k: agent.apply(s, grads))

        def work(s):
            s, b, _ = rollout(s)
            return s, gradient(s.agent, b)
    else:
        learn = jax.jit(lambda s, k: agent.update(s, batch, k))

        def work(s):
            s, b, _ = rollout(s)
            return s, b

    def rate(step, value):
        value = step(value)
        jax.block_until_ready(value)
        began = time.perf_counter()
        for _ in range(repeats):
            value = step(value)
        jax.block_until_ready(value)
        return repeats / (time.perf_counter() - began)

    learner = rate(lambda s: learn(s, jax.random.PRNGKey(1))[0], state.agent)
    actor = rate(lambda s: work(s)[0], state)
    steps = runner.config.steps_per_iteration
    return {"learner_results_per_s": learner, "learner_step_ms": 1e3 / learner,
            "learner_steps_per_s": learner * steps, "actor_results_per_s": actor,
            "actor_steps_per_s": actor * steps, "steps_per_result": steps,
            "actors_one_learner_feeds": learner / actor}


def scaling(algo: str, actors: list[int], steps: int) -> list[dict]:
    points = []
    for count in actors:
        run = pgax.train(algo, "CartPole-v1", steps, actors=count, evals=3, progress=False)
        points.append({"algo": algo, "actors": count, "steps_per_second": run.steps_per_second,
                       "train_s": run.train_s, "wall_clock_s": run.wall_clock_s,
                       "eval_return": run.eval_return_mean,
                       "mean_lag": float(np.mean(run.metrics[LAG[algo]]))})
        print(json.dumps(points[-1]), flush=True)
    return points


def two_nodes(steps: int) -> dict:
    """IMPALA with one actor on each of two Ray nodes on 127.0.0.1."""
    from ray.cluster_utils import Cluster

    from pgax.training import Callback

    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    cluster.add_node(num_cpus=1)
    cluster.wait_for_nodes()
    nodes = {}

    class Placement(Callback):
        def on_evaluation(self, event):
            if not nodes:
                nodes["actors"] = event.trainer.runner.actor_nodes()

    try:
        run = pgax.train("impala", "CartPole-v1", steps, actors=2, address=cluster.address,
                         evals=3, progress=False, callbacks=[Placement()])
        point = {"nodes": 2, "cluster_nodes": [n.node_id for n in cluster.list_all_nodes()],
                 "actor_nodes": nodes["actors"], "steps_per_second": run.steps_per_second,
                 "eval_return": run.eval_return_mean,
                 "mean_lag": float(np.mean(run.metrics["policy_lag"]))}
    finally:
        cluster.shutdown()
    point["actors_on_distinct_nodes"] = len(set(point["actor_nodes"])) == 2
    print(json.dumps(point), flush=True)
    return point


def rllib_side_by_side(actors: int, steps: int) -> dict:
    python = HERE / ".venvs" / "rllib" / "bin" / "python"
    if not python.exists():
        subprocess.run(["bash", str(HERE / "anchors" / "setup_venvs.sh"), "rllib"], check=True)
    began = time.perf_counter()
    done = subprocess.run([str(python), str(HERE / "anchors" / "rllib_impala.py"), "--actors",
                           str(actors), "--steps", str(steps)], capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"rllib_impala.py failed:\n{done.stderr[-3000:]}")
    rllib = json.loads(done.stdout.strip().splitlines()[-1])
    rllib["wall_clock_s"] = time.perf_counter() - began
    from pgax.training import Callback

    first = {}

    class FirstAt475(Callback):  # the training and wall seconds of the first eval ≥ 475
        def on_evaluation(self, event):
            if not first and event.mean_return >= 475:
                first.update(train_s=event.trainer.train_seconds(), steps=int(event.steps),
                             wall_s=time.perf_counter() - event.trainer.started)

    run = pgax.train("impala", "CartPole-v1", steps, actors=actors, evals=20, progress=False,
                     callbacks=[FirstAt475()])
    ours = {"library": "pgax", "actors": actors, "steps": int(run.eval_steps[-1]),
            "steps_per_second": run.steps_per_second, "train_s": run.train_s,
            "wall_clock_s": run.wall_clock_s, "solved_at_s": first.get("train_s"),
            "solved_at_wall_s": first.get("wall_s"), "solved_at_steps": first.get("steps"),
            "final_eval_return": run.eval_return_mean}
    found = {"pgax": ours, "rllib": {k: v for k, v in rllib.items() if k != "curve"},
             "rllib_curve": rllib["curve"],
             "steps_per_second_ratio": ours["steps_per_second"] / rllib["steps_per_second"]}
    print(json.dumps({k: v for k, v in found.items() if k != "rllib_curve"}), flush=True)
    return found


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--actors", type=int, nargs="*", default=[1, 2, 4])
    parser.add_argument("--algos", nargs="*", default=["impala", "a3c"], choices=list(LAG))
    parser.add_argument("--steps", type=int, default=300_000)
    parser.add_argument("--rllib", action="store_true", help="RLlib's IMPALA side by side")
    parser.add_argument("--rllib-actors", type=int, default=2)
    parser.add_argument("--parts", nargs="*", default=["scaling", "two-nodes", "rllib"],
                        choices=["scaling", "two-nodes", "rllib"],
                        help="what to measure (results merge into --json)")
    parser.add_argument("--json", default=str(HERE / "results" / "distributed.json"))
    args = parser.parse_args()
    # As the CLI does for one learner: XLA on one core in this process (the actors are
    # processes of their own).
    pgax.configure_process(cores=1, compilation_cache=False)
    path = Path(args.json)
    found = json.loads(path.read_text()) if path.exists() else {}
    found.update(date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                 machine=f"{os.cpu_count()} CPUs")
    found.setdefault("commands", {})
    command = ("unshare -n (loopback only) python benchmarks/distributed.py --parts "
               + " ".join(args.parts) + (" --rllib" if args.rllib else ""))
    if "scaling" in args.parts:
        found.update(steps=args.steps, scaling=[], rates={})
        for algo in args.algos:
            found["scaling"] += scaling(algo, args.actors, args.steps)
            found["rates"][algo] = learner_and_actor_rates(algo)
            print(json.dumps({algo: found["rates"][algo]}), flush=True)
        found["commands"]["scaling"] = command
    if "two-nodes" in args.parts:
        found["two_nodes"] = two_nodes(args.steps)
        found["commands"]["two_nodes"] = command
    if args.rllib and "rllib" in args.parts:
        found["rllib"] = rllib_side_by_side(args.rllib_actors, 1_000_000)
        found["commands"]["rllib"] = command
    for stale in ("command", "points", "learner"):  # the first version's layout
        found.pop(stale, None)
    path.write_text(json.dumps(found, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
