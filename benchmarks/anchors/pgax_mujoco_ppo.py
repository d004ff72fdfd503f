"""pgax PPO on a Gymnasium MuJoCo task with Stable-Baselines3's PPO defaults: the pgax side of
benchmarks/mujoco_ppo.py.

    python benchmarks/anchors/pgax_mujoco_ppo.py [--env gymnasium:HalfCheetah-v5] [--steps N]

SB3's defaults, field by field: 1 environment, 2048 steps per rollout, 10 epochs of
minibatches of 64 (32 per epoch), Adam 3e-4 not annealed, γ 0.99, λ 0.95, clip 0.2, no entropy
bonus, value coefficient 0.5, gradient norm 0.5, separate 64-64 tanh actor and critic, one
learned state-independent ln σ starting at 0, no observation or reward normalisation.
Steps/s is `Run.steps_per_second`: rollouts and updates, compilation and evaluation excluded
(compile_s is reported apart); SB3's figure is `model.learn`, whose only extra is its setup.
PGAX_XLA_CORES=1 in its environment starts XLA on one core (pgax.process.configure).
"""

import time

T_START = time.time()

import argparse  # noqa: E402
import os  # noqa: E402
from importlib.metadata import version  # noqa: E402

from _report import finish  # noqa: E402  (benchmarks/anchors, stdlib only)

import pgax  # noqa: E402

pgax.process.configure()  # XLA flags, PGAX_XLA_CORES, compilation cache (pgax.process)

SB3_DEFAULTS = dict(num_envs=1, rollout_length=2048, epochs=10, minibatches=32,
                    learning_rate=3e-4, anneal_lr=False, gamma=0.99, gae_lambda=0.95,
                    clip_eps=0.2, entropy_coef=0.0, value_coef=0.5, max_grad_norm=0.5,
                    hidden_sizes=(64, 64), activation="tanh", shared_torso=False,
                    std="state_independent", initial_log_std=0.0,
                    normalize_observations=False, normalize_rewards=False)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--env", default="gymnasium:HalfCheetah-v5")
    p.add_argument("--steps", type=int, default=102_400)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", default=None)
    p.add_argument("--t0", type=float, default=None)
    args = p.parse_args()
    run = pgax.train("ppo", args.env, args.steps, seeds=1, seed=args.seed, evals=1,
                     eval_episodes=1, progress=False, preset="none", **SB3_DEFAULTS)
    finish(dict(
        library="pgax", env=run.env, steps=int(run.eval_steps[-1]),
        steps_per_s=run.steps_per_second, compile_s=run.compile_s, train_s=run.train_s,
        eval_return=run.eval_return_mean,
        xla_cores=os.environ.get("PGAX_XLA_CORES") or "all",
        config={k: list(v) if isinstance(v, tuple) else v for k, v in SB3_DEFAULTS.items()},
        versions={m: version(m) for m in ("pgax", "jax", "gymnasium", "mujoco")},
        process_s=time.time() - (args.t0 or T_START),
    ), args.json)


if __name__ == "__main__":
    main()
