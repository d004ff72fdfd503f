"""Gradient-free policy search on the same objectives: hill climbing and an evolution strategy.

The lecture's point: J(θ) can be optimised without its gradient, by perturbing θ and keeping
what scores better — simple, parallel, and sample-hungry. Both learners search the flattened
policy parameters and take a *fitness* that is either a sampled return (`SampledReturn`: the
mean total reward of a few episodes — what a black-box optimiser really sees) or the exact
objective of the tabular model (`ExactObjective`: J from `pgax.mdp`, noise-free).

- Hill climbing, (1+1) with re-evaluation: θ' = θ + σε; keep θ' if F(θ') ≥ F(θ), both
  estimated afresh each iteration so a lucky estimate of θ cannot freeze the search.
- Evolution strategy (Salimans et al. 2017, "Evolution Strategies as a Scalable Alternative
  to RL", Algorithm 1 with antithetic sampling and centred-rank fitness shaping):
  θ ← θ + α/(nσ) Σ_i F̃_i ε_i, ε_i ~ N(0, I), the population being ±ε pairs.
"""

from __future__ import annotations

import dataclasses
from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree

from pgax.errors import ConfigError
from pgax.learners._common import check_count, check_step_size, collect_episode
from pgax.mdp import objective


@dataclasses.dataclass(frozen=True)
class SampledReturn:
    """F(θ) = mean undiscounted return of `episodes` fresh episodes; costs `episodes`."""

    env: object
    policy: object
    episodes: int = 10
    max_steps: int = 1000

    def __post_init__(self):
        check_count("episodes", self.episodes)
        check_count("max_steps", self.max_steps)

    @property
    def episodes_per_evaluation(self) -> int:
        return self.episodes

    def __call__(self, policy_params, env_params, key):
        def one(k):
            episode = collect_episode(self.env, env_params, self.policy, policy_params, k,
                                      self.max_steps)
            return episode.rewards.sum()

        return jnp.mean(jax.vmap(one)(jax.random.split(key, self.episodes)))


@dataclasses.dataclass(frozen=True)
class ExactObjective:
    """F(θ) = J(θ) of the environment's exact model (`kind` as in `pgax.mdp.objective`)."""

    env: object
    policy: object
    kind: str = "start"

    @property
    def episodes_per_evaluation(self) -> int:
        return 0

    def __call__(self, policy_params, env_params, key=None):
        return exact_objective(self.env, self.policy, policy_params, env_params, self.kind)


def exact_objective(env, policy, policy_params, env_params, kind: str = "start"):
    """J(θ) of `policy` acting on `env`'s observations, from its tabular model."""
    policy_matrix = env.observation_policy(
        env_params, lambda theta, obs: policy.distribution(theta, obs).probs
    )(policy_params)
    return objective(env.tabular_mdp(env_params), policy_matrix, kind)


@dataclasses.dataclass(frozen=True)
class HillClimbingConfig:
    noise_std: float = 0.5  # σ of the perturbation

    def __post_init__(self):
        check_step_size("noise_std", self.noise_std)


@dataclasses.dataclass(frozen=True)
class EvolutionStrategyConfig:
    population: int = 10  # n, even: n/2 antithetic pairs
    noise_std: float = 0.5  # σ
    learning_rate: float = 0.5  # α
    fitness_shaping: Literal["centered_ranks", "standardize", "none"] = "centered_ranks"

    def __post_init__(self):
        check_count("population", self.population)
        if self.population % 2:
            raise ConfigError(f"population is {self.population}; it must be even (±ε pairs).")
        check_step_size("noise_std", self.noise_std)
        check_step_size("learning_rate", self.learning_rate)
        if self.fitness_shaping not in ("centered_ranks", "standardize", "none"):
            raise ConfigError(
                f"fitness_shaping is {self.fitness_shaping!r}; it must be 'centered_ranks', "
                "'standardize' or 'none'."
            )


class SearchState(NamedTuple):
    policy_params: object
    key: jax.Array


class SearchMetrics(NamedTuple):
    fitness: jax.Array  # the fitness estimate of the current θ this iteration
    episodes: jax.Array  # episodes consumed so far (sampled fitness), for same-budget comparisons


def centered_ranks(values):
    """Ranks scaled to [−½, ½] (Salimans et al. 2017): invariant to any monotone reshaping of F."""
    ranks = jnp.argsort(jnp.argsort(values)).astype(jnp.float32)
    return ranks / jnp.maximum(values.shape[0] - 1, 1) - 0.5


class _Search:
    """Both searches start from given policy parameters (e.g. the corridor's π(right) = 0.05)."""

    def init(self, key, env_params, policy_params) -> SearchState:
        return SearchState(policy_params, key)


@dataclasses.dataclass(frozen=True)
class HillClimbing(_Search):
    fitness: object
    config: HillClimbingConfig = HillClimbingConfig()

    def run(self, state: SearchState, env_params, num_iterations: int):
        cost = 2 * self.fitness.episodes_per_evaluation

        def iteration(state, i):
            key, noise_key, current_key, candidate_key = jax.random.split(state.key, 4)
            flat, unravel = ravel_pytree(state.policy_params)
            candidate = flat + self.config.noise_std * jax.random.normal(noise_key, flat.shape)
            current_fitness = self.fitness(state.policy_params, env_params, current_key)
            candidate_fitness = self.fitness(unravel(candidate), env_params, candidate_key)
            better = candidate_fitness >= current_fitness
            params = unravel(jnp.where(better, candidate, flat))
            return SearchState(params, key), SearchMetrics(current_fitness, (i + 1) * cost)

        return jax.lax.scan(iteration, state, jnp.arange(num_iterations))


@dataclasses.dataclass(frozen=True)
class EvolutionStrategy(_Search):
    fitness: object
    config: EvolutionStrategyConfig = EvolutionStrategyConfig()

    def run(self, state: SearchState, env_params, num_iterations: int):
        config = self.config
        cost = config.population * self.fitness.episodes_per_evaluation

        def iteration(state, i):
            key, noise_key, eval_key = jax.random.split(state.key, 3)
            flat, unravel = ravel_pytree(state.policy_params)
            half = jax.random.normal(noise_key, (config.population // 2, flat.shape[0]))
            noise = jnp.concatenate([half, -half])
            candidates = flat + config.noise_std * noise
            fitness = jax.vmap(lambda c, k: self.fitness(unravel(c), env_params, k))(
                candidates, jax.random.split(eval_key, config.population)
            )
            if config.fitness_shaping == "centered_ranks":
                shaped = centered_ranks(fitness)
            elif config.fitness_shaping == "standardize":
                shaped = (fitness - fitness.mean()) / (fitness.std() + 1e-8)
            else:
                shaped = fitness
            step = config.learning_rate / (config.population * config.noise_std) * shaped @ noise
            return (SearchState(unravel(flat + step), key),
                    SearchMetrics(fitness.mean(), (i + 1) * cost))

        return jax.lax.scan(iteration, state, jnp.arange(num_iterations))
