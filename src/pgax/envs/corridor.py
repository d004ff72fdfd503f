"""The short corridor with switched actions (Sutton & Barto 2018, Example 13.1)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct
from gymnax.environments import spaces

from pgax.envs.base import TabularEnvironment, one_hot
from pgax.mdp import TabularMDP, short_corridor

RIGHT, LEFT = 0, 1
GOAL = 3


@struct.dataclass
class CorridorState:
    position: jax.Array  # 0, 1, 2 (3 is the goal, never observed: the episode ends)
    time: jax.Array


@struct.dataclass
class CorridorParams:
    max_steps_in_episode: int = 1000


class ShortCorridor(TabularEnvironment):
    """Three cells and a goal; reward −1 per step; in the middle cell the actions are switched.

    By default every cell looks the same (the observation is the constant [1]), as in the book,
    so a memoryless policy picks right with one probability p everywhere; the best is
    p = 2 − √2 with v(s0) ≈ −11.66. `fully_observed=True` emits a one-hot of the cell instead.
    """

    def __init__(self, fully_observed: bool = False):
        self.fully_observed = fully_observed

    @property
    def default_params(self) -> CorridorParams:
        return CorridorParams()

    @property
    def name(self) -> str:
        return "ShortCorridor" + ("-observed" if self.fully_observed else "")

    @property
    def num_actions(self) -> int:
        return 2

    def observation_space(self, params=None):
        size = 3 if self.fully_observed else 1
        return spaces.Box(0.0, 1.0, (size,), jnp.float32)

    def _observe(self, position):
        if self.fully_observed:
            return one_hot(position, 3)
        return jnp.ones(1, jnp.float32)

    def reset_env(self, key, params):
        state = CorridorState(position=jnp.int32(0), time=jnp.int32(0))
        return self._observe(state.position), state

    def step_env(self, key, state, action, params):
        step = jnp.where(action == RIGHT, 1, -1)
        step = jnp.where(state.position == 1, -step, step)  # the switched cell
        position = jnp.clip(state.position + step, 0, GOAL)
        terminated = position == GOAL
        new_state = CorridorState(position=position, time=state.time + 1)
        obs = self._observe(jnp.minimum(position, 2))
        return obs, new_state, jnp.float32(-1.0), terminated, {}

    def tabular_mdp(self, params=None) -> TabularMDP:
        return short_corridor()

    def state_index(self, state, params=None):
        return state.position

    def observations(self, params=None):
        return jnp.stack([self._observe(jnp.int32(min(s, 2))) for s in range(4)])
