"""pgax PPO on gymnax CartPole-v1: the pgax side of benchmarks/cartpole_ppo.py.

Same command line and JSON as rejax_ppo.py and sb3_ppo.py, run with pgax's own environment:

    python benchmarks/anchors/pgax_ppo.py --mode solve|throughput [--seeds K] [--json F]

* ``--mode throughput``: `pgax.train` with one evaluation at the end, twice; steps/s is the
  first run's `steps_per_second` (training only: the program is compiled ahead of time and
  its compile time is reported apart), per seed and over all seeds, and `second_call_s` the
  whole wall clock of the second call of the same configuration (another seed), which is
  what the JAX peers' `second_call_s` / `warm_call_s` measure.
* ``--mode hardware``: this CPU's XLA matmul throughput (GFLOP/s) at the shapes of this
  network's update ([512, 64] × [64, 64]) and at a large square shape, the FLOPs of one
  PPO iteration of the configuration, counted from the layer sizes, and the GFLOP/s one seed
  trains at (four calls of `pgax.train`, the median of the last three) as a fraction of the
  first. Run it with PGAX_XLA_CORES=1 for one core.
* ``--mode profile``: a jax.profiler trace of one warm training chunk, with the device time
  summed by kind of XLA operation (where the remaining time goes).
* ``--mode solve``: a greedy evaluation of ``--eval-episodes`` episodes every ``--eval-every``
  steps; ``solve_s`` is the wall time from process start (or ``--t0``) to the end of the first
  evaluation whose mean return is >= ``--threshold``, compilation included. Training stops
  there. PGAX_CACHE_DIR decides whether the compilation cache is cold or warm.
"""

import time

T_START = time.time()

import argparse  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
from importlib.metadata import version  # noqa: E402

import jax  # noqa: E402
from _report import finish  # noqa: E402  (benchmarks/anchors, stdlib only)

import pgax  # noqa: E402

pgax.process.configure()  # XLA flags, PGAX_XLA_CORES, compilation cache (pgax.process)


def parse_args():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=500_000, help="env steps per seed")
    p.add_argument("--seeds", type=int, default=1, help="seeds, vmapped in one compiled program")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threshold", type=float, default=475.0)
    p.add_argument("--mode", choices=["throughput", "solve", "hardware", "profile"],
                   default="solve")
    p.add_argument("--json", default=None)
    p.add_argument("--t0", type=float, default=None)
    p.add_argument("--eval-every", type=int, default=10_240)
    p.add_argument("--eval-episodes", type=int, default=10)
    p.add_argument("--lr", type=float, default=2.5e-4)
    return p.parse_args()


CONFIG = dict(num_envs=16, rollout_length=128, epochs=4, minibatches=4, hidden_sizes=(64, 64),
              activation="tanh", shared_torso=False, gamma=0.99, gae_lambda=0.95, clip_eps=0.2,
              entropy_coef=0.01, value_coef=0.5, max_grad_norm=0.5, normalize_advantages=True,
              anneal_lr=True, normalize_observations=False, normalize_rewards=False)


def iteration_flops(obs=4, hidden=64, actions=2, envs=16, steps=128, epochs=4) -> dict:
    """Multiply-adds ×2 of one PPO iteration: acting, bootstrap values, epochs of fwd+bwd.

    A dense layer costs 2·n_in·n_out FLOPs per sample forward and about twice that backward
    (input and weight gradients), so a training pass is ~3× the forward pass.
    """
    actor = obs * hidden + hidden * hidden + hidden * actions
    critic = obs * hidden + hidden * hidden + hidden * 1
    forward = 2 * (actor + critic)
    batch = envs * steps
    acting = batch * forward
    bootstrap = batch * 2 * critic
    training = epochs * batch * 3 * forward
    total = acting + bootstrap + training
    return dict(acting=acting, bootstrap=bootstrap, training=training, total=total,
                per_env_step=total / batch)


def hardware(args):
    import jax.numpy as jnp

    def gflops(m, k, n, repeats=50):
        a = jnp.ones((repeats, m, k), jnp.float32)
        b = jnp.ones((k, n), jnp.float32)
        f = jax.jit(lambda a, b: jax.lax.map(lambda x: x @ b, a)).lower(a, b).compile()
        jax.block_until_ready(f(a, b))
        best = float("inf")
        for _ in range(5):
            t = time.perf_counter()
            jax.block_until_ready(f(a, b))
            best = min(best, time.perf_counter() - t)
        return 2 * m * k * n * repeats / best / 1e9

    matmul = gflops(512, 64, 64)
    flops = iteration_flops()
    # Then one seed of this configuration, trained four times (the first call compiles; the
    # median of the other three), at the FLOPs counted above: the fraction of the matmul's
    # rate it reaches.
    trained = []
    for call in range(4):
        run = pgax.train("ppo", "CartPole-v1", args.steps, seeds=1, seed=args.seed + call,
                         evals=1, eval_episodes=2, progress=False, learning_rate=args.lr,
                         **CONFIG)
        trained.append(run.steps_per_second)
    steps_per_s = sorted(trained[1:])[1]
    achieved = steps_per_s * flops["per_env_step"] / 1e9
    return dict(library="pgax", mode="hardware", cores=os.cpu_count(),
                devices=len(jax.devices()), matmul_gflops_512x64x64=matmul,
                matmul_gflops_1024x1024x1024=gflops(1024, 1024, 1024, repeats=4),
                flops_per_iteration=flops, training_steps_per_s=trained,
                training_gflops=achieved, fraction_of_matmul=achieved / matmul)


def profile(args):
    import collections
    import glob
    import gzip
    import tempfile

    from pgax.api import make_runner

    runner, _ = make_runner("ppo", "CartPole-v1", learning_rate=args.lr, **CONFIG)
    state = jax.jit(lambda k: runner.init(k, 100))(jax.random.PRNGKey(0))
    chunk = jax.jit(lambda s: runner.run(s, 20)).lower(state).compile()
    jax.block_until_ready(chunk(state))
    trace_dir = tempfile.mkdtemp(prefix="pgax-trace-")
    jax.profiler.start_trace(trace_dir)
    t = time.perf_counter()
    jax.block_until_ready(chunk(state))
    wall = time.perf_counter() - t
    jax.profiler.stop_trace()
    path = sorted(glob.glob(f"{trace_dir}/**/*.trace.json.gz", recursive=True))[-1]
    events = [e for e in json.load(gzip.open(path))["traceEvents"] if e.get("ph") == "X"]
    kinds = collections.Counter()
    for e in events:
        name = e["name"]
        if name.startswith(("ThunkExecutor", "$", "PjitFunction", "while", "Slinky")):
            continue  # containers and host-side frames, not operations
        kind = name.split(".")[0]
        if kind.startswith("ynn_fusion"):
            kind = "ynn_fusion (XNNPACK: dots with their elementwise ops)"
        elif kind == "dot":
            kind = "dot (Eigen: the weight gradients x^T g)"
        elif "fusion" in kind:
            kind = "elementwise fusions (tanh, Adam, losses, ...)"
        kinds[kind] += e.get("dur", 0) / 1e3
    ops_ms = sum(kinds.values())
    return dict(library="pgax", mode="profile", iterations=20, wall_ms=wall * 1e3,
                op_ms=ops_ms, dispatch_and_loop_ms=wall * 1e3 - ops_ms,
                by_kind_ms=dict(kinds.most_common(12)))


def main():
    args = parse_args()
    t0 = args.t0 if args.t0 is not None else T_START
    if args.mode in ("hardware", "profile"):
        result = hardware(args) if args.mode == "hardware" else profile(args)
        finish(result, args.json)
        return
    per_iteration = 16 * 128
    entered = time.time()  # pgax.train's own clock (solved_at_s) starts here
    if args.mode == "solve":
        evals = max(1, round(args.steps / args.eval_every))
        run = pgax.train("ppo", "CartPole-v1", args.steps, seeds=args.seeds, seed=args.seed,
                         evals=evals, eval_episodes=args.eval_episodes, progress=False,
                         stop_at_return=args.threshold, learning_rate=args.lr, **CONFIG)
    else:
        first_started = time.time()
        run = pgax.train("ppo", "CartPole-v1", args.steps, seeds=args.seeds, seed=args.seed,
                         evals=1, eval_episodes=2, progress=False, learning_rate=args.lr,
                         **CONFIG)
        first_call_s = time.time() - first_started
        second_started = time.time()  # the same configuration again: what a sweep pays
        second = pgax.train("ppo", "CartPole-v1", args.steps, seeds=args.seeds,
                            seed=args.seed + 1, evals=1, eval_episodes=2, progress=False,
                            learning_rate=args.lr, **CONFIG)
        second_call_s = time.time() - second_started
    result = dict(
        library="pgax", mode=args.mode, seeds=args.seeds,
        versions={m: version(m) for m in ("pgax", "gymnax", "jax", "jaxlib", "flax", "optax")},
        device=str(jax.devices()[0]), devices=len(jax.devices()),
        xla_flags=os.environ.get("XLA_FLAGS", ""),
        cache_dir=jax.config.jax_compilation_cache_dir,
        loadavg_start=os.getloadavg()[0],
        env_steps_per_seed=int(run.steps),
        compile_s=run.compile_s,
        train_s=run.train_s,
    )
    if args.mode == "throughput":
        result.update(steps_per_s=run.steps_per_second / run.runs,
                      agg_steps_per_s=run.steps_per_second,
                      first_call_s=first_call_s, second_call_s=second_call_s,
                      second_call_compile_s=second.compile_s,
                      second_call_train_s=second.train_s,
                      second_call_steps_per_s=run.steps / second_call_s,
                      second_call_agg_steps_per_s=run.steps * run.runs / second_call_s)
    else:
        means = run.eval_returns.mean(axis=(1, 2))
        solved = run.solved_at_s is not None
        result.update(
            solve_s=(entered - t0 + run.solved_at_s) if solved else None,
            solve_step=int(run.eval_steps[-1]) if solved else None,
            final_eval_return=run.eval_return_per_seed,
            eval_log=[dict(step=int(s), ret=float(r))
                      for s, r in zip(run.eval_steps, means, strict=True)],
            process_s=time.time() - t0,
        )
    result["config"] = dict(CONFIG, learning_rate=args.lr,
                            iterations_per_eval=int(run.eval_steps[0]) // per_iteration,
                            threshold=args.threshold, eval_policy="greedy (argmax logits)")
    finish(result, args.json)


if __name__ == "__main__":
    main()
