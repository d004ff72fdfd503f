"""Time XLA compiler options against each other inside one process.

The same training chunk is compiled each way and the programs are timed alternately, round
after round.

    python benchmarks/xla_flag_ab.py xla_cpu_prefer_vector_width=256 xla_cpu_prefer_vector_width=512
    python benchmarks/xla_flag_ab.py ... --env Pendulum-v1 --algo ppo --iterations 5
    python benchmarks/xla_flag_ab.py ... --seeds 8 --rounds 8 --json benchmarks/results/F.json

Each variant is a set of XLA debug options (NAME=VALUE[,NAME=VALUE...]), passed to
`jax.jit(...).lower(...).compile(compiler_options=...)`; the first is the reference. The chunk
is `iterations` rollout-and-update iterations of `runner.run`, vmapped over `seeds`, with the
preset pgax would use for the environment (`--config` adds fields as JSON). Separate
processes of one program moved by up to 2× within minutes on the 2-core VM this was written
on, so only ratios taken in the same round, one variant right after the other, are reported:
the median over rounds of each variant's time divided by the reference's, with quartiles.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import statistics
import time


def parse_variant(text: str) -> dict:
    options = {}
    for item in text.split(","):
        name, _, value = item.partition("=")
        if value in ("true", "false"):
            options[name] = value == "true"
        elif value.lstrip("-").isdigit():
            options[name] = int(value)
        else:
            options[name] = value
    return options


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("variants", nargs="+",
                        help="NAME=VALUE[,NAME=VALUE...]; the first is the reference")
    parser.add_argument("--algo", default="ppo", help="a pgax algorithm (default ppo)")
    parser.add_argument("--env", default="CartPole-v1", help="a JAX environment id, with its "
                        "preset (default CartPole-v1)")
    parser.add_argument("--config", default="{}", help="extra config fields as JSON")
    parser.add_argument("--seeds", type=int, default=1, help="vmapped seeds (default 1)")
    parser.add_argument("--iterations", type=int, default=10,
                        help="rollout-and-update iterations per timed call (default 10)")
    parser.add_argument("--rounds", type=int, default=15, help="timed rounds (default 15)")
    parser.add_argument("--json", default=None, help="write the results here")
    args = parser.parse_args()

    import pgax.process

    pgax.process.configure()
    import jax
    import numpy as np

    from pgax import presets
    from pgax.api import make_runner

    fields = dict(presets.overrides_for(args.env, args.algo, None, {}), **json.loads(args.config))
    runner, _ = make_runner(args.algo, args.env, **fields)
    keys = jax.random.split(jax.random.PRNGKey(0), args.seeds)
    state = jax.jit(jax.vmap(lambda k: runner.init(k, 1000)))(keys)
    lowered = jax.jit(jax.vmap(lambda s: runner.run(s, args.iterations))).lower(state)
    try:
        programs = {v: lowered.compile(compiler_options=parse_variant(v))
                    for v in args.variants}
    except jax.errors.JaxRuntimeError as error:  # an unknown option or a bad value
        parser.error(str(error).splitlines()[0])
    reference = args.variants[0]
    finals = {v: jax.block_until_ready(p(state))[0] for v, p in programs.items()}
    differences = {v: max(float(np.max(np.abs(np.asarray(a) - np.asarray(b)))) for a, b in zip(
        jax.tree.leaves(finals[v].agent.params), jax.tree.leaves(finals[reference].agent.params),
        strict=True)) for v in programs}
    seconds = {v: [] for v in programs}
    for _ in range(args.rounds):
        for variant, program in programs.items():
            began = time.perf_counter()
            jax.block_until_ready(program(state))
            seconds[variant].append(time.perf_counter() - began)
    rows = {}
    for variant, times in seconds.items():
        ratios = [t / r for t, r in zip(times, seconds[reference], strict=True)]
        rows[variant] = {"median_ms": 1e3 * statistics.median(times),
                         "paired_ratio_median": statistics.median(ratios),
                         "paired_ratio_quartiles": [float(np.percentile(ratios, 25)),
                                                    float(np.percentile(ratios, 75))],
                         "max_abs_param_difference": differences[variant]}
        print(f"{variant:45s} {rows[variant]['median_ms']:8.1f} ms  ratio "
              f"{rows[variant]['paired_ratio_median']:.3f} "
              f"[{rows[variant]['paired_ratio_quartiles'][0]:.3f}, "
              f"{rows[variant]['paired_ratio_quartiles'][1]:.3f}]  "
              f"max |Δθ| {differences[variant]:.1e}")
    if args.json:
        record = {"what": __doc__.splitlines()[0], "algo": args.algo, "env": args.env,
                  "fields": fields, "seeds": args.seeds, "iterations": args.iterations,
                  "rounds": args.rounds, "reference": reference, "variants": rows,
                  "xla_flags": os.environ.get("XLA_FLAGS", ""),
                  "devices": jax.local_device_count(), "jax": jax.__version__,
                  "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
                  "machine": f"{platform.machine()}, {os.cpu_count()} CPUs"}
        with open(args.json, "w") as file:
            json.dump(record, file, indent=1, ensure_ascii=False)
            file.write("\n")


if __name__ == "__main__":
    main()
