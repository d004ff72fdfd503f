"""Stable-Baselines3 PPO on gymnasium CartPole-v1: the PyTorch anchor of benchmarks/cartpole_ppo.py.

Run with the sb3 venv (benchmarks/anchors/setup_venvs.sh builds it, CPU torch):

    benchmarks/.venvs/sb3/bin/python benchmarks/anchors/sb3_ppo.py --mode solve

Two measurements:

* ``--mode throughput``: env steps/s of ``model.learn(steps)`` with no callback
  (DummyVecEnv, CPU torch); model construction is timed separately.
* ``--mode solve``: an ``EvalCallback`` (deterministic policy, ``--eval-episodes`` episodes)
  every ``--eval-every`` env steps with ``StopTrainingOnRewardThreshold``; ``solve_s`` is the
  wall time from process start (or ``--t0``) to the evaluation that stops training.

The default PPO settings are the shared anchor config (16 envs x 128 steps, 4 epochs, minibatch
512, separate 64x64 tanh actor and critic, lr 2.5e-4 linearly annealed, ...); ``--zoo`` uses the
rl-zoo3 CartPole-v1 hyper-parameters instead. SB3's own ways: gradients clipped by global norm,
no value clipping, one Adam (eps 1e-5) on the summed loss, orthogonal init, and time-limit
truncations bootstrapped from the value of the final observation.
``--seeds K`` > 1 runs the seeds one after another and reports each.

torch runs on one thread by default (``--torch-threads 1``): with torch's default of one thread
per core, any other load on the machine stalls its thread pool (on a shared 2-core box learn()
fell from ~15k to <1k steps/s); for these small MLPs one thread is as fast even when idle.
"""

import time

T_START = time.time()

import argparse  # noqa: E402
import os  # noqa: E402
from importlib.metadata import version  # noqa: E402

import torch  # noqa: E402
from _report import finish  # noqa: E402  (benchmarks/anchors, stdlib only)
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.callbacks import (  # noqa: E402
    BaseCallback,
    EvalCallback,
    StopTrainingOnRewardThreshold,
)
from stable_baselines3.common.env_util import make_vec_env  # noqa: E402


class EvalLog(BaseCallback):
    """Run by EvalCallback after each evaluation: notes (wall time, env step, mean return)."""

    def __init__(self):
        super().__init__()
        self.log = []

    def _on_step(self):
        self.log.append((time.time(), self.num_timesteps, self.parent.last_mean_reward))
        return True


class StopAndLog(StopTrainingOnRewardThreshold):
    """Stops at the threshold and logs that evaluation too: EvalCallback skips its
    callback_after_eval once callback_on_new_best has asked to stop."""

    def __init__(self, reward_threshold, log):
        super().__init__(reward_threshold)
        self.eval_log = log

    def _on_step(self):
        keep_going = super()._on_step()
        if not keep_going:
            self.eval_log.on_step()
        return keep_going


def parse_args():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=None, help="env steps (500k; 100k with --zoo)")
    p.add_argument("--seeds", type=int, default=1, help="seeds, run sequentially")
    p.add_argument("--seed", type=int, default=0, help="first seed")
    p.add_argument("--threshold", type=float, default=475.0)
    p.add_argument("--mode", choices=["throughput", "solve"], default="solve")
    p.add_argument("--json", default=None, help="write the result dict here")
    p.add_argument("--t0", type=float, default=None, help="process start time from the parent")
    p.add_argument("--eval-every", type=int, default=10_000, help="env steps between evals")
    p.add_argument("--eval-episodes", type=int, default=10)
    p.add_argument(
        "--torch-threads", type=int, default=1, help="torch.set_num_threads; 0: torch's default"
    )
    p.add_argument("--zoo", action="store_true", help="rl-zoo3 CartPole-v1 hyper-parameters")
    args = p.parse_args()
    if args.steps is None:
        args.steps = 100_000 if args.zoo else 500_000
    return args


def ppo_config(zoo):
    """(n_envs, PPO kwargs, readable description of the schedules)."""
    net = dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=torch.nn.Tanh)
    if zoo:  # rl-zoo3 hyperparams/ppo.yml, CartPole-v1
        kw = dict(
            n_steps=32,
            batch_size=256,
            n_epochs=20,
            gamma=0.98,
            gae_lambda=0.8,
            ent_coef=0.0,
            learning_rate=lambda p: 1e-3 * p,
            clip_range=lambda p: 0.2 * p,
        )
        return 8, kw, dict(learning_rate="linear from 1e-3 to 0", clip_range="linear from 0.2")
    kw = dict(
        n_steps=128,
        batch_size=512,
        n_epochs=4,
        gamma=0.99,
        gae_lambda=0.95,
        clip_range=0.2,
        ent_coef=0.01,
        vf_coef=0.5,
        max_grad_norm=0.5,
        normalize_advantage=True,
        learning_rate=lambda p: 2.5e-4 * p,
        policy_kwargs=net,
    )
    return 16, kw, dict(learning_rate="linear from 2.5e-4 to 0")


def run_seed(args, seed, t0):
    n_envs, kw, schedules = ppo_config(args.zoo)
    t = time.time()
    env = make_vec_env("CartPole-v1", n_envs=n_envs, seed=seed)
    model = PPO("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **kw)
    out = dict(seed=seed, setup_s=time.time() - t)

    callback = None
    if args.mode == "solve":
        log = EvalLog()
        stop = StopAndLog(args.threshold, log)
        eval_env = make_vec_env("CartPole-v1", n_envs=1, seed=seed + 10_000)
        callback = EvalCallback(
            eval_env,
            callback_on_new_best=stop,
            callback_after_eval=log,
            verbose=0,
            n_eval_episodes=args.eval_episodes,
            deterministic=True,
            eval_freq=max(args.eval_every // n_envs, 1),
        )

    t = time.time()
    model.learn(total_timesteps=args.steps, callback=callback)
    learn_s = time.time() - t
    out.update(learn_s=learn_s, env_steps=model.num_timesteps)
    if args.mode == "throughput":
        out["steps_per_s"] = model.num_timesteps / learn_s
    else:
        hit = next(((t, n) for t, n, r in log.log if r >= args.threshold), (None, None))
        out.update(
            solve_s=None if hit[0] is None else hit[0] - t0,
            solve_step=hit[1],
            final_eval_return=float(callback.last_mean_reward),
            n_evals=len(log.log),
            eval_log=[dict(t=t - t0, step=n, ret=r) for t, n, r in log.log],
        )
    config = {k: v for k, v in kw.items() if not callable(v) and k != "policy_kwargs"}
    config.update(schedules, n_envs=n_envs, net="separate 64x64 tanh pi/vf (SB3 MlpPolicy)")
    return out, config


def main():
    args = parse_args()
    t0 = args.t0 if args.t0 is not None else T_START
    if args.torch_threads:
        torch.set_num_threads(args.torch_threads)
    load0 = os.getloadavg()[0]
    startup_s = time.time() - t0  # interpreter + imports, paid once
    runs = []
    for k in range(args.seeds):  # later seeds: solve_s from their own start + startup_s
        start = t0 if k == 0 else time.time() - startup_s
        out, config = run_seed(args, args.seed + k, start)
        runs.append(out)
    result = dict(
        library="stable-baselines3",
        mode=args.mode,
        seeds=args.seeds,
        versions={m: version(m) for m in ("stable_baselines3", "torch", "gymnasium")},
        torch_threads=torch.get_num_threads(),
        loadavg_start=load0,  # the machine may be shared
        startup_s=startup_s,
        **{k: v for k, v in runs[0].items() if k != "seed"},
        process_s=time.time() - t0,
    )
    if args.seeds > 1:
        result["runs"] = runs
    result["config"] = dict(
        config,
        steps=args.steps,
        zoo=args.zoo,
        threshold=args.threshold,
        eval_episodes=args.eval_episodes if args.mode == "solve" else 0,
        eval_every=args.eval_every,
        eval_policy="deterministic",
    )
    finish(result, args.json)


if __name__ == "__main__":
    main()
