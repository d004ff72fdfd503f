"""Optuna driving Stable-Baselines3 PPO on CartPole-v1: the anchor of benchmarks/tune.py.

Run with the sb3 venv (benchmarks/anchors/setup_venvs.sh sb3):

    benchmarks/.venvs/sb3/bin/python benchmarks/anchors/sb3_tune.py --timeout 300

The loop rl-baselines3-zoo's ``--optimize`` runs, written out: one trial after another, TPE
(multivariate) with the median pruner (5 startup trials, warm-up a third of the evaluations);
each trial builds PPO with the sampled hyper-parameters, evaluates the deterministic policy
``--evals`` times during ``--steps`` steps, reports each evaluation's mean return to Optuna and
stops when pruned. The search space and the fixed settings are pgax tune's defaults for ppo
on CartPole-v1 (benchmarks/tune.py passes the same): learning rate log-uniform on
[1e-5, 1e-2] (linearly annealed, as pgax's anneal_lr), γ and λ from the zoo's lists, entropy
coefficient log-uniform on [1e-8, 0.1], value coefficient uniform on [0.1, 1]; 8 envs × 128
steps, 4 epochs × 4 minibatches, clip 0.2, separate 64×64 tanh actor and critic.
No new trial starts after ``--timeout`` seconds; trials per hour counts finished trials
(complete or pruned) over the wall clock of the whole search.
"""

import time

T_START = time.time()

import argparse  # noqa: E402
import os  # noqa: E402
from importlib.metadata import version  # noqa: E402

import optuna  # noqa: E402
import torch  # noqa: E402
from _report import finish  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402
from stable_baselines3.common.env_util import make_vec_env  # noqa: E402
from stable_baselines3.common.evaluation import evaluate_policy  # noqa: E402

GAMMAS = [0.9, 0.95, 0.98, 0.99, 0.995, 0.999, 0.9999]
LAMBDAS = [0.8, 0.9, 0.92, 0.95, 0.98, 0.99, 1.0]


class TrialEval(BaseCallback):
    """Evaluate every `every` calls (env steps / n_envs), report to the trial, stop if pruned."""

    def __init__(self, trial, eval_env, every, episodes):
        super().__init__()
        self.trial, self.eval_env, self.every, self.episodes = trial, eval_env, every, episodes
        self.evaluations, self.last, self.pruned = 0, float("nan"), False

    def _on_step(self):
        if self.n_calls % self.every:
            return True
        self.last, _ = evaluate_policy(self.model, self.eval_env, self.episodes,
                                       deterministic=True)
        self.evaluations += 1
        self.trial.report(self.last, self.num_timesteps)
        if self.trial.should_prune():
            self.pruned = True
            return False
        return True


def objective(args):
    def run(trial):
        lr = trial.suggest_float("learning_rate", 1e-5, 1e-2, log=True)
        kw = dict(
            learning_rate=lambda p: lr * p,
            gamma=trial.suggest_categorical("gamma", GAMMAS),
            gae_lambda=trial.suggest_categorical("gae_lambda", LAMBDAS),
            ent_coef=trial.suggest_float("entropy_coef", 1e-8, 0.1, log=True),
            vf_coef=trial.suggest_float("value_coef", 0.1, 1.0),
            n_steps=128, batch_size=8 * 128 // 4, n_epochs=4, clip_range=0.2,
            max_grad_norm=0.5, normalize_advantage=True,
            policy_kwargs=dict(net_arch=dict(pi=[64, 64], vf=[64, 64]),
                               activation_fn=torch.nn.Tanh))
        seed = args.seed + trial.number
        env = make_vec_env("CartPole-v1", n_envs=8, seed=seed)
        eval_env = make_vec_env("CartPole-v1", n_envs=1, seed=seed + 10_000)
        model = PPO("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **kw)
        callback = TrialEval(trial, eval_env, max(args.steps // args.evals // 8, 1),
                             args.eval_episodes)
        model.learn(total_timesteps=args.steps, callback=callback)
        env.close()
        eval_env.close()
        if callback.pruned:
            raise optuna.TrialPruned()
        return callback.last
    return run


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=100_000, help="env steps per trial")
    p.add_argument("--evals", type=int, default=5, help="evaluations per trial")
    p.add_argument("--eval-episodes", type=int, default=5)
    p.add_argument("--timeout", type=float, default=300.0, help="seconds; no trial after it")
    p.add_argument("--trials", type=int, default=10_000, help="at most this many trials")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", default=None)
    p.add_argument("--torch-threads", type=int, default=1)
    args = p.parse_args()
    torch.set_num_threads(args.torch_threads)
    load0 = os.getloadavg()[0]
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sampler = optuna.samplers.TPESampler(seed=args.seed, multivariate=True)
    pruner = optuna.pruners.MedianPruner(n_startup_trials=5,
                                         n_warmup_steps=max(1, args.evals // 3))
    study = optuna.create_study(direction="maximize", sampler=sampler, pruner=pruner)
    began = time.time()
    study.optimize(objective(args), n_trials=args.trials, timeout=args.timeout)
    seconds = time.time() - began
    states = [t.state for t in study.trials]
    finished = sum(s in (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
                   for s in states)
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    best = max(complete, key=lambda t: t.value) if complete else None
    finish(dict(
        library="stable-baselines3 + optuna",
        versions={m: version(m) for m in ("stable_baselines3", "torch", "optuna", "gymnasium")},
        torch_threads=torch.get_num_threads(),
        loadavg_start=load0,
        startup_s=began - T_START,
        search_s=seconds,
        finished=finished,
        complete=len(complete),
        pruned=sum(s == optuna.trial.TrialState.PRUNED for s in states),
        trials_per_hour=finished / seconds * 3600,
        best_value=None if best is None else best.value,
        best_params=None if best is None else best.params,
        values=[t.value for t in complete],
        config=dict(steps=args.steps, evals=args.evals, eval_episodes=args.eval_episodes,
                    timeout=args.timeout, seed=args.seed, sampler="TPE multivariate",
                    pruner="median (5 startup, warm-up evals // 3)", n_envs=8, n_steps=128,
                    n_epochs=4, batch_size=256),
    ), args.json)


if __name__ == "__main__":
    main()
