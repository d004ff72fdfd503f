"""Recurrent agent state: GRU/LSTM cores trained on whole sequences, reset at episode starts."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pgax import agents, presets
from pgax.agents import Minibatch, make_agent
from pgax.api import make_runner, train
from pgax.nets.networks import ActionSpec

SPEC = ActionSpec("discrete", num_actions=3)


def _sequence_batch(agent, state, key, steps=7, num_envs=3):
    keys = jax.random.split(key, 5)
    obs = jax.random.normal(keys[0], (steps, num_envs, *agent.observation_shape))
    starts = jax.random.bernoulli(keys[1], 0.3, (steps, num_envs)).at[0].set(True)
    carry = agent.initial_carry(num_envs)
    noise = agent.action_noise(keys[2], (steps, num_envs))

    def act(carry, xs):
        o, s, n = xs
        return agent.act_step(state, carry, o, s, n)

    _, (actions, log_probs, values, outputs) = jax.lax.scan(act, carry, (obs, starts, noise))
    advantages = jax.random.normal(keys[3], (steps, num_envs))
    targets = jax.random.normal(keys[4], (steps, num_envs))
    return Minibatch(obs, actions, log_probs + 0.1, values, advantages, targets,
                     jnp.ones((steps, num_envs)), outputs, starts, carry)


def _one_by_one(agent, params, minibatch):
    """Each episode run alone from a zero state, one observation at a time, in Python."""
    steps, num_envs = minibatch.starts.shape
    outputs = np.zeros((steps, num_envs, *minibatch.policy_outputs.shape[2:]), np.float32)
    values = np.zeros((steps, num_envs), np.float32)
    for b in range(num_envs):
        carry = None
        for t in range(steps):
            if bool(minibatch.starts[t, b]):
                carry = agent.initial_carry(1)  # a new episode: forget everything
            carry, (out, value) = agent.step_outputs(
                params, carry, minibatch.observations[t, b][None], jnp.zeros(1, bool))
            outputs[t, b], values[t, b] = out[0], value[0]
    return jnp.asarray(outputs.reshape(steps * num_envs, -1)), jnp.asarray(values.reshape(-1))


@pytest.mark.parametrize("core", ["gru", "lstm"])
@pytest.mark.parametrize("shared", [False, True])
def test_sequence_loss_equals_running_each_episode_on_its_own(core, shared):
    agent = make_agent(agents.make_config("ppo", core=core, core_size=8,
                                                hidden_sizes=(16,), shared_torso=shared,
                                                num_envs=3, minibatches=1),
                             SPEC, (4,))
    state = agent.init(jax.random.PRNGKey(0), 1)
    minibatch = _sequence_batch(agent, state, jax.random.PRNGKey(1))
    outputs, values = agent.minibatch_outputs(state.params, minibatch)
    alone_outputs, alone_values = _one_by_one(agent, state.params, minibatch)
    np.testing.assert_allclose(outputs, alone_outputs, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(values, alone_values, rtol=1e-5, atol=1e-6)
    loss, _ = agent.loss(state.params, state, minibatch)
    alone_loss, _ = agent.loss_terms(alone_outputs, alone_values, state, minibatch,
                                     state.params)
    np.testing.assert_allclose(loss, alone_loss, rtol=1e-5)
    # Without the resets the same observations give other outputs: the state matters.
    no_resets = minibatch._replace(starts=jnp.zeros_like(minibatch.starts).at[0].set(True))
    assert not np.allclose(agent.minibatch_outputs(state.params, no_resets)[0], outputs,
                           atol=1e-4)


def test_rollouts_carry_the_state_across_their_boundary_and_flag_episode_starts():
    runner, _ = make_runner("ppo", "MemoryChain", core="gru", core_size=8, num_envs=4,
                            rollout_length=7, minibatches=2)
    state = runner.init(jax.random.PRNGKey(0), 2)
    first_state, first, _ = runner.rollout(state)
    _, second, _ = runner.rollout(first_state)
    # The second rollout starts from the carry the first one ended with, not from zeros.
    for a, b in zip(jax.tree.leaves(second.initial_carry), jax.tree.leaves(first_state.carry),
                    strict=True):
        np.testing.assert_array_equal(a, b)
    assert float(jnp.abs(jax.tree.leaves(second.initial_carry)[0]).sum()) > 0
    # S_t starts an episode exactly when the step before it ended one (episodes last 10 steps).
    done = jnp.logical_or(first.terminated, first.truncated)
    np.testing.assert_array_equal(first.starts[1:], done[:-1])
    np.testing.assert_array_equal(first.starts[0], jnp.ones(4, bool))
    np.testing.assert_array_equal(second.starts[0], done[-1])
    times = np.asarray(first.observations[:, :, 0])  # 1 − t/L
    # v(S_{t+1}) from the stored carries is the value the critic gave S_{t+1} when acting on
    # it, wherever the episode went on.
    next_values = runner.agent.network.apply(state.agent.params, first.carries,
                                             first.next_observations,
                                             method=type(runner.agent.network).step_value)
    going_on = ~np.asarray(done[:-1])
    np.testing.assert_allclose(np.asarray(next_values[:-1])[going_on],
                               np.asarray(first.values[1:])[going_on], rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(np.asarray(first.starts), np.isclose(times, 1.0))


def test_a_memoryless_policy_cannot_do_the_memory_chain():
    # Any policy of the current observation alone earns 0 in expectation (envs.memory). The
    # recurrent side is MemoryChain's presets' learning test (test_environment_presets.py:
    # LSTM PPO and GRU A2C, three seeds each at >= 0.9), whose settings this run shares but
    # for its core. core="none" named: MemoryChain's own preset gives PPO an LSTM.
    memoryless = train("ppo", "MemoryChain", 50_000, rollout_length=32, core="none",
                       seeds=2, progress=False, evals=1, num_envs=16)
    assert abs(memoryless.eval_return_mean) <= 0.6  # 32 greedy episodes: SE ≈ 0.18
    assert presets.overrides_for("MemoryChain", "ppo", None, {})["core"] == "lstm"


@pytest.mark.parametrize("sequence_length", [None, 4])
def test_the_update_replays_exactly_what_the_rollout_computed(sequence_length):
    """With one epoch and one minibatch the first gradient step sees π_old itself, so the
    replayed sequences — whole rollouts, or 4-step pieces starting from the stored carries —
    must give ratio 1 everywhere: zero KL and nothing clipped."""
    runner, _ = make_runner("ppo", "MemoryChain", core="lstm", core_size=8, num_envs=4,
                            rollout_length=8, epochs=1, minibatches=1,
                            sequence_length=sequence_length)
    state = runner.init(jax.random.PRNGKey(0), 3)
    for _ in range(2):  # the second rollout starts mid-episode, from a carried state
        state, batch, _ = runner.rollout(state)
    _, metrics = runner.agent.update(state.agent, batch, jax.random.PRNGKey(1))
    assert abs(float(metrics["approx_kl"])) < 1e-6
    assert float(metrics["kl"]) < 1e-6
    assert float(metrics["clip_fraction"]) == 0.0
