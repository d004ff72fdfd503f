"""sb3-contrib's TRPO and RecurrentPPO on gymnasium CartPole-v1: anchors of
benchmarks/agents_throughput.py, in the sb3 venv (CPU torch, one thread: see sb3_ppo.py).

    benchmarks/.venvs/sb3/bin/python benchmarks/anchors/sb3_contrib_agents.py --case trpo

Steps/s of ``model.learn(steps)`` without callbacks; the configurations mirror pgax_agents.py:
TRPO with 8 envs × 256 steps, 10 CG steps, damping 0.1, δ = 0.01, 10 line-search halvings,
5 critic epochs over minibatches of 512, Adam 1e-3; RecurrentPPO with 8 envs × 128 steps,
4 epochs × 4 minibatches, separate 64-unit LSTMs for actor and critic (SB3 puts the LSTM
before its 64×64 MLP, pgax after; the same layers either way), and plain PPO with the same
settings for SB3's own feed-forward/recurrent ratio. Neither SB3 nor any other
library we know ships CACLA or a recurrent A2C, so those rows have no anchor.
"""

import time

T_START = time.time()

import argparse  # noqa: E402
import os  # noqa: E402
from importlib.metadata import version  # noqa: E402

import torch  # noqa: E402
from _report import finish  # noqa: E402
from sb3_contrib import TRPO, RecurrentPPO  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.env_util import make_vec_env  # noqa: E402
from stable_baselines3.common.evaluation import evaluate_policy  # noqa: E402

NET = dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=torch.nn.Tanh)


def build(case, env, seed):
    if case == "trpo":
        return TRPO("MlpPolicy", env, seed=seed, device="cpu", n_steps=256, batch_size=512,
                    n_critic_updates=5, cg_max_steps=10, cg_damping=0.1,
                    line_search_shrinking_factor=0.5, line_search_max_iter=10, target_kl=0.01,
                    learning_rate=1e-3, gamma=0.99, gae_lambda=0.95, policy_kwargs=NET)
    ppo = dict(n_steps=128, batch_size=256, n_epochs=4, learning_rate=1e-3, gamma=0.99,
               gae_lambda=0.95, clip_range=0.2, ent_coef=0.01)
    if case == "ppo":  # the feed-forward run of the same configuration: SB3's own ratio
        return PPO("MlpPolicy", env, seed=seed, device="cpu", policy_kwargs=NET, **ppo)
    return RecurrentPPO("MlpLstmPolicy", env, seed=seed, device="cpu",
                        policy_kwargs=dict(NET, lstm_hidden_size=64, shared_lstm=False,
                                           enable_critic_lstm=True), **ppo)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--case", choices=["trpo", "ppo", "ppo_lstm"], required=True)
    p.add_argument("--steps", type=int, default=100_000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", default=None)
    p.add_argument("--t0", type=float, default=None)
    args = p.parse_args()
    torch.set_num_threads(1)
    load0 = os.getloadavg()[0]
    env = make_vec_env("CartPole-v1", n_envs=8, seed=args.seed)
    model = build(args.case, env, args.seed)
    started = time.time()
    model.learn(total_timesteps=args.steps)
    learn_s = time.time() - started
    eval_env = make_vec_env("CartPole-v1", n_envs=1, seed=args.seed + 10_000)
    mean_return, _ = evaluate_policy(model, eval_env, n_eval_episodes=10, deterministic=True)
    finish(dict(
        library="sb3-contrib", case=args.case, seeds=1, steps=model.num_timesteps,
        steps_per_s=model.num_timesteps / learn_s, learn_s=learn_s,
        eval_return=float(mean_return), loadavg_start=load0,
        versions={m: version(m) for m in ("sb3_contrib", "stable_baselines3", "torch")},
        process_s=time.time() - (args.t0 or T_START),
    ), args.json)


if __name__ == "__main__":
    main()
