"""The lecture's aliased gridworld (also D. Silver, UCL RL lecture 7).

    c0   c1   c2   c3   c4        top row; c1 and c3 (grey) look the same
    X         $         X         below c0 and c4: −1 and the end; below c2: +1 and the end
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from gymnax.environments import spaces

from pgax.envs.base import TabularEnvironment, one_hot
from pgax.mdp import TabularMDP

NORTH, EAST, SOUTH, WEST = 0, 1, 2, 3
TERMINAL = 5
# Walls around each top-row cell, as [N, E, S, W] bits: the agent's only observation.
WALLS = np.array([[1, 0, 0, 1], [1, 0, 1, 0], [1, 0, 0, 0], [1, 0, 1, 0], [1, 1, 0, 0]],
                 dtype=np.float32)
SOUTH_REWARD = np.array([-1.0, 0.0, 1.0, 0.0, -1.0], dtype=np.float32)  # entering X, wall, $


@struct.dataclass
class GridState:
    cell: jax.Array  # 0..4 in the top row
    time: jax.Array


@struct.dataclass
class GridParams:
    max_steps_in_episode: int = 100
    discount: float = 0.95  # used by tabular_mdp only; the agent picks its own γ


class AliasedGridworld(TabularEnvironment):
    """Start uniformly in the top row; moving into a wall stays put; going south from c0/c4
    gives −1, from c2 gives +1, and ends the episode; every other step gives 0.

    With `fully_observed=False` (the lecture's case) the observation is the wall bits, so c1 and
    c3 are indistinguishable and the best memoryless policy is stochastic there. With
    `fully_observed=True` the observation is a one-hot of the cell.
    """

    def __init__(self, fully_observed: bool = False):
        self.fully_observed = fully_observed

    @property
    def default_params(self) -> GridParams:
        return GridParams()

    @property
    def name(self) -> str:
        return "AliasedGridworld" + ("-observed" if self.fully_observed else "")

    @property
    def num_actions(self) -> int:
        return 4

    def observation_space(self, params=None):
        return spaces.Box(0.0, 1.0, (5 if self.fully_observed else 4,), jnp.float32)

    def _observe(self, cell):
        if self.fully_observed:
            return one_hot(cell, 5)
        return jnp.asarray(WALLS)[cell]

    def reset_env(self, key, params):
        cell = jax.random.randint(key, (), 0, 5)
        state = GridState(cell=cell, time=jnp.int32(0))
        return self._observe(cell), state

    def step_env(self, key, state, action, params):
        moved = state.cell + jnp.where(action == EAST, 1, 0) - jnp.where(action == WEST, 1, 0)
        cell = jnp.clip(moved, 0, 4)
        down_open = (state.cell % 2) == 0  # below c0, c2, c4 there is a terminal cell
        terminated = (action == SOUTH) & down_open
        reward = jnp.where(terminated, jnp.asarray(SOUTH_REWARD)[state.cell], 0.0)
        new_state = GridState(cell=cell, time=state.time + 1)
        return self._observe(cell), new_state, reward.astype(jnp.float32), terminated, {}

    def tabular_mdp(self, params=None) -> TabularMDP:
        params = self.default_params if params is None else params
        transitions = np.zeros((6, 4, 6))
        rewards = np.zeros((6, 4))
        for cell in range(5):
            transitions[cell, NORTH, cell] = 1.0
            transitions[cell, EAST, min(cell + 1, 4)] = 1.0
            transitions[cell, WEST, max(cell - 1, 0)] = 1.0
            if cell % 2 == 0:
                transitions[cell, SOUTH, TERMINAL] = 1.0
                rewards[cell, SOUTH] = SOUTH_REWARD[cell]
            else:
                transitions[cell, SOUTH, cell] = 1.0
        initial = np.append(np.full(5, 0.2), 0.0)
        return TabularMDP(transitions, rewards, float(params.discount), initial)

    def state_index(self, state, params=None):
        return state.cell

    def observations(self, params=None):
        rows = [self._observe(jnp.int32(cell)) for cell in range(5)]
        return jnp.stack([*rows, jnp.zeros_like(rows[0])])


def follow_aliased_cells(observations):
    """λ(S) for `state_lambda` on the wall-bit AliasedGridworld: 1 in the two aliased cells,
    whose shared value estimate is the mean of two different values, and 0 elsewhere, so a
    λ-return bootstraps only from the cells the observation tells apart and follows the
    sampled return through the aliased ones (Sutton & Barto 2018, §12.8).

        pgax train a2c --env AliasedGridworld --gae-lambda 0 \\
            --state-lambda pgax.envs.gridworld:follow_aliased_cells
    """
    aliased = jnp.asarray(WALLS[1])
    return jnp.all(observations == aliased, axis=-1).astype(jnp.float32)
