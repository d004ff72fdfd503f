"""Which of a dense layer's three dots XLA's CPU runs slowly, in each layout.

    python benchmarks/dot_layouts.py [--json benchmarks/results/dot_layouts.json]

A layer y = x W on a minibatch has three dots: the forward x·W, the input gradient g·Wᵀ and
the weight gradient xᵀ·g. XLA's CPU backend runs a dot whose operands are both contracted
over their first dimension ("TN") slower per FLOP than the others. Batch-major x [B, I] makes
the weight gradient that kind; a feature-major layout (x stored [I, B]) moves it to the input
gradient instead, so it only pays on a first layer, which has no input gradient. The script
times each dot at PPO's update shape ([512, 64] and 64 × 64 weights, one CPU device), and the
weight gradient with its transpose materialised first (behind an optimisation barrier, so XLA
cannot fold it back into the dot).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import time

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=1")

import jax
from jax import lax

B, I, O = 512, 64, 64
REPEATS = 2000


def timed(dot, operands) -> float:
    """Seconds per call of `dot`, inside one compiled loop (the operands change each step,
    so nothing is hoisted out)."""
    def loop(*operands):
        def step(carry, _):
            return tuple(t * 1.0001 for t in carry), dot(*carry).sum()

        return lax.scan(step, operands, None, length=REPEATS)[1].sum()

    program = jax.jit(loop)
    program(*operands).block_until_ready()
    began = time.perf_counter()
    for _ in range(5):
        program(*operands).block_until_ready()
    return (time.perf_counter() - began) / 5 / REPEATS


def contract(a_dim: int, b_dim: int):
    return lambda a, b: lax.dot_general(a, b, (((a_dim,), (b_dim,)), ((), ())))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    key = jax.random.PRNGKey(0)
    x, g = jax.random.normal(key, (B, I)), jax.random.normal(key, (B, O))
    w = jax.random.normal(key, (I, O))
    cases = {
        "batch-major forward x·W": (contract(1, 0), (x, w)),
        "batch-major weight gradient xᵀ·g (TN)": (contract(0, 0), (x, g)),
        "batch-major input gradient g·Wᵀ": (contract(1, 1), (g, w)),
        "feature-major forward Wᵀ·xᵀ as W' [O, I] · x' [I, B]": (contract(1, 0), (w.T, x.T)),
        "feature-major weight gradient g'·x'ᵀ": (contract(1, 1), (g.T, x.T)),
        "feature-major input gradient W'ᵀ·g' (TN)": (contract(0, 0), (w.T, g.T)),
        "batch-major weight gradient, transpose materialised first": (
            lambda a, b: lax.optimization_barrier(a.T) @ b, (x, g)),
    }
    flops = 2 * B * I * O
    rows = {}
    for name, (dot, operands) in cases.items():
        seconds = timed(dot, operands)
        rows[name] = {"us": seconds * 1e6, "gflops": flops / seconds / 1e9}
        print(f"{name:58s} {seconds * 1e6:7.2f} µs  {flops / seconds / 1e9:6.1f} GFLOP/s")
    if args.json:
        record = {"what": __doc__.splitlines()[0], "shape": [B, I, O], "cases": rows,
                  "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
                  "machine": f"{platform.processor() or platform.machine()}, "
                             f"{os.cpu_count()} CPUs", "jax": jax.__version__}
        with open(args.json, "w") as file:
            json.dump(record, file, indent=1)
            file.write("\n")


if __name__ == "__main__":
    main()
