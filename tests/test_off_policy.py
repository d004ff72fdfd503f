"""pgax.core.off_policy: V-trace golden values, on-policy reductions, and an exact expectation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import rlax

from pgax import mdp
from pgax.core import off_policy, returns
from pgax.errors import ConfigError


def _log_softmax_at(logits, actions):
    return np.take_along_axis(jax.nn.log_softmax(logits), actions[..., None], -1)[..., 0]


def test_vtrace_golden():
    # Inputs and outputs published in rlax/_src/vtrace_test.py (batch-major there).
    behaviour_logits = np.array([[[8.9, 0.7], [5.0, 1.0], [0.6, 0.1], [-0.9, -0.1]],
                                 [[0.3, -5.0], [1.0, -8.0], [0.3, 1.7], [4.7, 3.3]]])
    target_logits = np.array([[[0.4, 0.5], [9.2, 8.8], [0.7, 4.4], [7.9, 1.4]],
                              [[1.0, 0.9], [1.0, -1.0], [-4.3, 8.7], [0.8, 0.3]]])
    actions = np.array([[0, 1, 0, 0], [1, 0, 0, 1]])
    ratios = off_policy.importance_ratios(_log_softmax_at(target_logits, actions),
                                          _log_softmax_at(behaviour_logits, actions))
    rewards = np.array([[-1.3, -1.3, 2.3, 42.0], [1.3, 5.3, -3.3, -5.0]])
    discounts = np.array([[0.0, 0.89, 0.85, 0.99], [0.88, 1.0, 0.83, 0.95]])
    values = np.array([[2.1, 1.1, -3.1, 0.0], [3.1, 0.1, -1.1, 7.4]])
    bootstrap = np.array([8.4, -1.2])
    next_values = np.concatenate([values[:, 1:], bootstrap[:, None]], axis=1)
    out = off_policy.vtrace(rewards.T, discounts.T, values.T, next_values.T, ratios.T,
                            clip_rho=1.0)  # rlax applies its default ρ̄_pg = 1 here
    expected_errors = np.array([[-1.6155143, -3.4973226, 1.8670533, 5.0316002e1],
                                [1.4662437, 3.6116405, -8.3327293e-5, -1.3540000e1]])
    expected_pg = np.array([[-1.6155143, -3.4973226, 1.8670534, 5.0316002e1],
                            [1.4662433, 3.6116405, -8.3369283e-05, -1.3540000e1]])
    np.testing.assert_allclose(out.errors, expected_errors.T, rtol=1e-3)
    np.testing.assert_allclose(out.pg_advantages, expected_pg.T, rtol=1e-3)
    np.testing.assert_allclose(out.targets, out.errors + values.T, rtol=1e-6)


@pytest.mark.parametrize("lam", [1.0, 0.6])
def test_vtrace_matches_rlax_oracle(lam):
    rng = np.random.default_rng(7)
    shape = (10, 4)
    rewards = rng.normal(size=shape).astype(np.float32)
    discounts = (0.9 * (rng.uniform(size=shape) > 0.2)).astype(np.float32)
    values = rng.normal(size=(11, 4)).astype(np.float32)
    ratios = np.exp(rng.normal(scale=0.7, size=shape)).astype(np.float32)
    ours = off_policy.vtrace(rewards, discounts, values[:-1], values[1:], ratios, lam,
                             clip_rho=1.0, clip_pg_rho=1.0)
    oracle = jax.vmap(
        lambda v, vn, r, d, rho: rlax.vtrace_td_error_and_advantage(v, vn, r, d, rho, lam),
        in_axes=1, out_axes=1,
    )(values[:-1], values[1:], rewards, discounts, ratios)
    np.testing.assert_allclose(ours.errors, oracle.errors, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(ours.pg_advantages, oracle.pg_advantage, rtol=1e-5, atol=1e-5)


def test_on_policy_vtrace_is_the_n_step_return_and_the_lambda_return():
    rng = np.random.default_rng(3)
    rewards = rng.normal(size=(9,))
    discounts = 0.9 * (rng.uniform(size=9) > 0.2)
    values = rng.normal(size=10)
    ones = np.ones(9)
    # On-policy, c̄ ≥ 1, λ = 1: the n-step return to the end of the data (Espeholt et al. 2018).
    out = off_policy.vtrace(rewards, discounts, values[:-1], values[1:], ones, clip_c=2.0)
    np.testing.assert_allclose(out.targets,
                               returns.discounted_returns(rewards, discounts, values[1:]),
                               rtol=1e-5)
    # With c_i = λ min(c̄, ρ_i) it is TD(λ): the λ-return (Remark 1).
    out = off_policy.vtrace(rewards, discounts, values[:-1], values[1:], ones, lambda_=0.7)
    np.testing.assert_allclose(out.targets,
                               returns.lambda_returns(rewards, discounts, values[1:], 0.7),
                               rtol=1e-5)


def test_on_policy_importance_sampled_return_is_the_n_step_return():
    rng = np.random.default_rng(4)
    rewards, discounts = rng.normal(size=(8, 2)), 0.9 * np.ones((8, 2))
    values = rng.normal(size=(9, 2))
    truncated = np.zeros((8, 2))
    truncated[3, 0] = 1.0
    for n in (1, 3, 8):
        expected = returns.n_step_returns(rewards, discounts, values[1:], n, truncated)
        plain = off_policy.importance_sampled_n_step_returns(
            rewards, discounts, values[1:], np.ones((8, 2)), n, truncated)
        control = off_policy.importance_sampled_n_step_returns(
            rewards, discounts, values[1:], np.ones((8, 2)), n, truncated, values=values[:-1])
        np.testing.assert_allclose(plain, expected, rtol=1e-5)
        np.testing.assert_allclose(control, expected, rtol=1e-5)


def test_importance_sampled_return_is_unbiased_for_the_target_policy(x64):
    """E_μ[G^{ρ,n}_0] equals the exact on-policy n-step return of π, computed from the model:
    Σ_{k<n} γ^k μ₀ᵀP_π^k r_π + γ^n μ₀ᵀP_π^n v, for an arbitrary bootstrap v."""
    m = mdp.random_mdp(11, 4, 3, discount=0.9)
    rng = np.random.default_rng(0)
    target = np.asarray(jax.nn.softmax(rng.normal(size=(4, 3))))
    behaviour = np.asarray(jax.nn.softmax(0.3 * rng.normal(size=(4, 3))))
    bootstrap = rng.normal(size=4)
    n, num = 3, 40_000
    p_pi = np.einsum("sa,sat->st", target, m.transitions)
    r_pi = (target * m.rewards).sum(-1)
    exact, occupancy = 0.0, m.initial
    for k in range(n):
        exact += m.discount**k * occupancy @ r_pi
        occupancy = occupancy @ p_pi
    exact += m.discount**n * occupancy @ bootstrap

    episodes = mdp.sample_episodes(m, behaviour, jax.random.PRNGKey(0), num, n + 1)
    states, actions = np.asarray(episodes.states).T, np.asarray(episodes.actions).T
    ratios = target[states[:n], actions[:n]] / behaviour[states[:n], actions[:n]]
    rewards = np.asarray(episodes.rewards).T[:n]
    discounts = np.full((n, num), m.discount)
    next_values = bootstrap[states[1:n + 1]]
    samples = {
        "plain": off_policy.importance_sampled_n_step_returns(
            rewards, discounts, next_values, ratios, n)[0],
        "control_variate": off_policy.importance_sampled_n_step_returns(
            rewards, discounts, next_values, ratios, n, values=bootstrap[states[:n]])[0],
    }
    for name, g in samples.items():
        g = np.asarray(g)
        standard_error = g.std() / np.sqrt(num)
        assert abs(g.mean() - exact) < 4 * standard_error, name
    # Ignoring the correction is measurably biased on the same data.
    naive = np.asarray(returns.n_step_returns(rewards, discounts, next_values, n)[0])
    assert abs(naive.mean() - exact) > 10 * naive.std() / np.sqrt(num)


def test_bad_thresholds_raise():
    z = np.zeros(3)
    with pytest.raises(ConfigError, match="clip_rho"):
        off_policy.vtrace(z, z, z, z, np.ones(3), clip_rho=0.0)
    with pytest.raises(ConfigError, match="ratios"):
        off_policy.vtrace(z, z, z, z, np.ones(4))
    with pytest.raises(ConfigError, match="n is"):
        off_policy.importance_sampled_n_step_returns(z, z, z, np.ones(3), -1)


def test_vtrace_targets_carry_no_gradient():
    def total_target(values):
        out = off_policy.vtrace(jnp.ones(4), 0.9 * jnp.ones(4), values[:-1], values[1:],
                                jnp.ones(4))
        return out.targets.sum()

    np.testing.assert_allclose(jax.grad(total_target)(jnp.arange(5.0)), np.zeros(5))


@pytest.mark.parametrize("estimator", ["lambda", "n_step", "gae", "is_n_step", "vtrace"])
def test_a_truncation_splits_the_trace_into_independent_episodes(estimator):
    """With a time-limit cut after step 3, every estimator computed on the whole trace equals the
    estimator computed on each episode alone (the first one bootstrapping from next_values[3])."""
    rng = np.random.default_rng(8)
    rewards, values = rng.normal(size=8), rng.normal(size=8)
    next_values = np.append(values[1:], rng.normal())
    next_values[3] = 5.0  # the first episode's true final observation, not values[4]
    discounts, ratios = np.full(8, 0.9), np.exp(rng.normal(scale=0.5, size=8))
    truncated = np.zeros(8)
    truncated[3] = 1.0

    def compute(sl, flags):
        r, v, nv, d, rho = rewards[sl], values[sl], next_values[sl], discounts[sl], ratios[sl]
        f = None if flags is None else flags[sl]
        if estimator == "lambda":
            return returns.lambda_returns(r, d, nv, 0.8, f)
        if estimator == "n_step":
            return returns.n_step_returns(r, d, nv, 3, f)
        if estimator == "gae":
            return returns.gae(r, d, v, nv, 0.8, f)
        if estimator == "is_n_step":
            return off_policy.importance_sampled_n_step_returns(r, d, nv, rho, 3, f)
        out = off_policy.vtrace(r, d, v, nv, rho, 0.8, truncated=f)
        return jnp.concatenate([out.targets, out.pg_advantages])

    whole = compute(slice(0, 8), truncated)
    first, second = compute(slice(0, 4), None), compute(slice(4, 8), None)
    if estimator == "vtrace":
        whole = whole.reshape(2, 8)
        first, second = first.reshape(2, 4), second.reshape(2, 4)
        np.testing.assert_allclose(whole, np.concatenate([first, second], axis=1), rtol=1e-5)
    else:
        np.testing.assert_allclose(whole, np.concatenate([first, second]), rtol=1e-5)
