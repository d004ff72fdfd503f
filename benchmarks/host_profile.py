"""Where a host-runner PPO step goes, on HalfCheetah-v5 with SB3's PPO defaults.

    python benchmarks/host_profile.py

Prints µs per environment step of: Gymnasium's own step; pgax's rollout loop with the NumPy
actor on a stand-in environment that returns at once; the whole rollout on the real one; and
the jitted update per rollout of 2048 steps. Best of three each.
"""

import sys
import time
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent / "anchors"))
from pgax_mujoco_ppo import SB3_DEFAULTS

from pgax.agents import make_agent, make_config
from pgax.envs.host import HostStep, action_spec_of, make_host
from pgax.runners.host import HostRunner


class InstantEnv:
    """Returns the same step at once: what is left is pgax's own per-step cost."""

    num_envs, observation_shape, observation_dtype = 1, (17,), np.float32

    def __init__(self):
        zeros = np.zeros((1, 17), np.float32)
        self.result = HostStep(zeros, np.zeros(1, np.float32), np.zeros(1, bool),
                               np.zeros(1, bool), zeros, [])

    def step(self, actions):
        return self.result


def best_of(fn, repeats=3):
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        fn()
        times.append(time.perf_counter() - started)
    return min(times)


def main():
    config = make_config("ppo", **SB3_DEFAULTS)
    envs = make_host("gymnasium:HalfCheetah-v5", 1)
    agent = make_agent(config, action_spec_of(envs.action_space), envs.observation_shape)
    runner = HostRunner(agent, envs)
    state = runner.init(jax.random.PRNGKey(0), 10)
    data, _ = runner.rollout(state)
    jax.block_until_ready(runner.update(state.agent, data, state.key))
    steps = config.rollout_length
    env, action = envs.envs[0], np.zeros(6, np.float32)
    print(f"Gymnasium HalfCheetah-v5 step     {best_of(lambda: [env.step(action) for _ in range(steps)]) / steps * 1e6:6.1f} µs")  # noqa: E501
    real = runner.envs
    runner.envs = InstantEnv()
    print(f"pgax loop + NumPy actor (no env)  {best_of(lambda: runner.rollout(state)) / steps * 1e6:6.1f} µs")  # noqa: E501
    runner.envs = real
    print(f"whole rollout step                {best_of(lambda: runner.rollout(state)) / steps * 1e6:6.1f} µs")  # noqa: E501
    update = best_of(lambda: jax.block_until_ready(runner.update(state.agent, data, state.key)))
    print(f"update, per step                  {update / steps * 1e6:6.1f} µs "
          f"({update * 1e3:.0f} ms per {steps}-step rollout)")


if __name__ == "__main__":
    main()
