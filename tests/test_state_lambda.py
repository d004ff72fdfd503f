"""State-dependent λ (`state_lambda`): each step's λ_t = λ · λ(S_{t+1}), in GAE and V-trace."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import pgax
from pgax import agents
from pgax.core.off_policy import vtrace
from pgax.core.returns import gae, lambda_returns
from pgax.envs.gridworld import WALLS, follow_aliased_cells
from pgax.errors import ConfigError
from pgax.spaces import ActionSpec

SPEC = ActionSpec("discrete", num_actions=3)
HASHED = "test_state_lambda:hashed_lambda"


def hashed_lambda(observations):
    """A λ in [0, 1] that varies from state to state with no pattern (a hash of S)."""
    return jnp.abs(jnp.sin(observations @ jnp.array([12.9898, 78.233, 37.719, 4.581]))
                   * 43758.5453) % 1.0


def not_a_batch(observations):
    return jnp.ones(())


NOT_CALLABLE = 3


def _agent(algo, **overrides):
    return agents.make_agent(agents.make_config(algo, num_envs=2, rollout_length=5,
                                                **overrides), SPEC, (4,))


def _batch(agent, state, key, terminated_at=None):
    keys = jax.random.split(key, 3)
    # S_{t+1} of step t is S of step t + 1, so the λ-return and GAE(λ) + v agree.
    trajectory = jax.random.normal(keys[0], (6, 2, 4))
    obs = trajectory[:-1]
    outputs, values = agent.policy_outputs(state.params, obs.reshape(-1, 4))
    outputs = outputs.reshape(5, 2, 3)
    actions = jax.random.categorical(keys[1], outputs)
    log_probs = jax.nn.log_softmax(outputs)[jnp.arange(5)[:, None], jnp.arange(2)[None],
                                            actions]
    terminated = jnp.zeros((5, 2), bool)
    if terminated_at is not None:
        terminated = terminated.at[terminated_at].set(True)
    return agents.Batch(obs, actions, log_probs, values.reshape(5, 2),
                        jax.random.normal(keys[2], (5, 2)), terminated,
                        jnp.zeros((5, 2), bool), trajectory[1:], outputs)


@pytest.mark.parametrize("algo", ["a2c", "ppo", "a3c"])
def test_gae_with_a_state_lambda_is_the_lambda_return_of_core_returns(algo):
    agent = _agent(algo, gae_lambda=0.9, state_lambda=HASHED, minibatches=1)
    state = agent.init(jax.random.PRNGKey(0), 10)
    batch = _batch(agent, state, jax.random.PRNGKey(1), terminated_at=(2, 1))
    advantages, targets, _ = agent.advantages(state, batch)

    per_step = 0.9 * hashed_lambda(batch.next_observations.reshape(-1, 4)).reshape(5, 2)
    assert float(per_step.min()) < 0.1 and float(per_step.max()) > 0.5  # really varies
    discounts = 0.99 * (1.0 - batch.terminated.astype(jnp.float32))
    next_values = agent.next_values(state, batch)
    want_targets = lambda_returns(batch.rewards, discounts, next_values, per_step)
    np.testing.assert_allclose(targets, want_targets, rtol=1e-5, atol=1e-5)
    want = gae(batch.rewards, discounts, batch.values, next_values, per_step)
    np.testing.assert_allclose(advantages, want, rtol=1e-5, atol=1e-5)
    constant, _, _ = _agent(algo, gae_lambda=0.9, minibatches=1).advantages(state, batch)
    assert float(jnp.max(jnp.abs(constant - advantages))) > 1e-2


def test_lambda_of_zero_everywhere_is_the_one_step_td_error():
    agent = _agent("a2c", gae_lambda=1.0, state_lambda="test_state_lambda:zero_lambda")
    state = agent.init(jax.random.PRNGKey(0), 10)
    batch = _batch(agent, state, jax.random.PRNGKey(3))
    advantages, _, _ = agent.advantages(state, batch)
    delta = batch.rewards + 0.99 * agent.next_values(state, batch) - batch.values
    np.testing.assert_allclose(advantages, delta, rtol=1e-5, atol=1e-5)


def zero_lambda(observations):
    return jnp.zeros(observations.shape[:1])


def test_vtrace_with_a_state_lambda_and_the_likelihood_ratio_cut():
    agent = agents.make_agent(agents.make_config(
        "impala", num_envs=2, rollout_length=5, clip_rho=1.5, clip_c=0.9, vtrace_lambda=0.8,
        trace_lambda="likelihood_ratio", state_lambda=HASHED), SPEC, (4,))
    state = agent.init(jax.random.PRNGKey(0), 10)
    batch = _batch(agent, state, jax.random.PRNGKey(1))
    shifted = batch.policy_outputs + 0.7 * jnp.arange(3.0)  # μ differs from π
    batch = batch._replace(log_probs=jax.nn.log_softmax(shifted)[
        jnp.arange(5)[:, None], jnp.arange(2)[None], batch.actions])
    advantages, targets, _ = agent.advantages(state, batch)

    outputs, values = agent.policy_outputs(state.params, batch.observations.reshape(-1, 4))
    log_pi = jax.nn.log_softmax(outputs.reshape(5, 2, 3))[
        jnp.arange(5)[:, None], jnp.arange(2)[None], batch.actions]
    ratios = jnp.exp(log_pi - batch.log_probs)
    per_step = (0.8 * hashed_lambda(batch.next_observations.reshape(-1, 4)).reshape(5, 2)
                * jnp.minimum(1.0, ratios))
    out = vtrace(batch.rewards, 0.99 * jnp.ones((5, 2)), values.reshape(5, 2),
                 agent.next_values(state, batch), ratios, per_step, 1.5, 0.9)
    np.testing.assert_allclose(advantages, out.pg_advantages, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(targets, out.targets, rtol=1e-5, atol=1e-5)


def test_follow_aliased_cells_is_one_exactly_in_the_two_aliased_cells():
    assert follow_aliased_cells(jnp.asarray(WALLS)).tolist() == [0.0, 1.0, 0.0, 1.0, 0.0]


@pytest.mark.parametrize("algo, overrides, words", [
    ("a2c", {"state_lambda": "nocolon"}, "'module:function'"),
    ("a2c", {"state_lambda": ":f"}, "'module:function'"),
    ("a2c", {"state_lambda": "no_such_module_xyz:f"}, "cannot be loaded"),
    ("a2c", {"state_lambda": "pgax.envs.gridworld:no_such"}, "cannot be loaded"),
    ("a2c", {"state_lambda": "test_state_lambda:NOT_CALLABLE"}, "not a function"),
    ("reinforce", {"state_lambda": HASHED}, "never bootstrap"),
    ("impala", {"state_lambda": HASHED, "correction": "is"}, "correction='is' has no λ"),
])
def test_a_state_lambda_that_cannot_be_used_is_refused(algo, overrides, words):
    with pytest.raises(ConfigError, match=words.replace("(", r"\(")):
        agents.make_config(algo, **overrides)


def test_a_state_lambda_of_the_wrong_shape_is_refused_when_traced():
    agent = _agent("a2c", state_lambda="test_state_lambda:not_a_batch")
    state = agent.init(jax.random.PRNGKey(0), 10)
    with pytest.raises(ConfigError, match="one λ per observation"):
        agent.advantages(state, _batch(agent, state, jax.random.PRNGKey(1)))


def test_a2c_trains_on_the_aliased_gridworld_with_the_aliased_cells_followed():
    # The uniform policy's expected return is −0.28 (exact, from the tabular MDP).
    run = pgax.train("a2c", "AliasedGridworld", steps=10_000, seeds=2, evals=1,
                     progress=False, greedy_eval=False, gae_lambda=0.0,
                     state_lambda="pgax.envs.gridworld:follow_aliased_cells")
    assert run.config.state_lambda == "pgax.envs.gridworld:follow_aliased_cells"
    assert float(run.eval_returns[-1].mean()) >= 0.8
