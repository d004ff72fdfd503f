"""pgax.mdp: exact values, objectives and the exact policy gradient two ways."""

import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pgax import mdp
from pgax.errors import ConfigError


@pytest.fixture(autouse=True, scope="module")
def _float64():
    """Exact comparisons to 1e-5 and below need 64-bit floats for the whole module."""
    with jax.enable_x64(True):
        yield


@pytest.mark.parametrize("p", [0.05, 0.2, 0.5, 2 - np.sqrt(2), 0.8, 0.95])
def test_short_corridor_start_value_closed_form(p):
    corridor = mdp.short_corridor()
    theta = jnp.array([np.log(p), np.log1p(-p)])
    value = mdp.objective(corridor, mdp.short_corridor_policy(theta), "start")
    assert float(value) == pytest.approx((2 * p - 4) / (p * (1 - p)), rel=1e-10)


def test_short_corridor_book_facts():
    grid = np.linspace(0.01, 0.99, 9801)
    values = mdp.short_corridor_start_value(grid)
    assert grid[np.argmax(values)] == pytest.approx(0.59, abs=0.006)
    assert values.max() == pytest.approx(-11.6, abs=0.06)
    # ε-greedy (ε = 0.1) picks right with probability 0.95 or 0.05: the book's −44 and −82.
    assert float(mdp.short_corridor_start_value(0.95)) == pytest.approx(-44, abs=0.5)
    assert float(mdp.short_corridor_start_value(0.05)) == pytest.approx(-82, abs=0.5)


def test_evaluate_satisfies_the_bellman_equations():
    m = mdp.random_mdp(3, 5, 3, discount=0.8, termination=0.2)
    policy = jax.nn.softmax(jnp.asarray(np.random.default_rng(0).normal(size=(6, 3))))
    v, q = mdp.evaluate(m, policy)
    np.testing.assert_allclose(v, (policy * q).sum(-1), atol=1e-12)
    np.testing.assert_allclose(q, m.rewards + m.discount * m.transitions @ v, atol=1e-12)
    assert float(v[-1]) == 0.0  # the terminal state


def test_stationary_distribution_and_average_objectives():
    m = mdp.random_mdp(5, 6, 2, discount=0.7)
    policy = jax.nn.softmax(jnp.asarray(np.random.default_rng(1).normal(size=(6, 2))))
    d = mdp.stationary_distribution(m, policy)
    np.testing.assert_allclose(d @ mdp.state_transition_matrix(m, policy), d, atol=1e-12)
    assert float(d.sum()) == pytest.approx(1.0) and bool(jnp.all(d > 0))
    average_reward = mdp.objective(m, policy, "average_reward")
    average_value = mdp.objective(m, policy, "average_value")
    assert float(average_value) == pytest.approx(float(average_reward) / (1 - 0.7), rel=1e-10)
    j, v_diff, q_diff = mdp.differential_values(m, policy)
    assert float(j) == pytest.approx(float(average_reward))
    assert float(d @ v_diff) == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(v_diff, (policy * q_diff).sum(-1), atol=1e-12)


def _flat(tree):
    return np.concatenate([np.ravel(x) for x in jax.tree_util.tree_leaves(tree)])


def _finite_difference(f, theta, eps=1e-5):
    flat, unravel = jax.flatten_util.ravel_pytree(theta)
    grads = []
    for i in range(flat.size):
        step = jnp.zeros_like(flat).at[i].set(eps)
        grads.append((f(unravel(flat + step)) - f(unravel(flat - step))) / (2 * eps))
    return np.array(grads)


def _tabular_softmax(theta):
    return jax.nn.softmax(theta, axis=-1)


def _mlp_policy(num_states, num_actions):
    """A tiny neural softmax policy over one-hot states; θ is a pytree of two layers."""
    def policy(theta):
        hidden = jnp.tanh(jnp.eye(num_states) @ theta["w1"] + theta["b1"])
        return jax.nn.softmax(hidden @ theta["w2"], axis=-1)
    return policy


@given(seed=st.integers(0, 10_000), num_states=st.integers(2, 6), num_actions=st.integers(2, 4),
       kind=st.sampled_from(mdp.OBJECTIVE_KINDS))
def test_exact_gradients_agree_on_random_mdps(seed, num_states, num_actions, kind):
    episodic = kind == "start" and seed % 2 == 0
    m = mdp.random_mdp(seed, num_states, num_actions, discount=0.9,
                       termination=0.3 if episodic else 0.0)
    rng = np.random.default_rng(seed)
    states = m.num_states
    theta = jnp.asarray(rng.normal(size=(states, num_actions)))
    gradient = mdp.policy_gradient(m, _tabular_softmax, theta, kind)
    np.testing.assert_allclose(gradient.autodiff, gradient.theorem, rtol=1e-5, atol=1e-8)
    numeric = _finite_difference(
        lambda th: mdp.objective(m, _tabular_softmax(th), kind), theta)
    np.testing.assert_allclose(_flat(gradient.autodiff), numeric, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("kind", mdp.OBJECTIVE_KINDS)
def test_exact_gradients_agree_for_linear_and_neural_policies(kind):
    m = mdp.random_mdp(42, 4, 3, discount=0.95)
    rng = np.random.default_rng(2)
    features = jnp.asarray(rng.normal(size=(4, 3, 5)))

    def linear(theta):
        return jax.nn.softmax(features @ theta, axis=-1)

    theta = jnp.asarray(rng.normal(size=5))
    g = mdp.policy_gradient(m, linear, theta, kind)
    np.testing.assert_allclose(g.autodiff, g.theorem, rtol=1e-5, atol=1e-8)
    neural = _mlp_policy(4, 3)
    params = {"w1": jnp.asarray(rng.normal(size=(4, 8))), "b1": jnp.zeros(8),
              "w2": jnp.asarray(rng.normal(size=(8, 3)))}
    g = mdp.policy_gradient(m, neural, params, kind)
    np.testing.assert_allclose(_flat(g.autodiff), _flat(g.theorem), rtol=1e-5, atol=1e-8)
    numeric = _finite_difference(lambda th: mdp.objective(m, neural(th), kind), params)
    np.testing.assert_allclose(_flat(g.autodiff), numeric, rtol=1e-4, atol=1e-7)


def test_short_corridor_gradient_points_to_the_optimum():
    corridor = mdp.short_corridor()
    for p, sign in ((0.3, 1.0), (0.8, -1.0)):
        theta = jnp.array([np.log(p), np.log1p(-p)])
        g = mdp.policy_gradient(corridor, mdp.short_corridor_policy, theta, "start")
        np.testing.assert_allclose(g.autodiff, g.theorem, rtol=1e-10)
        # dJ/dp · dp/dθ with dp/dθ = p(1 − p)[1, −1]; J(p) = (2p − 4)/(p(1 − p)).
        dj_dp = (2 * p * (1 - p) - (2 * p - 4) * (1 - 2 * p)) / (p * (1 - p)) ** 2
        np.testing.assert_allclose(g.autodiff, dj_dp * p * (1 - p) * np.array([1.0, -1.0]),
                                   rtol=1e-8)
        assert sign * float(g.autodiff[0]) > 0


def test_gradient_bias_of_the_usual_average_value_estimator():
    rng = np.random.default_rng(5)
    # A general MDP: the usual estimator points in another direction than the true gradient.
    m = mdp.random_mdp(9, 5, 3, discount=0.9, concentration=0.3)
    theta = jnp.asarray(rng.normal(size=(5, 3)))
    bias = mdp.gradient_bias(m, _tabular_softmax, theta)
    assert bias.relative_error > 0.1 and bias.cosine < 0.999
    exact = mdp.policy_gradient(m, _tabular_softmax, theta, "average_value")
    np.testing.assert_allclose(bias.true_gradient, exact.theorem, rtol=1e-6)
    np.testing.assert_allclose(_flat(bias.bias), _flat(bias.naive_gradient) - _flat(
        bias.true_gradient), atol=1e-12)
    # States drawn i.i.d. (a contextual bandit): d_π does not depend on π, so the estimator has
    # the right direction but is (1 − γ) times too small.
    iid = np.tile(rng.dirichlet(np.ones(5)), (5, 3, 1))
    bandit = mdp.TabularMDP(iid, rng.normal(size=(5, 3)), 0.9, np.full(5, 0.2))
    bias = mdp.gradient_bias(bandit, _tabular_softmax, theta)
    assert bias.cosine == pytest.approx(1.0, abs=1e-9)
    np.testing.assert_allclose(bias.naive_gradient, (1 - 0.9) * bias.true_gradient, rtol=1e-8)


def test_vmap_over_policies_and_discounts():
    m = mdp.random_mdp(1, 3, 2, discount=0.5)
    thetas = jnp.asarray(np.random.default_rng(3).normal(size=(7, 3, 2)))
    batched = jax.vmap(lambda th: mdp.objective(m, _tabular_softmax(th)))(thetas)
    looped = [mdp.objective(m, _tabular_softmax(th)) for th in thetas]
    np.testing.assert_allclose(batched, looped, rtol=1e-12)
    discounts = jnp.array([0.1, 0.5, 0.9])
    values = jax.vmap(lambda g: mdp.objective(
        mdp.TabularMDP(m.transitions, m.rewards, g, m.initial), _tabular_softmax(thetas[0])))(
        discounts)
    for g, value in zip([0.1, 0.5, 0.9], values, strict=True):
        again = mdp.TabularMDP(m.transitions, m.rewards, g, m.initial)
        assert float(value) == pytest.approx(float(mdp.objective(
            again, _tabular_softmax(thetas[0]))), rel=1e-12)


GOOD_P = np.full((2, 2, 2), 0.5)
GOOD_R = np.zeros((2, 2))
GOOD_MU = np.array([1.0, 0.0])


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"transitions": np.full((2, 2), 0.5)}, "transitions"),
        ({"transitions": np.full((2, 2, 3), 1 / 3)}, "transitions"),
        ({"transitions": np.full((2, 2, 2), 0.4)}, r"transitions\[0, 0, :\]"),
        ({"transitions": np.stack([GOOD_P[0], -GOOD_P[1] + 1.5])}, "transitions"),
        ({"rewards": np.zeros((2, 3))}, "rewards"),
        ({"rewards": np.array([[0.0, np.nan], [0.0, 0.0]])}, "rewards"),
        ({"discount": 1.5}, "discount"),
        ({"discount": -0.1}, "discount"),
        ({"initial": np.array([0.5, 0.4])}, "initial"),
        ({"initial": np.array([1.0, 0.0, 0.0])}, "initial"),
    ],
)
def test_malformed_mdps_raise_config_error_naming_the_field(kwargs, field):
    args = {"transitions": GOOD_P, "rewards": GOOD_R, "discount": 0.9, "initial": GOOD_MU,
            **kwargs}
    with pytest.raises(ConfigError, match=field):
        mdp.TabularMDP(**args)


def test_bad_policies_and_objectives_raise_config_error():
    m = mdp.TabularMDP(GOOD_P, GOOD_R, 0.9, GOOD_MU)
    with pytest.raises(ConfigError, match="policy has shape"):
        mdp.evaluate(m, jnp.full((3, 2), 0.5))
    with pytest.raises(ConfigError, match=r"policy\[1, :\] sums to"):
        mdp.evaluate(m, jnp.array([[0.5, 0.5], [0.7, 0.7]]))
    with pytest.raises(ConfigError, match="negative"):
        mdp.evaluate(m, jnp.array([[1.5, -0.5], [0.5, 0.5]]))
    with pytest.raises(ConfigError, match="kind"):
        mdp.objective(m, jnp.full((2, 2), 0.5), "average")
    corridor = mdp.short_corridor()
    with pytest.raises(ConfigError, match="continuing"):
        mdp.objective(corridor, jnp.full((4, 2), 0.5), "average_reward")
    # γ = 1 and a policy that never reaches G: the values are infinite.
    always_left = jnp.tile(jnp.array([0.0, 1.0]), (4, 1))
    with pytest.raises(ConfigError, match="never end"):
        mdp.evaluate(corridor, always_left)
    # Two closed classes: no unique stationary distribution.
    split = np.zeros((2, 1, 2))
    split[0, 0, 0] = split[1, 0, 1] = 1.0
    two_classes = mdp.TabularMDP(split, np.zeros((2, 1)), 0.9, np.array([0.5, 0.5]))
    with pytest.raises(ConfigError, match="unique stationary"):
        mdp.objective(two_classes, jnp.ones((2, 1)), "average_reward")
    undiscounted = mdp.TabularMDP(GOOD_P, GOOD_R, 1.0, GOOD_MU)
    with pytest.raises(ConfigError, match="discount"):
        mdp.policy_gradient(undiscounted, _tabular_softmax, jnp.zeros((2, 2)), "average_value")


def test_sampled_episodes_agree_with_the_model():
    corridor = mdp.short_corridor()
    p = 0.5
    policy = jnp.tile(jnp.array([p, 1 - p]), (4, 1))
    episodes = mdp.sample_episodes(corridor, policy, jax.random.PRNGKey(0), 4000, 400)
    assert bool(episodes.ended.all())
    returns = np.asarray(episodes.rewards.sum(-1))
    assert abs(returns.mean() - (2 * p - 4) / (p * (1 - p))) < 4 * returns.std() / np.sqrt(4000)
    assert not bool(jnp.any(episodes.valid & (episodes.states == 3)))  # never acts in G
