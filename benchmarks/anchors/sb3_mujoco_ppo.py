"""Stable-Baselines3 PPO with its defaults on a Gymnasium MuJoCo task: the anchor of
benchmarks/mujoco_ppo.py (run it with the sb3 venv, CPU torch).

    benchmarks/.venvs/sb3/bin/python benchmarks/anchors/sb3_mujoco_ppo.py [--env HalfCheetah-v5]

`PPO("MlpPolicy", env)` untouched: 1 DummyVecEnv environment, n_steps 2048, batch 64,
10 epochs, Adam 3e-4, γ 0.99, λ 0.95, clip 0.2. Steps/s is steps over the wall time of
`model.learn(steps)`; building the model is timed apart. torch runs on one thread (see
sb3_ppo.py: on this shared 2-core machine that is as fast and far steadier).
"""

import time

T_START = time.time()

import argparse  # noqa: E402
from importlib.metadata import version  # noqa: E402

import torch  # noqa: E402
from _report import finish  # noqa: E402  (benchmarks/anchors, stdlib only)
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.env_util import make_vec_env  # noqa: E402


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--env", default="HalfCheetah-v5")
    p.add_argument("--steps", type=int, default=20_480)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--torch-threads", type=int, default=1)
    p.add_argument("--json", default=None)
    p.add_argument("--t0", type=float, default=None)
    args = p.parse_args()
    torch.set_num_threads(args.torch_threads)
    built = time.time()
    model = PPO("MlpPolicy", make_vec_env(args.env, n_envs=1, seed=args.seed),
                seed=args.seed, device="cpu", verbose=0)
    setup_s = time.time() - built
    started = time.time()
    model.learn(args.steps)
    learn_s = time.time() - started
    finish(dict(
        library="stable-baselines3", env=args.env, steps=args.steps,
        steps_per_s=args.steps / learn_s, learn_s=learn_s, setup_s=setup_s,
        torch_threads=args.torch_threads,
        versions={m: version(m) for m in ("stable_baselines3", "torch", "gymnasium", "mujoco")},
        process_s=time.time() - (args.t0 or T_START),
    ), args.json)


if __name__ == "__main__":
    main()
