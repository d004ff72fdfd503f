"""pgax.nets.action_distributions: one distribution per kind of action space.

Each kind's ln π, entropy and KL against distrax (or a closed form where distrax has no such
distribution), sampling from pre-drawn noise against the distribution it should follow
(20k samples, within 5 standard errors), the greedy and environment actions, and the NumPy
twins the host runner acts with against the JAX methods.
"""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import distrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pgax.core import distributions as core_distributions
from pgax.errors import ConfigError
from pgax.nets import networks
from pgax.nets.action_distributions import (
    ActionDistribution,
    Categorical,
    DiagGaussian,
    MultiCategorical,
    TanhGaussian,
    distribution_for,
)
from pgax.spaces import ActionSpec

N = 20_000
DISCRETE = ActionSpec("discrete", num_actions=4)
MULTI = ActionSpec.multi_discrete([3, 2, 4])  # uneven parts: padded logits must carry nothing
BOX = ActionSpec("continuous", action_dim=2, low=(-2.0, 0.0), high=(2.0, 1.0))
SQUASHED = dataclasses.replace(BOX, bounds="tanh")
SPECS = {"discrete": DISCRETE, "multi_discrete": MULTI, "clip": BOX, "tanh": SQUASHED}


def _outputs(spec, rows, seed):
    rng = np.random.default_rng(seed)
    width = distribution_for(spec).head_size
    out = rng.normal(size=(rows, width)) * 1.5
    if not spec.discrete:
        out[:, spec.action_dim:] *= 0.4  # ln σ in a sensible range
    return jnp.asarray(out, jnp.float32)


def _actions(spec, rows, seed):
    rng = np.random.default_rng(seed)
    if spec.kind == "multi_discrete":
        return jnp.asarray(np.stack([rng.integers(0, k, rows) for k in spec.nvec], -1))
    if spec.discrete:
        return jnp.asarray(rng.integers(0, spec.num_actions, rows))
    return jnp.asarray(rng.normal(size=(rows, spec.action_dim)) * 1.5, jnp.float32)


def _part_distributions(spec, outputs):
    """distrax Categoricals of each MultiDiscrete part, from its own nvec_k logits."""
    width = max(spec.nvec)
    rows = outputs.reshape((*outputs.shape[:-1], len(spec.nvec), width))
    return [distrax.Categorical(logits=rows[..., k, :n]) for k, n in enumerate(spec.nvec)]


def _gaussian(outputs):
    mean, log_std = jnp.split(outputs, 2, axis=-1)
    return distrax.MultivariateNormalDiag(mean, jnp.exp(log_std))


# ---- choosing the class ------------------------------------------------------------------


def test_distribution_for_picks_one_class_per_kind_and_shares_instances():
    assert type(distribution_for(DISCRETE)) is Categorical
    assert type(distribution_for(MULTI)) is MultiCategorical
    assert type(distribution_for(BOX)) is DiagGaussian
    assert type(distribution_for(SQUASHED)) is TanhGaussian
    assert distribution_for(BOX) is distribution_for(ActionSpec(**dataclasses.asdict(BOX)))
    assert TanhGaussian(SQUASHED) == distribution_for(SQUASHED)
    assert hash(TanhGaussian(SQUASHED)) == hash(distribution_for(SQUASHED))
    assert DiagGaussian(BOX) != TanhGaussian(SQUASHED)
    with pytest.raises(ConfigError, match="kind"):
        distribution_for(ActionSpec("ternary"))
    with pytest.raises(ConfigError, match="bounds"):
        distribution_for(dataclasses.replace(BOX, bounds="wrap"))


@pytest.mark.parametrize("name", list(SPECS))
def test_shapes_of_heads_noise_and_actions(name):
    spec = SPECS[name]
    dist = distribution_for(spec)
    outputs = _outputs(spec, 5, 0)
    assert outputs.shape == (5, dist.head_size)
    noise = dist.noise(jax.random.PRNGKey(0), (3, 5))
    np_noise = dist.noise_np(np.random.default_rng(0), (3, 5))
    assert noise.shape == np_noise.shape and np_noise.dtype == np.float32
    action = dist.sample(outputs, noise[0])
    assert action.shape == (5, *dist.action_shape) and action.dtype == dist.action_dtype
    assert dist.greedy(outputs).shape == action.shape
    assert dist.log_prob(outputs, action).shape == (5,)
    assert dist.entropy(outputs).shape == (5,)
    assert dist.kl(outputs, outputs).shape == (5,)


# ---- log π, entropy, KL --------------------------------------------------------------------


@pytest.mark.parametrize("name", list(SPECS))
def test_log_prob_entropy_and_kl_match_distrax(name):
    spec = SPECS[name]
    dist = distribution_for(spec)
    p, q = _outputs(spec, 6, 1), _outputs(spec, 6, 2)
    actions = _actions(spec, 6, 3)
    if spec.kind == "discrete":
        ref_p, ref_q = distrax.Categorical(logits=p), distrax.Categorical(logits=q)
        want_log_prob = ref_p.log_prob(actions)
        want_entropy, want_kl = ref_p.entropy(), ref_p.kl_divergence(ref_q)
    elif spec.kind == "multi_discrete":
        parts_p, parts_q = _part_distributions(spec, p), _part_distributions(spec, q)
        want_log_prob = sum(d.log_prob(actions[:, k]) for k, d in enumerate(parts_p))
        want_entropy = sum(d.entropy() for d in parts_p)
        want_kl = sum(a.kl_divergence(b) for a, b in zip(parts_p, parts_q, strict=True))
    else:
        ref_p, ref_q = _gaussian(p), _gaussian(q)
        want_entropy, want_kl = ref_p.entropy(), ref_p.kl_divergence(ref_q)
        if spec.bounds == "tanh":
            # distrax's affine ∘ tanh bijector, scored at the squashed action itself.
            mean, log_std = jnp.split(p, 2, axis=-1)
            squashed = core_distributions.tanh_squashed_gaussian(
                mean, log_std, jnp.asarray(spec.low), jnp.asarray(spec.high))
            actions = jnp.clip(actions, -3.0, 3.0)  # inverting tanh near ±1 loses accuracy
            want_log_prob = squashed.log_prob(dist.env_action(actions))
        else:
            want_log_prob = ref_p.log_prob(actions)
    tol = 1e-4 if spec.bounds == "tanh" and not spec.discrete else 1e-5
    np.testing.assert_allclose(dist.log_prob(p, actions), want_log_prob, rtol=tol, atol=tol)
    np.testing.assert_allclose(dist.entropy(p), want_entropy, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(dist.kl(p, q), want_kl, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(dist.kl(p, p), 0.0, atol=1e-5)


def test_tanh_log_prob_is_the_gaussian_minus_the_log_jacobian_and_finite_in_the_tails():
    dist = distribution_for(SQUASHED)
    outputs, u = _outputs(SQUASHED, 6, 4), _actions(SQUASHED, 6, 5)
    half = 0.5 * (np.asarray(SQUASHED.high) - np.asarray(SQUASHED.low))
    want = np.sum(np.log(half) + np.log1p(-np.tanh(np.asarray(u, np.float64)) ** 2), axis=-1)
    np.testing.assert_allclose(dist.log_abs_det(u), want, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(dist.log_prob(outputs, u),
                               distribution_for(BOX).log_prob(outputs, u) - dist.log_abs_det(u),
                               rtol=1e-6)
    assert np.all(np.isfinite(dist.log_abs_det(jnp.array([[40.0, -40.0]]))))


def test_multicategorical_pads_with_no_probability():
    dist = distribution_for(MULTI)
    probs = jax.nn.softmax(dist.part_logits(_outputs(MULTI, 3, 6)), axis=-1)
    np.testing.assert_array_equal(probs[:, 0, 3:], 0.0)
    np.testing.assert_array_equal(probs[:, 1, 2:], 0.0)


# ---- sampling from pre-drawn noise ---------------------------------------------------------


def _check_frequencies(samples, probs):
    counts = np.bincount(np.asarray(samples), minlength=len(probs))[: len(probs)]
    standard_errors = np.sqrt(probs * (1 - probs) / N)
    assert np.all(np.abs(counts / N - probs) <= 5 * standard_errors + 1e-12), (counts, probs)
    assert counts.sum() == N


@pytest.mark.parametrize("numpy", [False, True])
def test_categorical_samples_follow_the_softmax(numpy):
    dist = distribution_for(DISCRETE)
    logits = jnp.array([[1.0, 0.0, -0.5, 0.3]])
    if numpy:
        noise = dist.noise_np(np.random.default_rng(0), (N,))
        samples = dist.sample_np(*dist.location_scale_np(np.asarray(logits)), noise)
    else:
        samples = dist.sample(logits, dist.noise(jax.random.PRNGKey(0), (N,)))
    _check_frequencies(samples, np.asarray(jax.nn.softmax(logits[0])))


@pytest.mark.parametrize("numpy", [False, True])
def test_multicategorical_samples_follow_each_part(numpy):
    dist = distribution_for(MULTI)
    outputs = _outputs(MULTI, 1, 7)
    if numpy:
        noise = dist.noise_np(np.random.default_rng(1), (N,))
        samples = dist.sample_np(*dist.location_scale_np(np.asarray(outputs)), noise)
    else:
        samples = dist.sample(outputs, dist.noise(jax.random.PRNGKey(1), (N,)))
    assert samples.shape == (N, 3)
    for k, part in enumerate(_part_distributions(MULTI, outputs[0])):
        _check_frequencies(samples[:, k], np.asarray(part.probs))


@pytest.mark.parametrize("numpy", [False, True])
@pytest.mark.parametrize("name", ["clip", "tanh"])
def test_gaussian_samples_have_the_head_mean_and_std(name, numpy):
    spec = SPECS[name]
    dist = distribution_for(spec)
    mean, log_std = np.array([0.5, -1.0], np.float32), np.array([-0.3, 0.4], np.float32)
    outputs = jnp.asarray(np.concatenate([mean, log_std])[None])
    if numpy:
        noise = dist.noise_np(np.random.default_rng(2), (N,))
        u = dist.sample_np(*dist.location_scale_np(np.asarray(outputs)), noise)
    else:
        u = np.asarray(dist.sample(outputs, dist.noise(jax.random.PRNGKey(2), (N,))))
    std = np.exp(log_std)
    assert np.all(np.abs(u.mean(0) - mean) <= 5 * std / np.sqrt(N))
    assert np.all(np.abs(u.std(0) - std) <= 5 * std / np.sqrt(2 * N))
    a = np.asarray(dist.env_action(u))
    assert np.all(a >= np.asarray(spec.low)) and np.all(a <= np.asarray(spec.high))
    if spec.bounds == "tanh":
        # E[mid + half·tanh(u)] by Gauss–Hermite quadrature against the squashed samples.
        nodes, weights = np.polynomial.hermite_e.hermegauss(80)
        mid = 0.5 * (np.asarray(spec.low) + np.asarray(spec.high))
        half = 0.5 * (np.asarray(spec.high) - np.asarray(spec.low))
        want = mid + half * (weights @ np.tanh(mean + std * nodes[:, None])) / weights.sum()
        assert np.all(np.abs(a.mean(0) - want) <= 5 * a.std(0) / np.sqrt(N))


def test_noise_has_the_gumbel_and_normal_moments():
    euler = 0.5772156649
    for draw in (distribution_for(DISCRETE).noise(jax.random.PRNGKey(3), (N,)),
                 distribution_for(DISCRETE).noise_np(np.random.default_rng(3), (N,))):
        g = np.asarray(draw, np.float64).ravel()
        assert abs(g.mean() - euler) < 5 * np.sqrt(np.pi**2 / 6 / g.size)
    for draw in (distribution_for(BOX).noise(jax.random.PRNGKey(4), (N,)),
                 distribution_for(BOX).noise_np(np.random.default_rng(4), (N,))):
        e = np.asarray(draw, np.float64).ravel()
        assert abs(e.mean()) < 5 / np.sqrt(e.size) and abs(e.std() - 1) < 5 / np.sqrt(2 * e.size)


# ---- greedy and environment actions --------------------------------------------------------


def test_greedy_actions():
    logits = jnp.array([[0.1, 2.0, -1.0, 0.5], [3.0, 0.0, 0.0, 0.0]])
    np.testing.assert_array_equal(distribution_for(DISCRETE).greedy(logits), [1, 0])
    multi = jnp.array([[0.0, 1.0, 0.5, 9.0, 2.0, 3.0, 9.0, 9.0, -1.0, 0.0, 4.0, 1.0]])
    # Part 0 has 3 choices and part 1 has 2: their padded 9s must never win.
    np.testing.assert_array_equal(distribution_for(MULTI).greedy(multi), [[1, 1, 2]])
    outputs = jnp.array([[0.3, -4.0, 1.0, 1.0]])
    for spec in (BOX, SQUASHED):
        np.testing.assert_array_equal(distribution_for(spec).greedy(outputs), outputs[:, :2])


def test_environment_actions_clip_squash_or_pass_through():
    u = jnp.array([[3.0, -1.0], [0.0, 0.5]])
    np.testing.assert_allclose(distribution_for(BOX).env_action(u), [[2.0, 0.0], [0.0, 0.5]])
    np.testing.assert_allclose(distribution_for(SQUASHED).env_action(u),
                               [[2 * np.tanh(3.0), 0.5 + 0.5 * np.tanh(-1.0)],
                                [0.0, 0.5 + 0.5 * np.tanh(0.5)]], rtol=1e-6)
    choices = jnp.array([2, 0])
    np.testing.assert_array_equal(distribution_for(DISCRETE).env_action(choices), choices)
    np.testing.assert_array_equal(distribution_for(MULTI).env_action(choices[None]),
                                  choices[None])


# ---- the NumPy twins -----------------------------------------------------------------------


@pytest.mark.parametrize("name", list(SPECS))
def test_numpy_twins_give_the_jax_actions(name):
    spec = SPECS[name]
    dist = distribution_for(spec)
    outputs = _outputs(spec, 64, 8)
    noise = dist.noise_np(np.random.default_rng(9), (64,))
    location, scale = dist.location_scale_np(np.asarray(outputs))
    sampled = dist.sample_np(location, scale, noise)
    np.testing.assert_allclose(sampled, dist.sample(outputs, jnp.asarray(noise)), atol=1e-5)
    np.testing.assert_allclose(dist.greedy_np(location), dist.greedy(outputs), atol=1e-5)
    np.testing.assert_allclose(dist.env_action_np(sampled), dist.env_action(sampled),
                               atol=1e-5)
    if spec.discrete:
        assert np.issubdtype(sampled.dtype, np.integer)
    else:
        assert dist.env_action_np(sampled).dtype == np.float32


def test_network_functions_delegate_to_the_distributions():
    for spec in SPECS.values():
        dist = distribution_for(spec)
        p, q, a = _outputs(spec, 4, 10), _outputs(spec, 4, 11), _actions(spec, 4, 12)
        np.testing.assert_array_equal(networks.log_prob(spec, p, a), dist.log_prob(p, a))
        np.testing.assert_array_equal(networks.entropy(spec, p), dist.entropy(p))
        np.testing.assert_array_equal(networks.kl_divergence(spec, p, q), dist.kl(p, q))
        np.testing.assert_array_equal(networks.greedy_action(spec, p), dist.greedy(p))
        np.testing.assert_array_equal(networks.env_action(spec, a), dist.env_action(a))
    # log_abs_det_squash reads the box whatever the spec's bounds say.
    u = _actions(BOX, 4, 13)
    np.testing.assert_array_equal(networks.log_abs_det_squash(BOX, u),
                                  distribution_for(SQUASHED).log_abs_det(u))


# ---- the host runner's NumPy actor ---------------------------------------------------------


@pytest.mark.parametrize(("name", "std"), [("discrete", "state_independent"),
                                           ("multi_discrete", "state_independent"),
                                           ("clip", "fixed"), ("clip", "state_independent"),
                                           ("tanh", "state_dependent")])
def test_numpy_policy_acts_as_the_network_and_the_distribution(name, std):
    from pgax.runners.host import NumpyPolicy

    spec = SPECS[name]
    dist: ActionDistribution = distribution_for(spec)
    config = networks.NetworkConfig(hidden_sizes=(16, 8), activation="tanh", std=std,
                                    initial_log_std=-0.5)
    network = networks.ActorCriticNetwork(config, spec)
    observations = np.random.default_rng(14).normal(size=(7, 3)).astype(np.float32)
    params = network.init(jax.random.PRNGKey(0), jnp.asarray(observations))
    params = jax.tree.map(lambda x: x + 0.3 * jax.random.normal(jax.random.PRNGKey(1), x.shape),
                          params)  # move the heads away from their near-zero start
    agent = SimpleNamespace(config=SimpleNamespace(network=config, normalize_observations=False),
                            action_spec=spec)
    policy = NumpyPolicy(agent, SimpleNamespace(params=params))
    outputs, _ = network.apply(params, jnp.asarray(observations))
    np.testing.assert_allclose(policy.outputs(observations), outputs, atol=1e-5)
    noise = dist.noise_np(np.random.default_rng(15), (7,))
    np.testing.assert_allclose(policy.sample(observations, noise),
                               dist.sample(outputs, jnp.asarray(noise)), atol=1e-5)
    np.testing.assert_allclose(policy.greedy(observations), dist.greedy(outputs), atol=1e-5)


def test_an_action_space_is_described_in_words_for_messages():
    from pgax.spaces import ActionSpec

    assert ActionSpec("discrete", num_actions=2).describe() == "2 discrete actions"
    assert ActionSpec("continuous", action_dim=1, low=(-2.0,), high=(2.0,)).describe() == \
        "a 1-vector in [-2, 2]^1"
    assert ActionSpec("continuous", action_dim=2, low=(-1.0, 0.0),
                      high=(1.0, 0.5)).describe() == \
        "a 2-vector in the box (-1.0, 0.0) to (1.0, 0.5)"
    assert ActionSpec.multi_discrete([3, 4]).describe() == "one of (3, 4) choices per part"
