"""Pieces every classic learner shares: config checks, parameter steps and one episode of play."""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from pgax.errors import ConfigError


def check_step_size(name: str, value) -> None:
    if not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
        raise ConfigError(f"{name} is {value!r}; it must be a finite number > 0.")


def check_discount(name: str, value) -> None:
    if not isinstance(value, int | float) or not 0.0 <= value <= 1.0:
        raise ConfigError(f"{name} is {value!r}; it must be a number in [0, 1].")


def check_count(name: str, value) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value < 1:
        raise ConfigError(f"{name} is {value!r}; it must be an integer >= 1.")


def ascend(params, direction, step_size):
    """θ ← θ + α·d, leaf by leaf (the learners' stochastic gradient *ascent* step)."""
    return jax.tree.map(lambda p, d: p + step_size * d, params, direction)


def sample_action(policy, params, observation, key):
    return policy.distribution(params, observation).sample(seed=key)


class Episode(NamedTuple):
    """One episode padded to `max_steps`; entries at t >= length are zeros."""

    observations: jax.Array  # [T, ...] O_t
    actions: jax.Array  # [T, ...] A_t
    rewards: jax.Array  # [T] R_{t+1}
    length: jax.Array  # int: number of steps taken
    terminated: jax.Array  # bool: reached a terminal state
    final_observation: jax.Array  # O_length, the true last observation (not the reset one)


def collect_episode(env, env_params, policy, policy_params, key, max_steps: int) -> Episode:
    """Run π_θ from a fresh reset until the episode ends or `max_steps` steps have been taken.

    A `lax.while_loop`, so a batch of episodes under `vmap` costs the longest one, not
    `max_steps`. An episode cut by the environment's time limit or by `max_steps` has
    `terminated = False`.
    """
    reset_key, key = jax.random.split(key)
    obs, env_state = env.reset(reset_key, env_params)
    action0 = sample_action(policy, policy_params, obs, reset_key)
    buffers = (
        jnp.zeros((max_steps, *jnp.shape(obs)), jnp.result_type(obs)),
        jnp.zeros((max_steps, *jnp.shape(action0)), jnp.result_type(action0)),
        jnp.zeros(max_steps, jnp.float32),
    )

    def cond(carry):
        t, done = carry[0], carry[1]
        return (t < max_steps) & ~done

    def body(carry):
        t, _, terminated, obs, env_state, key, (observations, actions, rewards), _ = carry
        key, action_key, step_key = jax.random.split(key, 3)
        action = sample_action(policy, policy_params, obs, action_key)
        next_obs, env_state, reward, terminated, truncated, info = env.step(
            step_key, env_state, action, env_params
        )
        buffers = (observations.at[t].set(obs), actions.at[t].set(action),
                   rewards.at[t].set(reward))
        done = terminated | truncated
        return (t + 1, done, terminated, next_obs, env_state, key, buffers,
                info["final_observation"])

    carry = (jnp.int32(0), jnp.bool_(False), jnp.bool_(False), obs, env_state, key, buffers, obs)
    length, _, terminated, _, _, _, (observations, actions, rewards), final = jax.lax.while_loop(
        cond, body, carry
    )
    return Episode(observations, actions, rewards, length, terminated, final)


def reward_to_go(rewards, length, gamma):
    """G_t = Σ_{k=t}^{T−1} γ^{k−t} R_{k+1} for t < T = length (0 beyond), S&B eq. 3.8."""
    padded = jnp.zeros(rewards.shape[0] + 1, jnp.result_type(rewards, jnp.float32))

    def backward(i, returns):
        t = length - 1 - i
        return returns.at[t].set(rewards[t] + gamma * returns[t + 1])

    return jax.lax.fori_loop(0, length, backward, padded)[:-1]


class EpisodeMetrics(NamedTuple):
    returns: jax.Array  # undiscounted Σ_t R_{t+1} of the episode
    lengths: jax.Array
    terminated: jax.Array
