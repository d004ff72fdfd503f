"""bsuite's memory chain (Osband et al. 2020, "Behaviour Suite for RL", ICLR): a task that a
memoryless policy provably cannot do better than chance at.

At t = 0 the agent sees `num_bits` random context bits (as ±1); then nothing of them for
`memory_length − 1` steps; at the last step t = L − 1 it is shown which bit is queried and
must act with that bit's value: reward +1 if right, −1 if wrong, 0 on every earlier step, and
the episode ends. The observation is [1 − t/L, query at the last step else 0, context at t = 0
else 0]. At the last step it does not depend on the context, so any policy of the current
observation alone earns 0 in expectation; a policy with memory of o_0 earns +1.

(gymnax's port of it returns the observation of the state *before* each step, which shows
the context twice and the query one step early; this one follows bsuite's definition.)
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct
from gymnax.environments import environment, spaces


@struct.dataclass
class MemoryState:
    context: jax.Array  # [num_bits] in {0, 1}
    query: jax.Array  # which bit is asked for
    time: jax.Array


@struct.dataclass
class MemoryParams:
    memory_length: int = 10
    max_steps_in_episode: int = 10  # the episode always ends at t = memory_length − 1


class MemoryChain(environment.Environment):
    """Remember bit `query` of a context shown only at the first step; act on it at the last."""

    def __init__(self, num_bits: int = 1, memory_length: int = 10):
        self.num_bits = num_bits
        self.memory_length = memory_length

    @property
    def default_params(self) -> MemoryParams:
        return MemoryParams(self.memory_length, self.memory_length)

    @property
    def name(self) -> str:
        return "MemoryChain"

    @property
    def num_actions(self) -> int:
        return 2

    def action_space(self, params=None):
        return spaces.Discrete(2)

    def observation_space(self, params=None):
        return spaces.Box(-1.0, float(max(self.num_bits, 1)), (self.num_bits + 2,), jnp.float32)

    def get_obs(self, state: MemoryState, params: MemoryParams, key=None):
        last = state.time == params.memory_length - 1
        remaining = 1.0 - state.time / params.memory_length
        query = jnp.where(last, state.query, 0).astype(jnp.float32)
        context = jnp.where(state.time == 0, 2.0 * state.context - 1.0, 0.0)
        return jnp.concatenate([jnp.stack([remaining, query]), context]).astype(jnp.float32)

    def reset_env(self, key, params):
        context_key, query_key = jax.random.split(key)
        state = MemoryState(
            context=jax.random.bernoulli(context_key, 0.5, (self.num_bits,)).astype(jnp.int32),
            query=jax.random.randint(query_key, (), 0, self.num_bits),
            time=jnp.zeros((), jnp.int32),
        )
        return self.get_obs(state, params), state

    def step_env(self, key, state, action, params):
        last = state.time == params.memory_length - 1
        correct = action == state.context[state.query]
        reward = jnp.where(last, jnp.where(correct, 1.0, -1.0), 0.0).astype(jnp.float32)
        state = state.replace(time=state.time + 1)
        return self.get_obs(state, params), state, reward, last, {}

    def is_terminated(self, state, params):
        return state.time >= params.memory_length
