"""pgax.nets: every parameterisation's score matches its closed form (S&B eqs. 2.12, 13.9,
13.19-13.20), and configuration errors name the field."""

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pgax import nets
from pgax.errors import ConfigError


def test_tabular_softmax_score_is_indicator_minus_probabilities():
    policy = nets.TabularSoftmax(3, 4)
    theta = jax.random.normal(jax.random.PRNGKey(0), (3, 4))
    state, action = 1, 2
    score = nets.score(policy, theta, jnp.int32(state), action)
    expected = np.zeros((3, 4))
    expected[state] = np.eye(4)[action] - np.asarray(jax.nn.softmax(theta[state]))
    np.testing.assert_allclose(score, expected, atol=1e-6)


def test_action_feature_softmax_score_is_feature_minus_expected_feature():
    features = jax.random.normal(jax.random.PRNGKey(1), (3, 5))  # x(s, a) for 3 actions
    policy = nets.ActionFeatureSoftmax(lambda obs: features * obs[0], 5)
    theta = jax.random.normal(jax.random.PRNGKey(2), (5,))
    obs = jnp.array([0.7])
    x = features * 0.7
    pi = jax.nn.softmax(x @ theta)
    for action in range(3):
        expected = x[action] - pi @ x  # S&B eq. 13.9
        np.testing.assert_allclose(nets.score(policy, theta, obs, action), expected, atol=1e-5)


def test_linear_softmax_score_has_the_outer_product_form():
    policy = nets.LinearSoftmax(num_actions=3)
    obs = jnp.array([0.5, -1.0, 2.0])
    params = policy.init(None, obs)
    params = jax.tree.map(lambda p: p + 0.3 * jnp.arange(p.size).reshape(p.shape), params)
    pi = policy.distribution(params, obs).probs
    score = nets.score(policy, params, obs, 1)
    indicator = jnp.eye(3)[1]
    np.testing.assert_allclose(score["weights"], jnp.outer(obs, indicator - pi), atol=1e-5)
    np.testing.assert_allclose(score["bias"], indicator - pi, atol=1e-6)


def test_linear_gaussian_with_state_dependent_sigma_matches_sutton_barto_13_19():
    policy = nets.GaussianPolicy(action_dim=1, mean="linear", std="state_dependent")
    obs = jnp.array([1.0, 0.5])
    params = policy.init(None, obs)
    params = {"mean": jnp.array([[0.3, -0.2], [0.1, 0.4]]), "bias": jnp.zeros(2)}
    mu = float(obs @ params["mean"][:, 0])
    sigma = float(np.exp(obs @ params["mean"][:, 1]))
    action = jnp.array([1.3])
    score = nets.score(policy, params, obs, action)
    grad_mu = (1.3 - mu) / sigma**2 * np.asarray(obs)  # eq. 13.19 (via μ = θ_μᵀx)
    grad_sigma = ((1.3 - mu) ** 2 / sigma**2 - 1) * np.asarray(obs)  # eq. 13.20
    np.testing.assert_allclose(score["mean"][:, 0], grad_mu, rtol=1e-5)
    np.testing.assert_allclose(score["mean"][:, 1], grad_sigma, rtol=1e-5)


@pytest.mark.parametrize("std", ["fixed", "state_independent", "state_dependent"])
@pytest.mark.parametrize("mean", ["linear", "mlp"])
def test_gaussian_policies_have_the_requested_sigma(mean, std):
    policy = nets.GaussianPolicy(action_dim=2, mean=mean, std=std, initial_log_std=-0.5)
    obs = jnp.ones(3)
    params = policy.init(jax.random.PRNGKey(0), obs)
    dist = policy.distribution(params, obs)
    # An MLP's state-dependent ln σ starts at initial_log_std up to its small output layer.
    rtol = 0.05 if (mean, std) == ("mlp", "state_dependent") else 1e-5
    np.testing.assert_allclose(dist.stddev(), np.exp(-0.5), rtol=rtol)
    grads = nets.score(policy, params, obs, jnp.array([0.4, -0.2]))
    if std == "fixed":  # no gradient reaches a fixed σ
        assert "log_std" not in params
    if std == "state_independent":
        assert np.all(np.asarray(grads["log_std"]) != 0)


def test_mlp_softmax_starts_near_uniform_and_is_vmappable():
    policy = nets.MLPSoftmax(num_actions=4, hidden_sizes=(16, 16))
    obs = jax.random.normal(jax.random.PRNGKey(0), (32, 6))
    params = policy.init(jax.random.PRNGKey(1), obs[0])
    probs = nets.action_probabilities(policy, params, obs)
    np.testing.assert_allclose(probs.sum(-1), 1.0, atol=1e-6)
    assert float(jnp.max(jnp.abs(probs - 0.25))) < 0.05


def test_observation_index_helpers():
    assert int(nets.binary_index(jnp.array([1.0, 0.0, 1.0, 1.0]))) == 1 + 4 + 8
    assert int(nets.argmax_index(jnp.array([0.0, 0.0, 1.0]))) == 2
    values = nets.TabularValue(16, state_of=nets.binary_index)
    w = values.init().at[13].set(2.5)
    assert float(values.value(w, jnp.array([1.0, 0.0, 1.0, 1.0]))) == 2.5


def test_bad_parameterisations_name_the_field():
    with pytest.raises(ConfigError, match="num_actions"):
        nets.LinearSoftmax(num_actions=0)
    with pytest.raises(ConfigError, match="std"):
        nets.GaussianPolicy(std="learned")
    with pytest.raises(ConfigError, match="hidden_sizes"):
        nets.MLPSoftmax(num_actions=2, hidden_sizes=(8, 0))
    with pytest.raises(ConfigError, match="initial_theta"):
        nets.ActionFeatureSoftmax(lambda o: jnp.eye(2), 2, initial_theta=(0.0,))


@pytest.mark.parametrize("module", ["SlicedConv", "SpaceToDepthConv"])
@pytest.mark.parametrize(("size", "stride", "height", "width"),
                         [(8, 4, 84, 84), (4, 2, 20, 20), (3, 1, 7, 9), (3, 2, 10, 11),
                          (4, 2, 21, 23), (8, 4, 87, 90)])
def test_sliced_and_space_to_depth_convolutions_are_the_valid_convolution(
        module, size, stride, height, width):
    from pgax.nets import networks

    x = jax.random.normal(jax.random.PRNGKey(0), (3, height, width, 5))
    conv = getattr(networks, module)(7, size, stride)
    params = conv.init(jax.random.PRNGKey(1), x)
    params = jax.tree.map(lambda p: p + 0.1, params)  # a non-zero bias too
    reference = nn.Conv(7, (size, size), (stride, stride), padding="VALID").apply(params, x)
    out = conv.apply(params, x)
    assert out.shape == reference.shape
    np.testing.assert_allclose(out, reference, rtol=1e-5, atol=1e-5)
    # ... and so is its gradient with respect to the kernel and the input.
    def loss(module, params, x):
        return jnp.sum(jnp.sin(module.apply(params, x)))

    mine = jax.grad(loss, argnums=(1, 2))(conv, params, x)
    theirs = jax.grad(loss, argnums=(1, 2))(
        nn.Conv(7, (size, size), (stride, stride), padding="VALID"), params, x)
    for a, b in zip(jax.tree.leaves(mine), jax.tree.leaves(theirs), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize(("discrete", "std"), [(True, "state_independent"), (False, "fixed"),
                                               (False, "state_independent"),
                                               (False, "state_dependent")])
def test_describe_mlp_actor_lists_every_actor_parameter_in_order(discrete, std):
    from pgax.nets.networks import ActorCriticNetwork, NetworkConfig, describe_mlp_actor
    from pgax.spaces import ActionSpec

    spec = (ActionSpec("discrete", num_actions=3) if discrete else
            ActionSpec("continuous", action_dim=2, low=(-1.0, -1.0), high=(1.0, 1.0)))
    config = NetworkConfig(hidden_sizes=(8, 6, 4), activation="relu", std=std,
                           initial_log_std=-0.7)
    params = ActorCriticNetwork(config, spec).init(jax.random.PRNGKey(0), jnp.zeros((1, 5)))
    actor = describe_mlp_actor(config, spec, params)
    assert [k.shape for k, _ in actor.layers] == [(5, 8), (8, 6), (6, 4)]
    assert [b.shape for _, b in actor.layers] == [(8,), (6,), (4,)]
    assert actor.activation == "relu"
    assert actor.head[0].shape == (4, 3 if discrete else 2)
    assert actor.std == (None if discrete else std)
    if std == "fixed" and not discrete:
        assert actor.log_std == np.float32(-0.7)
    # Every parameter of the actor's torso and head is in the description, once.
    described = [*(x for layer in actor.layers for x in layer), *actor.head]
    if std == "state_dependent":
        described += list(actor.log_std)
    elif std == "state_independent" and not discrete:
        described.append(actor.log_std)
    inner = params["params"]
    actor_leaves = jax.tree.leaves((inner["actor_torso"], inner["policy_head"]))
    assert len(described) == len(actor_leaves)
    assert sorted(np.asarray(x).tobytes() for x in described) == sorted(
        np.asarray(x).tobytes() for x in actor_leaves)
    # ... and it evaluates to the network's head output.
    x = np.random.default_rng(0).normal(size=(4, 5)).astype(np.float32)
    h = x
    for kernel, bias in actor.layers:
        h = np.maximum(h @ kernel + bias, 0.0)
    location = h @ actor.head[0] + actor.head[1]
    outputs, _ = ActorCriticNetwork(config, spec).apply(params, jnp.asarray(x))
    np.testing.assert_allclose(outputs[:, :location.shape[1]], location, atol=1e-5)


def test_describe_mlp_actor_refuses_image_and_recurrent_actors():
    from pgax.nets.networks import NetworkConfig, describe_mlp_actor
    from pgax.spaces import ActionSpec

    spec = ActionSpec("discrete", num_actions=2)
    with pytest.raises(ConfigError, match="torso"):
        describe_mlp_actor(NetworkConfig(torso="minatar_cnn"), spec, {})
    with pytest.raises(ConfigError, match="core"):
        describe_mlp_actor(NetworkConfig(core="gru"), spec, {})


def test_action_spec_lives_in_spaces_and_is_re_exported():
    import dataclasses

    from pgax.nets.networks import ActionSpec as FromNetworks
    from pgax.spaces import ActionSpec

    assert FromNetworks is ActionSpec
    spec = ActionSpec.multi_discrete([3, 2])
    saved = dataclasses.asdict(spec)
    assert list(saved) == ["kind", "num_actions", "action_dim", "low", "high", "bounds", "nvec"]
    assert ActionSpec(**saved) == spec and spec.parts == 2 and spec.discrete


def test_the_dense_layers_weight_gradient_is_plain_differentiation_with_a_materialised_transpose():
    """nn.Dense with pgax's dot_general has the same outputs, gradients and forward-over-reverse
    products (TRPO's Fisher-vector products) as plain nn.Dense, for inputs with extra leading
    axes too, and its reverse pass multiplies by a materialised xᵀ."""
    from pgax.nets.networks import dense_dot_general

    ours = nn.Dense(3, dot_general=dense_dot_general)
    plain = nn.Dense(3)
    x = jax.random.normal(jax.random.PRNGKey(0), (2, 5, 4))
    params = plain.init(jax.random.PRNGKey(1), x)

    def loss(module):
        return lambda p: jnp.sum(jnp.tanh(module.apply(p, x)) ** 2)

    np.testing.assert_allclose(ours.apply(params, x), plain.apply(params, x), rtol=1e-6)
    ours_grad, plain_grad = jax.grad(loss(ours))(params), jax.grad(loss(plain))(params)
    jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6),
                 ours_grad, plain_grad)
    direction = jax.tree.map(jnp.ones_like, params)
    ours_fvp = jax.jvp(jax.grad(loss(ours)), (params,), (direction,))[1]
    plain_fvp = jax.jvp(jax.grad(loss(plain)), (params,), (direction,))[1]
    jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5),
                 ours_fvp, plain_fvp)
    assert "optimization_barrier" in jax.jit(jax.grad(loss(ours))).lower(params).as_text()
    assert "optimization_barrier" not in jax.jit(loss(ours)).lower(params).as_text()
    # Anything but nn.Dense's own contraction goes to lax.dot_general unchanged.
    a, b = jnp.ones((2, 3, 4)), jnp.ones((2, 4, 5))
    np.testing.assert_array_equal(dense_dot_general(a, b, (((2,), (1,)), ((0,), (0,)))),
                                  jnp.full((2, 3, 5), 4.0))


def test_nature_cnn_programs_get_the_convolution_options_and_their_numbers():
    """The Nature CNN's programs are compiled with XLA options that leave convolutions to
    XLA's own kernels (pgax._xla); other networks' programs get none. The options change
    which kernels run, not the function: the gradient matches the one compiled without them."""
    from pgax import _xla
    from pgax.nets.networks import CNNTorso, NetworkConfig

    assert _xla.compiler_options(NetworkConfig()) == {}
    assert _xla.compiler_options(NetworkConfig(torso="minatar_cnn")) == {}
    options = _xla.compiler_options(NetworkConfig(torso="nature_cnn"))
    assert options == _xla.CONVOLUTION_COMPILER_OPTIONS  # this jaxlib accepts them

    torso = CNNTorso("nature")
    frames = jax.random.randint(jax.random.PRNGKey(0), (4, 84, 84, 4), 0, 256).astype(jnp.uint8)
    params = torso.init(jax.random.PRNGKey(1), frames)

    def loss(params, frames):
        return jnp.sum(jnp.sin(torso.apply(params, frames)))

    gradient = jax.grad(loss)
    with_options = jax.jit(gradient, compiler_options=options)(params, frames)
    without = jax.jit(gradient)(params, frames)
    for a, b in zip(jax.tree.leaves(with_options), jax.tree.leaves(without), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-4 * float(np.abs(b).max()))


def test_compiler_options_a_jaxlib_refuses_are_dropped_not_raised(monkeypatch):
    # The option is experimental: should a later jaxlib rename it, the Nature CNN's programs
    # compile with XLA's defaults (slower) instead of failing.
    from pgax import _xla

    monkeypatch.setattr(_xla, "CONVOLUTION_COMPILER_OPTIONS",
                        {"xla_cpu_experimental_ynn_fusion_type": "NOT_A_FUSION_TYPE"})
    assert _xla._convolution_options_apply.__wrapped__() is False
    monkeypatch.setattr(_xla, "CONVOLUTION_COMPILER_OPTIONS", {"xla_no_such_option": True})
    assert _xla._convolution_options_apply.__wrapped__() is False
