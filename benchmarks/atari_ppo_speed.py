"""Seconds per rollout and per update of PPO on an Atari game through the host runner.

    python benchmarks/atari_ppo_speed.py [--env ALE/Pong-v5] [--iterations 3]

The atari preset (8 envs × 128 steps, 4 epochs × 4 minibatches, one Nature CNN under both
heads). The first iteration includes compiling; steps/s is from the last one. Needs
`pip install 'pgax[atari]'`.
"""

import argparse
import time

import jax

import pgax.process

# Before pgax.envs.host, whose import of gymnax starts JAX's backend.
pgax.process.configure()  # XLA flags, PGAX_XLA_CORES, compilation cache (pgax.process)

from pgax import presets  # noqa: E402
from pgax.agents import make_agent, make_config  # noqa: E402
from pgax.envs.host import action_spec_of, make_host  # noqa: E402
from pgax.runners.host import HostRunner  # noqa: E402


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--env", default="ALE/Pong-v5")
    parser.add_argument("--iterations", type=int, default=3)
    args = parser.parse_args()
    config = make_config("ppo", **presets.overrides_for(args.env, "ppo", None, {}))
    envs = make_host(args.env, config.num_envs, seed=0)
    agent = make_agent(config, action_spec_of(envs.action_space, envs.name),
                             envs.observation_shape)
    runner = HostRunner(agent, envs)
    state = runner.init(jax.random.PRNGKey(0), 100)
    for index in range(args.iterations):
        began = time.perf_counter()
        data, _ = runner.rollout(state)
        rolled = time.perf_counter()
        key = jax.random.fold_in(state.key, index)
        runner.compile(state.agent, data, key)
        compiled = time.perf_counter()
        state.agent, _ = runner.update(state.agent, data, key)
        jax.block_until_ready(state.agent.params)
        updated = time.perf_counter()
        steps = config.num_envs * config.rollout_length
        print(f"iteration {index}: rollout {rolled - began:.2f} s, compile "
              f"{compiled - rolled:.2f} s, update {updated - compiled:.2f} s, "
              f"{steps / (updated - compiled + rolled - began):.0f} steps/s", flush=True)
    envs.close()


if __name__ == "__main__":
    main()
