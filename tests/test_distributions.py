"""pgax.core.distributions: closed-form scores, KL, entropy, sampling, tanh squashing."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import integrate, stats

from pgax.core import distributions
from pgax.errors import ConfigError


def test_softmax_score_matches_autodiff_for_linear_preferences():
    rng = np.random.default_rng(0)
    features = jnp.asarray(rng.normal(size=(5, 4, 3)))  # 5 states, 4 actions, 3 features
    theta = jnp.asarray(rng.normal(size=3))

    def log_prob(th, s, a):
        return distributions.softmax_policy(features[s] @ th).log_prob(a)

    for s in range(5):
        probs = jax.nn.softmax(features[s] @ theta)
        closed = distributions.softmax_score(features[s], probs)
        for a in range(4):
            np.testing.assert_allclose(jax.grad(log_prob)(theta, s, a), closed[a], rtol=1e-5,
                                       atol=1e-6)


def test_softmax_entropy_kl_and_temperature():
    logits = jnp.array([2.0, 0.5, -1.0])
    policy = distributions.softmax_policy(logits)
    p = np.asarray(jax.nn.softmax(logits))
    assert float(policy.entropy()) == pytest.approx(float(-(p * np.log(p)).sum()), rel=1e-6)
    assert float(distributions.kl_divergence(policy, policy)) == pytest.approx(0.0, abs=1e-7)
    other = distributions.softmax_policy(jnp.zeros(3))
    assert float(distributions.kl_divergence(policy, other)) == pytest.approx(
        float((p * np.log(3 * p)).sum()), rel=1e-5)
    hot = distributions.softmax_policy(logits, temperature=0.5)
    np.testing.assert_allclose(hot.probs, jax.nn.softmax(2 * logits), rtol=1e-6)
    with pytest.raises(ConfigError, match="temperature"):
        distributions.softmax_policy(logits, temperature=0.0)


def test_softmax_samples_follow_the_probabilities():
    logits = jnp.array([1.0, 0.0, -0.5, 0.3])
    samples = distributions.softmax_policy(logits).sample(seed=jax.random.PRNGKey(0),
                                                          sample_shape=20_000)
    counts = np.bincount(np.asarray(samples), minlength=4)
    expected = 20_000 * np.asarray(jax.nn.softmax(logits))
    chi2 = ((counts - expected) ** 2 / expected).sum()
    assert chi2 < stats.chi2.ppf(0.999, df=3)


def test_gaussian_scores_match_autodiff_linear_mean_and_log_std():
    """S&B eqs. 13.19–13.20: μ = θ_μᵀx, σ = exp(θ_σᵀx); ∇_μ = (a − μ)/σ² x,
    ∇_σ = ((a − μ)²/σ² − 1) x."""
    x = jnp.array([0.5, -1.0, 2.0])
    theta_mu, theta_sigma = jnp.array([0.1, 0.4, -0.3]), jnp.array([0.2, 0.1, -0.15])
    action = jnp.array([0.7])

    def log_prob(tm, ts):
        return distributions.diag_gaussian(jnp.array([tm @ x]), jnp.array([ts @ x])).log_prob(
            action)

    grad_mu, grad_sigma = jax.grad(log_prob, argnums=(0, 1))(theta_mu, theta_sigma)
    mu, sigma = theta_mu @ x, jnp.exp(theta_sigma @ x)
    score_mu, score_log_std = distributions.gaussian_score(action, mu, sigma)
    np.testing.assert_allclose(grad_mu, (action[0] - mu) / sigma**2 * x, rtol=1e-5)
    np.testing.assert_allclose(grad_sigma, ((action[0] - mu) ** 2 / sigma**2 - 1) * x, rtol=1e-5)
    np.testing.assert_allclose(score_mu[0] * x, grad_mu, rtol=1e-5)
    np.testing.assert_allclose(score_log_std[0] * x, grad_sigma, rtol=1e-5)


def test_gaussian_std_fixed_state_independent_and_state_dependent():
    mean = jnp.zeros((4, 2))
    action = jnp.ones((4, 2))

    def total_log_prob(log_std, learn):
        return distributions.diag_gaussian(mean, log_std, learn_std=learn).log_prob(action).sum()

    shared = jnp.array([0.0, -0.5])  # state-independent: one vector for the whole batch
    assert distributions.diag_gaussian(mean, shared).scale_diag.shape == (4, 2)
    assert jax.grad(total_log_prob)(shared, True).shape == (2,)
    per_state = jnp.zeros((4, 2))  # state-dependent: a network output per state
    assert jax.grad(total_log_prob)(per_state, True).shape == (4, 2)
    np.testing.assert_allclose(jax.grad(total_log_prob)(shared, False), np.zeros(2))
    with pytest.raises(ConfigError, match="log_std"):
        distributions.diag_gaussian(mean, jnp.zeros(3))
    p = distributions.diag_gaussian(mean, shared)
    assert float(distributions.kl_divergence(p, p).sum()) == pytest.approx(0.0, abs=1e-6)


def _squashed_log_density(u, mean, std, low, high):
    """ln π(a) for a = c + s·tanh(u), by the change of variables, in float64 numpy."""
    scale = (high - low) / 2
    base = stats.norm.logpdf(u, mean, std).sum(-1)
    return base - np.log(scale * (1.0 - np.tanh(u) ** 2)).sum(-1)


def test_tanh_squashed_log_prob_matches_change_of_variables():
    mean, log_std = jnp.array([0.3, -1.2]), jnp.array([-0.2, 0.4])
    low, high = jnp.array([-2.0, 0.0]), jnp.array([2.0, 1.0])
    policy = distributions.tanh_squashed_gaussian(mean, log_std, low, high)
    actions, log_probs = policy.sample_and_log_prob(seed=jax.random.PRNGKey(1), sample_shape=500)
    actions = np.asarray(actions, dtype=np.float64)
    assert np.all(actions > np.asarray(low)) and np.all(actions < np.asarray(high))
    low64, high64 = np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64)
    centre, scale = (high64 + low64) / 2, (high64 - low64) / 2
    u = np.arctanh(np.clip((actions - centre) / scale, -1 + 1e-12, 1 - 1e-12))
    keep = np.all(np.abs(u) < 4, axis=-1)  # float32 round-trip through tanh is exact enough here
    expected = _squashed_log_density(u, np.asarray(mean), np.exp(np.asarray(log_std)),
                                     np.asarray(low), np.asarray(high))
    np.testing.assert_allclose(np.asarray(log_probs)[keep], expected[keep], rtol=1e-3, atol=1e-3)
    np.testing.assert_allclose(np.asarray(policy.log_prob(actions[keep].astype(np.float32))),
                               expected[keep], rtol=1e-3, atol=1e-3)


def test_tanh_squashed_density_integrates_to_one():
    with jax.enable_x64(True):
        policy = distributions.tanh_squashed_gaussian(jnp.array([0.8]), jnp.array([0.3]), -3.0,
                                                      1.0)
        density = jax.jit(lambda a: jnp.exp(policy.log_prob(jnp.array([a]))))
        mass, _ = integrate.quad(lambda a: float(density(a)), -3.0, 1.0, limit=200)
    assert mass == pytest.approx(1.0, abs=1e-6)


def test_tanh_bounds_must_be_ordered():
    with pytest.raises(ConfigError, match="bounds"):
        distributions.tanh_squashed_gaussian(jnp.zeros(1), jnp.zeros(1), 1.0, -1.0)
