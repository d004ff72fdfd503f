"""pgax.core.returns: rlax golden values, closed forms and truncation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import rlax

from pgax.core import returns
from pgax.errors import ConfigError

# Golden inputs and outputs published in rlax/_src/multistep_test.py (batch-major [B, T] there;
# pgax is time-major, so they are transposed). rlax's v_t is the value of the next state.
R = np.array([[1.0, 0.0, -1.0, 0.0, 1.0], [0.5, 0.8, -0.7, 0.0, 2.1]]).T
DISCOUNT = np.array([[0.5, 0.9, 1.0, 0.5, 0.8], [0.9, 0.5, 0.3, 0.8, 0.7]]).T
V_NEXT = np.array([[3.0, 1.0, 5.0, -5.0, 3.0], [-1.7, 1.2, 2.3, 2.2, 2.7]]).T


def test_lambda_returns_golden():
    expected = np.array([[1.6460547, 0.72281253, 0.7375001, 0.6500001, 3.4],
                         [0.7866317, 0.9913063, 0.1101501, 2.834, 3.99]]).T
    actual = returns.lambda_returns(R, DISCOUNT, V_NEXT, 0.75)
    np.testing.assert_allclose(actual, expected, rtol=1e-5)


def test_discounted_returns_golden_with_scalar_or_per_step_bootstrap():
    expected = np.array([[1.315, 0.63000005, 0.70000005, 1.7, 3.4],
                         [1.33592, 0.9288, 0.2576, 3.192, 3.9899998]]).T
    np.testing.assert_allclose(returns.discounted_returns(R, DISCOUNT, V_NEXT), expected, rtol=1e-5)
    np.testing.assert_allclose(returns.discounted_returns(R, DISCOUNT, V_NEXT[-1]), expected,
                               rtol=1e-5)


@pytest.mark.parametrize(
    ("n", "expected"),
    [
        (3, [[2.8, -3.15, 0.7, 1.7, 3.4], [1.2155, 0.714, 0.2576, 3.192, 3.99]]),
        (5, [[1.315, 0.63, 0.7, 1.7, 3.4], [1.33592, 0.9288, 0.2576, 3.192, 3.99]]),
        (7, [[1.315, 0.63, 0.7, 1.7, 3.4], [1.33592, 0.9288, 0.2576, 3.192, 3.99]]),
    ],
)
def test_n_step_returns_golden(n, expected):
    actual = returns.n_step_returns(R, DISCOUNT, V_NEXT, n)
    np.testing.assert_allclose(actual, np.array(expected).T, rtol=1e-5)


GAE_R = np.array([[0.0, 0.0, 1.0, 0.0, -0.5], [0.0, 0.0, 0.0, 0.0, 1.0]]).T
GAE_V = np.array([[1.0, 4.0, -3.0, -2.0, -1.0, -1.0], [-3.0, -2.0, -1.0, 0.0, 5.0, -1.0]]).T
GAE_DISCOUNT = np.array([[0.99, 0.99, 0.99, 0.99, 0.99], [0.9, 0.9, 0.9, 0.0, 0.9]]).T


@pytest.mark.parametrize(
    ("lam", "expected"),
    [
        (1.0, [[-1.45118, -4.4557, 2.5396, 0.5249, -0.49], [3.0, 2.0, 1.0, 0.0, -4.9]]),
        (0.7, [[-0.676979, -5.248167, 2.4846, 0.6704, -0.49], [2.2899, 1.73, 1.0, 0.0, -4.9]]),
        (0.4, [[0.56731, -6.042, 2.3431, 0.815, -0.49], [1.725, 1.46, 1.0, 0.0, -4.9]]),
    ],
)
def test_gae_golden(lam, expected):
    actual = returns.gae(GAE_R, GAE_DISCOUNT, GAE_V[:-1], GAE_V[1:], lam)
    np.testing.assert_allclose(actual, np.array(expected).T, atol=1e-3)


def _random_rollout(seed, shape=(12, 3)):
    rng = np.random.default_rng(seed)
    rewards = rng.normal(size=shape).astype(np.float32)
    discounts = (0.95 * (rng.uniform(size=shape) > 0.15)).astype(np.float32)
    values = rng.normal(size=(shape[0] + 1, *shape[1:])).astype(np.float32)
    lambdas = rng.uniform(size=shape).astype(np.float32)
    return rewards, discounts, values, lambdas


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_matches_rlax_oracle_with_per_step_lambda(seed):
    rewards, discounts, values, lambdas = _random_rollout(seed)
    ours = returns.lambda_returns(rewards, discounts, values[1:], lambdas)
    oracle = jax.vmap(rlax.lambda_returns, in_axes=1, out_axes=1)(
        rewards, discounts, values[1:], lambdas)
    np.testing.assert_allclose(ours, oracle, rtol=1e-5, atol=1e-5)
    ours_gae = returns.gae(rewards, discounts, values[:-1], values[1:], lambdas)
    oracle_gae = jax.vmap(rlax.truncated_generalized_advantage_estimation, in_axes=(1, 1, 1, 1),
                          out_axes=1)(rewards, discounts, lambdas, values)
    np.testing.assert_allclose(ours_gae, oracle_gae, rtol=1e-5, atol=1e-5)
    for n in (1, 2, 4, 20):
        ours_n = returns.n_step_returns(rewards, discounts, values[1:], n)
        oracle_n = jax.vmap(lambda r, d, v, n=n: rlax.n_step_bootstrapped_returns(r, d, v, n),
                            in_axes=1, out_axes=1)(rewards, discounts, values[1:])
        np.testing.assert_allclose(ours_n, oracle_n, rtol=1e-5, atol=1e-5)


def test_gae_closed_forms():
    rewards, discounts, values, lambdas = _random_rollout(3)
    v, v_next = values[:-1], values[1:]
    # λ = 0: the TD error.
    np.testing.assert_allclose(returns.gae(rewards, discounts, v, v_next, 0.0),
                               returns.td_errors(rewards, discounts, v, v_next), atol=1e-6)
    # λ = 1: the Monte-Carlo return minus the baseline.
    mc = returns.discounted_returns(rewards, discounts, v_next)
    np.testing.assert_allclose(returns.gae(rewards, discounts, v, v_next, 1.0), mc - v, atol=1e-5)
    # A^λ + v = G^λ, for per-step λ too.
    np.testing.assert_allclose(returns.gae(rewards, discounts, v, v_next, lambdas) + v,
                               returns.lambda_returns(rewards, discounts, v_next, lambdas),
                               atol=1e-5)
    # One step: n = 1 is the TD target, n ≥ T is the Monte-Carlo return.
    np.testing.assert_allclose(returns.n_step_returns(rewards, discounts, v_next, 1),
                               rewards + discounts * v_next, atol=1e-6)
    np.testing.assert_allclose(returns.n_step_returns(rewards, discounts, v_next, 50), mc,
                               atol=1e-5)


def test_truncated_step_bootstraps_from_final_observation_and_terminal_does_not():
    # Two episodes in one rollout: a time-limit cut after step 1, a termination after step 3.
    rewards = np.array([1.0, 1.0, 1.0, 1.0, 1.0])
    terminated = np.array([0.0, 0.0, 0.0, 1.0, 0.0])
    truncated = np.array([0.0, 1.0, 0.0, 0.0, 0.0])
    gamma = 0.5
    discounts = gamma * (1.0 - terminated)
    # v of the true next observations; 10 at the truncated step's final observation.
    next_values = np.array([2.0, 10.0, 3.0, 99.0, 4.0])
    expected = np.array([
        1.0 + gamma * (1.0 + gamma * 10.0),  # runs to the cut, then bootstraps on 10
        1.0 + gamma * 10.0,  # truncated: bootstrap on the final observation with full γ
        1.0 + gamma * 1.0,  # next step is terminal: no bootstrap on 99
        1.0,
        1.0 + gamma * 4.0,  # end of data: bootstrap
    ])
    mc = returns.discounted_returns(rewards, discounts, next_values, truncated)
    np.testing.assert_allclose(mc, expected, rtol=1e-6)
    np.testing.assert_allclose(returns.n_step_returns(rewards, discounts, next_values, 4,
                                                      truncated), expected, rtol=1e-6)
    # v(S_t) agrees with next_values[t − 1] except across the cut and the termination.
    values = np.array([0.5, 2.0, 0.5, 3.0, 0.5])
    np.testing.assert_allclose(returns.gae(rewards, discounts, values, next_values, 1.0,
                                           truncated), expected - values, rtol=1e-6)
    # Treating the cut as a termination gives a different, wrong target.
    wrong = returns.discounted_returns(rewards, gamma * (1.0 - terminated - truncated),
                                       next_values)
    assert wrong[1] == pytest.approx(1.0)


@pytest.mark.parametrize("estimator", ["n_step", "lambda", "gae"])
def test_infinite_horizon_critic_under_time_limit(estimator):
    """Stable-Baselines3 test_gae.py::test_infinite_horizon, on pgax's targets: reward 1 every
    step, γ = 0.98, an 8-step time limit. A critic that bootstraps correctly at the cut learns
    V = 1/(1 − γ) = 50; one that treats the cut as termination learns much less."""
    gamma, limit, steps = 0.98, 8, 64

    def learn(truncation_is_termination):
        rewards = jnp.ones(steps)
        truncated = (jnp.arange(steps) % limit == limit - 1).astype(jnp.float32)
        discounts = gamma * (1.0 - truncated) if truncation_is_termination else gamma * jnp.ones(
            steps)
        flags = None if truncation_is_termination else truncated

        def update(value, _):
            v = jnp.full(steps, value)
            if estimator == "n_step":
                target = returns.n_step_returns(rewards, discounts, v, 5, flags)
            elif estimator == "lambda":
                target = returns.lambda_returns(rewards, discounts, v, 0.9, flags)
            else:
                target = v + returns.gae(rewards, discounts, v, v, 0.9, flags)
            return value + 0.1 * jnp.mean(target - value), None

        value, _ = jax.lax.scan(update, 0.0, None, length=3000)
        return float(value)

    assert learn(False) == pytest.approx(1.0 / (1.0 - gamma), rel=1e-2)
    assert learn(True) < 10.0


def test_jit_and_vmap_agree_with_eager():
    rewards, discounts, values, lambdas = _random_rollout(4)
    eager = returns.lambda_returns(rewards, discounts, values[1:], lambdas)
    jitted = jax.jit(returns.lambda_returns)(rewards, discounts, values[1:], lambdas)
    np.testing.assert_allclose(eager, jitted, rtol=1e-6)
    mapped = jax.vmap(returns.lambda_returns, in_axes=1, out_axes=1)(
        rewards, discounts, values[1:], lambdas)
    np.testing.assert_allclose(eager, mapped, rtol=1e-6)
    n_jit = jax.jit(returns.n_step_returns, static_argnames="n")(rewards, discounts, values[1:],
                                                                 n=3)
    np.testing.assert_allclose(n_jit, returns.n_step_returns(rewards, discounts, values[1:], 3),
                               rtol=1e-6)


def test_shape_errors_name_the_field():
    with pytest.raises(ConfigError, match="discounts"):
        returns.lambda_returns(np.zeros(4), np.zeros(5), np.zeros(4))
    with pytest.raises(ConfigError, match="next_values"):
        returns.discounted_returns(np.zeros((4, 2)), np.zeros((4, 2)), np.zeros(3))
    with pytest.raises(ConfigError, match="per-step"):
        returns.discounted_returns(np.zeros(4), np.zeros(4), 0.0, truncated=np.zeros(4))
    with pytest.raises(ConfigError, match="lambda_"):
        returns.lambda_returns(np.zeros(4), np.zeros(4), np.zeros(4), np.zeros(3))
    with pytest.raises(ConfigError, match="n is"):
        returns.n_step_returns(np.zeros(4), np.zeros(4), np.zeros(4), 0)
    with pytest.raises(ConfigError, match="time-major"):
        returns.td_errors(np.float32(1.0), 0.0, 0.0, 0.0)
