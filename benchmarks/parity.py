"""Final parameters of fixed-seed runs, to compare two versions of pgax bit for bit.

    XLA_FLAGS="--xla_backend_optimization_level=1 --xla_force_host_platform_device_count=2" \
        PGAX_XLA_FLAGS= PGAX_CACHE_DIR= python benchmarks/parity.py --out before.npz
    ... (check out the other version) ...
    python benchmarks/parity.py --out after.npz --compare before.npz

Each case trains a few updates with pgax.train and stores every run's flattened final
parameters; --compare prints, per case, whether they are bit-identical and the largest
difference. Both sides must run with the same XLA flags (set XLA_FLAGS yourself), since the
thread count changes how XLA partitions reductions.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

CASES = {
    "ppo-CartPole-v1": dict(algo="ppo", env="CartPole-v1", steps=8192, seeds=1),
    "ppo-CartPole-v1-3seeds": dict(algo="ppo", env="CartPole-v1", steps=4096, seeds=3),
    "a2c-CartPole-v1": dict(algo="a2c", env="CartPole-v1", steps=4000, seeds=1),
    "reinforce-CartPole-v1": dict(algo="reinforce", env="CartPole-v1", steps=8000, seeds=1),
    "trpo-CartPole-v1": dict(algo="trpo", env="CartPole-v1", steps=8192, seeds=1),
    "ppo-Pendulum-v1": dict(algo="ppo", env="Pendulum-v1", steps=8192, seeds=1),
    "ppo_kl-Pendulum-v1": dict(algo="ppo_kl", env="Pendulum-v1", steps=4096, seeds=1),
    "cacla-Pendulum-v1": dict(algo="cacla", env="Pendulum-v1", steps=4096, seeds=1),
    "kl_pg-CartPole-v1": dict(algo="kl_pg", env="CartPole-v1", steps=4096, seeds=1),
    "ppo-gru-CartPole-v1": dict(algo="ppo", env="CartPole-v1", steps=4096, seeds=1,
                                core="gru", core_size=16),
    "a2c-host-CartPole-v1": dict(algo="a2c", env="gymnasium:CartPole-v1", steps=400, seeds=2),
}


def final_parameters(case: dict) -> np.ndarray:
    import jax
    from jax.flatten_util import ravel_pytree

    import pgax

    case = dict(case)
    run = pgax.train(case.pop("algo"), case.pop("env"), case.pop("steps"), case.pop("seeds"),
                     evals=2, eval_episodes=2, progress=False, **case)
    return np.stack([np.asarray(ravel_pytree(jax.device_get(run.params(r)))[0])
                     for r in range(run.runs)])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True)
    parser.add_argument("--compare")
    parser.add_argument("--cases", nargs="*", default=list(CASES))
    parser.add_argument("--json", help="with --compare: write the verdicts here")
    args = parser.parse_args(argv)
    results = {name: final_parameters(CASES[name]) for name in args.cases}
    np.savez(args.out, **results)
    if args.compare:
        before = np.load(args.compare)
        different, verdicts = 0, {}
        for name, after in results.items():
            old = before[name]
            same = old.shape == after.shape and np.array_equal(old, after)
            gap = float(np.max(np.abs(old - after))) if old.shape == after.shape else np.inf
            different += not same
            print(f"{name:28s} {'bit-identical' if same else 'DIFFERENT'}  max |Δ| = {gap:.3g}")
            verdicts[name] = {"case": CASES[name], "bit_identical": bool(same),
                              "max_abs_difference": gap, "parameters": int(after.size)}
        if args.json:
            import json
            import os
            import time

            with open(args.json, "w") as handle:
                json.dump({"command": " ".join(sys.argv), "xla_flags": os.environ.get(
                    "XLA_FLAGS", ""), "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                    "cases": verdicts}, handle, indent=2)
        return 1 if different else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
