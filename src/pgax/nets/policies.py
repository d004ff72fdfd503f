"""Policy parameterisations shared by every learner: params + a map obs ↦ π(·|obs).

A policy here is a small frozen dataclass with two pure methods,

    params = policy.init(key, example_observation)
    dist = policy.distribution(params, observation)      # a distrax distribution

so a learner never needs to know which parameterisation it is given: it samples from `dist`
and differentiates `dist.log_prob(action)` with respect to `params` (the score ∇θ ln π).

- `TabularSoftmax`: one preference per (state, action); the state is an integer index, or
  computed from the observation by `state_of` (e.g. `binary_index` for wall bits).
- `LinearSoftmax`: h(s, a) = θ_aᵀ x(s), features x(s) = the observation (S&B §13.1).
- `ActionFeatureSoftmax`: h(s, a) = θᵀ x(s, a) with user features x(s, a) (S&B eq. 13.3;
  the short corridor's x(s, right) = [1, 0], x(s, left) = [0, 1]).
- `MLPSoftmax`: h(s, ·) = a small tanh MLP of the observation.
- `GaussianPolicy`: N(μ(s), σ(s)²) for continuous actions, μ linear or an MLP, σ fixed,
  learned state-independent, or learned state-dependent (S&B §13.7, eqs. 13.18–13.20).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Literal, Protocol

import flax.linen as nn
import jax
import jax.numpy as jnp

from pgax._lazy import lazy_module
from pgax.core.distributions import diag_gaussian, softmax_policy
from pgax.errors import ConfigError

distrax = lazy_module("distrax")


class Policy(Protocol):
    def init(self, key, observation): ...

    def distribution(self, params, observation) -> distrax.Distribution: ...


def _positive_int(name: str, value) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value < 1:
        raise ConfigError(f"{name} is {value!r}; it must be an integer >= 1.")


def _hidden_sizes(value) -> tuple[int, ...]:
    sizes = tuple(value)
    for size in sizes:
        _positive_int("hidden_sizes entry", size)
    return sizes


def binary_index(observation):
    """Σ_i 2^i·o_i: the integer code of a 0/1 observation vector (e.g. wall bits)."""
    bits = jnp.asarray(observation).astype(jnp.int32)
    return jnp.sum(bits * (2 ** jnp.arange(bits.shape[-1])), axis=-1)


def argmax_index(observation):
    """The index of a one-hot observation."""
    return jnp.argmax(jnp.asarray(observation), axis=-1)


def _integer_state(observation):
    return jnp.asarray(observation, dtype=jnp.int32).reshape(())


@dataclasses.dataclass(frozen=True)
class TabularSoftmax:
    """π(a|s) = softmax(θ[s])_a with one preference per state–action pair (S&B §13.1)."""

    num_states: int
    num_actions: int
    state_of: Callable = _integer_state
    initial_preferences: float = 0.0

    def __post_init__(self):
        _positive_int("num_states", self.num_states)
        _positive_int("num_actions", self.num_actions)

    def init(self, key, observation=None):
        return jnp.full((self.num_states, self.num_actions), self.initial_preferences, jnp.float32)

    def preferences(self, params, observation):
        return params[self.state_of(observation)]

    def distribution(self, params, observation):
        return softmax_policy(self.preferences(params, observation))


@dataclasses.dataclass(frozen=True)
class LinearSoftmax:
    """h(s, a) = θ_aᵀ x(s) + b_a: linear in the observation's features x(s)."""

    num_actions: int
    use_bias: bool = True

    def __post_init__(self):
        _positive_int("num_actions", self.num_actions)

    def init(self, key, observation):
        num_features = int(jnp.size(observation))
        params = {"weights": jnp.zeros((num_features, self.num_actions), jnp.float32)}
        if self.use_bias:
            params["bias"] = jnp.zeros(self.num_actions, jnp.float32)
        return params

    def preferences(self, params, observation):
        h = jnp.ravel(observation).astype(jnp.float32) @ params["weights"]
        return h + params["bias"] if self.use_bias else h

    def distribution(self, params, observation):
        return softmax_policy(self.preferences(params, observation))


@dataclasses.dataclass(frozen=True)
class ActionFeatureSoftmax:
    """h(s, a) = θᵀ x(s, a) for user features `features(observation) -> [A, d]` (S&B eq. 13.3).

    `initial_theta` sets θ at init (e.g. the short corridor's start at π(right) ≈ 0.05).
    """

    features: Callable
    num_features: int
    initial_theta: tuple[float, ...] | None = None

    def __post_init__(self):
        _positive_int("num_features", self.num_features)
        if self.initial_theta is not None and len(self.initial_theta) != self.num_features:
            raise ConfigError(
                f"initial_theta has {len(self.initial_theta)} entries; it must have "
                f"num_features = {self.num_features}."
            )

    def init(self, key, observation=None):
        if self.initial_theta is None:
            return jnp.zeros(self.num_features, jnp.float32)
        return jnp.asarray(self.initial_theta, jnp.float32)

    def preferences(self, params, observation):
        return self.features(observation) @ params

    def distribution(self, params, observation):
        return softmax_policy(self.preferences(params, observation))


class _MLP(nn.Module):
    hidden_sizes: tuple[int, ...]
    outputs: int
    output_scale: float = 0.01

    @nn.compact
    def __call__(self, x):
        x = jnp.ravel(x).astype(jnp.float32)
        for size in self.hidden_sizes:
            x = jnp.tanh(nn.Dense(size, kernel_init=nn.initializers.orthogonal(2**0.5))(x))
        # A small last layer starts the policy near uniform / μ near 0 (Andrychowicz et al. 2021).
        out = nn.Dense(self.outputs, kernel_init=nn.initializers.orthogonal(self.output_scale))
        return out(x)


@dataclasses.dataclass(frozen=True)
class MLPSoftmax:
    """h(s, ·) = MLP(x(s)): tanh hidden layers, a linear output per action."""

    num_actions: int
    hidden_sizes: tuple[int, ...] = (32,)

    def __post_init__(self):
        _positive_int("num_actions", self.num_actions)
        object.__setattr__(self, "hidden_sizes", _hidden_sizes(self.hidden_sizes))

    @property
    def _net(self):
        return _MLP(self.hidden_sizes, self.num_actions)

    def init(self, key, observation):
        return self._net.init(key, observation)

    def preferences(self, params, observation):
        return self._net.apply(params, observation)

    def distribution(self, params, observation):
        return softmax_policy(self.preferences(params, observation))


@dataclasses.dataclass(frozen=True)
class GaussianPolicy:
    """π(a|s) = N(a; μ(s), diag σ(s)²) over `action_dim` continuous actions.

    mean: "linear" μ = θ_μᵀx(s) (S&B eq. 13.20) or "mlp" (tanh hidden layers).
    std:  "fixed" σ = exp(initial_log_std), no gradient; "state_independent", one learned ln σ
          per action dimension; "state_dependent", ln σ = θ_σᵀx(s) (linear mean) or a second
          output of the MLP — S&B's σ(s, θ) = exp(θ_σᵀx(s)).
    """

    action_dim: int = 1
    mean: Literal["linear", "mlp"] = "linear"
    std: Literal["fixed", "state_independent", "state_dependent"] = "state_independent"
    initial_log_std: float = 0.0
    hidden_sizes: tuple[int, ...] = (32,)

    def __post_init__(self):
        _positive_int("action_dim", self.action_dim)
        if self.mean not in ("linear", "mlp"):
            raise ConfigError(f"mean is {self.mean!r}; it must be 'linear' or 'mlp'.")
        if self.std not in ("fixed", "state_independent", "state_dependent"):
            raise ConfigError(
                f"std is {self.std!r}; it must be 'fixed', 'state_independent' or "
                "'state_dependent'."
            )
        object.__setattr__(self, "hidden_sizes", _hidden_sizes(self.hidden_sizes))

    @property
    def _outputs(self) -> int:
        return self.action_dim * (2 if self.std == "state_dependent" else 1)

    def init(self, key, observation):
        if self.mean == "linear":
            num_features = int(jnp.size(observation))
            params = {"mean": jnp.zeros((num_features, self._outputs), jnp.float32)}
            if self.std == "state_dependent":
                # ln σ(s) = θ_σᵀx(s); start at initial_log_std for a constant feature.
                bias = jnp.concatenate([jnp.zeros(self.action_dim),
                                        jnp.full(self.action_dim, self.initial_log_std)])
                params["bias"] = bias.astype(jnp.float32)
            else:
                params["bias"] = jnp.zeros(self.action_dim, jnp.float32)
        else:
            params = {"mean": _MLP(self.hidden_sizes, self._outputs).init(key, observation)}
            if self.std == "state_dependent":
                params["bias"] = jnp.concatenate([
                    jnp.zeros(self.action_dim), jnp.full(self.action_dim, self.initial_log_std)
                ]).astype(jnp.float32)
        if self.std == "state_independent":
            params["log_std"] = jnp.full(self.action_dim, self.initial_log_std, jnp.float32)
        return params

    def _outputs_of(self, params, observation):
        if self.mean == "linear":
            out = jnp.ravel(observation).astype(jnp.float32) @ params["mean"] + params["bias"]
        else:
            out = _MLP(self.hidden_sizes, self._outputs).apply(params["mean"], observation)
            if "bias" in params:
                out = out + params["bias"]
        return out

    def distribution(self, params, observation):
        out = self._outputs_of(params, observation)
        mean = out[: self.action_dim]
        if self.std == "state_dependent":
            return diag_gaussian(mean, out[self.action_dim:])
        if self.std == "state_independent":
            return diag_gaussian(mean, params["log_std"])
        return diag_gaussian(mean, jnp.full(self.action_dim, self.initial_log_std),
                             learn_std=False)


def log_prob(policy: Policy, params, observation, action):
    """ln π(a|s; θ)."""
    return policy.distribution(params, observation).log_prob(action)


def score(policy: Policy, params, observation, action):
    """∇θ ln π(a|s; θ), a pytree shaped like `params` (the score function, lecture eq. for ∇J)."""
    return jax.grad(lambda theta: log_prob(policy, theta, observation, action))(params)


def action_probabilities(policy: Policy, params, observations):
    """π(·|o) for every row of `observations` [N, ...]; a discrete policy only."""
    return jax.vmap(lambda o: policy.distribution(params, o).probs)(observations)
