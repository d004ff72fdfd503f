"""RLlib's IMPALA on CartPole-v1, configured like pgax's `impala` defaults; prints one JSON line.

    benchmarks/.venvs/rllib/bin/python benchmarks/anchors/rllib_impala.py --actors 2

Run it in the RLlib venv (benchmarks/anchors/setup_venvs.sh rllib) inside a network
namespace with only loopback. Same problem as pgax's side: N env runners (Ray actors) of 8
environments × 64-step fragments, a 512-step train batch, V-trace with ρ̄ = c̄ = 1, lr 6e-4
annealed linearly, entropy 0.01, value coefficient 0.5, gradient norm clipped to 0.5,
64-64 tanh separate policy and value networks, γ 0.99. The learner is local
(num_learners=0), like pgax's.
Steps/s is env steps sampled over training wall time (after build); the time to 475 is the
first training iteration whose mean return of recent training episodes reaches 475 (RLlib
reports no greedy evaluation unless configured, which would slow it further).
"""

from __future__ import annotations

import argparse
import json
import time


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--actors", type=int, default=2)
    parser.add_argument("--steps", type=int, default=1_000_000)
    parser.add_argument("--max-seconds", type=float, default=600.0)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    import os

    import ray
    from ray.rllib.algorithms.impala import IMPALAConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    ray.init(num_cpus=os.cpu_count(), include_dashboard=False, log_to_driver=False,
             configure_logging=False)
    config = (
        IMPALAConfig()
        .environment("CartPole-v1")
        .env_runners(num_env_runners=args.actors, num_envs_per_env_runner=8,
                     rollout_fragment_length=64,
                     num_cpus_per_env_runner=min(1.0, max(os.cpu_count() - 1, 1) / args.actors))
        .learners(num_learners=0)
        .training(lr=[[0, 6e-4], [args.steps, 1e-12]], train_batch_size_per_learner=512,
                  gamma=0.99, vtrace=True,
                  vtrace_clip_rho_threshold=1.0, vtrace_clip_pg_rho_threshold=1.0,
                  entropy_coeff=0.01, vf_loss_coeff=0.5, grad_clip=0.5)
        .rl_module(model_config=DefaultModelConfig(fcnet_hiddens=[64, 64],
                                                   fcnet_activation="tanh",
                                                   vf_share_layers=False))
        .debugging(seed=args.seed)
    )
    built = time.perf_counter()
    algo = config.build_algo()
    build_s = time.perf_counter() - built
    began = time.perf_counter()
    steps, solved_at, curve = 0, None, []
    while steps < args.steps and time.perf_counter() - began < args.max_seconds:
        result = algo.train()
        steps = int(result.get("num_env_steps_sampled_lifetime", 0))
        runners = result.get("env_runners", {})
        mean_return = runners.get("episode_return_mean")
        elapsed = time.perf_counter() - began
        curve.append([steps, elapsed, mean_return])
        if solved_at is None and mean_return is not None and mean_return >= 475:
            solved_at = elapsed
    seconds = time.perf_counter() - began
    algo.stop()
    ray.shutdown()
    print(json.dumps({"library": "rllib", "ray": ray.__version__, "actors": args.actors,
                      "steps": steps, "train_s": seconds, "build_s": build_s,
                      "steps_per_second": steps / seconds, "solved_at_s": solved_at,
                      "final_train_return": curve[-1][2] if curve else None,
                      "curve": curve}))


if __name__ == "__main__":
    main()
