"""Sampling episodes from a TabularMDP, for testing estimators against the exact answers."""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp

from pgax.errors import ConfigError
from pgax.mdp.tabular import TabularMDP, check_policy


class Episodes(NamedTuple):
    """A batch of episodes, padded to `max_steps` ([N, T] arrays; `valid` marks real steps)."""

    states: jax.Array  # int [N, T]: S_t
    actions: jax.Array  # int [N, T]: A_t
    rewards: jax.Array  # float [N, T]: R_{t+1}
    valid: jax.Array  # bool [N, T]: step t happened (the episode had not ended before it)
    ended: jax.Array  # bool [N]: the episode reached a terminal transition within max_steps


def _log(p):
    return jnp.where(p > 0, jnp.log(jnp.where(p > 0, p, 1.0)), -jnp.inf)


@partial(jax.jit, static_argnames=("num_episodes", "max_steps"))
def _sample(mdp, policy, key, num_episodes: int, max_steps: int) -> Episodes:
    transitions = jnp.asarray(mdp.transitions)
    row_sums = transitions.sum(axis=-1)
    terminal = jnp.all(row_sums < 0.5, axis=-1)
    log_policy = _log(jnp.asarray(policy))

    def one_episode(episode_key):
        start_key, steps_key = jax.random.split(episode_key)
        s0 = jax.random.categorical(start_key, _log(jnp.asarray(mdp.initial)))

        def step(carry, step_key):
            s, alive = carry
            action_key, next_key = jax.random.split(step_key)
            a = jax.random.categorical(action_key, log_policy[s])
            row = transitions[s, a]
            continues = row_sums[s, a] > 0.5
            safe_row = jnp.where(continues, row, jnp.ones_like(row))
            s_next = jax.random.categorical(next_key, _log(safe_row))
            ends_now = ~continues | terminal[s_next]
            out = (s, a, jnp.asarray(mdp.rewards)[s, a], alive)
            return (s_next, alive & ~ends_now), out

        (_, alive), (states, actions, rewards, valid) = jax.lax.scan(
            step, (s0, ~terminal[s0]), jax.random.split(steps_key, max_steps)
        )
        return Episodes(states, actions, rewards * valid, valid, ~alive)

    return jax.vmap(one_episode)(jax.random.split(key, num_episodes))


def sample_episodes(
    mdp: TabularMDP, policy, key, num_episodes: int, max_steps: int
) -> Episodes:
    """Run `num_episodes` independent episodes of `policy` from S_0 ~ μ₀, for at most `max_steps`.

    An episode ends on a transition row that sums to 0 or on entering a terminal state.
    """
    check_policy(mdp, policy)
    for name, value in (("num_episodes", num_episodes), ("max_steps", max_steps)):
        if not isinstance(value, int) or value < 1:
            raise ConfigError(f"{name} is {value!r}; it must be an integer >= 1.")
    return _sample(mdp, jnp.asarray(policy), key, num_episodes, max_steps)
