"""Score-function policy gradient for bandits and contextual bandits, with baselines.

Each pull: observe O (a constant for a plain bandit, the context otherwise), sample A ~ π_θ(·|O),
receive R, then

    θ ← θ + α (R − b) ∇_θ ln π(A | O, θ)

For a softmax over one preference per arm, ∇ ln π(A) = 1[a = A] − π(a), which is the gradient
bandit algorithm H(A) += α(R − R̄)(1 − π(A)), H(a) −= α(R − R̄)π(a) (Sutton & Barto 2018, §2.8,
eq. 2.12); for a Gaussian policy it is the Gaussian score (§13.7). Baselines b:

- "none": b = 0;
- "average": b = R̄, the running mean of the rewards *including* this one (the book's Fig 2.5),
  or an exponential recency-weighted mean when `baseline_learning_rate` is given;
- "learned": b = v̂(O, w), a context-dependent baseline, w ← w + α_w (R − v̂(O, w)) ∇v̂.

Any baseline that does not depend on A leaves the expected update unchanged (lecture,
"baselines do not bias the gradient") and can reduce its variance.
"""

from __future__ import annotations

import dataclasses
from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp

from pgax.errors import ConfigError
from pgax.learners._common import ascend, check_step_size, sample_action
from pgax.nets.policies import score


@dataclasses.dataclass(frozen=True)
class BanditConfig:
    learning_rate: float = 0.1  # α
    baseline: Literal["none", "average", "learned"] = "average"
    baseline_learning_rate: float | None = None  # α_w ("learned"), or recency weight ("average")

    def __post_init__(self):
        check_step_size("learning_rate", self.learning_rate)
        if self.baseline not in ("none", "average", "learned"):
            raise ConfigError(
                f"baseline is {self.baseline!r}; it must be 'none', 'average' or 'learned'."
            )
        if self.baseline_learning_rate is not None:
            check_step_size("baseline_learning_rate", self.baseline_learning_rate)
        if self.baseline == "learned" and self.baseline_learning_rate is None:
            raise ConfigError("baseline 'learned' needs baseline_learning_rate (α_w > 0).")


class BanditState(NamedTuple):
    policy_params: object
    baseline: object  # R̄ (a scalar) or the value function's parameters
    count: jax.Array  # pulls so far
    key: jax.Array


class Pulls(NamedTuple):
    observations: jax.Array  # [T, ...]
    actions: jax.Array  # [T, ...]
    rewards: jax.Array  # [T]


@dataclasses.dataclass(frozen=True)
class BanditLearner:
    """Gradient bandit (+ contextual and Gaussian variants); pure `init` / `update` / `run`."""

    env: object
    policy: object
    config: BanditConfig = BanditConfig()
    value: object | None = None  # for baseline="learned"

    def __post_init__(self):
        if (self.config.baseline == "learned") != (self.value is not None):
            raise ConfigError(
                "baseline 'learned' needs a value function (value=...), and only it uses one."
            )

    def init(self, key, env_params) -> BanditState:
        policy_key, value_key, obs_key, key = jax.random.split(key, 4)
        obs, _ = self.env.reset(obs_key, env_params)
        if self.config.baseline == "learned":
            baseline = self.value.init(value_key, obs)
        else:
            baseline = jnp.float32(0.0)
        return BanditState(self.policy.init(policy_key, obs), baseline, jnp.int32(0), key)

    def update(self, state: BanditState, observation, action, reward) -> BanditState:
        """One gradient-bandit step from a single pull (O, A, R)."""
        config = self.config
        count = state.count + 1
        baseline = state.baseline
        if config.baseline == "none":
            b = 0.0
        elif config.baseline == "average":
            step = (1.0 / count if config.baseline_learning_rate is None
                    else config.baseline_learning_rate)
            baseline = baseline + step * (reward - baseline)
            b = baseline
        else:
            b, grad_v = jax.value_and_grad(self.value.value)(baseline, observation)
            baseline = ascend(baseline, grad_v, config.baseline_learning_rate * (reward - b))
        theta = ascend(state.policy_params, score(self.policy, state.policy_params, observation,
                                                  action),
                       config.learning_rate * (reward - b))
        return BanditState(theta, baseline, count, state.key)

    def run(self, state: BanditState, env_params, num_pulls: int):
        def pull(state, _):
            key, reset_key, action_key, step_key = jax.random.split(state.key, 4)
            obs, env_state = self.env.reset(reset_key, env_params)
            action = sample_action(self.policy, state.policy_params, obs, action_key)
            # step_env: every pull is its own episode, so step's automatic reset is wasted.
            reward = self.env.step_env(step_key, env_state, action, env_params)[2]
            state = self.update(state._replace(key=key), obs, action, reward)
            return state, Pulls(obs, action, reward)

        return jax.lax.scan(pull, state, length=num_pulls)
