"""The classic policy-gradient learners of the lecture, pure and vmappable over runs.

Each learner is a frozen dataclass holding the environment, the parameterisation and a
validated config, with `init(key, env_params, ...) -> state` and
`run(state, env_params, n) -> (state, per-iteration metrics)`; `run` is one `lax.scan`, so
`jax.jit(jax.vmap(learner.run, ...))` trains many independent runs in one compiled program.
"""

from pgax.learners._common import (
    Episode,
    EpisodeMetrics,
    LearnerState,
    collect_episode,
    reward_to_go,
)
from pgax.learners.actor_critic import ActorCritic, ActorCriticConfig
from pgax.learners.bandit import BanditConfig, BanditLearner, BanditState, Pulls
from pgax.learners.gradient_free import (
    EvolutionStrategy,
    EvolutionStrategyConfig,
    ExactObjective,
    GeneticAlgorithm,
    GeneticAlgorithmConfig,
    HillClimbing,
    HillClimbingConfig,
    PopulationState,
    SampledReturn,
    SearchMetrics,
    SearchState,
    centered_ranks,
    exact_objective,
    next_generation,
)
from pgax.learners.reinforce import Reinforce, ReinforceConfig

__all__ = [
    "ActorCritic",
    "ActorCriticConfig",
    "BanditConfig",
    "BanditLearner",
    "BanditState",
    "Episode",
    "EpisodeMetrics",
    "EvolutionStrategy",
    "EvolutionStrategyConfig",
    "ExactObjective",
    "GeneticAlgorithm",
    "GeneticAlgorithmConfig",
    "HillClimbing",
    "HillClimbingConfig",
    "LearnerState",
    "PopulationState",
    "Pulls",
    "Reinforce",
    "ReinforceConfig",
    "SampledReturn",
    "SearchMetrics",
    "SearchState",
    "centered_ranks",
    "collect_episode",
    "exact_objective",
    "next_generation",
    "reward_to_go",
]
