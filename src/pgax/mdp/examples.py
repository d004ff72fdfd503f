"""MDPs with known answers: the textbook's short corridor and seeded random MDPs."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from pgax.errors import ConfigError
from pgax.mdp.tabular import TabularMDP

RIGHT, LEFT = 0, 1
SHORT_CORRIDOR_FEATURES = np.array([[1.0, 0.0], [0.0, 1.0]])  # x(s, right), x(s, left), all s


def short_corridor() -> TabularMDP:
    """Sutton & Barto (2018) Example 13.1, the short corridor with switched actions.

    States 0, 1, 2 and the terminal G (state 3); start in 0; actions right (0) and left (1);
    reward −1 on every step, γ = 1. In state 1 the actions are switched. s0: right → s1,
    left → s0; s1: right → s0, left → s2; s2: right → G, left → s1.
    """
    transitions = np.zeros((4, 2, 4))
    transitions[0, RIGHT, 1] = transitions[0, LEFT, 0] = 1.0
    transitions[1, RIGHT, 0] = transitions[1, LEFT, 2] = 1.0
    transitions[2, RIGHT, 3] = transitions[2, LEFT, 1] = 1.0
    rewards = np.full((4, 2), -1.0)
    rewards[3] = 0.0
    return TabularMDP(transitions, rewards, 1.0, np.array([1.0, 0.0, 0.0, 0.0]))


def short_corridor_policy(theta):
    """π_θ for the short corridor: softmax of θᵀx(s, a) with x(s, right) = [1, 0],
    x(s, left) = [0, 1] in every state, so all states share one p = π(right) (S&B Ex. 13.1)."""
    probs = jax.nn.softmax(jnp.asarray(SHORT_CORRIDOR_FEATURES) @ theta)
    return jnp.broadcast_to(probs, (4, 2))


def short_corridor_start_value(p):
    """Closed form v_π(s0) = (2p − 4) / (p (1 − p)) with p = π(right) (derived from the
    Bellman equations of Example 13.1). Maximised at p* = 2 − √2 with v* = −(3 + 2√2)·2 ≈ −11.66.
    """
    p = np.asarray(p, dtype=np.float64)
    return (2.0 * p - 4.0) / (p * (1.0 - p))


def random_mdp(
    seed: int,
    num_states: int,
    num_actions: int,
    discount: float = 0.9,
    termination: float = 0.0,
    concentration: float = 1.0,
) -> TabularMDP:
    """A seeded random MDP: Dirichlet(concentration) transitions, N(0, 1) rewards.

    With `termination` > 0 it is episodic: a terminal state is appended (index `num_states`)
    and each (s, a) enters it with a probability drawn from U(termination/2, 3·termination/2).
    """
    if num_states < 1 or num_actions < 1:
        raise ConfigError("num_states and num_actions must be integers >= 1.")
    if not 0.0 <= termination < 2.0 / 3.0:
        raise ConfigError(f"termination is {termination}; it must be in [0, 2/3).")
    rng = np.random.default_rng(seed)
    transitions = rng.dirichlet(np.full(num_states, concentration), (num_states, num_actions))
    rewards = rng.normal(size=(num_states, num_actions))
    initial = rng.dirichlet(np.ones(num_states))
    if termination > 0:
        stop = rng.uniform(termination / 2, 1.5 * termination, (num_states, num_actions, 1))
        transitions = np.concatenate([transitions * (1.0 - stop), stop], axis=-1)
        transitions = np.concatenate([transitions, np.zeros((1, num_actions, num_states + 1))])
        rewards = np.concatenate([rewards, np.zeros((1, num_actions))])
        initial = np.append(initial, 0.0)
    return TabularMDP(transitions, rewards, discount, initial)
