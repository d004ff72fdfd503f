"""The environment interface: gymnax's, plus an exact model where one exists.

pgax environments subclass `gymnax.environments.environment.Environment`, so they have gymnax
1.x semantics: `reset(key, params) -> (obs, state)` and `step(key, state, action, params) ->
(obs, state, reward, terminated, truncated, info)` with automatic reset, where
`info["final_observation"]` is the true last observation of an episode that just ended.
A `TabularEnvironment` also exposes its exact model, so learners can be checked against
`pgax.mdp`.
"""

from __future__ import annotations

import abc

import jax
import jax.numpy as jnp
from gymnax.environments import environment, spaces

from pgax.mdp import TabularMDP


class TabularEnvironment(environment.Environment, abc.ABC):
    """A gymnax environment with an exact finite model.

    Subclasses implement `tabular_mdp(params)`, `state_index(state, params)` (the model's index
    of an environment state) and `observations(params)` (the observation emitted in each model
    state, [S, ...]; aliased states share a row).
    """

    def action_space(self, params=None):
        """Discrete(num_actions): every tabular environment has finitely many actions."""
        return spaces.Discrete(self.num_actions)

    @abc.abstractmethod
    def tabular_mdp(self, params) -> TabularMDP:
        """The exact model of this environment under `params`."""

    @abc.abstractmethod
    def state_index(self, state, params) -> jax.Array:
        """The model's state index of an environment state (int, jittable)."""

    @abc.abstractmethod
    def observations(self, params) -> jax.Array:
        """The observation emitted in each model state, [S, ...]."""

    def observation_policy(self, params, policy_fn):
        """Turn an observation-based policy, obs ↦ π(·|obs), into the model's π[S, A].

        Aliased states get the same row, exactly as the agent acting on observations would.
        """
        observations = self.observations(params)

        def policy(theta):
            return jax.vmap(lambda obs: policy_fn(theta, obs))(observations)

        return policy


def one_hot(index, size: int):
    return jax.nn.one_hot(index, size, dtype=jnp.float32)
