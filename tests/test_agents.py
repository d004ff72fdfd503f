"""Deep agents and the compiled runner: each update is its formula, truncation bootstraps,
PPO reduces to A2C, runs are reproducible, bad input is refused, and the agents learn."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct
from gymnax.environments import environment, spaces

import pgax
from pgax import agents, envs
from pgax.agents import Batch, Minibatch, complete_episode_mask, make_agent
from pgax.api import make_runner, train
from pgax.errors import ConfigError
from pgax.nets.networks import ActionSpec


@struct.dataclass
class _ConstantState:
    time: int


@struct.dataclass
class _ConstantParams:
    max_steps_in_episode: int = 8


class ConstantReward(environment.Environment):
    """One state, reward 1 every step, never terminal, cut by a time limit of 8 steps.

    The infinite-horizon test of Stable-Baselines3 (tests/test_gae.py): a correctly
    bootstrapped critic learns v(s) = 1/(1 − γ); one that treats the cut as terminal learns
    the mean of (1 − γ^k)/(1 − γ) over k = 1..8 instead.
    """

    @property
    def default_params(self):
        return _ConstantParams()

    def step_env(self, key, state, action, params):
        state = _ConstantState(state.time + 1)
        return jnp.ones(1), state, jnp.float32(1.0), jnp.bool_(False), {}

    def reset_env(self, key, params):
        return jnp.ones(1), _ConstantState(0)

    def is_terminated(self, state, params):
        return jnp.bool_(False)

    def action_space(self, params=None):
        return spaces.Discrete(2)

    def observation_space(self, params=None):
        return spaces.Box(0.0, 1.0, (1,), jnp.float32)

    @property
    def name(self):
        return "ConstantReward"


THREE_ACTIONS = ActionSpec("discrete", num_actions=3)


def _agent(algo="ppo", spec=THREE_ACTIONS, shape=(4,), **overrides):
    return make_agent(agents.make_config(algo, **overrides), spec, shape)


def _batch(key, agent, state, steps=6, envs_=2):
    keys = jax.random.split(key, 6)
    obs = jax.random.normal(keys[0], (steps, envs_, *agent.observation_shape))
    noise = agent.action_noise(keys[1], (steps, envs_))
    actions, log_probs, values, outputs = jax.vmap(lambda o, n: agent.act(state, o, n))(obs,
                                                                                        noise)
    rewards = jax.random.normal(keys[2], (steps, envs_))
    terminated = jax.random.bernoulli(keys[3], 0.2, (steps, envs_))
    truncated = jnp.logical_and(jax.random.bernoulli(keys[4], 0.2, (steps, envs_)), ~terminated)
    next_obs = jax.random.normal(keys[5], obs.shape)
    return Batch(obs, actions, log_probs, values, rewards, terminated, truncated, next_obs,
                 outputs)


def _reference_advantages(rewards, discounts, values, next_values, lam, truncated):
    """GAE by an explicit Python loop over time, written from Schulman et al. (2016) eq. 16."""
    rewards, discounts, values, next_values, truncated = map(
        np.asarray, (rewards, discounts, values, next_values, truncated))
    steps = rewards.shape[0]
    adv = np.zeros_like(rewards)
    following = np.zeros_like(rewards[0])
    for t in reversed(range(steps)):
        delta = rewards[t] + discounts[t] * next_values[t] - values[t]
        carry_on = 0.0 if t == steps - 1 else 1.0 - truncated[t]
        following = delta + discounts[t] * lam * carry_on * following
        adv[t] = following
    return adv


@pytest.mark.parametrize("algo", ["ppo", "a2c", "reinforce"])
def test_gradient_on_a_tiny_batch_is_the_formula(algo):
    agent = _agent(algo, num_envs=2, rollout_length=6, minibatches=1, epochs=1,
                   entropy_coef=0.05, value_coef=0.7, normalize_advantages=False)
    state = agent.init(jax.random.PRNGKey(0), 10)
    batch = _batch(jax.random.PRNGKey(1), agent, state)
    network = agent.network

    next_values = network.apply(state.params, batch.next_observations, method=network.value)
    discounts = 0.99 * (1.0 - batch.terminated)
    lam = 1.0 if algo != "ppo" else 0.95
    adv = _reference_advantages(batch.rewards, discounts, batch.values, next_values, lam,
                                batch.truncated)
    if algo == "reinforce":
        # Monte-Carlo: only steps whose episode ends inside the rollout.
        ends = np.asarray(batch.terminated | batch.truncated)
        mask = np.zeros_like(adv)
        for e in range(adv.shape[1]):
            last_end = np.nonzero(ends[:, e])[0]
            if len(last_end):
                mask[: last_end[-1] + 1, e] = 1.0
    else:
        mask = np.ones_like(adv)
    targets = adv + np.asarray(batch.values)
    weights = mask * mask.size / max(mask.sum(), 1.0)

    def formula(params):
        logits, values = network.apply(params, batch.observations.reshape(-1, 4))
        log_pi = jax.nn.log_softmax(logits)
        actions = batch.actions.reshape(-1)
        log_prob = log_pi[jnp.arange(actions.size), actions]
        a, g, w = adv.reshape(-1), targets.reshape(-1), weights.reshape(-1)
        if algo == "ppo":
            ratio = jnp.exp(log_prob - batch.log_probs.reshape(-1))
            surrogate = jnp.minimum(ratio * a, jnp.clip(ratio, 0.8, 1.2) * a)
            policy = -jnp.mean(w * surrogate)
        else:
            policy = -jnp.mean(w * a * log_prob)
        value = 0.5 * jnp.mean(w * (g - values) ** 2)
        entropy = -jnp.sum(jnp.exp(log_pi) * log_pi, axis=-1)
        return policy + 0.7 * value - 0.05 * jnp.mean(w * entropy)

    advantages, targets_agent, weights_agent = agent.advantages(state, batch)
    np.testing.assert_allclose(advantages, adv, rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(np.asarray(weights_agent), mask)
    minibatch = Minibatch(*(x.reshape((-1, *x.shape[2:])) for x in (
        batch.observations, batch.actions, batch.log_probs, batch.values, advantages,
        targets_agent, weights_agent, batch.policy_outputs)))
    got = jax.grad(lambda p: agent.loss(p, state, minibatch)[0])(state.params)
    want = jax.grad(formula)(state.params)
    for g, w in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
        np.testing.assert_allclose(g, w, rtol=2e-4, atol=1e-6)


def test_ppo_with_one_epoch_one_minibatch_and_no_clipping_is_exactly_a2c():
    common = dict(num_envs=2, rollout_length=6, epochs=1, minibatches=1, learning_rate=1e-2,
                  anneal_lr=False, optimizer="adam", gae_lambda=0.9, entropy_coef=0.01,
                  normalize_advantages=True, max_grad_norm=0.5)
    a2c = _agent("a2c", **common)
    ppo = _agent("ppo", clip_eps=None, **common)
    assert type(a2c) is agents.A2CAgent and type(ppo) is agents.PPOAgent
    state = a2c.init(jax.random.PRNGKey(0), 10)
    batch = _batch(jax.random.PRNGKey(2), a2c, state)
    after_a2c, _ = a2c.update(state, batch, jax.random.PRNGKey(3))
    after_ppo, _ = ppo.update(state, batch, jax.random.PRNGKey(3))
    moved = 0.0
    for x, y, p in zip(jax.tree.leaves(after_a2c.params), jax.tree.leaves(after_ppo.params),
                       jax.tree.leaves(state.params), strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-6, atol=1e-7)
        moved = max(moved, float(jnp.max(jnp.abs(x - p))))
    assert moved > 1e-4  # the update did something, so the equality is not vacuous


def test_complete_episode_mask_keeps_steps_up_to_the_last_episode_end():
    terminated = jnp.array([[0, 0], [1, 0], [0, 0], [0, 0]], bool)
    truncated = jnp.array([[0, 0], [0, 0], [0, 1], [0, 0]], bool)
    mask = complete_episode_mask(terminated, truncated)
    np.testing.assert_array_equal(mask, [[1, 1], [1, 1], [0, 1], [0, 0]])


def test_infinite_horizon_truncation_bootstraps_to_one_over_one_minus_gamma():
    gamma = 0.98
    runner, _ = make_runner("a2c", (ConstantReward(), _ConstantParams()), gamma=gamma,
                            num_envs=4, rollout_length=16, learning_rate=3e-3,
                            optimizer="adam", hidden_sizes=(16,))
    state = runner.init(jax.random.PRNGKey(0), 3000)
    state, _ = jax.jit(runner.run, static_argnums=1)(state, 3000)
    network = runner.agent.network
    value = float(network.apply(state.agent.params, jnp.ones((1, 1)), method=network.value)[0])
    # Treating the cut as terminal would give mean_k (1 − γ^k)/(1 − γ) over k = 1..8 ≈ 4.4.
    assert value == pytest.approx(1.0 / (1.0 - gamma), rel=0.1)


def test_same_seed_gives_identical_parameters_and_a_different_seed_does_not():
    kwargs = dict(num_envs=4, rollout_length=32, progress=False, evals=2, eval_episodes=2)
    first = train("ppo", "CartPole-v1", 4 * 32 * 4, seeds=2, seed=7, **kwargs)
    second = train("ppo", "CartPole-v1", 4 * 32 * 4, seeds=2, seed=7, **kwargs)
    other = train("ppo", "CartPole-v1", 4 * 32 * 4, seeds=2, seed=8, **kwargs)
    for x, y in zip(jax.tree.leaves(first.final_state.agent.params),
                    jax.tree.leaves(second.final_state.agent.params), strict=True):
        np.testing.assert_array_equal(x, y)
    assert any(not np.array_equal(x, y) for x, y in zip(
        jax.tree.leaves(first.final_state.agent.params),
        jax.tree.leaves(other.final_state.agent.params), strict=True))
    # The two seeds of one call are different runs.
    leaf = jax.tree.leaves(first.final_state.agent.params)[0]
    assert not np.array_equal(leaf[0], leaf[1])


def test_a_sweep_lane_equals_the_run_with_that_value_alone():
    kwargs = dict(num_envs=4, rollout_length=32, progress=False, evals=1, eval_episodes=2)
    swept = train("a2c", "CartPole-v1", 4 * 32 * 3, seeds=1,
                  sweep={"learning_rate": [1e-3, 3e-3]}, **kwargs)
    alone = train("a2c", "CartPole-v1", 4 * 32 * 3, seeds=1, learning_rate=3e-3, **kwargs)
    for x, y in zip(jax.tree.leaves(swept.final_state.agent.params),
                    jax.tree.leaves(alone.final_state.agent.params), strict=True):
        np.testing.assert_allclose(x[1], y[0], rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("runs,devices,lanes", [
    (1, 2, 1), (2, 2, 2), (3, 2, 4), (3, 8, 3), (5, 2, 6), (8, 2, 8), (17, 16, 18)])
def test_runs_are_padded_only_to_fill_whole_rows_of_devices(runs, devices, lanes):
    from pgax.runners.devices import lanes as _lanes
    from pgax.runners.devices import pad_runs as _pad_runs

    assert _lanes(runs, devices) == lanes
    padded = _pad_runs(jnp.arange(runs), lanes)
    assert padded.tolist() == list(range(runs)) + [runs - 1] * (lanes - runs)


@pytest.mark.skipif(len(jax.devices()) < 2, reason="padding needs two or more CPU devices")
def test_runs_that_do_not_divide_over_the_devices_are_padded_and_the_padding_dropped():
    from pgax.runners.devices import lanes as _lanes

    assert _lanes(3) > 3
    kwargs = dict(num_envs=4, rollout_length=32, progress=False, evals=2, eval_episodes=2)
    swept = train("a2c", "CartPole-v1", 4 * 32 * 4, seeds=1,
                  sweep={"learning_rate": [1e-3, 2e-3, 3e-3]}, **kwargs)
    alone = train("a2c", "CartPole-v1", 4 * 32 * 4, seeds=1, learning_rate=3e-3, **kwargs)
    assert swept.metrics["value_loss"].shape == (4, 3)
    assert swept.eval_returns.shape == (2, 3, 2)
    for x, y in zip(jax.tree.leaves(swept.final_state.agent.params),
                    jax.tree.leaves(alone.final_state.agent.params), strict=True):
        assert x.shape[0] == 3
        np.testing.assert_allclose(x[2], y[0], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(swept.metrics["value_loss"][:, 2], alone.metrics["value_loss"][:, 0],
                               rtol=1e-5)


def test_observation_normalisation_statistics_live_in_the_agent_state():
    run = train("ppo", "Pendulum-v1", 4 * 64 * 2, num_envs=4, rollout_length=64,
                normalize_observations=True, normalize_rewards=True, progress=False, evals=1,
                eval_episodes=2)
    stats = run.final_state.agent.observation_stats
    assert stats.mean.shape == (1, 3)
    assert float(stats.count[0]) == pytest.approx(4 + 4 * 64 * 2, abs=1)
    # Pendulum's observation is (cos θ, sin θ, θ̇): the first two lie in [-1, 1].
    assert np.all(np.abs(stats.mean[0, :2]) <= 1.0) and np.all(stats.var[0] > 0)


@pytest.mark.parametrize("overrides, field", [
    ({"learning_rate": 0.0}, "learning_rate"),
    ({"learning_rate": float("nan")}, "learning_rate"),
    ({"gamma": 1.5}, "gamma"),
    ({"num_envs": 0}, "num_envs"),
    ({"minibatches": 3}, "minibatches"),
    ({"clip_eps": -0.1}, "clip_eps"),
    ({"hidden_sizes": (64, 0)}, "hidden_sizes"),
    ({"optimizer": "lion"}, "optimizer"),
    ({"core": "transformer"}, "core"),
    ({"core": "gru", "minibatches": 3, "num_envs": 4, "rollout_length": 6}, "minibatches"),
    ({"action_bounds": "sigmoid"}, "action_bounds"),
    ({"not_a_field": 1}, "not_a_field"),
])
def test_invalid_hyper_parameters_raise_config_error_naming_the_field(overrides, field):
    with pytest.raises(ConfigError, match=field):
        agents.make_config("ppo", **overrides)


def test_unknown_environment_algorithm_and_unusable_spaces_are_refused():
    with pytest.raises(ConfigError, match="not known"):
        train("ppo", "NoSuchEnv-v0", 10_000, progress=False)
    with pytest.raises(ConfigError, match="algorithm 'dqn'"):
        train("dqn", "CartPole-v1", 10_000, progress=False)
    with pytest.raises(ConfigError, match="image observations"):
        train("ppo", "CartPole-v1", 10_000, torso="nature_cnn", progress=False)
    with pytest.raises(ConfigError, match="rollout_length"):
        train("reinforce", "CartPole-v1", 10_000, rollout_length=100, progress=False)
    with pytest.raises(ConfigError, match="steps"):
        train("ppo", "CartPole-v1", 100, progress=False)

    class DictActions(ConstantReward):
        def action_space(self, params=None):
            return spaces.Dict({"a": spaces.Discrete(2)})

    with pytest.raises(ConfigError, match="Dict action space"):
        train("ppo", (DictActions(), _ConstantParams()), 10_000, progress=False)


def test_gaussian_heads_for_box_actions_and_their_log_probability():
    env, params = envs.make("Pendulum-v1")
    spec = envs.action_spec(env, params)
    assert spec.kind == "continuous" and spec.action_dim == 1 and spec.high == (2.0,)
    for std in ("fixed", "state_independent", "state_dependent"):
        agent = make_agent(agents.make_config("ppo", std=std, initial_log_std=-0.5),
                                 spec, (3,))
        state = agent.init(jax.random.PRNGKey(0), 1)
        obs = jnp.ones((5, 3))
        noise = jax.random.normal(jax.random.PRNGKey(1), (5, 1))
        actions, log_probs, _, _ = agent.act(state, obs, noise)
        outputs, _ = agent.policy_outputs(state.params, obs)
        mean, log_std = outputs[:, :1], outputs[:, 1:]
        np.testing.assert_allclose(log_std, -0.5, atol=0.05)
        expected = (-0.5 * ((actions - mean) / jnp.exp(log_std)) ** 2 - log_std
                    - 0.5 * jnp.log(2 * jnp.pi))[:, 0]
        np.testing.assert_allclose(log_probs, expected, rtol=1e-5, atol=1e-5)


@pytest.mark.learning
def test_a2c_and_reinforce_improve_on_cartpole():
    a2c = train("a2c", "CartPole-v1", 100_000, seeds=2, progress=False, evals=2)
    reinforce = train("reinforce", "CartPole-v1", 150_000, seeds=2, progress=False, evals=2)
    assert a2c.eval_return_mean >= 150
    assert reinforce.eval_return_mean >= 150


def test_run_save_writes_results_metrics_and_the_learning_curve(tmp_path):
    run = train("ppo", "CartPole-v1", 4 * 32 * 2, num_envs=4, rollout_length=32, seeds=2,
                progress=False, evals=2, eval_episodes=3)
    run.save(tmp_path)
    import json

    results = json.loads((tmp_path / "results.json").read_text())
    for key in ("algo", "env", "steps", "seeds", "eval_return_per_seed", "eval_return_mean",
                "eval_return_std", "wall_clock_s", "steps_per_second"):
        assert key in results
    assert results["seeds"] == 2 and len(results["eval_return_per_seed"]) == 2
    assert results["eval_return_mean"] == pytest.approx(np.mean(results["eval_return_per_seed"]))
    lines = (tmp_path / "metrics.csv").read_text().splitlines()
    assert lines[0].startswith("steps,run,") and len(lines) == 1 + 2 * 2
    assert (tmp_path / "learning_curve.png").stat().st_size > 5000
    assert dataclasses.asdict(run.config)["num_envs"] == 4
    from importlib.metadata import version

    assert pgax.__version__ == version("pgax") != "0.0.0+unknown"


@pytest.mark.parametrize(("name", "start"), [("rmsprop", 0.0), ("rmsprop_tf", 1.0)])
def test_rmsprop_steps_by_the_root_of_its_mean_square_from_its_start(name, start):
    # ν_n = 0.99 ν_{n−1} + 0.01 g_n² from ν_0 = start; the direction is g_n / sqrt(ν_n + ε).
    from pgax.agents.sgd import optimizer

    transform = optimizer(name)
    grads = [jnp.array([1e-3, -0.2, 3.0]), jnp.array([2e-3, 0.1, -1.0]),
             jnp.array([0.0, 0.5, 0.5])]
    state, nu = transform.init(jnp.zeros(3)), np.full(3, start)
    for g in grads:
        direction, state = transform.update(g, state)
        nu = 0.99 * nu + 0.01 * np.asarray(g, np.float64) ** 2
        np.testing.assert_allclose(direction, np.asarray(g) / np.sqrt(nu + 1e-5), rtol=1e-5)
    if name == "rmsprop_tf":  # a small gradient's first step is about the gradient itself
        first, _ = transform.update(jnp.array([1e-3]), transform.init(jnp.zeros(1)))
        assert float(first[0]) == pytest.approx(1e-3 / np.sqrt(0.99 + 1e-8 + 1e-5), rel=1e-5)


def test_epoch_orders_are_permutations_with_fresh_minibatches_each_epoch():
    from pgax.agents.sgd import epoch_orders

    orders = np.asarray(epoch_orders(jax.random.PRNGKey(0), 4, 2048))
    for row in orders:
        np.testing.assert_array_equal(np.sort(row), np.arange(2048))
    first = [set(block) for block in orders[0].reshape(4, -1)]
    second = [set(block) for block in orders[1].reshape(4, -1)]
    # A uniform random quarter shares about a quarter of its samples with each other quarter.
    overlaps = np.array([[len(a & b) / 512 for b in second] for a in first])
    assert np.all(np.abs(overlaps - 0.25) < 0.08)
    # Minibatches mix time steps and environments: not one contiguous run of the rollout.
    assert np.ptp(orders[0][:512] // 16) > 100


def test_uniform_permutation_is_uniform_and_breaks_ties_by_composing_rounds():
    from scipy import stats

    from pgax.agents.sgd import permutation_rounds, uniform_permutation

    assert [permutation_rounds(n) for n in (2, 2048, 300_000, 2**24)] == [2, 2, 3, 4]
    # All 120 orders of 5 items, 24,000 draws of one round: a chi-square test of uniformity.
    words = jax.random.bits(jax.random.PRNGKey(3), (24_000, 1, 5), jnp.uint32)
    drawn = np.asarray(jax.vmap(uniform_permutation)(words))
    codes = np.unique(drawn @ 5 ** np.arange(5), return_counts=True)[1]
    assert codes.size == 120 and stats.chisquare(codes).pvalue > 1e-3
    # Equal high bits: one round keeps index order; a second round with distinct words
    # decides the order.
    tied = jnp.full((1, 4), 0xABCDE000, jnp.uint32)
    np.testing.assert_array_equal(uniform_permutation(tied), [0, 1, 2, 3])
    second = jnp.asarray([[4 << 28, 3 << 28, 1 << 28, 2 << 28]], jnp.uint32)
    np.testing.assert_array_equal(uniform_permutation(jnp.concatenate([tied, second])),
                                  [2, 3, 1, 0])
    with pytest.raises(ValueError, match="too large to permute"):
        permutation_rounds(2**29)


def test_epoch_orders_stay_permutations_where_stride_times_index_passes_two_to_the_31():
    from pgax.agents.sgd import epoch_orders

    # 300,000 samples (e.g. 2,400 environments × 125 steps), not a power of two: strides of a
    # few thousand times indices near 300,000 overflowed int32 and repeated some samples.
    size = 300_000
    orders = np.asarray(epoch_orders(jax.random.PRNGKey(1), 4, size))
    for row in orders:
        assert np.unique(row).size == size and row.min() == 0 and row.max() == size - 1


def test_pgax_environments_plug_into_the_runner_and_aliasing_needs_a_stochastic_policy():
    kwargs = dict(seeds=2, evals=1, eval_episodes=16, progress=False)
    stochastic = train("a2c", "ShortCorridor", 20_000, greedy_eval=False, **kwargs)
    greedy = train("a2c", "ShortCorridor", 20_000, **kwargs)
    # v* = −11.66 at π(right) = 2 − √2; a deterministic policy never leaves the corridor.
    assert -20 < stochastic.eval_return_mean < -8
    assert greedy.eval_return_mean < -500
    assert stochastic.summary()["eval_policy"] == "stochastic"


def test_adaptive_kl_rule_halves_doubles_or_keeps_beta():
    from pgax.core.losses import adaptive_kl_coefficient

    target = 0.01
    cases = [(0.001, 0.5), (0.0066, 0.5), (0.0067, 1.0), (0.01, 1.0), (0.0149, 1.0),
             (0.0151, 2.0), (0.2, 2.0)]
    for kl, factor in cases:
        assert float(adaptive_kl_coefficient(1.0, kl, target)) == pytest.approx(factor), kl


def test_exact_kl_of_head_outputs_matches_distrax():
    import distrax

    from pgax.nets.networks import kl_divergence

    key_p, key_q = jax.random.split(jax.random.PRNGKey(3))
    p, q = jax.random.normal(key_p, (5, 4)), jax.random.normal(key_q, (5, 4))
    discrete = ActionSpec("discrete", num_actions=4)
    want = distrax.Categorical(logits=p).kl_divergence(distrax.Categorical(logits=q))
    np.testing.assert_allclose(kl_divergence(discrete, p, q), want, rtol=1e-5, atol=1e-6)
    continuous = ActionSpec("continuous", action_dim=2, low=(-1.0, -1.0), high=(1.0, 1.0))
    gaussian_p = distrax.MultivariateNormalDiag(p[:, :2], jnp.exp(p[:, 2:]))
    gaussian_q = distrax.MultivariateNormalDiag(q[:, :2], jnp.exp(q[:, 2:]))
    np.testing.assert_allclose(kl_divergence(continuous, p, q),
                               gaussian_p.kl_divergence(gaussian_q), rtol=1e-5, atol=1e-5)


def test_ppo_kl_update_moves_beta_by_the_kl_it_measures():
    from pgax.core.losses import adaptive_kl_coefficient
    from pgax.nets.networks import kl_divergence

    agent = _agent("ppo_kl", num_envs=2, rollout_length=6, minibatches=2, learning_rate=3e-2,
                   kl_coef=0.5)
    state = agent.init(jax.random.PRNGKey(0), 10)
    batch = _batch(jax.random.PRNGKey(4), agent, state)
    after, metrics = agent.update(state, batch, jax.random.PRNGKey(5))
    outputs, _ = agent.policy_outputs(after.params, batch.observations.reshape(-1, 4))
    d = float(jnp.mean(kl_divergence(agent.action_spec,
                                     batch.policy_outputs.reshape(-1, 3), outputs)))
    assert float(metrics["kl_after_update"]) == pytest.approx(d, rel=1e-4)
    assert d > 0
    assert float(after.own.kl_coef) == pytest.approx(float(adaptive_kl_coefficient(0.5, d, 0.01)))
    assert float(after.own.kl_coef) != 0.5  # this step size moves π far enough to change β


@pytest.mark.learning
def test_ppo_kl_learns_cartpole_far_above_a_random_policy():
    run = train("ppo_kl", "CartPole-v1", 150_000, seeds=2, progress=False, evals=2)
    assert run.eval_return_mean >= 150  # a random policy: about 22


def _pendulum_batch(agent, state, reward):
    key = jax.random.PRNGKey(6)
    batch = _batch(key, agent, state)
    return batch._replace(rewards=jnp.full_like(batch.rewards, reward),
                          terminated=jnp.zeros_like(batch.terminated),
                          truncated=jnp.zeros_like(batch.truncated))


def test_cacla_actor_moves_only_when_the_td_error_is_positive():
    spec = ActionSpec("continuous", action_dim=1, low=(-2.0,), high=(2.0,))
    agent = _agent("cacla", spec=spec, shape=(3,), num_envs=2, rollout_length=6,
                   learning_rate=1e-2)
    state = agent.init(jax.random.PRNGKey(0), 10)
    actor = ("actor_torso", "policy_head")
    # Rewards of −100 make every δ = r + γ v' − v negative: the actor must not move at all.
    after, _ = agent.update(state, _pendulum_batch(agent, state, -100.0), jax.random.PRNGKey(1))
    for name in actor:
        for x, y in zip(jax.tree.leaves(state.params["params"][name]),
                        jax.tree.leaves(after.params["params"][name]), strict=True):
            np.testing.assert_array_equal(x, y)
    critic_moved = any(not np.array_equal(x, y) for x, y in zip(
        jax.tree.leaves(state.params["params"]["critic_torso"]),
        jax.tree.leaves(after.params["params"]["critic_torso"]), strict=True))
    assert critic_moved
    # Rewards of +100: every δ > 0, and the actor's mean moves towards the actions taken.
    batch = _pendulum_batch(agent, state, 100.0)
    after, _ = agent.update(state, batch, jax.random.PRNGKey(1))
    obs = batch.observations.reshape(-1, 3)
    before_mean = agent.policy_outputs(state.params, obs)[0][:, 0]
    after_mean = agent.policy_outputs(after.params, obs)[0][:, 0]
    actions = batch.actions.reshape(-1)
    assert float(jnp.mean((actions - after_mean) ** 2)) < float(
        jnp.mean((actions - before_mean) ** 2))


def test_cacla_var_repeats_the_update_by_td_error_over_its_std():
    spec = ActionSpec("continuous", action_dim=1, low=(-2.0,), high=(2.0,))
    agent = _agent("cacla", spec=spec, shape=(3,), cacla_variance=True,
                   cacla_variance_rate=0.5)
    state = agent.init(jax.random.PRNGKey(0), 10)
    deltas = jnp.array([[-1.0, 0.5], [2.0, 3.5]])
    gate, after = agent.shape_advantages(state, deltas)
    variance = 0.5 * 1.0 + 0.5 * float(jnp.mean(deltas**2))
    assert float(after.own.td_variance) == pytest.approx(variance)
    expected = np.where(np.asarray(deltas) > 0, np.ceil(np.asarray(deltas) / variance**0.5), 0)
    np.testing.assert_allclose(gate, expected)
    with pytest.raises(ConfigError, match="Discrete"):
        train("cacla", "CartPole-v1", 10_000, progress=False)


@pytest.mark.learning
def test_cacla_learns_pendulum_far_above_a_random_policy():
    run = train("cacla", "Pendulum-v1", 300_000, seeds=1, progress=False, evals=1, gamma=0.95,
                normalize_observations=True, normalize_rewards=True)
    assert run.eval_return_mean > -700  # a uniformly random policy: about −1200


def test_conjugate_gradient_matches_a_direct_solve_of_the_fisher_system():
    from jax.flatten_util import ravel_pytree

    from pgax.agents.trpo import conjugate_gradient, join_actor, split_actor
    from pgax.nets.networks import kl_divergence

    agent = _agent("trpo", hidden_sizes=(4,), num_envs=2, rollout_length=6)
    state = agent.init(jax.random.PRNGKey(0), 10)
    batch = _batch(jax.random.PRNGKey(7), agent, state)
    obs, old = batch.observations.reshape(-1, 4), batch.policy_outputs.reshape(-1, 3)
    actor, rest = split_actor(state.params)
    flat, unravel = ravel_pytree(actor)

    def mean_kl(f):
        outputs = agent.policy_outputs(join_actor(unravel(f), rest), obs)[0]
        return jnp.mean(kl_divergence(agent.action_spec, old, outputs))

    fisher = jax.hessian(mean_kl)(flat) + 0.1 * jnp.eye(flat.size)
    v = jax.random.normal(jax.random.PRNGKey(8), flat.shape)
    fvp = jax.jvp(jax.grad(mean_kl), (flat,), (v,))[1] + 0.1 * v
    np.testing.assert_allclose(fvp, fisher @ v, rtol=1e-4, atol=1e-6)
    g = jax.random.normal(jax.random.PRNGKey(9), flat.shape)
    direct = np.linalg.solve(np.asarray(fisher, np.float64), np.asarray(g, np.float64))
    solved = conjugate_gradient(lambda p: fisher @ p, g, flat.size)
    np.testing.assert_allclose(solved, direct, rtol=2e-3, atol=2e-3 * np.abs(direct).max())


def test_trpo_step_keeps_the_kl_limit_and_improves_the_surrogate():
    from pgax.nets.networks import kl_divergence, log_prob

    agent = _agent("trpo", num_envs=4, rollout_length=16, max_kl=0.005)
    state = agent.init(jax.random.PRNGKey(0), 10)
    batch = _batch(jax.random.PRNGKey(10), agent, state, steps=16, envs_=4)
    after, metrics = agent.update(state, batch, jax.random.PRNGKey(11))
    assert float(metrics["trpo_accepted"]) == 1.0
    obs = batch.observations.reshape(-1, 4)
    old = batch.policy_outputs.reshape(-1, 3)
    new = agent.policy_outputs(after.params, obs)[0]
    kl = float(jnp.mean(kl_divergence(agent.action_spec, old, new)))
    assert 0 < kl <= 0.005 * (1 + 1e-5)
    advantages, _, _ = agent.advantages(state, batch)
    adv = advantages.reshape(-1)
    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    actions, old_log_probs = batch.actions.reshape(-1), batch.log_probs.reshape(-1)
    ratio = jnp.exp(log_prob(agent.action_spec, new, actions) - old_log_probs)
    assert float(jnp.mean(ratio * adv)) > 0.0  # the surrogate was 0 at π_old (normalised A)
    assert float(metrics["trpo_improvement"]) == pytest.approx(float(jnp.mean(ratio * adv)),
                                                              rel=1e-3, abs=1e-6)


def _trpo_inputs(agent, state, key, steps=16, envs_=4):
    batch = _batch(key, agent, state, steps=steps, envs_=envs_)
    advantages, _, _ = agent.advantages(state, batch)
    adv = advantages.reshape(-1)
    return (batch.observations.reshape(-1, 4), batch.actions.reshape(-1),
            batch.log_probs.reshape(-1), batch.policy_outputs.reshape(-1, 3),
            (adv - adv.mean()) / (adv.std() + 1e-8))


def _natural_step_against_closed_form(every: int, max_kl: float = 0.02,
                                      entropy_coef: float = 0.0, shrink: float = 0.5,
                                      shared: bool = False) -> int:
    """natural_policy_step's move against the closed form; returns the first accepted k."""
    from jax.flatten_util import ravel_pytree

    from pgax.agents.trpo import join_actor, natural_policy_step, split_actor
    from pgax.nets.networks import kl_divergence, log_prob

    agent = _agent("trpo", hidden_sizes=(3,), num_envs=4, rollout_length=16, max_kl=max_kl,
                   cg_iterations=100, fisher_subsample=every, entropy_coef=entropy_coef,
                   line_search_shrink=shrink, shared_torso=shared)
    state = agent.init(jax.random.PRNGKey(0), 10)
    obs, actions, old_log_probs, old, adv = _trpo_inputs(agent, state, jax.random.PRNGKey(3))
    # The closed form runs the whole network on the observations for every candidate.
    actor, rest = split_actor(state.params, shared)
    flat, unravel = ravel_pytree(actor)
    assert flat.size <= 100  # so that 100 CG iterations are exact

    def outputs(f, o=obs):
        return agent.policy_outputs(join_actor(unravel(f), rest), o)[0]

    def mean_kl(f, o=obs, reference=old):
        return jnp.mean(kl_divergence(agent.action_spec, reference, outputs(f, o)))

    def surrogate(f):
        probabilities = jax.nn.softmax(outputs(f))  # three actions: a softmax over logits
        entropy = -jnp.sum(probabilities * jnp.log(probabilities), axis=-1)
        return jnp.mean(jnp.exp(log_prob(agent.action_spec, outputs(f), actions)
                                - old_log_probs) * adv) + entropy_coef * jnp.mean(entropy)

    fisher = np.asarray(jax.hessian(lambda f: mean_kl(f, obs[::every], old[::every]))(flat),
                        np.float64) + 0.1 * np.eye(flat.size)
    g = np.asarray(jax.grad(surrogate)(flat), np.float64)
    x = np.linalg.solve(fisher, g)
    full = np.sqrt(2 * max_kl / (x @ fisher @ x)) * x
    accepted = [k for k in range(10)
                if float(mean_kl(flat + shrink ** k * full)) <= max_kl
                and float(surrogate(flat + shrink ** k * full) - surrogate(flat)) > 0]
    after, metrics = natural_policy_step(agent, state.params, obs, actions, old_log_probs,
                                         old, adv)
    moved = np.asarray(ravel_pytree(split_actor(after, shared)[0])[0] - flat, np.float64)
    assert accepted and float(metrics["trpo_accepted"]) == 1.0
    assert float(metrics["trpo_step_fraction"]) == pytest.approx(shrink ** accepted[0])
    np.testing.assert_allclose(moved, shrink ** accepted[0] * full, rtol=2e-3,
                               atol=2e-3 * np.abs(full).max())
    return accepted[0]


def test_trpo_step_is_the_closed_form_natural_step_with_the_first_fraction_accepted():
    # With as many CG iterations as actor parameters, CG solves (F + λI)x = g exactly, so the
    # step is a fraction 2^−k of √(2δ / xᵀ(F+λI)x)·x for the first k that keeps KL̄ ≤ δ and
    # improves L; F is the Hessian of KL̄ over the samples the Fisher uses (every k-th).
    # Measured: the full step for the whole batch and for every 3rd sample; a Fisher of 4
    # samples (every 16th) underestimates the batch's KL̄, so its full step breaks δ and is
    # halved once.
    assert [_natural_step_against_closed_form(every) for every in (1, 3, 16)] == [0, 0, 1]
    # An entropy bonus (OpenAI Baselines' entcoeff) is part of the surrogate, its gradient
    # and the line search's improvement.
    assert _natural_step_against_closed_form(1, entropy_coef=0.5) == 0
    # sb3-contrib's line search (the mujoco preset's) shrinks a rejected step by 0.8, not ½:
    # the full step that broke δ is accepted at 0.8² = 0.64 of its length, more than ½.
    assert _natural_step_against_closed_form(16, shrink=0.8) == 2
    # With a shared torso (the Atari family's) the step moves the policy head alone, and is
    # the closed form's over the head's parameters with the torso held.
    assert _natural_step_against_closed_form(16, shared=True) == 1


def test_trpo_refuses_a_line_search_shrink_outside_zero_to_one():
    for bad in (0.0, 1.0, 1.5, -0.5, float("nan")):
        with pytest.raises(ConfigError, match=f"line_search_shrink is {bad!r}; it must be a "
                                              r"number in \(0, 1\)"):
            agents.make_config("trpo", line_search_shrink=bad)


def test_trpo_with_a_shared_torso_steps_the_head_and_its_kl_term_holds_the_policy():
    # With a shared torso the trust-region step moves the policy head alone; the critic's
    # epochs then train the torso, and β·KL(π_after ‖ π) keeps that from moving the policy.
    from pgax.agents.trpo import natural_policy_step
    from pgax.nets.networks import kl_divergence

    def parts(params):
        inner = params["params"]
        return {k: np.concatenate([np.ravel(x) for x in jax.tree.leaves(inner[k])])
                for k in ("actor_torso", "policy_head", "value_head")}

    finals, drifts = {}, {}
    for coef in (0.0, 1.0):
        agent = _agent("trpo", shared_torso=True, num_envs=4, rollout_length=16, max_kl=0.01,
                       epochs=10, minibatches=2, learning_rate=1e-2, torso_kl_coef=coef)
        state = agent.init(jax.random.PRNGKey(0), 10)
        obs, actions, old_log_probs, old, adv = _trpo_inputs(agent, state,
                                                             jax.random.PRNGKey(3))
        stepped, metrics = natural_policy_step(agent, state.params, obs, actions,
                                               old_log_probs, old, adv)
        before, moved = parts(state.params), parts(stepped)
        assert float(metrics["trpo_accepted"]) == 1.0
        np.testing.assert_array_equal(moved["actor_torso"], before["actor_torso"])
        np.testing.assert_array_equal(moved["value_head"], before["value_head"])
        assert np.abs(moved["policy_head"] - before["policy_head"]).max() > 1e-4
        after_step = agent.policy_outputs(stepped, obs)[0]
        assert 0 < float(jnp.mean(kl_divergence(agent.action_spec, old, after_step))) <= 0.0101
        batch = _batch(jax.random.PRNGKey(3), agent, state, steps=16, envs_=4)
        updated, _ = agent.update(state, batch, jax.random.PRNGKey(4))
        finals[coef] = parts(updated.params)
        assert np.abs(finals[coef]["actor_torso"] - before["actor_torso"]).max() > 1e-4
        drifts[coef] = float(jnp.mean(kl_divergence(
            agent.action_spec, after_step, agent.policy_outputs(updated.params, obs)[0])))
    # β = 0: the critic's loss never reads the head, so the head is the step's own.
    np.testing.assert_allclose(finals[0.0]["policy_head"], moved["policy_head"], atol=1e-7)
    # Measured: KL(π_after ‖ π) 1.5e-3 with β = 0, 2.8e-4 with β = 1.
    assert drifts[1.0] < 0.5 * drifts[0.0], drifts


def test_trpo_refuses_a_fisher_subsample_larger_than_its_batch():
    with pytest.raises(ConfigError, match="fisher_subsample is 65, more than the 64 samples"):
        agents.make_config("trpo", num_envs=4, rollout_length=16, fisher_subsample=65)
    with pytest.raises(ConfigError, match="fisher_subsample"):
        agents.make_config("trpo", fisher_subsample=0)
    with pytest.raises(ConfigError, match="entropy_coef"):
        agents.make_config("trpo", entropy_coef=-0.1)


@pytest.mark.learning
def test_kl_pg_improves_on_its_reference_while_staying_close_to_it():
    reference = train("ppo", "CartPole-v1", 4096, seeds=1, num_envs=4, progress=False,
                      evals=1, eval_episodes=32, preset="none")  # a weak policy
    kwargs = dict(seeds=2, progress=False, evals=2, eval_episodes=32,
                  reference_params=reference.params(0))
    careful = train("kl_pg", "CartPole-v1", 100_000, kl_coef=1.0, **kwargs)
    free = train("kl_pg", "CartPole-v1", 100_000, kl_coef=1e-9, **kwargs)
    careful_kl = float(np.nanmax(careful.metrics["kl"]))
    assert careful.eval_return_mean > 1.5 * reference.eval_return_mean
    assert careful_kl < 0.03  # measured: 0.0135 and 0.0166 for the two seeds
    assert float(np.nanmax(free.metrics["kl"])) > 2 * careful_kl
    with pytest.raises(ConfigError, match="ppo has no reference policy"):
        train("ppo", "CartPole-v1", 4096, num_envs=4, progress=False,
              reference_params=reference.params(0))
    with pytest.raises(ConfigError, match="kl_reference"):
        train("kl_pg", "CartPole-v1", 4096, num_envs=4, progress=False, kl_reference="old",
              reference_params=reference.params(0))


def test_a_cnn_agent_trains_in_compiled_iterations_to_the_one_program_result():
    """CNN torsos run a chunk as a Python loop of compiled iterations with unrolled updates
    (pgax.runners.compiled.IteratedChunk); the parameters must be those of the one-program
    lax.scan."""
    overrides = dict(torso="minatar_cnn", num_envs=4, rollout_length=8, epochs=2,
                     minibatches=2)
    iterations, seeds = 3, 2
    run = train("ppo", "Breakout-MinAtar", 4 * 8 * iterations, seeds=seeds, evals=1,
                eval_episodes=1, progress=False, preset="none", **overrides)
    runner, _ = make_runner("ppo", "Breakout-MinAtar", agents.make_config("ppo", **overrides))
    keys = jax.random.split(jax.random.PRNGKey(0), seeds)
    state = jax.jit(lambda k: jax.lax.map(lambda key: runner.init(key, iterations, {}), k))(keys)
    state, metrics = jax.jit(jax.vmap(lambda s: runner.run(s, iterations)))(state)
    expected = jax.tree.leaves(state.agent.params)
    found = jax.tree.leaves(run.final_state.agent.params)
    assert len(found) == len(expected)
    for a, b in zip(found, expected, strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-4, atol=1e-5)
    assert run.metrics["policy_loss"].shape == (iterations, seeds)
    np.testing.assert_allclose(run.metrics["value_loss"], np.asarray(metrics["value_loss"]).T,
                               rtol=1e-4, atol=1e-6)
    # and the parameters moved: the comparison is not of two untrained networks
    initial = jax.tree.leaves(jax.jit(lambda k: jax.lax.map(
        lambda key: runner.init(key, iterations, {}), k))(keys).agent.params)
    assert max(float(np.abs(np.asarray(a) - np.asarray(b)).max())
               for a, b in zip(found, initial, strict=True)) > 1e-4


def test_the_residual_critic_adds_the_gradient_through_the_next_states_value():
    # ∇ ½(G(w) − v_w(S))² − ∇ ½(sg G − v_w(S))² = ∇ ½(G(w) − sg v(S))², G = R + γ_t v_w(S').
    from pgax.agents.base import Minibatch
    from pgax.spaces import ActionSpec

    spec = ActionSpec("discrete", num_actions=2)
    residual = agents.make_agent(agents.make_config(
        "a2c", num_envs=2, rollout_length=4, critic_loss="residual", hidden_sizes=(8,)),
        spec, (3,))
    semi = agents.make_agent(agents.make_config("a2c", num_envs=2, rollout_length=4,
                                                hidden_sizes=(8,)), spec, (3,))
    state = residual.init(jax.random.PRNGKey(0), 10)
    keys = jax.random.split(jax.random.PRNGKey(1), 4)
    n = 8
    obs, next_obs = jax.random.normal(keys[0], (n, 3)), jax.random.normal(keys[1], (n, 3))
    outputs, values = residual.policy_outputs(state.params, obs)
    rewards = jax.random.normal(keys[2], (n,))
    discounts = 0.99 * (jax.random.uniform(keys[3], (n,)) > 0.3)  # some terminal steps
    actions = jnp.arange(n) % 2
    minibatch = Minibatch(obs, actions, jnp.full(n, -0.7), values, jnp.ones(n), jnp.zeros(n),
                          jnp.ones(n), outputs, rewards=rewards, next_observations=next_obs,
                          discounts=discounts)
    grad_residual = jax.grad(lambda p: residual.loss(p, state, minibatch)[0])(state.params)
    fixed = residual.residual_targets(state.params, minibatch).targets  # G at the current w
    grad_semi = jax.grad(lambda p: semi.loss(p, state, minibatch._replace(targets=fixed))[0])(
        state.params)

    def through_next(p):
        g = rewards + discounts * residual.policy_outputs(p, next_obs)[1]
        v = jax.lax.stop_gradient(residual.policy_outputs(p, obs)[1])
        return 0.5 * jnp.mean((g - v) ** 2)

    want = jax.tree.map(lambda a, b: a + residual.config.value_coef * b, grad_semi,
                        jax.grad(through_next)(state.params))
    for got, expected in zip(jax.tree.leaves(grad_residual), jax.tree.leaves(want),
                             strict=True):
        np.testing.assert_allclose(got, expected, rtol=1e-4, atol=1e-6)
    extra = jax.tree.leaves(jax.grad(through_next)(state.params))
    assert sum(float(jnp.abs(leaf).sum()) for leaf in extra) > 1e-3  # the term is not empty


def test_the_residual_critic_is_refused_where_it_cannot_apply():
    with pytest.raises(pgax.ConfigError, match="critic_loss is 'residual', which needs v"):
        agents.make_config("a2c", critic_loss="residual", core="gru")
    with pytest.raises(pgax.ConfigError, match="has no clipped form"):
        agents.make_config("ppo", critic_loss="residual", value_clip_eps=0.2)
    run = pgax.train("a2c", "CartPole-v1", 4096, critic_loss="residual", progress=False,
                     evals=1, eval_episodes=1)
    assert np.isfinite(run.metrics["value_loss"]).all()
