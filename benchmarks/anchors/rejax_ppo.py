"""rejax PPO on gymnax CartPole-v1: the JAX anchor of benchmarks/cartpole_ppo.py.

Run with the rejax venv (benchmarks/anchors/setup_venvs.sh builds it):

    benchmarks/.venvs/rejax/bin/python benchmarks/anchors/rejax_ppo.py --mode solve

Two measurements:

* ``--mode throughput``: ``jax.jit(jax.vmap(algo.train))`` over ``--seeds`` keys, called twice.
  The first call includes tracing and XLA compilation, the second is warm; steps/s is
  ``env steps per seed / warm-call seconds`` (``agg_steps_per_s`` multiplies by the seeds).
  Evaluation is replaced by a no-op so only training is timed.
* ``--mode solve``: one call with a greedy evaluation every ``--eval-every`` env steps.
  A ``jax.debug.callback`` stamps each evaluation with ``time.time()`` on the host, so
  ``solve_s`` is the wall time from process start (or ``--t0``) to the first evaluation whose
  mean return is >= ``--threshold``; compilation counts, as it does for a user.

The PPO settings are the shared anchor config (16 envs x 128 steps, 4 epochs x 4 minibatches,
separate 64x64 tanh actor and critic, lr 2.5e-4 linearly annealed per iteration, ...). What rejax
does its own way and cannot be switched off: gradients are clipped element-wise
(``optax.clip``, not by global norm), the value loss is always clipped with ``clip_eps``, actor
and critic have separate Adam optimisers (eps 1e-8), and a time-limit truncation is treated as a
termination (no bootstrap).
"""

import time

T_START = time.time()

import argparse  # noqa: E402
import os  # noqa: E402
from importlib.metadata import version  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import rejax  # noqa: E402
from _report import finish  # noqa: E402  (benchmarks/anchors, stdlib only)
from rejax.evaluate import evaluate  # noqa: E402


def parse_args():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=500_000, help="env steps per seed")
    p.add_argument("--seeds", type=int, default=1, help="seeds, vmapped in one compiled call")
    p.add_argument("--seed", type=int, default=0, help="first PRNG seed")
    p.add_argument("--threshold", type=float, default=475.0)
    p.add_argument("--mode", choices=["throughput", "solve"], default="solve")
    p.add_argument("--json", default=None, help="write the result dict here")
    p.add_argument("--t0", type=float, default=None, help="process start time from the parent")
    p.add_argument("--eval-every", type=int, default=10_240, help="env steps between evals")
    p.add_argument("--eval-episodes", type=int, default=10)
    p.add_argument("--lr", type=float, default=2.5e-4)
    p.add_argument("--no-anneal", action="store_true", help="constant learning rate")
    return p.parse_args()


def ppo_config(args, eval_freq):
    n_envs, n_steps, epochs, minibatches = 16, 128, 4, 4
    # rejax runs ceil(total / eval_freq) evals, each after ceil(eval_freq / batch) iterations.
    n_iters = int(np.ceil(args.steps / eval_freq) * np.ceil(eval_freq / (n_envs * n_steps)))
    updates_per_iter = epochs * minibatches
    lr0 = args.lr

    def lr_schedule(count):  # optax counts minibatch updates; anneal once per iteration
        return lr0 * (1.0 - (count // updates_per_iter) / n_iters)

    return dict(
        env="CartPole-v1",
        agent_kwargs=dict(activation="tanh", hidden_layer_sizes=(64, 64)),
        num_envs=n_envs,
        num_steps=n_steps,
        num_epochs=epochs,
        num_minibatches=minibatches,
        learning_rate=lr0 if args.no_anneal else lr_schedule,
        gamma=0.99,
        gae_lambda=0.95,
        clip_eps=0.2,
        vf_coef=0.5,
        ent_coef=0.01,
        max_grad_norm=0.5,
        normalize_observations=False,
        normalize_rewards=False,
        total_timesteps=args.steps,
        eval_freq=eval_freq,
    ), n_iters


def greedy_eval(n_episodes, seed_idx, log):
    """An eval_callback: mean greedy return over n_episodes, time-stamped on the host."""

    def record(idx, step, mean_return):
        log.append((int(idx), time.time(), int(step), float(mean_return)))

    def eval_callback(algo, ts, rng):
        def act(obs, rng):
            logits = algo.actor.apply(
                ts.actor_ts.params, obs[None], method=lambda m, o: m.action_logits(m.features(o))
            )
            return jnp.argmax(logits[0])

        max_steps = algo.env_params.max_steps_in_episode
        _, returns = evaluate(act, rng, algo.env, algo.env_params, n_episodes, max_steps)
        mean_return = returns.mean()
        jax.debug.callback(record, seed_idx, ts.global_step, mean_return)
        return mean_return

    return eval_callback


def main():
    args = parse_args()
    t0 = args.t0 if args.t0 is not None else T_START
    keys = jax.random.split(jax.random.PRNGKey(args.seed), args.seeds)
    idx = jnp.arange(args.seeds)
    log = []  # (seed index, time, global step, mean return) per evaluation

    eval_freq = args.eval_every if args.mode == "solve" else args.steps
    config, n_iters = ppo_config(args, eval_freq)
    algo = rejax.PPO.create(**config)
    if args.mode == "throughput":
        algo = algo.replace(
            eval_callback=lambda algo, ts, rng: jnp.zeros(()), skip_initial_evaluation=True
        )

    def train(key, i):
        a = (
            algo
            if args.mode == "throughput"
            else algo.replace(eval_callback=greedy_eval(args.eval_episodes, i, log))
        )
        return a.train(key)  # the whole train state comes back, so XLA cannot drop the training

    train_fn = jax.jit(jax.vmap(train))
    result = dict(
        library="rejax",
        mode=args.mode,
        seeds=args.seeds,
        versions={m: version(m) for m in ("rejax", "gymnax", "jax", "jaxlib", "flax", "optax")},
        device=str(jax.devices()[0]),
        loadavg_start=os.getloadavg()[0],  # the machine may be shared
    )

    t = time.time()
    ts, evals = jax.block_until_ready(train_fn(keys, idx))
    first_call_s = time.time() - t
    env_steps = int(ts.global_step[0])
    result["env_steps_per_seed"] = env_steps

    if args.mode == "throughput":
        t = time.time()
        keys2 = jax.random.split(jax.random.PRNGKey(args.seed + 1), args.seeds)
        jax.block_until_ready(train_fn(keys2, idx))
        warm_s = time.time() - t
        result.update(
            first_call_s=first_call_s,
            warm_call_s=warm_s,
            compile_s_est=first_call_s - warm_s,
            steps_per_s=env_steps / warm_s,
            agg_steps_per_s=args.seeds * env_steps / warm_s,
        )
    else:
        # Sort by step: XLA may run the step-0 evaluation's callback late (it is unordered).
        log.sort(key=lambda r: (r[2], r[0]))
        solve = {}
        for i, stamp, step, ret in log:
            if ret >= args.threshold and i not in solve:
                solve[i] = (stamp - t0, step)
        per_seed = [solve.get(i, (None, None)) for i in range(args.seeds)]
        solved = [s for s, _ in per_seed if s is not None]
        result.update(
            solve_s=max(solved) if len(solved) == args.seeds else None,  # all seeds solved
            solve_s_per_seed=[s for s, _ in per_seed],
            solve_step_per_seed=[n for _, n in per_seed],
            train_call_s=first_call_s,
            final_eval_return=np.asarray(evals[:, -1]).tolist(),
            n_evals=len(log) // args.seeds,
            eval_log=[dict(seed=i, t=s - t0, step=n, ret=r) for i, s, n, r in log],
            process_s=time.time() - t0,
        )

    lr = dict(lr0=args.lr, schedule="constant" if args.no_anneal else "linear per iteration")
    result["config"] = {
        **{k: v for k, v in config.items() if k != "learning_rate"},
        "learning_rate": lr,
        "n_iterations": n_iters,
        "threshold": args.threshold,
        "eval_episodes": args.eval_episodes if args.mode == "solve" else 0,
        "eval_policy": "greedy (argmax logits)",
        "rejax_fixed": "elementwise grad clip (optax.clip), value-loss clipping with clip_eps, "
        "separate Adam (eps 1e-8) for actor and critic, truncation treated as termination",
    }
    finish(result, args.json)


if __name__ == "__main__":
    main()
