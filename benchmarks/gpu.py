"""pgax on one accelerator: the cases of benchmarks/gpu.sh, one JSON file each.

    python benchmarks/gpu.py [--quick] [--out benchmarks/results] [--budget-s 540]

Cases (PPO, `pgax.train`, training-only steps/s from the run, compilation reported apart):

- CartPole-v1 at 1, 8, 64 and 512 vmapped seeds (16 envs × 128 steps, the README's PPO) —
  one compiled program per case, the seeds its lanes;
- Breakout-MinAtar with 256 environments (the MinAtar preset otherwise);
- Pong through envpool (`envpool:Pong-v5`) with the Nature CNN: the host runner, whose
  update is the compiled part.

Each case writes `gpu-CASE.json` to --out with the device's name (`jax.devices()[0]
.device_kind`), the versions, steps, steps/s, compile and wall seconds and the final greedy
return. A case whose environment is not installed is recorded as skipped, with the reason.
Cases start only while --budget-s is not spent, so the whole script ends within its time on
one GPU. `--quick` runs every case at a few thousand steps on whatever device JAX has (CI runs
it on the CPU, to keep the script working).

Before timing, the compiled CartPole program is checked for what would tie it to the host:
host callbacks and float64 (its lowered StableHLO text is searched), so that a GPU runs it
without a round trip per step.
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform
import sys
import time
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

HERE = Path(__file__).resolve().parent

FULL = {"cartpole_steps": 500_000, "breakout_steps": 2_000_000, "pong_steps": 200_000,
        "eval_episodes": 8}
# 1–2 rollouts; one evaluation episode, since 8 greedy Pong episodes took most of the case
QUICK = {"cartpole_steps": 2_048, "breakout_steps": 16_384, "pong_steps": 2_048,
         "eval_episodes": 1}


def versions() -> dict:
    found = {}
    for name in ("pgax", "jax", "jaxlib", "flax", "gymnax", "envpool"):
        try:
            found[name] = version(name)
        except PackageNotFoundError:
            found[name] = None
    return found


def host_ties(lowered_text: str) -> list[str]:
    """What in a lowered program's StableHLO text needs the host or doubles: host callbacks
    (jax.debug.callback, pure_callback, io_callback lower to custom calls of these names) and
    64-bit floats."""
    found = []
    for marker in ("xla_python_cpu_callback", "xla_python_gpu_callback", "xla_ffi_python",
                   "host_callback"):
        if marker in lowered_text:
            found.append(f"host callback ({marker})")
    if "f64" in lowered_text:
        found.append("float64 values")
    return found


def check_cartpole_program(seeds: int) -> dict:
    """Lower PPO's CartPole training chunk and search it for host ties."""
    import jax

    from pgax.agents import make_config
    from pgax.training.schedule import schedule
    from pgax.training.setup import training_runner

    config = make_config("ppo")
    plan = schedule(16 * 128 * 2, 1, config.num_envs * config.rollout_length)
    training = training_runner("CartPole-v1", config, plan, seeds=seeds, seed=0, sweep={},
                               eval_episodes=2, greedy_eval=True)
    lowered = jax.jit(training._chunk_function).lower(training.state, training.eval_keys,
                                                      training._chunk_lengths)
    ties = host_ties(lowered.as_text())
    return {"seeds": seeds, "host_ties": ties, "ok": not ties}


def run_case(name: str, out: Path, budget_end: float, build) -> dict:
    """Run `build()` (returns a dict of numbers) unless the budget is spent; write the JSON."""
    import jax

    record = {"case": name, "date": datetime.datetime.now(datetime.UTC).isoformat(
        timespec="seconds"), "device": jax.devices()[0].device_kind,
        "platform": jax.devices()[0].platform, "devices": jax.device_count(),
        "machine": f"{platform.machine()}, {platform.node()}", "versions": versions()}
    if time.time() > budget_end:
        record.update(skipped="the time budget was spent before this case started")
    else:
        began = time.time()
        try:
            record.update(build())
        except ImportError as error:  # an optional environment that is not installed
            record.update(skipped=f"not installed: {error}")
        record["case_wall_s"] = time.time() - began
    out.mkdir(parents=True, exist_ok=True)
    (out / f"gpu-{name}.json").write_text(json.dumps(record, indent=2) + "\n")
    summary = record.get("skipped") or (
        f"{record['steps_per_s']:,.0f} steps/s over all runs, compile {record['compile_s']:.1f} s,"
        f" return {record['final_return']:.1f}")
    print(f"{name:28s} {summary}", flush=True)
    return record


def train_case(algo: str, env: str, steps: int, eval_episodes: int, seeds: int = 1,
               **overrides):
    def build():
        import pgax

        began = time.time()
        run = pgax.train(algo, env, steps, seeds=seeds, evals=1, eval_episodes=eval_episodes,
                         progress=False, **overrides)
        return {"algo": algo, "env": env, "seeds": seeds, "steps_per_seed": int(run.steps),
                "overrides": overrides, "steps_per_s": float(run.steps_per_second),
                "steps_per_s_per_seed": float(run.steps_per_second) / seeds,
                "compile_s": float(run.compile_s), "train_s": float(run.train_s),
                "wall_s": time.time() - began, "runner": run.runner,
                "final_return": float(run.eval_returns[-1].mean()),
                "final_return_per_seed": [float(x) for x in run.eval_returns[-1].mean(-1)]}
    return build


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="a few thousand steps per case")
    parser.add_argument("--out", default=str(HERE / "results"))
    parser.add_argument("--budget-s", type=float, default=540.0,
                        help="start no case after this many seconds")
    args = parser.parse_args(argv)

    import pgax

    pgax.process.configure()
    sizes = QUICK if args.quick else FULL
    out = Path(args.out)
    budget_end = time.time() + args.budget_s
    check = check_cartpole_program(seeds=8)
    print(f"host ties in the compiled CartPole program: {check['host_ties'] or 'none'}")
    if not check["ok"]:
        print("the compiled loop needs the host; fix that before timing", file=sys.stderr)
        return 1
    records = []
    for seeds in (1, 8, 64, 512):
        records.append(run_case(f"cartpole-ppo-{seeds}", out, budget_end, train_case(
            "ppo", "CartPole-v1", sizes["cartpole_steps"], seeds=seeds,
            eval_episodes=sizes["eval_episodes"])))
    records.append(run_case("breakout-minatar-ppo-256", out, budget_end, train_case(
        "ppo", "Breakout-MinAtar", sizes["breakout_steps"], num_envs=256,
        eval_episodes=sizes["eval_episodes"])))
    records.append(run_case("pong-envpool-ppo", out, budget_end, train_case(
        "ppo", "envpool:Pong-v5", sizes["pong_steps"], eval_episodes=sizes["eval_episodes"])))
    (out / "gpu-host-ties.json").write_text(json.dumps(check, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
