"""sb3-contrib's TRPO or SB3's A2C on a Gymnasium MuJoCo task with the RL Baselines3 Zoo's settings
that pgax's mujoco preset copies (pgax/presets.py): the anchor of benchmarks/mujoco_parity.py, in
the sb3 venv (CPU torch, one thread).

    benchmarks/.venvs/sb3/bin/python benchmarks/anchors/sb3_mujoco_returns.py \
        --algo trpo --env Hopper-v5 --seed 0 [--steps 1000000] [--eval-every N] [--json F]

TRPO: the RL Baselines3 Zoo's (hyperparams/trpo.yml): 2 envs × 1024 steps, δ 0.01, 25 CG
steps, damping 0.1, 20 critic epochs over minibatches of 128 with Adam 1e-3, γ 0.99, λ 0.95,
VecNormalize. A2C: the zoo's PyBullet locomotion settings without gSDE, as pgax runs them:
4 envs × 8 steps, RMSprop 9.6e-4 annealed to 0, λ 0.9, value weight 0.4, gradient norm 0.5,
raw advantages, log σ starting at −2, no orthogonal initialisation, VecNormalize. Both use
separate 64×64 tanh actor and critic. Where pgax differs: its A2C value loss is ½·(G − v)², so
its value_coef 0.4 weighs the critic half as much as SB3's vf_coef 0.4; its RMSProp adds ε
inside the square root (TensorFlow's, OpenAI Baselines'), PyTorch's outside; its layers start
orthogonal. The final return is the mean of 10 greedy episodes with
the normalisation statistics frozen, as pgax's final evaluation is.
"""

import time

T_START = time.time()

import argparse  # noqa: E402
from importlib.metadata import version  # noqa: E402

import torch  # noqa: E402
from _report import finish  # noqa: E402
from sb3_contrib import TRPO  # noqa: E402
from stable_baselines3 import A2C  # noqa: E402
from stable_baselines3.common.env_util import make_vec_env  # noqa: E402
from stable_baselines3.common.evaluation import evaluate_policy  # noqa: E402
from stable_baselines3.common.vec_env import VecNormalize  # noqa: E402

NET = dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=torch.nn.Tanh)


def build(algo, env_id, seed):
    if algo == "trpo":
        env = VecNormalize(make_vec_env(env_id, n_envs=2, seed=seed), gamma=0.99)
        model = TRPO("MlpPolicy", env, seed=seed, device="cpu", n_steps=1024, batch_size=128,
                     n_critic_updates=20, cg_max_steps=25, cg_damping=0.1, target_kl=0.01,
                     learning_rate=1e-3, gamma=0.99, gae_lambda=0.95, policy_kwargs=NET)
    else:
        env = VecNormalize(make_vec_env(env_id, n_envs=4, seed=seed), gamma=0.99)
        model = A2C("MlpPolicy", env, seed=seed, device="cpu", n_steps=8,
                    learning_rate=lambda remaining: 9.6e-4 * remaining, gamma=0.99,
                    gae_lambda=0.9, ent_coef=0.0, vf_coef=0.4, max_grad_norm=0.5,
                    normalize_advantage=False, use_rms_prop=True,
                    policy_kwargs=dict(NET, log_std_init=-2.0, ortho_init=False))
    return model, env


def curve_callback(env_id, seed, train_env, every, episodes, curve):
    """Every `every` steps, the mean of `episodes` greedy episodes on an environment of its own
    with the training run's observation statistics copied in and frozen, appended to `curve`
    as {"steps", "return"}. The training environment and its statistics are not touched."""
    import copy

    from stable_baselines3.common.callbacks import BaseCallback

    evaluation = VecNormalize(make_vec_env(env_id, n_envs=1, seed=seed + 10_000),
                              training=False, norm_reward=False, gamma=0.99)

    class Curve(BaseCallback):
        def _on_step(self):
            if self.num_timesteps % every < train_env.num_envs:
                evaluation.obs_rms = copy.deepcopy(train_env.obs_rms)
                returns, _ = evaluate_policy(self.model, evaluation, n_eval_episodes=episodes,
                                             deterministic=True, return_episode_rewards=True)
                curve.append({"steps": self.num_timesteps,
                              "return": float(sum(returns) / len(returns))})
            return True

    return Curve()


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--algo", choices=["trpo", "a2c"], required=True)
    p.add_argument("--env", default="Hopper-v5")
    p.add_argument("--steps", type=int, default=1_000_000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--eval-every", type=int, default=0,
                   help="also evaluate every N steps (greedy episodes on a separate env with "
                   "the training statistics frozen) and record the curve; 0: only at the end")
    p.add_argument("--json", default=None)
    args = p.parse_args()
    torch.set_num_threads(1)
    model, env = build(args.algo, args.env, args.seed)
    curve = []
    callback = None
    if args.eval_every:
        callback = curve_callback(args.env, args.seed, env, args.eval_every, args.episodes,
                                  curve)
    started = time.time()
    model.learn(total_timesteps=args.steps, callback=callback)
    learn_s = time.time() - started
    env.training, env.norm_reward = False, False  # frozen statistics, raw returns
    returns, _ = evaluate_policy(model, env, n_eval_episodes=args.episodes,
                                 deterministic=True, return_episode_rewards=True)
    finish(dict(
        library="sb3-contrib" if args.algo == "trpo" else "stable-baselines3",
        algo=args.algo, env=args.env, seed=args.seed, steps=model.num_timesteps,
        final_return=float(sum(returns) / len(returns)), episode_returns=list(map(float, returns)),
        eval_curve=curve,
        steps_per_s=model.num_timesteps / learn_s, learn_s=learn_s,
        versions={m: version(m) for m in ("sb3_contrib", "stable_baselines3", "torch",
                                          "gymnasium", "mujoco")},
        process_s=time.time() - T_START,
    ), args.json)


if __name__ == "__main__":
    main()
