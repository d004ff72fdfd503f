"""Auxiliary predictions on a shared torso: their losses, gradients and effect on learning."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pgax import agents
from pgax.agents import Minibatch, make_agent
from pgax.api import train
from pgax.errors import ConfigError
from pgax.nets.networks import ActionSpec

SPEC = ActionSpec("discrete", num_actions=2)


def _minibatch(agent, state, n=12):
    keys = jax.random.split(jax.random.PRNGKey(5), 4)
    obs = jax.random.normal(keys[0], (n, 4))
    actions = jax.random.randint(keys[1], (n,), 0, 2)
    outputs, values = agent.policy_outputs(state.params, obs)
    return Minibatch(obs, actions, jnp.zeros(n), values, jnp.zeros(n), values, jnp.ones(n),
                     outputs, rewards=jax.random.normal(keys[2], (n,)),
                     next_observations=jax.random.normal(keys[3], (n, 4)))


def test_auxiliary_losses_are_the_stated_squared_errors_and_train_the_shared_torso():
    agent = make_agent(agents.make_config(
        "ppo", shared_torso=True, auxiliary=("reward", "next_observation"),
        auxiliary_coef=0.5, hidden_sizes=(8,)), SPEC, (4,))
    state = agent.init(jax.random.PRNGKey(0), 1)
    minibatch = _minibatch(agent, state)
    total, metrics = agent.loss(state.params, state, minibatch)
    # By hand from the network's parameters: features φ = tanh(W x + b), input [φ, one-hot a].
    p = state.params["params"]
    phi = jnp.tanh(minibatch.observations @ p["actor_torso"]["Dense_0"]["kernel"]
                   + p["actor_torso"]["Dense_0"]["bias"])
    x = jnp.concatenate([phi, jax.nn.one_hot(minibatch.actions, 2)], axis=-1)
    reward = x @ p["reward_head"]["kernel"][:, 0] + p["reward_head"]["bias"][0]
    next_obs = minibatch.observations + (x @ p["next_observation_head"]["kernel"]
                                         + p["next_observation_head"]["bias"])
    reward_loss = 0.5 * np.mean((reward - minibatch.rewards) ** 2)
    next_loss = 0.5 * np.mean((next_obs - minibatch.next_observations) ** 2)
    np.testing.assert_allclose(metrics["auxiliary_reward_loss"], reward_loss, rtol=1e-5)
    np.testing.assert_allclose(metrics["auxiliary_next_observation_loss"], next_loss, rtol=1e-5)
    plain = make_agent(agents.make_config("ppo", shared_torso=True, hidden_sizes=(8,)),
                             SPEC, (4,))
    base, _ = plain.loss(state.params, state, minibatch)
    np.testing.assert_allclose(total, base + 0.5 * (reward_loss + next_loss), rtol=1e-5)
    # The auxiliary losses' gradient reaches the shared torso.
    grads = jax.grad(lambda q: agent.loss(q, state, minibatch)[0]
                     - plain.loss(q, state, minibatch)[0])(state.params)
    assert float(jnp.abs(grads["params"]["actor_torso"]["Dense_0"]["kernel"]).sum()) > 0


def test_auxiliary_heads_do_not_hurt_cartpole_and_their_losses_fall():
    # Over 8 seeds (BENCHMARKS.md) a shared-torso PPO scores 382 without the heads and 395
    # with them; over 32 (2026-12-24, four evaluations each) 348 and 400 at the end, with a
    # quarter of the seeds ending at 150-220 either way, and every seed's best evaluation 182
    # or more with the heads. Here each of 2 seeds must reach 150 at one of four evaluations,
    # which a random policy (≈ 22) never does.
    run = train("ppo", "CartPole-v1", 300_000, seeds=2, progress=False, evals=4,
                eval_episodes=8, shared_torso=True, auxiliary=("reward", "next_observation"))
    per_evaluation = run.eval_returns.mean(axis=-1)  # [evaluations, seeds]
    assert per_evaluation.max(axis=0).min() >= 150, per_evaluation
    for name in ("auxiliary_reward_loss", "auxiliary_next_observation_loss"):
        curve = run.metrics[name].mean(axis=1)
        assert curve[-10:].mean() < 0.2 * curve[:3].mean(), name


@pytest.mark.parametrize("overrides", [
    {"auxiliary": ("value",)},
    {"auxiliary": ("reward", "reward")},
    {"auxiliary": ("reward",), "core": "gru"},
    {"auxiliary": ("next_observation",), "torso": "minatar_cnn"},
    {"auxiliary_coef": -1.0},
])
def test_bad_auxiliary_settings_are_refused(overrides):
    with pytest.raises(ConfigError, match="auxiliary"):
        agents.make_config("ppo", **overrides)
