"""Stable-Baselines3 PPO (or A2C) on an Atari game with the RL Baselines3 Zoo's Atari settings:
the anchor of benchmarks/atari_ppo_speed.py (training steps per second, CPU torch).

    benchmarks/.venvs/sb3/bin/python benchmarks/anchors/sb3_atari_ppo.py \
        [--algo ppo|a2c] [--env ALE/Pong-v5] [--iterations 6] [--torch-threads 2] [--json F]

The zoo's hyperparams/ppo.yml for Atari, which pgax's atari preset copies: 8 envs × 128 steps,
4 epochs over minibatches of 256, Adam 2.5e-4 and clip 0.1 (both annealed), entropy 0.01,
value weight 0.5, gradient norm 0.5, the Nature CNN under both heads. Its hyperparams/a2c.yml,
which the preset's A2C copies: 16 envs × 5 steps, RMSprop (TensorFlow's form, ε 1e-5) at 7e-4,
entropy 0.01, value weight 0.25, gradient norm 0.5. The environment is the
same as pgax's: `ALE/...-v5` made with frameskip 1 (sticky actions 0.25 kept) under SB3's
AtariWrapper (no-op starts, 4-frame max-pooled skip, episodic life, FIRE reset, 84 × 84 grey,
sign-clipped rewards) and a 4-frame stack, in a DummyVecEnv like pgax's serial host runner.

One iteration (a rollout of 1024 steps, or A2C's 80, and its update) is learned first and not
timed: it
holds torch's first-call costs. Steps/s is over the next `--iterations` iterations.
"""

import time

T_START = time.time()

import argparse  # noqa: E402
from importlib.metadata import version  # noqa: E402

import ale_py  # noqa: E402
import gymnasium as gym  # noqa: E402
import torch  # noqa: E402
from _report import finish  # noqa: E402
from stable_baselines3 import A2C, PPO  # noqa: E402
from stable_baselines3.common.env_util import make_atari_env  # noqa: E402
from stable_baselines3.common.sb2_compat.rmsprop_tf_like import RMSpropTFLike  # noqa: E402
from stable_baselines3.common.vec_env import VecFrameStack  # noqa: E402

SIZES = {"ppo": (8, 128), "a2c": (16, 5)}  # envs, rollout length


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--algo", choices=tuple(SIZES), default="ppo")
    p.add_argument("--env", default="ALE/Pong-v5")
    p.add_argument("--iterations", type=int, default=6)
    p.add_argument("--torch-threads", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", default=None)
    args = p.parse_args()
    torch.set_num_threads(args.torch_threads)
    num_envs, rollout = SIZES[args.algo]
    gym.register_envs(ale_py)
    kwargs = {"frameskip": 1} if args.env.startswith("ALE/") else {}
    env = VecFrameStack(make_atari_env(args.env, n_envs=num_envs, seed=args.seed,
                                       env_kwargs=kwargs), n_stack=4)
    total = num_envs * rollout * (args.iterations + 1)

    def anneal(value):
        return lambda remaining: value * remaining

    if args.algo == "ppo":
        model = PPO("CnnPolicy", env, seed=args.seed, device="cpu", n_steps=rollout,
                    batch_size=256, n_epochs=4, learning_rate=anneal(2.5e-4),
                    clip_range=anneal(0.1), ent_coef=0.01, vf_coef=0.5, max_grad_norm=0.5,
                    gamma=0.99, gae_lambda=0.95)
    else:
        model = A2C("CnnPolicy", env, seed=args.seed, device="cpu", n_steps=rollout,
                    learning_rate=7e-4, ent_coef=0.01, vf_coef=0.25, max_grad_norm=0.5,
                    policy_kwargs={"optimizer_class": RMSpropTFLike,
                                   "optimizer_kwargs": {"eps": 1e-5}})
    built = time.time()
    model.learn(total_timesteps=num_envs * rollout)  # the untimed first iteration
    warmed = time.time()
    # The same schedule as one learn() of `total` steps would have: SB3 anneals over
    # _total_timesteps, which learn() sets from its argument plus the steps already taken.
    model.learn(total_timesteps=total - num_envs * rollout, reset_num_timesteps=False)
    timed = time.time() - warmed
    steps = num_envs * rollout * args.iterations
    finish(dict(
        library="stable-baselines3", algo=args.algo, env=args.env, num_envs=num_envs,
        rollout_length=rollout, iterations_timed=args.iterations, steps_timed=steps,
        train_steps_per_s=steps / timed, first_iteration_s=warmed - built,
        process_s=time.time() - T_START, torch_threads=args.torch_threads,
        versions={m: version(m) for m in ("stable_baselines3", "torch", "gymnasium",
                                          "ale_py")},
    ), args.json)
    env.close()


if __name__ == "__main__":
    main()
