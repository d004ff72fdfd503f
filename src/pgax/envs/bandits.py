"""One-step problems: the k-armed Gaussian bandit and a contextual bandit with finite contexts."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from gymnax.environments import environment, spaces

from pgax.envs.base import TabularEnvironment, one_hot
from pgax.errors import ConfigError
from pgax.mdp import TabularMDP


@struct.dataclass
class BanditState:
    context: jax.Array
    time: jax.Array


@struct.dataclass
class GaussianBanditParams:
    means: jax.Array  # q*(a), [k]
    reward_std: float = 1.0
    max_steps_in_episode: int = 1


def testbed_params(key, num_arms: int = 10, mean: float = 0.0, std: float = 1.0,
                   reward_std: float = 1.0) -> GaussianBanditParams:
    """The k-armed testbed (Sutton & Barto 2018, §2.3): q*(a) ~ N(mean, std²) per run.

    Fig 2.5 uses mean = 4. `vmap` over keys draws one testbed per run.
    """
    means = mean + std * jax.random.normal(key, (num_arms,))
    return GaussianBanditParams(means=means, reward_std=reward_std)


class _OneStepBandit(TabularEnvironment):
    """Shared parts of the one-pull problems: k arms, and episodes that always terminate."""

    num_arms: int

    @property
    def name(self) -> str:
        return type(self).__name__

    @property
    def num_actions(self) -> int:
        return self.num_arms

    def is_truncated(self, state, params):
        return jnp.bool_(False)  # every episode terminates after its one step


class GaussianBandit(_OneStepBandit):
    """Each episode is one pull: R ~ N(q*(A), σ²), then the episode ends. Observation: [1]."""

    def __init__(self, num_arms: int = 10):
        if num_arms < 1:
            raise ConfigError(f"num_arms is {num_arms}; it must be an integer >= 1.")
        self.num_arms = num_arms

    @property
    def default_params(self) -> GaussianBanditParams:
        return testbed_params(jax.random.PRNGKey(0), self.num_arms, mean=4.0)

    def observation_space(self, params=None):
        return spaces.Box(1.0, 1.0, (1,), jnp.float32)

    def reset_env(self, key, params):
        return jnp.ones(1, jnp.float32), BanditState(context=jnp.int32(0), time=jnp.int32(0))

    def step_env(self, key, state, action, params):
        reward = params.means[action] + params.reward_std * jax.random.normal(key)
        new_state = BanditState(context=state.context, time=state.time + 1)
        return jnp.ones(1, jnp.float32), new_state, reward, jnp.bool_(True), {}

    def tabular_mdp(self, params=None) -> TabularMDP:
        params = self.default_params if params is None else params
        k = self.num_arms
        transitions = np.zeros((2, k, 2))
        transitions[0, :, 1] = 1.0
        rewards = np.zeros((2, k))
        rewards[0] = np.asarray(params.means)
        return TabularMDP(transitions, rewards, 1.0, np.array([1.0, 0.0]))

    def state_index(self, state, params=None):
        return jnp.int32(0)

    def observations(self, params=None):
        return jnp.ones((2, 1), jnp.float32)


@struct.dataclass
class ContextualBanditParams:
    means: jax.Array  # q*(c, a), [C, k]
    context_probs: jax.Array  # Pr(context = c), [C]
    reward_std: float = 1.0
    max_steps_in_episode: int = 1


class ContextualBandit(_OneStepBandit):
    """Observe a context c ~ Pr(c) as a one-hot, pull an arm, get R ~ N(q*(c, A), σ²), end.

    The lecture's "bandit with different observations": the best arm depends on the context.
    """

    def __init__(self, num_contexts: int = 3, num_arms: int = 4):
        if num_contexts < 1 or num_arms < 1:
            raise ConfigError("num_contexts and num_arms must be integers >= 1.")
        self.num_contexts, self.num_arms = num_contexts, num_arms

    @property
    def default_params(self) -> ContextualBanditParams:
        means = jax.random.normal(jax.random.PRNGKey(1), (self.num_contexts, self.num_arms))
        probs = jnp.full(self.num_contexts, 1.0 / self.num_contexts)
        return ContextualBanditParams(means=means, context_probs=probs)

    def observation_space(self, params=None):
        return spaces.Box(0.0, 1.0, (self.num_contexts,), jnp.float32)

    def reset_env(self, key, params):
        context = jax.random.categorical(key, jnp.log(params.context_probs))
        state = BanditState(context=context, time=jnp.int32(0))
        return one_hot(context, self.num_contexts), state

    def step_env(self, key, state, action, params):
        reward = params.means[state.context, action] + params.reward_std * jax.random.normal(key)
        new_state = BanditState(context=state.context, time=state.time + 1)
        return one_hot(state.context, self.num_contexts), new_state, reward, jnp.bool_(True), {}

    def tabular_mdp(self, params=None) -> TabularMDP:
        params = self.default_params if params is None else params
        c, k = self.num_contexts, self.num_arms
        transitions = np.zeros((c + 1, k, c + 1))
        transitions[:c, :, c] = 1.0
        rewards = np.zeros((c + 1, k))
        rewards[:c] = np.asarray(params.means)
        initial = np.append(np.asarray(params.context_probs, dtype=np.float64), 0.0)
        return TabularMDP(transitions, rewards, 1.0, initial / initial.sum())

    def state_index(self, state, params=None):
        return state.context

    def observations(self, params=None):
        return jnp.concatenate([jnp.eye(self.num_contexts), jnp.zeros((1, self.num_contexts))])


@struct.dataclass
class ContinuousBanditParams:
    target: float = 2.0  # the best action c
    reward_std: float = 0.5
    max_steps_in_episode: int = 1


class ContinuousBandit(environment.Environment):
    """A one-step problem with one continuous action: R = −(A − c)² + noise.

    Under a Gaussian policy N(μ, σ²), J(μ, σ) = E[R] = −(μ − c)² − σ², maximised by μ = c,
    σ → 0: the smallest test that the Gaussian score function (S&B §13.7) ascends J.
    """

    @property
    def name(self) -> str:
        return "ContinuousBandit"

    @property
    def default_params(self) -> ContinuousBanditParams:
        return ContinuousBanditParams()

    def action_space(self, params=None):
        return spaces.Box(-10.0, 10.0, (1,), jnp.float32)

    def observation_space(self, params=None):
        return spaces.Box(1.0, 1.0, (1,), jnp.float32)

    def reset_env(self, key, params):
        return jnp.ones(1, jnp.float32), BanditState(context=jnp.int32(0), time=jnp.int32(0))

    def step_env(self, key, state, action, params):
        action = jnp.reshape(action, ())
        reward = -((action - params.target) ** 2) + params.reward_std * jax.random.normal(key)
        return (jnp.ones(1, jnp.float32), BanditState(context=state.context, time=state.time + 1),
                reward.astype(jnp.float32), jnp.bool_(True), {})

    def is_truncated(self, state, params):
        return jnp.bool_(False)

    @staticmethod
    def expected_reward(params, mean, std):
        """J(μ, σ) = −(μ − c)² − σ², exactly."""
        return -((mean - params.target) ** 2) - std**2
