"""State-value parameterisations v̂(s, w) for baselines and critics, same shape as the policies.

    w = value.init(key, example_observation);  v = value.value(w, observation)   # a scalar
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax.numpy as jnp

from pgax.nets.policies import _MLP, _hidden_sizes, _integer_state, _positive_int


@dataclasses.dataclass(frozen=True)
class TabularValue:
    """v̂(s, w) = w[s], with the state index computed from the observation by `state_of`."""

    num_states: int
    state_of: Callable = _integer_state

    def __post_init__(self):
        _positive_int("num_states", self.num_states)

    def init(self, key=None, observation=None):
        return jnp.zeros(self.num_states, jnp.float32)

    def value(self, params, observation):
        return params[self.state_of(observation)]


@dataclasses.dataclass(frozen=True)
class LinearValue:
    """v̂(s, w) = wᵀx(s) (+ b): the short corridor's scalar baseline is x(s) = [1], no bias."""

    use_bias: bool = False

    def init(self, key, observation):
        params = {"weights": jnp.zeros(int(jnp.size(observation)), jnp.float32)}
        if self.use_bias:
            params["bias"] = jnp.zeros((), jnp.float32)
        return params

    def value(self, params, observation):
        v = jnp.ravel(observation).astype(jnp.float32) @ params["weights"]
        return v + params["bias"] if self.use_bias else v


@dataclasses.dataclass(frozen=True)
class MLPValue:
    """v̂(s, w) = MLP(x(s)), tanh hidden layers and one linear output."""

    hidden_sizes: tuple[int, ...] = (32,)

    def __post_init__(self):
        object.__setattr__(self, "hidden_sizes", _hidden_sizes(self.hidden_sizes))

    @property
    def _net(self):
        return _MLP(self.hidden_sizes, 1, output_scale=1.0)

    def init(self, key, observation):
        return self._net.init(key, observation)

    def value(self, params, observation):
        return self._net.apply(params, observation)[0]
