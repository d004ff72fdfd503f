"""Bounded Gaussian actions (clip or tanh) and CACLA's invariance to the reward scale."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gymnax.environments.classic_control.pendulum import Pendulum

from pgax import agents, envs
from pgax.agents import make_agent
from pgax.api import make_runner, train
from pgax.core import distributions
from pgax.nets.networks import ActionSpec, env_action, log_abs_det_squash, log_prob

BOX = ActionSpec("continuous", action_dim=2, low=(-2.0, 0.0), high=(2.0, 1.0), bounds="tanh")


def test_squashed_log_probability_matches_distrax_and_integrates_to_one():
    mean = jnp.array([[0.3, -1.2], [2.5, 0.1]])
    log_std = jnp.array([[-0.4, 0.2], [0.5, -1.0]])
    outputs = jnp.concatenate([mean, log_std], axis=-1)
    pre_tanh = jnp.array([[0.1, -1.5], [2.0, 0.7]])
    ours = log_prob(BOX, outputs, pre_tanh)
    a = env_action(BOX, pre_tanh)
    # Independent: distrax's affine ∘ tanh bijector on the diagonal Gaussian
    # (pgax.core.distributions), scored at the squashed action itself.
    reference = distributions.tanh_squashed_gaussian(mean, log_std, jnp.array(BOX.low),
                                                     jnp.array(BOX.high))
    np.testing.assert_allclose(ours, reference.log_prob(a), rtol=1e-4, atol=1e-4)
    # The environment gets mid + half·tanh(u), inside the box.
    np.testing.assert_allclose(a, jnp.array([0.0, 0.5]) + jnp.array([2.0, 0.5])
                               * jnp.tanh(pre_tanh), rtol=1e-6)
    # A 1-D squashed density integrates to 1 over the box (−2, 2).
    spec = ActionSpec("continuous", action_dim=1, low=(-2.0,), high=(2.0,), bounds="tanh")
    grid = np.linspace(-2 + 1e-4, 2 - 1e-4, 200_001)
    u = jnp.arctanh(jnp.asarray(grid / 2.0, jnp.float32))[:, None]
    density = np.asarray(jnp.exp(log_prob(spec, jnp.array([[0.8, -0.3]]), u)))
    assert abs(float(np.trapezoid(density, grid)) - 1.0) < 1e-3
    # Far in the tails the log-Jacobian stays finite (no log(0)).
    assert np.all(np.isfinite(log_abs_det_squash(spec, jnp.array([[40.0], [-40.0]]))))


def test_tanh_bounds_reach_the_agents_and_keep_actions_in_the_box():
    run_, _ = make_runner("ppo", "Pendulum-v1", action_bounds="tanh", num_envs=4,
                          rollout_length=16)
    assert run_.agent.action_spec.bounds == "tanh"
    state = run_.init(jax.random.PRNGKey(0), 1)
    _, batch, _ = run_.rollout(state)
    taken = env_action(run_.agent.action_spec, batch.actions)
    assert float(jnp.max(jnp.abs(taken))) <= 2.0
    # The stored log-probability is the squashed one: Gaussian minus the log-Jacobian.
    outputs = batch.policy_outputs
    plain = dataclasses.replace(run_.agent.action_spec, bounds="clip")
    np.testing.assert_allclose(
        batch.log_probs,
        log_prob(plain, outputs, batch.actions)
        - log_abs_det_squash(run_.agent.action_spec, batch.actions), rtol=1e-5, atol=1e-5)


@pytest.mark.learning
def test_ppo_with_tanh_squashed_actions_learns_pendulum():
    run = train("ppo", "Pendulum-v1", 200_000, seeds=1, progress=False, evals=1,
                action_bounds="tanh", num_envs=16, rollout_length=128, epochs=10,
                minibatches=8, gamma=0.95, learning_rate=1e-3, entropy_coef=0.0,
                normalize_observations=True, normalize_rewards=True)
    assert run.eval_return_mean > -600  # a uniformly random policy: about −1200


class ScaledPendulum(Pendulum):
    """Pendulum-v1 with every reward multiplied by `scale`."""

    def __init__(self, scale: float):
        super().__init__()
        self.scale = scale

    def step_env(self, key, state, action, params):
        obs, state, reward, done, info = super().step_env(key, state, action, params)
        return obs, state, reward * self.scale, done, info


def test_cacla_trajectory_is_unchanged_when_rewards_are_scaled():
    """CACLA's actor sees only the sign of δ, so rewards × c with a critic that is c× the
    original (initial weights × c; a linear critic under plain gradient steps then stays c×,
    since δ and its gradient scale by c) gives the very same actor and actions. c = 4, a power
    of two, keeps every floating-point product exact, so the test asks for bit-identity."""
    scale = 4.0
    settings = dict(optimizer="sgd", max_grad_norm=None, hidden_sizes=(), learning_rate=1e-2,
                    num_envs=4, rollout_length=16, epochs=2, minibatches=2)
    base, _ = make_runner("cacla", "Pendulum-v1", **settings)
    env_params = base.env_params
    scaled, _ = make_runner("cacla", (ScaledPendulum(scale), env_params), **settings)
    state = base.init(jax.random.PRNGKey(3), 20)
    head = state.agent.params["params"]["value_head"]
    scaled_params = {"params": dict(state.agent.params["params"],
                                    value_head=jax.tree.map(lambda w: w * scale, head))}
    scaled_state = state._replace(agent=state.agent._replace(params=scaled_params))
    after, metrics = jax.jit(lambda s: base.run(s, 20))(state)
    after_scaled, metrics_scaled = jax.jit(lambda s: scaled.run(s, 20))(scaled_state)
    actor = ("actor_torso", "policy_head")
    p, q = after.agent.params["params"], after_scaled.agent.params["params"]
    moved = False
    for name in actor:
        if name not in p:
            continue
        for x, y, x0 in zip(jax.tree.leaves(p[name]), jax.tree.leaves(q[name]),
                            jax.tree.leaves(state.agent.params["params"][name]), strict=True):
            np.testing.assert_array_equal(x, y)
            moved = moved or not np.array_equal(x, x0)
    assert moved  # the actor did learn something, identically in both runs
    for x, y in zip(jax.tree.leaves(p["value_head"]), jax.tree.leaves(q["value_head"]),
                    strict=True):
        np.testing.assert_allclose(y, scale * x, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(metrics_scaled["episode_return"],
                               scale * np.asarray(metrics["episode_return"]), rtol=1e-5)


def test_cacla_rejects_nothing_it_can_use_and_names_a_bad_optimizer():
    from pgax.errors import ConfigError

    with pytest.raises(ConfigError, match="optimizer"):
        agents.make_config("cacla", optimizer="lion")
    spec = envs.action_spec(*envs.make("Pendulum-v1"))
    agent = make_agent(agents.make_config("cacla", optimizer="sgd"), spec, (3,))
    assert agent.init(jax.random.PRNGKey(0), 1).opt_state == ()


@pytest.mark.learning
def test_cacla_reaches_the_flag_of_mountain_car_continuous():
    # Never reaching the flag scores at most 0 (the zero action) and a uniformly random
    # policy about −33; reaching it is worth +100 minus the fuel. Whether a seed's
    # exploration finds the flag is luck: two seeds, held to a mean above 50, passed on one
    # CPU and failed on another (2026-12-25, AVX2: both seeds near 0 in the suite's
    # configuration, 93.9 and −99.6 with the same two devices outside it). Of 8 seeds, 6
    # reached it (93.6-94.1; the others 11.4 and −0.2). So: at least 3 of 12, which a run
    # that finds the flag six times in ten misses about once in 300, and which a policy that
    # never finds it cannot pass.
    run = train("cacla", "MountainCarContinuous-v0", 600_000, seeds=12, progress=False,
                evals=1, normalize_observations=True)
    reached = sum(r > 50 for r in run.eval_return_per_seed)
    assert reached >= 3, run.eval_return_per_seed


@pytest.mark.parametrize("algo, std, bounds", [
    ("ppo", "state_dependent", "tanh"),
    ("ppo_kl", "fixed", "tanh"),
    ("trpo", "state_independent", "tanh"),
    ("kl_pg", "state_dependent", "clip"),
    ("a2c", "fixed", "clip"),
    ("reinforce", "state_independent", "tanh"),
    ("cacla", "state_independent", "clip"),
])
def test_every_agent_acts_in_a_box_with_each_kind_of_sigma_and_bounds(algo, std, bounds):
    extra = {"rollout_length": 200} if algo == "reinforce" else {"rollout_length": 16}
    runner, _ = make_runner(algo, "Pendulum-v1", std=std, action_bounds=bounds, num_envs=4,
                            minibatches=1 if algo in ("a2c", "reinforce", "kl_pg") else 2,
                            initial_log_std=-0.5, **extra)
    state = runner.init(jax.random.PRNGKey(0), 2)
    state, metrics = jax.jit(lambda s: runner.run(s, 2))(state)
    assert all(np.all(np.isfinite(np.asarray(v))) for k, v in metrics.items()
               if k not in ("episode_return", "episode_length", "explained_variance"))
    _, batch, _ = runner.rollout(state)
    taken = env_action(runner.agent.action_spec, batch.actions)
    assert float(jnp.max(jnp.abs(taken))) <= 2.0
    log_std = batch.policy_outputs[..., 1]
    if std == "fixed":
        np.testing.assert_allclose(log_std, -0.5)
    elif std == "state_independent":
        assert float(jnp.std(log_std)) < 1e-6  # one σ for every state
    else:
        assert float(jnp.std(log_std)) > 0  # σ(s) varies with the state
