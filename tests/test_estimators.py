"""Sampled policy-gradient estimators against the exact gradient of pgax.mdp.

The REINFORCE estimator Σ_t γ^t (G_t − b) ∇ln π(A_t|S_t) is unbiased for ∇J₁ = ∇μ₀ᵀv_π for any
constant baseline b (S&B eq. 13.8 and §13.4); the baseline changes only its variance.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pgax import core, mdp

NUM_EPISODES = 40_000


@pytest.fixture(autouse=True, scope="module")
def _float64():
    with jax.enable_x64(True):
        yield


def _cost_per_step_mdp(discount):
    """A random episodic MDP whose rewards are shifted by −1 per step, like the short corridor,
    so that returns are far from 0 and a baseline has something to remove."""
    m = mdp.random_mdp(17, 3, 2, discount=discount, termination=0.25)
    rewards = np.asarray(m.rewards) - (~m.terminal_states)[:, None]
    return mdp.TabularMDP(m.transitions, rewards, discount, m.initial)


def _reinforce_samples(m, theta, baseline, key):
    """One REINFORCE gradient per episode, [N, *θ.shape], built from pgax.core pieces."""
    policy = jax.nn.softmax(theta, axis=-1)
    episodes = mdp.sample_episodes(m, policy, key, NUM_EPISODES, 120)
    assert bool(episodes.ended.all())
    horizon = episodes.states.shape[1]
    powers = m.discount ** jnp.arange(horizon)

    def one(states, actions, rewards, valid):
        discounts = m.discount * valid
        g = core.discounted_returns(rewards, discounts, 0.0)

        def surrogate(th):
            log_probs = core.softmax_policy(th[states]).log_prob(actions)
            # The loss is minimised, so its negative gradient is the ascent direction.
            return -horizon * core.policy_gradient_loss(log_probs, powers * (g - baseline), valid)

        return jax.grad(surrogate)(theta)

    return jax.jit(jax.vmap(one))(episodes.states, episodes.actions, episodes.rewards,
                                  episodes.valid)


@pytest.mark.parametrize("discount", [1.0, 0.9])
def test_reinforce_matches_exact_gradient_and_baseline_reduces_variance(discount):
    m = _cost_per_step_mdp(discount)
    theta = jnp.asarray(np.random.default_rng(0).normal(size=(m.num_states, 2)))
    exact = mdp.policy_gradient(m, lambda th: jax.nn.softmax(th, axis=-1), theta, "start")
    np.testing.assert_allclose(exact.autodiff, exact.theorem, rtol=1e-8)
    start_value = float(mdp.objective(m, jax.nn.softmax(theta, axis=-1)))
    variances = {}
    for label, baseline in (("none", 0.0), ("constant", start_value)):
        samples = np.asarray(_reinforce_samples(m, theta, baseline, jax.random.PRNGKey(3)))
        samples = samples[:, :-1]  # the terminal state's preferences have zero gradient
        mean, std = samples.mean(0), samples.std(0)
        standard_error = std / np.sqrt(NUM_EPISODES)
        error = np.abs(mean - np.asarray(exact.autodiff)[:-1])
        assert np.all(error < 4 * standard_error + 1e-9), (label, error / standard_error)
        variances[label] = float((std**2).sum())
    print(f"discount {discount}: total variance without baseline {variances['none']:.3f}, "
          f"with b = J {variances['constant']:.3f}")
    assert variances["constant"] < 0.5 * variances["none"], variances


def test_a_wrong_sign_estimator_fails_the_same_check():
    """The check can fail: ascending the loss instead of descending it is caught."""
    m = _cost_per_step_mdp(1.0)
    theta = jnp.asarray(np.random.default_rng(0).normal(size=(m.num_states, 2)))
    exact = np.asarray(mdp.policy_gradient(m, lambda th: jax.nn.softmax(th, axis=-1), theta,
                                           "start").autodiff)[:-1]
    samples = -np.asarray(_reinforce_samples(m, theta, 0.0, jax.random.PRNGKey(3)))[:, :-1]
    standard_error = samples.std(0) / np.sqrt(NUM_EPISODES)
    assert np.any(np.abs(samples.mean(0) - exact) > 4 * standard_error)
