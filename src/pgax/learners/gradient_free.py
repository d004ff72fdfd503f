"""Gradient-free policy search on the same objectives: hill climbing, an evolution strategy and
a genetic algorithm.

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
- Genetic algorithm (Holland 1975; the truncation-selection GA of Such et al. 2017, "Deep
  Neuroevolution", with uniform crossover added): a population of parameter vectors; each
  generation scores every member, keeps the `elites` best unchanged, and fills the rest with
  children of two parents drawn from the `parents` best — each gene from either parent with
  probability ½ (with probability `crossover_rate`, else a copy of the first) — mutated by
  σε. The current θ is the best member of the last scoring.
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


@dataclasses.dataclass(frozen=True)
class GeneticAlgorithmConfig:
    population: int = 20  # members per generation
    parents: int = 5  # truncation selection: parents are drawn from the best `parents`
    elites: int = 1  # the best members carried over unchanged
    crossover_rate: float = 0.5  # probability that a child mixes two parents
    mutation_std: float = 0.3  # σ of the Gaussian mutation

    def __post_init__(self):
        check_count("population", self.population)
        check_count("parents", self.parents)
        if not isinstance(self.elites, int) or isinstance(self.elites, bool) or \
                not 0 <= self.elites < self.population:
            raise ConfigError(f"elites is {self.elites!r}; it must be an integer in "
                              f"[0, population) = [0, {self.population}).")
        if self.parents > self.population:
            raise ConfigError(f"parents is {self.parents}; it must be at most population "
                              f"({self.population}).")
        if not isinstance(self.crossover_rate, int | float) or isinstance(
                self.crossover_rate, bool) or not 0.0 <= self.crossover_rate <= 1.0:
            raise ConfigError(f"crossover_rate is {self.crossover_rate!r}; it must be a "
                              "number in [0, 1].")
        check_step_size("mutation_std", self.mutation_std)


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


class PopulationState(NamedTuple):
    """A genetic algorithm's state: the best member of the last scoring as `policy_params`
    (as the other searches' θ), and the whole population, flattened [P, D]."""

    policy_params: object
    population: jax.Array
    key: jax.Array


def next_generation(key, population, fitness, config: GeneticAlgorithmConfig):
    """Elites, then children of truncation-selected parents by uniform crossover and Gaussian
    mutation: [P, D] from the scored [P, D] population."""
    order = jnp.argsort(-fitness)
    elites = population[order[:config.elites]]
    children = config.population - config.elites
    pick_key, mix_key, cross_key, mutate_key = jax.random.split(key, 4)
    parents = population[order[:config.parents]][
        jax.random.randint(pick_key, (2, children), 0, config.parents)]
    genes = jax.random.bernoulli(mix_key, 0.5, parents[0].shape)
    crosses = jax.random.bernoulli(cross_key, config.crossover_rate, (children, 1))
    child = jnp.where(genes & crosses, parents[1], parents[0])
    child = child + config.mutation_std * jax.random.normal(mutate_key, child.shape)
    return jnp.concatenate([elites, child])


@dataclasses.dataclass(frozen=True)
class GeneticAlgorithm:
    fitness: object
    config: GeneticAlgorithmConfig = GeneticAlgorithmConfig()

    def init(self, key, env_params, policy_params) -> PopulationState:
        """The given θ and `population − 1` mutations of it."""
        flat, _ = ravel_pytree(policy_params)
        key, noise_key = jax.random.split(key)
        noise = self.config.mutation_std * jax.random.normal(
            noise_key, (self.config.population - 1, flat.shape[0]))
        return PopulationState(policy_params, jnp.concatenate([flat[None], flat + noise]), key)

    def run(self, state: PopulationState, env_params, num_iterations: int):
        config = self.config
        cost = config.population * self.fitness.episodes_per_evaluation
        _, unravel = ravel_pytree(state.policy_params)

        def generation(state, i):
            key, eval_key, breed_key = jax.random.split(state.key, 3)
            fitness = jax.vmap(lambda c, k: self.fitness(unravel(c), env_params, k))(
                state.population, jax.random.split(eval_key, config.population))
            best = unravel(state.population[jnp.argmax(fitness)])
            population = next_generation(breed_key, state.population, fitness, config)
            return (PopulationState(best, population, key),
                    SearchMetrics(jnp.max(fitness), (i + 1) * cost))

        return jax.lax.scan(generation, state, jnp.arange(num_iterations))
