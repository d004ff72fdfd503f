"""IMPALA's learner: V-trace, importance-sampled and uncorrected returns on lagging data."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import pgax
from pgax import agents
from pgax.core.off_policy import importance_sampled_n_step_returns, vtrace
from pgax.errors import ConfigError
from pgax.spaces import ActionSpec

SPEC = ActionSpec("discrete", num_actions=3)


def _agent(**overrides):
    return agents.make_agent(agents.make_config("impala", num_envs=2, rollout_length=5,
                                                **overrides), SPEC, (4,))


def _batch(agent, state, key, behaviour_shift=0.0):
    keys = jax.random.split(key, 4)
    obs = jax.random.normal(keys[0], (5, 2, 4))
    outputs, values = agent.policy_outputs(state.params, obs.reshape(-1, 4))
    behaviour = outputs.reshape(5, 2, 3) + behaviour_shift * jnp.arange(3.0)
    actions = jax.random.categorical(keys[1], behaviour)
    log_mu = jax.nn.log_softmax(behaviour)[jnp.arange(5)[:, None], jnp.arange(2)[None],
                                           actions]
    return agents.Batch(obs, actions, log_mu, values.reshape(5, 2),
                        jax.random.normal(keys[2], (5, 2)), jnp.zeros((5, 2), bool),
                        jnp.zeros((5, 2), bool), jax.random.normal(keys[3], (5, 2, 4)),
                        behaviour)


def _ratios_and_values(agent, state, batch):
    """π(A|S)/μ(A|S) under the learner's parameters, and its v(S), [5, 2] each."""
    outputs, values = agent.policy_outputs(state.params, batch.observations.reshape(-1, 4))
    log_pi = jax.nn.log_softmax(outputs.reshape(5, 2, 3))
    log_pi = log_pi[jnp.arange(5)[:, None], jnp.arange(2)[None], batch.actions]
    return jnp.exp(log_pi - batch.log_probs), values.reshape(5, 2)


@pytest.mark.parametrize("correction", ["vtrace", "is", "none"])
def test_the_learners_returns_are_the_formulas_of_its_correction(correction):
    agent = _agent(correction=correction, clip_rho=1.5, clip_c=0.9, vtrace_lambda=0.8)
    state = agent.init(jax.random.PRNGKey(0), 10)
    batch = _batch(agent, state, jax.random.PRNGKey(1), behaviour_shift=0.7)
    advantages, targets, weights = agent.advantages(state, batch)
    ratios, values = _ratios_and_values(agent, state, batch)
    assert float(jnp.max(jnp.abs(ratios - 1))) > 0.05  # the data are off-policy
    next_values = agent.next_values(state, batch)
    discounts = 0.99 * jnp.ones((5, 2))
    if correction == "is":
        g = importance_sampled_n_step_returns(batch.rewards, discounts, next_values, ratios, 5,
                                              values=values)
        want_adv, want_targets = g - values, g
    else:
        used = ratios if correction == "vtrace" else jnp.ones_like(ratios)
        out = vtrace(batch.rewards, discounts, values, next_values, used, 0.8, 1.5, 0.9)
        want_adv, want_targets = out.pg_advantages, out.targets
    np.testing.assert_allclose(advantages, want_adv, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(targets, want_targets, rtol=1e-5, atol=1e-5)
    assert np.all(np.asarray(weights) == 1)


def test_the_behaviour_policy_acts_with_the_parameters_of_k_updates_before():
    agent = _agent(policy_lag=2, learning_rate=0.05)
    state = agent.init(jax.random.PRNGKey(0), 10)
    seen = [state.params]
    for step in range(4):
        batch = _batch(agent, state, jax.random.PRNGKey(10 + step))
        state, metrics = agent.update(state, batch, jax.random.PRNGKey(20 + step))
        seen.append(state.params)
        assert float(metrics["policy_lag"]) == 2
    # After n updates the actor uses θ_{n−2}: θ_2 after 4 updates (θ_0 while n < 2).
    behaviour = agent.acting_params(state)
    for got, want in zip(jax.tree.leaves(behaviour), jax.tree.leaves(seen[2]), strict=True):
        np.testing.assert_array_equal(got, want)
    assert not np.array_equal(jax.tree.leaves(seen[2])[0], jax.tree.leaves(seen[4])[0])
    fresh = _agent(policy_lag=0)
    fresh_state = fresh.init(jax.random.PRNGKey(0), 10)
    assert fresh.acting_params(fresh_state) is fresh_state.params


def test_bad_impala_settings_name_the_field():
    for overrides, field in [({"correction": "retrace"}, "correction"),
                             ({"policy_lag": -1}, "policy_lag"), ({"clip_rho": 0.0}, "clip_rho"),
                             ({"epochs": 2}, "epochs")]:
        with pytest.raises(ConfigError, match=field):
            agents.make_config("impala", **overrides)


@pytest.mark.learning
def test_impala_learns_cartpole_with_lagging_actors():
    run = pgax.train("impala", "CartPole-v1", 200_000, seeds=2, evals=2, progress=False,
                     policy_lag=4)
    assert run.eval_return_mean > 200  # a random policy: about 22


def test_the_policy_gradient_variance_is_that_of_the_environments_own_estimates():
    from jax.flatten_util import ravel_pytree

    from pgax.core.losses import policy_gradient_loss

    agent = _agent(measure_gradient_variance=True)
    state = agent.init(jax.random.PRNGKey(0), 10)
    batch = _batch(agent, state, jax.random.PRNGKey(1), behaviour_shift=0.5)
    got = agent.policy_gradient_variance(state, batch)

    def env_gradient(b):  # environment b's rollout alone, its estimate of the gradient
        alone = jax.tree.map(lambda x: x[:, b:b + 1], batch)
        advantages, _, weights = agent.advantages(state, alone)

        def loss(params):
            outputs, _ = agent.policy_outputs(params, alone.observations.reshape(-1, 4))
            log_pi = jax.nn.log_softmax(outputs)[jnp.arange(5), alone.actions.reshape(-1)]
            return policy_gradient_loss(log_pi, advantages.reshape(-1), weights.reshape(-1))

        return ravel_pytree(jax.grad(loss)(state.params))[0]

    g = jnp.stack([env_gradient(0), env_gradient(1)])
    want = jnp.sum(jnp.var(g, axis=0)) / 2  # = ‖g_0 − g_1‖² / 8 for two estimates
    np.testing.assert_allclose(got, want, rtol=1e-5)
    np.testing.assert_allclose(want, jnp.sum((g[0] - g[1]) ** 2) / 8, rtol=1e-5)
    assert float(got) > 0
    _, metrics = agent.update(state, batch, jax.random.PRNGKey(2))
    np.testing.assert_allclose(metrics["policy_gradient_variance"], got, rtol=1e-5)


def test_a_likelihood_ratio_lambda_cuts_the_trace_where_the_action_is_unlikely():
    # λ_t = λ · min(1, π/μ), per step, against core.vtrace given those λ_t by hand.
    agent = _agent(clip_rho=1.5, clip_c=0.9, vtrace_lambda=0.8,
                   trace_lambda="likelihood_ratio")
    constant = _agent(clip_rho=1.5, clip_c=0.9, vtrace_lambda=0.8)
    state = agent.init(jax.random.PRNGKey(0), 10)
    batch = _batch(agent, state, jax.random.PRNGKey(1), behaviour_shift=0.7)
    advantages, targets, _ = agent.advantages(state, batch)
    ratios, values = _ratios_and_values(agent, state, batch)
    step_lambdas = 0.8 * jnp.minimum(1.0, ratios)
    assert float(step_lambdas.min()) < 0.7 and float(step_lambdas.max()) == pytest.approx(0.8)
    out = vtrace(batch.rewards, 0.99 * jnp.ones((5, 2)), values,
                 agent.next_values(state, batch), ratios, step_lambdas, 1.5, 0.9)
    np.testing.assert_allclose(advantages, out.pg_advantages, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(targets, out.targets, rtol=1e-5, atol=1e-5)
    unchanged, _, _ = constant.advantages(state, batch)
    assert float(jnp.max(jnp.abs(unchanged - advantages))) > 1e-3  # the cut changed them
