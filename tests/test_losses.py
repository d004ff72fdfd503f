"""pgax.core.losses: rlax golden values, the sign convention, and stop-gradients."""

import distrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pgax.core import distributions, losses
from pgax.errors import ConfigError

# Golden inputs and outputs published in rlax/_src/policy_gradients_test.py.
LOGITS = np.array([[1.0, 1.0, 1.0], [2.0, 0.0, 0.0], [-1.0, -2.0, -3.0]])
BATCH_LOGITS = np.stack([LOGITS, LOGITS + 1.0])
WEIGHTS = np.stack([np.array([-2.0, 2.0, 0.0]), np.array([-3.0, 1.0, -1.0])])
ADVANTAGES = np.stack([np.array([0.3, 0.2, 0.1]), -np.array([0.3, 0.2, 0.1])])


def _log_prob(logits, actions):
    return distributions.softmax_policy(logits).log_prob(actions)


def test_policy_gradient_loss_golden():
    actions = np.array([[0, 1, 2], [0, 0, 0]])
    actual = jax.vmap(lambda lg, a, adv, w: losses.policy_gradient_loss(_log_prob(lg, a), adv, w))(
        BATCH_LOGITS, actions, ADVANTAGES, WEIGHTS)
    np.testing.assert_allclose(actual, [0.0788835088, 0.327200909], atol=1e-4)


def test_entropy_loss_golden():
    actual = jax.vmap(lambda lg, w: losses.entropy_loss(
        distributions.softmax_policy(lg).entropy(), w))(BATCH_LOGITS, WEIGHTS)
    np.testing.assert_allclose(actual, [0.288693, 1.15422], atol=1e-4)


def test_ppo_clip_loss_golden():
    old_logits = np.array([[1.0, 1.0, 1.0], [2.0, 0.0, 0.0], [-3.0, -2.0, -1.0]])
    actions = np.array([0, 1, 2])
    ratios = jnp.exp(_log_prob(LOGITS, actions) - _log_prob(old_logits, actions))
    actual = [losses.ppo_clip_loss(ratios, adv, 0.2) for adv in ADVANTAGES]
    np.testing.assert_allclose(actual, [-0.17117467, 0.19333333], atol=1e-4)


def test_descending_the_pg_loss_raises_probability_of_advantageous_actions():
    logits = jnp.zeros(4)
    action = jnp.array([2])
    for advantage, direction in ((1.0, 1.0), (-1.0, -1.0)):
        def loss(lg, advantage=advantage):
            return losses.policy_gradient_loss(_log_prob(lg, action), jnp.array([advantage]))

        stepped = logits - 0.5 * jax.grad(loss)(logits)
        change = jax.nn.softmax(stepped)[2] - jax.nn.softmax(logits)[2]
        assert direction * change > 0.05


def test_pg_loss_gradient_is_minus_advantage_times_score():
    theta = jnp.array([0.3, -0.2, 0.5])
    actions = jnp.array([0, 2, 2, 1])
    advantages = jnp.array([1.5, -0.5, 2.0, 0.25])

    def loss(th):
        return losses.policy_gradient_loss(_log_prob(th, actions), advantages)

    probs = jax.nn.softmax(theta)
    scores = jax.nn.one_hot(actions, 3) - probs  # closed-form softmax score, one-hot features
    np.testing.assert_allclose(jax.grad(loss)(theta), -(advantages[:, None] * scores).mean(0),
                               rtol=1e-5)


def test_pg_loss_does_not_differentiate_the_advantage():
    def loss(w):
        advantage = w * jnp.ones(3)  # a critic's output would depend on its parameters like this
        return losses.policy_gradient_loss(jnp.log(jnp.array([0.2, 0.3, 0.5])), advantage)

    assert float(jax.grad(loss)(2.0)) == 0.0


def test_td_loss_semi_gradient_and_residual_gradient():
    """Linear v(s) = wᵀx(s), one-step target R + γ v(S'): the semi-gradient is −δ x(s); the
    residual gradient is −δ (x(s) − γ x(s'))."""
    x, x_next = jnp.array([1.0, 0.0, 2.0]), jnp.array([0.0, 1.0, 1.0])
    w, reward, gamma = jnp.array([0.5, -1.0, 0.25]), 1.0, 0.9

    def loss(w, residual):
        target = reward + gamma * (x_next @ w)
        return losses.td_value_loss(jnp.array([x @ w]), jnp.array([target]),
                                    residual_gradient=residual)

    delta = reward + gamma * (x_next @ w) - x @ w
    np.testing.assert_allclose(jax.grad(loss)(w, False), -delta * x, rtol=1e-6)
    np.testing.assert_allclose(jax.grad(loss)(w, True), -delta * (x - gamma * x_next), rtol=1e-6)
    assert float(loss(w, False)) == pytest.approx(0.5 * float(delta) ** 2)


def test_kl_penalty_zero_at_itself_and_closed_form():
    logits = jnp.array([[0.2, -1.0, 0.5], [1.0, 1.0, -2.0]])
    old = distributions.softmax_policy(logits)
    assert float(losses.kl_penalty(old, distributions.softmax_policy(logits))) == pytest.approx(
        0.0, abs=1e-7)
    grad = jax.grad(lambda lg: losses.kl_penalty(old, distributions.softmax_policy(lg)))(logits)
    np.testing.assert_allclose(grad, np.zeros_like(logits), atol=1e-6)
    new_logits = logits + jnp.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.5]])
    p, q = jax.nn.softmax(logits), jax.nn.softmax(new_logits)
    expected = np.mean(np.sum(p * (np.log(p) - np.log(q)), axis=-1))
    actual = losses.kl_penalty(old, distributions.softmax_policy(new_logits))
    assert float(actual) == pytest.approx(float(expected), rel=1e-5)


def test_kl_penalty_does_not_move_the_old_policy():
    def penalty(old_logits):
        return losses.kl_penalty(distrax.Softmax(old_logits), distrax.Softmax(jnp.zeros(3)))

    np.testing.assert_allclose(jax.grad(penalty)(jnp.array([1.0, 0.0, -1.0])), np.zeros(3))


def test_ppo_clip_gradient_vanishes_outside_the_trust_region():
    def loss(ratio, advantage):
        return losses.ppo_clip_loss(jnp.array([ratio]), jnp.array([advantage]), 0.2)

    assert float(jax.grad(loss)(1.5, 1.0)) == 0.0  # already above 1 + ε with A > 0
    assert float(jax.grad(loss)(0.5, -1.0)) == 0.0  # already below 1 − ε with A < 0
    assert float(jax.grad(loss)(1.1, 1.0)) == pytest.approx(-1.0)
    assert float(jax.grad(loss)(1.5, -1.0)) == pytest.approx(1.0)  # pessimistic side unclipped


def test_loss_shape_and_parameter_errors():
    with pytest.raises(ConfigError, match="advantages"):
        losses.policy_gradient_loss(jnp.zeros(3), jnp.zeros(4))
    with pytest.raises(ConfigError, match="clip_eps"):
        losses.ppo_clip_loss(jnp.ones(3), jnp.ones(3), 0.0)
    with pytest.raises(ConfigError, match="weights"):
        losses.entropy_loss(jnp.ones(3), jnp.ones(2))
