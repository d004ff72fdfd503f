# Hyper-parameters tuned for one environment, applied over its family's preset
# (pgax.presets: classic, mujoco, atari, minatar) and under the user's own flags, so that
# `pgax train ALGO --env ID` with no other flag reaches the return BENCHMARKS.md documents.
# Keys are environment ids as pgax names them (a "gymnasium:" or "envpool:" prefix is
# dropped), then algorithms, then config fields (network fields included).

Pendulum-v1:
  # 3 seeds × 300k steps: −164 / −137 / −158 (the PPO defaults alone: about −580).
  ppo:
    num_envs: 16
    rollout_length: 128
    epochs: 10
    minibatches: 8
    gamma: 0.95
    learning_rate: 1.0e-3
    entropy_coef: 0.0
    normalize_observations: true
    normalize_rewards: true
