"""Rock–paper–scissors as a repeated game: against a fixed mixed strategy, against an
exploiter, and in self-play. The lecture's argument for stochastic policies: every
deterministic policy is exploitable, and the uniform policy (the Nash equilibrium) is not.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from gymnax.environments import spaces

from pgax.envs.base import TabularEnvironment
from pgax.errors import ConfigError
from pgax.mdp import TabularMDP

ROCK, PAPER, SCISSORS = 0, 1, 2
# PAYOFF[a, b]: the row player's reward for playing a against b (+1 win, −1 loss, 0 draw).
PAYOFF = np.array([[0, -1, 1], [1, 0, -1], [-1, 1, 0]], dtype=np.float32)
OPPONENTS = ("fixed", "exploiter", "self_play")


@struct.dataclass
class GameState:
    counts: jax.Array  # how often the agent (row player) has played each move, [3]
    time: jax.Array


@struct.dataclass
class GameParams:
    opponent_policy: jax.Array = struct.field(
        default_factory=lambda: jnp.array([0.5, 0.3, 0.2], jnp.float32)
    )  # the fixed opponent's mixed strategy (rock-heavy, so paper is the best response)
    max_steps_in_episode: int = 1000  # rounds per episode; the exploiter's memory spans one
    discount: float = 0.9  # for tabular_mdp only (a continuing one-state MDP)


def best_response(key, counts):
    """A move that maximises the expected payoff against the empirical frequencies `counts`;
    ties (including the first round, when there is no history) are broken uniformly."""
    expected = jnp.asarray(PAYOFF) @ counts  # payoff of each reply against the agent's mix
    best = expected >= expected.max() - 1e-6
    return jax.random.categorical(key, jnp.where(best, 0.0, -jnp.inf))


class RockPaperScissors(TabularEnvironment):
    """Each step is one round; the observation is the constant [1] (the game has no state the
    agent can see), the reward is the agent's payoff, and an episode is `max_steps` rounds.

    opponent = "fixed": the column player samples `params.opponent_policy`;
    "exploiter": it best-responds to the empirical frequency of the agent's moves so far;
    "self_play": the action is an int array [2], both players' moves, and the reward is the
    first player's payoff (the second receives its negative).
    """

    def __init__(self, opponent: str = "fixed"):
        if opponent not in OPPONENTS:
            raise ConfigError(
                f"opponent is {opponent!r}; it must be one of {', '.join(OPPONENTS)}."
            )
        self.opponent = opponent

    @property
    def name(self) -> str:
        return "RockPaperScissors" + ("" if self.opponent == "fixed" else f"-{self.opponent}")

    @property
    def default_params(self) -> GameParams:
        return GameParams()

    @property
    def num_actions(self) -> int:
        return 3

    def observation_space(self, params=None):
        return spaces.Box(1.0, 1.0, (1,), jnp.float32)

    def reset_env(self, key, params):
        return jnp.ones(1, jnp.float32), GameState(jnp.zeros(3, jnp.float32), jnp.int32(0))

    def step_env(self, key, state, action, params):
        if self.opponent == "self_play":
            action, opponent_action = action[0], action[1]
        elif self.opponent == "fixed":
            opponent_action = jax.random.categorical(key, jnp.log(params.opponent_policy))
        else:
            opponent_action = best_response(key, state.counts)
        reward = jnp.asarray(PAYOFF)[action, opponent_action]
        counts = state.counts + jax.nn.one_hot(action, 3, dtype=jnp.float32)
        new_state = GameState(counts, state.time + 1)
        info = {"opponent_action": opponent_action}
        return jnp.ones(1, jnp.float32), new_state, reward, jnp.bool_(False), info

    def tabular_mdp(self, params=None) -> TabularMDP:
        """Against the fixed opponent: one continuing state, r(a) = Σ_b π_opp(b) PAYOFF[a, b].

        The exploiter remembers the whole history and self-play has two learners, so neither
        has a finite single-agent model.
        """
        if self.opponent != "fixed":
            raise ConfigError(
                f"RockPaperScissors with opponent {self.opponent!r} has no tabular model; only "
                "opponent 'fixed' does."
            )
        params = self.default_params if params is None else params
        rewards = PAYOFF @ np.asarray(params.opponent_policy, dtype=np.float64)
        return TabularMDP(np.ones((1, 3, 1)), rewards[None], float(params.discount), np.ones(1))

    def state_index(self, state, params=None):
        return jnp.int32(0)

    def observations(self, params=None):
        return jnp.ones((1, 1), jnp.float32)
