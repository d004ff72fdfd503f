"""Pieces every classic learner shares: config checks, parameter steps and one episode of play."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from pgax._checks import check_count, check_discount, check_step_size  # noqa: F401
from pgax._lazy import lazy_module

distrax = lazy_module("distrax")


def ascend(params, direction, step_size):
    """θ ← θ + α·d, leaf by leaf (the learners' stochastic gradient *ascent* step)."""
    return jax.tree.map(lambda p, d: p + step_size * d, params, direction)


def sample_action(policy, params, observation, key):
    return policy.distribution(params, observation).sample(seed=key)


def draw_action_noise(distribution, key, num_steps: int):
    """The randomness for `num_steps` actions from `distribution`'s family, in one draw.

    On the CPU a threefry call costs microseconds whatever its size, so the sequential loops
    draw a chunk's noise at once and turn it into actions with `sample_from_noise`:
    a uniform per step for a categorical policy (inverse CDF), a standard normal vector for a
    diagonal Gaussian (a = μ + σε), and a key per step for anything else.
    """
    if isinstance(distribution, distrax.Categorical):
        return jax.random.uniform(key, (num_steps,))
    if isinstance(distribution, distrax.MultivariateNormalDiag):
        return jax.random.normal(key, (num_steps, *distribution.event_shape))
    return jax.random.split(key, num_steps)


def sample_from_noise(distribution, noise):
    """A ~ distribution, exactly, from one step of `draw_action_noise`."""
    if isinstance(distribution, distrax.Categorical):
        cumulative = jnp.cumsum(distribution.probs, axis=-1)[..., :-1]
        return jnp.sum(noise > cumulative, axis=-1).astype(jnp.int32)
    if isinstance(distribution, distrax.MultivariateNormalDiag):
        return distribution.loc + distribution.scale_diag * noise
    return distribution.sample(seed=noise)


class LearnerState(NamedTuple):
    """What an episodic learner carries between episodes."""

    policy_params: object
    value_params: object  # () when there is no baseline / critic
    key: jax.Array


class Episode(NamedTuple):
    """One episode padded to `max_steps`; entries at t >= length are zeros."""

    observations: jax.Array  # [T, ...] O_t
    actions: jax.Array  # [T, ...] A_t
    rewards: jax.Array  # [T] R_{t+1}
    length: jax.Array  # int: number of steps taken
    terminated: jax.Array  # bool: reached a terminal state
    final_observation: jax.Array  # O_length, the true last observation (not the reset one)


def collect_episode(env, env_params, policy, policy_params, key, max_steps: int,
                    chunk: int = 16) -> Episode:
    """Run π_θ from a fresh reset until the episode ends or `max_steps` steps have been taken.

    A `lax.while_loop` over chunks of `chunk` steps (each a `lax.scan`): under `vmap` a batched
    while loop selects its whole carry on every iteration, so stepping one chunk at a time
    copies the episode buffers once per chunk instead of once per step, while a batch of
    episodes still stops with its longest member rather than at `max_steps`. An episode cut by
    the environment's time limit or by `max_steps` has `terminated = False`.
    """
    reset_key, key = jax.random.split(key)
    obs, env_state = env.reset(reset_key, env_params)
    action_shape = jax.eval_shape(
        lambda theta, o, k: sample_action(policy, theta, o, k), policy_params, obs, reset_key)
    num_chunks = -(-max_steps // chunk)
    padded = num_chunks * chunk
    buffers = (
        jnp.zeros((padded, *jnp.shape(obs)), jnp.result_type(obs)),
        jnp.zeros((padded, *action_shape.shape), action_shape.dtype),
        jnp.zeros(padded, jnp.float32),
    )

    def one_step(carry, randomness):
        alive, length, terminated, obs, env_state = carry
        noise, step_key = randomness
        action = sample_from_noise(policy.distribution(policy_params, obs), noise)
        # step_env, not step: the episode stops here, so gymnax's automatic reset is wasted work.
        next_obs, next_state, reward, ends, _ = env.step_env(step_key, env_state, action,
                                                             env_params)
        alive_now = alive & (length < max_steps)
        keep = lambda new, old: jax.tree.map(  # noqa: E731
            lambda n, o: jnp.where(alive_now, n, o), new, old)
        truncated = env.is_truncated(next_state, env_params)
        carry = (alive_now & ~ends & ~truncated, length + alive_now,
                 terminated | (alive_now & ends), keep(next_obs, obs),
                 keep(next_state, env_state))
        record = (obs, action, jnp.where(alive_now, reward, 0.0).astype(jnp.float32))
        return carry, record

    example = policy.distribution(policy_params, obs)

    def cond(carry):
        return (carry[0] < num_chunks) & carry[1][0]

    def body(carry):
        c, inner, (observations, actions, rewards) = carry
        chunk_key = jax.random.fold_in(key, c)
        noise_key, env_key = jax.random.split(chunk_key)
        randomness = (draw_action_noise(example, noise_key, chunk),
                      jax.random.split(env_key, chunk))
        inner, (obs_chunk, action_chunk, reward_chunk) = jax.lax.scan(one_step, inner,
                                                                      randomness)
        start = c * chunk
        buffers = (jax.lax.dynamic_update_slice_in_dim(observations, obs_chunk, start, 0),
                   jax.lax.dynamic_update_slice_in_dim(actions, action_chunk, start, 0),
                   jax.lax.dynamic_update_slice_in_dim(rewards, reward_chunk, start, 0))
        return c + 1, inner, buffers

    inner = (jnp.bool_(True), jnp.int32(0), jnp.bool_(False), obs, env_state)
    _, inner, (observations, actions, rewards) = jax.lax.while_loop(cond, body,
                                                                   (0, inner, buffers))
    _, length, terminated, final_obs, _ = inner
    valid = jnp.arange(padded) < length
    mask = lambda x: jnp.where(valid.reshape(-1, *([1] * (x.ndim - 1))), x, 0)  # noqa: E731
    return Episode(mask(observations)[:max_steps], mask(actions)[:max_steps],
                   rewards[:max_steps], length, terminated, final_obs)


def reward_to_go(rewards, length, gamma):
    """G_t = Σ_{k=t}^{T−1} γ^{k−t} R_{k+1} for t < T = length (0 beyond), S&B eq. 3.8.

    The recursion G_t = R_{t+1} + γ G_{t+1} is linear, so it runs as a parallel prefix
    (`lax.associative_scan`, O(log T) depth): a sequential loop over the padded buffer would
    cost one loop iteration per slot on the CPU, used or not.
    """
    valid = jnp.arange(rewards.shape[0]) < length
    decay = jnp.where(valid, gamma, 0.0).astype(jnp.float32)
    offset = jnp.where(valid, rewards, 0.0).astype(jnp.float32)

    def compose(later, earlier):  # (a, b) maps G_{t+1} to a·G_{t+1} + b
        a_later, b_later = later
        a_earlier, b_earlier = earlier
        return a_earlier * a_later, b_earlier + a_earlier * b_later

    _, returns = jax.lax.associative_scan(compose, (decay, offset), reverse=True)
    return returns


class EpisodeMetrics(NamedTuple):
    returns: jax.Array  # undiscounted Σ_t R_{t+1} of the episode
    lengths: jax.Array
    terminated: jax.Array
