"""The host runner: Gymnasium (serial, sync, async), envpool, MuJoCo and Atari environments."""

import subprocess
import sys
import textwrap

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pgax import train
from pgax.agents import make_agent, make_config
from pgax.api import make_runner
from pgax.core.normalization import update_running_mean_std
from pgax.envs.host import ActionMap, action_spec_of, make_host
from pgax.errors import ConfigError
from pgax.nets.networks import ActionSpec, entropy, kl_divergence, log_prob
from pgax.runners.build import make_host_runner
from pgax.runners.host import HostRunner, NumpyPolicy, RolloutData


class ConstantReward(gym.Env):
    """One state, reward 1 every step, never terminal; a TimeLimit of 8 steps cuts it."""

    observation_space = gym.spaces.Box(0.0, 1.0, (1,), np.float32)
    action_space = gym.spaces.Discrete(2)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        return np.ones(1, np.float32), {}

    def step(self, action):
        return np.ones(1, np.float32), 1.0, False, False, {}


def constant_reward_with_time_limit():
    return gym.wrappers.TimeLimit(ConstantReward(), max_episode_steps=8)


class PatternBandit(gym.Env):
    """A Dict observation and a MultiDiscrete([3, 2]) action; reward 1 only for (2, 1)."""

    observation_space = gym.spaces.Dict({"cue": gym.spaces.Box(-1.0, 1.0, (2,), np.float32),
                                         "colour": gym.spaces.Discrete(3)})
    action_space = gym.spaces.MultiDiscrete([3, 2])

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        return {"cue": np.zeros(2, np.float32), "colour": 1}, {}

    def step(self, action):
        reward = float(action[0] == 2 and action[1] == 1)
        return {"cue": np.zeros(2, np.float32), "colour": 1}, reward, True, False, {}


@pytest.mark.learning
def test_host_ppo_solves_gymnasium_cartpole_like_the_compiled_runner():
    # The compiled runner's test asks 475 of PPO with its defaults (test_agents.py). Here one
    # seed must reach it and every seed 400 at one of the four evaluations, which see only
    # snapshots of a moving curve: of 16 seeds (2026-12-23, eight under each of two random
    # streams) 15 reached 500 and one peaked at 445 between them. The final evaluation may
    # have dipped after (PPO on CartPole does: one of six seeds here fell from 500 to 183-285,
    # another to 452, with float rounding on another CPU enough to move which), so it is held
    # to 300. A random policy scores ~22.
    run = train("ppo", "gymnasium:CartPole-v1", 300_000, seeds=2, evals=4, eval_episodes=8,
                progress=False)
    assert run.runner == "host"
    per_evaluation = run.eval_returns.mean(axis=-1)  # [evaluations, seeds]
    best = per_evaluation.max(axis=0)
    assert best.max() >= 475 and best.min() >= 400, per_evaluation
    assert run.eval_return_mean >= 300, per_evaluation
    assert np.nanmean(run.metrics["episode_return"][-3:]) >= 300


def test_host_and_compiled_runner_make_the_same_update_from_the_same_rollout():
    compiled, _ = make_runner("ppo", "CartPole-v1", num_envs=4, rollout_length=32)
    state = compiled.init(jax.random.PRNGKey(3), 10)
    _, batch, _ = jax.jit(compiled.rollout)(state)
    key = jax.random.PRNGKey(11)
    expected, expected_metrics = jax.jit(compiled.agent.update)(state.agent, batch, key)

    host = HostRunner(compiled.agent, make_host("gymnasium:CartPole-v1", 4))
    data = RolloutData(np.asarray(batch.observations), np.asarray(batch.actions),
                       np.asarray(batch.rewards), np.asarray(batch.terminated),
                       np.asarray(batch.truncated), np.asarray(batch.next_observations),
                       np.zeros(batch.rewards.shape, np.float32))
    updated, metrics = host.update(state.agent, data, key)
    for got, want in zip(jax.tree.leaves(updated.params), jax.tree.leaves(expected.params),
                         strict=True):
        np.testing.assert_allclose(got, want, atol=2e-5)
    assert float(metrics["policy_loss"]) == pytest.approx(
        float(expected_metrics["policy_loss"]), abs=1e-5)
    # The update really moved the parameters: the comparison is not of two copies of θ_old.
    moved = max(float(jnp.max(jnp.abs(a - b))) for a, b in zip(
        jax.tree.leaves(updated.params), jax.tree.leaves(state.agent.params), strict=True))
    assert moved > 1e-4


def test_truncation_through_a_gymnasium_time_limit_bootstraps():
    # Stable-Baselines3's infinite-horizon test through a real gymnasium TimeLimit: the
    # critic must learn 1/(1 − γ) = 50, not the ≈ 4.4 of treating the cut as terminal.
    gamma = 0.98
    run = train("a2c", constant_reward_with_time_limit, 4 * 16 * 3000, seeds=1, evals=1,
                eval_episodes=1, progress=False, gamma=gamma, num_envs=4, rollout_length=16,
                learning_rate=3e-3, hidden_sizes=(16,))
    agent = make_agent(run.config, ActionSpec("discrete", num_actions=2), (1,))
    network = agent.network
    value = float(network.apply(run.params(0), jnp.ones((1, 1)), method=network.value)[0])
    assert value == pytest.approx(1.0 / (1.0 - gamma), rel=0.1)


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_gymnasium_vector_envs_give_the_serial_loop_steps(mode):
    serial = make_host("gymnasium:CartPole-v1", 3, seed=5, vectorization="serial")
    other = make_host("gymnasium:CartPole-v1", 3, seed=5, vectorization=mode)
    try:
        np.testing.assert_array_equal(serial.reset(), other.reset())
        rng = np.random.default_rng(0)
        ended = 0
        for _ in range(80):
            actions = rng.integers(0, 2, 3)
            a, b = serial.step(actions), other.step(actions)
            for field in ("observations", "next_observations", "rewards", "terminated",
                          "truncated"):
                np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
            assert a.finished == b.finished
            ended += len(a.finished)
            done = a.terminated | a.truncated
            # Where an episode ended, the agent continues from a fresh start, while the
            # transition keeps the true final observation.
            if done.any():
                assert np.all(np.abs(a.observations[done]) <= 0.05)
                assert not np.array_equal(a.observations[done], a.next_observations[done])
        assert ended >= 3
    finally:
        serial.close()
        other.close()


def test_multidiscrete_distribution_matches_independent_parts():
    spec = ActionSpec.multi_discrete([3, 2])
    rng = np.random.default_rng(0)
    outputs = jnp.asarray(rng.normal(size=(5, spec.num_actions)), jnp.float32)
    others = jnp.asarray(rng.normal(size=(5, spec.num_actions)), jnp.float32)
    actions = jnp.asarray(np.stack([rng.integers(0, 3, 5), rng.integers(0, 2, 5)], -1))

    def parts(out):
        out = np.asarray(out).reshape(5, 2, 3)
        first = np.exp(out[:, 0]) / np.exp(out[:, 0]).sum(-1, keepdims=True)
        second = np.exp(out[:, 1, :2]) / np.exp(out[:, 1, :2]).sum(-1, keepdims=True)
        return first, second

    p1, p2 = parts(outputs)
    q1, q2 = parts(others)
    rows = np.arange(5)
    want_log_prob = np.log(p1[rows, actions[:, 0]]) + np.log(p2[rows, actions[:, 1]])
    np.testing.assert_allclose(log_prob(spec, outputs, actions), want_log_prob, rtol=1e-5)
    want_entropy = -(p1 * np.log(p1)).sum(-1) - (p2 * np.log(p2)).sum(-1)
    np.testing.assert_allclose(entropy(spec, outputs), want_entropy, rtol=1e-5)
    want_kl = (p1 * np.log(p1 / q1)).sum(-1) + (p2 * np.log(p2 / q2)).sum(-1)
    np.testing.assert_allclose(kl_divergence(spec, outputs, others), want_kl, rtol=1e-4,
                               atol=1e-6)


@pytest.mark.learning
def test_ppo_learns_a_multidiscrete_action_from_a_dict_observation():
    envs = make_host(PatternBandit, 2)
    assert envs.observation_shape == (5,)  # the Box's 2 numbers and a one-hot of 3
    assert action_spec_of(envs.action_space).nvec == (3, 2)
    run = train("ppo", PatternBandit, 8 * 16 * 40, seeds=1, evals=1, eval_episodes=4,
                progress=False, num_envs=8, rollout_length=16, learning_rate=3e-3)
    # A uniform policy earns 1/6.
    assert run.eval_return_mean == 1.0
    assert np.nanmean(run.metrics["episode_return"][-5:]) >= 0.8


@pytest.mark.parametrize("std", ["fixed", "state_independent", "state_dependent"])
@pytest.mark.parametrize("discrete", [False, True])
def test_numpy_policy_gives_the_network_outputs(std, discrete):
    spec = (ActionSpec("discrete", num_actions=4) if discrete else
            ActionSpec("continuous", action_dim=2, low=(-1.0, -1.0), high=(1.0, 1.0)))
    config = make_config("ppo", std=std, normalize_observations=True, activation="relu",
                         hidden_sizes=(32, 16))
    agent = make_agent(config, spec, (3,))
    state = agent.init(jax.random.PRNGKey(1), 10)
    params = jax.tree.map(lambda x: x + 0.1 * jax.random.normal(jax.random.PRNGKey(2), x.shape),
                          state.params)  # move every head away from its near-zero start
    stats = state.observation_stats._replace(mean=jnp.array([0.5, -1.0, 2.0]),
                                             var=jnp.array([4.0, 0.25, 1.0]))
    state = state._replace(params=params, observation_stats=stats)
    raw = np.random.default_rng(3).normal(size=(7, 3)).astype(np.float32) * 3
    from pgax.core.normalization import normalize

    want, _ = agent.policy_outputs(params, normalize(stats, raw))
    policy = NumpyPolicy(agent, state)
    np.testing.assert_allclose(policy.outputs(raw), want, atol=1e-5)
    noise = np.random.default_rng(4).normal(size=(7, spec.num_actions or 2)).astype(np.float32)
    sampled = policy.sample(raw, noise)
    if discrete:
        np.testing.assert_array_equal(sampled, np.argmax(np.asarray(want) + noise, -1))
    else:
        mean, log_std = np.split(np.asarray(want), 2, -1)
        np.testing.assert_allclose(sampled, mean + np.exp(log_std) * noise, atol=1e-5)


def test_action_map_clips_squashes_and_shifts():
    box = gym.spaces.Box(np.array([-2.0, 0.0]), np.array([2.0, 1.0]))
    spec = action_spec_of(box)
    u = np.array([[3.0, -1.0], [0.0, 0.5]], np.float32)
    np.testing.assert_allclose(ActionMap(spec, box)(u), [[2.0, 0.0], [0.0, 0.5]])
    squash = ActionMap(ActionSpec(**{**spec.__dict__, "bounds": "tanh"}), box)
    np.testing.assert_allclose(squash(u), [[2 * np.tanh(3.0), 0.5 + 0.5 * np.tanh(-1.0)],
                                           [0.0, 0.5 + 0.5 * np.tanh(0.5)]], rtol=1e-6)
    shifted = gym.spaces.Discrete(3, start=-1)
    np.testing.assert_array_equal(ActionMap(action_spec_of(shifted), shifted)(np.array([0, 2])),
                                  [-1, 1])


def test_normalisation_statistics_live_in_the_agent_state():
    run = train("ppo", "gymnasium:Pendulum-v1", 2 * 64 * 3, seeds=1, evals=1,
                eval_episodes=1, progress=False, num_envs=2, rollout_length=64,
                normalize_observations=True, normalize_rewards=True)
    stats = run.final_state.agent.observation_stats
    # The first observations, then every observation of the three rollouts.
    assert float(stats.count[0]) == pytest.approx(2 + 2 * 64 * 3, abs=1e-3)
    assert 0.1 < float(jnp.min(stats.var[0])) and float(jnp.max(jnp.abs(stats.mean[0]))) < 8
    assert float(run.final_state.agent.return_stats.count[0]) == pytest.approx(
        2 * 64 * 3, abs=1e-3)


def test_host_errors_name_the_problem():
    with pytest.raises(ConfigError, match="not known"):
        train("ppo", "NoSuchEnvironment-v3", 10_000, progress=False)
    with pytest.raises(ConfigError, match="Discrete action space"):
        train("cacla", "gymnasium:CartPole-v1", 10_000, progress=False)

    class TupleActions(ConstantReward):
        action_space = gym.spaces.Tuple((gym.spaces.Discrete(2), gym.spaces.Discrete(2)))

    with pytest.raises(ConfigError, match="Tuple action space"):
        train("ppo", TupleActions, 10_000, progress=False)
    with pytest.raises(ConfigError, match="needs image observations"):
        train("ppo", "gymnasium:CartPole-v1", 10_000, torso="nature_cnn", progress=False)
    with pytest.raises(ConfigError, match="vectorization"):
        train("ppo", "gymnasium:CartPole-v1", 10_000, vectorization="threads",
              progress=False)
    with pytest.raises(ConfigError, match="vectorization is 'gpu'"):  # compiled: it was ignored
        train("ppo", "CartPole-v1", 10_000, vectorization="gpu", progress=False)
    with pytest.raises(ConfigError, match="compiled runner"):
        train("ppo", "gymnasium:CartPole-v1", 10_000, sweep={"learning_rate": [1e-3]},
              progress=False)


@pytest.mark.parametrize("module,env,extra", [
    ("mujoco", "gymnasium:HalfCheetah-v5", "pgax[mujoco]"),
    ("ale_py", "ALE/Pong-v5", "pgax[atari]"),
])
def test_a_missing_extra_says_which_to_install(module, env, extra):
    script = textwrap.dedent(f"""
        import sys
        sys.modules[{module!r}] = None  # as if the package were not installed
        from pgax.cli import main
        sys.exit(main(["train", "ppo", "--env", {env!r}, "--steps", "4096", "--no-progress"]))
    """)
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                            timeout=300)
    assert result.returncode == 2
    assert extra in result.stderr and "Traceback" not in result.stderr


def test_mujoco_ppo_smoke_run_uses_the_preset_and_stays_in_bounds(tmp_path):
    from pgax.cli import main

    status = main(["train", "ppo", "--env", "gymnasium:HalfCheetah-v5", "--steps", "4096",
                   "--seeds", "1", "--evals", "1", "--eval-episodes", "1", "--no-progress",
                   "--out", str(tmp_path)])
    assert status == 0
    import json

    summary = json.loads((tmp_path / "results.json").read_text())
    assert summary["runner"] == "host"
    config = summary["config"]
    assert (config["rollout_length"], config["minibatches"], config["epochs"]) == (2048, 32, 10)
    assert config["normalize_observations"] and config["normalize_rewards"]
    assert np.isfinite(summary["eval_return_mean"])
    envs = make_host("gymnasium:HalfCheetah-v5", 1)
    envs.reset()
    spec = action_spec_of(envs.action_space)
    actions = ActionMap(spec, envs.action_space)(np.full((1, 6), 5.0, np.float32))
    assert np.all(actions <= 1.0) and envs.step(actions).rewards.shape == (1,)


def test_a_mujoco_warning_is_printed_once_and_the_handler_restored():
    """Gymnasium's HalfCheetah model makes MuJoCo warn at every load; pgax's environments
    print it once per process, and leave MuJoCo's own handler in place afterwards."""
    script = textwrap.dedent("""
        import gymnasium, mujoco
        from pgax.envs.host import gymnasium_factory
        make = gymnasium_factory("HalfCheetah-v5")
        for _ in range(3):
            make().close()
        assert mujoco.get_mju_user_warning() is None
        for _ in range(2):
            gymnasium.make("HalfCheetah-v5").close()
    """)
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                            timeout=300)
    assert result.returncode == 0, result.stderr
    output = result.stdout + result.stderr
    unrouted = output.count("WARNING: compiler attribute")
    if unrouted == 0:
        pytest.skip("this MuJoCo no longer warns about Gymnasium's HalfCheetah model")
    assert unrouted == 2  # MuJoCo's own handler is back: every raw load warns
    assert output.count("MuJoCo warning (shown once)") == 1


def test_envpool_atari_is_the_atari_family_with_channels_last_frames():
    # envpool's Atari ids ("Pong-v5") carry no "ALE/": the registry says which they are, so
    # `pgax train ppo --env envpool:Pong-v5` gets the atari preset's Nature CNN, not an MLP on
    # pixels; envpool stacks frames channels-first, and the CNN takes them channels-last.
    pytest.importorskip("envpool")
    from pgax import presets

    assert presets.family("envpool:Pong-v5") == "atari"
    assert presets.family("envpool:CartPole-v1") == "classic"
    assert presets.family("envpool:Hopper-v4") == "mujoco"
    envs = make_host("envpool:Pong-v5", 2, seed=0)
    try:
        assert envs.observation_shape == (84, 84, 4)
        first = envs.reset()
        assert first.shape == (2, 84, 84, 4) and first.dtype == np.uint8
        raw = envs.env.reset()[0]  # envpool's own [2, 4, 84, 84]
        assert raw.shape == (2, 4, 84, 84)
        np.testing.assert_array_equal(envs._array(raw), np.moveaxis(raw, 1, -1))
        assert envs.step(np.zeros(2, np.int64)).observations.shape == (2, 84, 84, 4)
    finally:
        envs.close()


def test_envpool_next_step_resets_become_invalid_steps():
    pytest.importorskip("envpool")
    envs = make_host("envpool:CartPole-v1", 2, seed=0)
    envs.reset()
    seen_invalid = False
    previous_done = np.zeros(2, bool)
    for _ in range(60):
        step = envs.step(np.ones(2, np.int64))
        # The step after an episode's end only resets: no reward, no weight, no return across.
        np.testing.assert_array_equal(step.valid, ~previous_done)
        assert np.all(step.rewards[~step.valid] == 0) and np.all(step.terminated[~step.valid])
        seen_invalid |= bool((~step.valid).any())
        previous_done = (step.terminated | step.truncated) & step.valid
    assert seen_invalid
    run = train("ppo", "envpool:CartPole-v1", 4 * 64 * 4, seeds=1, evals=1, eval_episodes=2,
                progress=False, num_envs=4, rollout_length=64)
    assert np.isfinite(run.metrics["policy_loss"]).all()


def test_invalid_steps_get_no_weight():
    agent = make_agent(make_config("a2c"), ActionSpec("discrete", num_actions=2), (1,))
    state = agent.init(jax.random.PRNGKey(0), 1)
    from pgax.agents import Batch

    shape = (4, 2)
    zeros = jnp.zeros(shape)
    batch = Batch(jnp.ones((*shape, 1)), jnp.zeros(shape, jnp.int32), zeros, zeros,
                  jnp.ones(shape), jnp.zeros(shape, bool), jnp.zeros(shape, bool),
                  jnp.ones((*shape, 1)), jnp.zeros((*shape, 2)),
                  valid=jnp.array([[1, 1], [0, 1], [1, 1], [1, 0]], bool))
    _, _, weights = agent.advantages(state, batch)
    np.testing.assert_array_equal(weights, [[1, 1], [0, 1], [1, 1], [1, 0]])


def test_atari_preprocessing_shapes_clipping_and_episodic_life():
    pytest.importorskip("ale_py")
    from pgax.envs.atari import make_atari
    from pgax.envs.host import _register_atari

    _register_atari()
    env = make_atari("ALE/Breakout-v5")
    obs, _ = env.reset(seed=0)
    assert obs.shape == (84, 84, 4) and obs.dtype == np.uint8
    assert env.observation_space.shape == (84, 84, 4)
    lives = env.unwrapped.ale.lives()
    rng = np.random.default_rng(0)
    for _ in range(3000):
        obs, reward, terminated, _, info = env.step(int(rng.integers(4)))
        assert reward in (-1.0, 0.0, 1.0)
        if terminated:
            break
    # The first lost life ends the learner's episode, not the game: reset continues it.
    assert terminated and info.get("game_over") is False
    env.reset()
    assert env.unwrapped.ale.lives() == lives - 1
    # The frames are a moving stack: each step's newest frame moves one place back.
    obs, _ = env.reset()
    assert all(np.array_equal(obs[..., 0], obs[..., k]) for k in range(4))
    for _ in range(20):
        following, *_ = env.step(int(rng.integers(4)))
        np.testing.assert_array_equal(following[..., :-1], obs[..., 1:])
        obs = following
    env.close()


def test_atari_host_run_with_the_nature_cnn():
    pytest.importorskip("ale_py")
    run = train("ppo", "ALE/Pong-v5", 2 * 32, seeds=1, evals=1, eval_episodes=1,
                progress=False, num_envs=2, rollout_length=32, minibatches=2, epochs=1)
    assert run.config.network.torso == "nature_cnn" and run.config.clip_eps == 0.1
    # A whole game of Pong (to 21 points), not a clipped or per-point sum: an untrained policy
    # loses nearly every point, so the game's score is a whole number far below zero.
    score = float(run.eval_returns[-1, 0, 0])
    assert score.is_integer() and -21 <= score <= -15, score
    assert np.isfinite(run.metrics["value_loss"]).all()


@pytest.mark.parametrize(("env", "length", "rollouts"), [
    ("gymnasium:CartPole-v1", 48, 3),  # episodes end by termination inside the rollout
    ("gymnasium:Pendulum-v1", 50, 4),  # the 200-step limit cuts the last step only
    ("gymnasium:Pendulum-v1", 60, 4),  # it cuts mid-rollout: every next state is valued
])
def test_a_host_rollouts_next_values_are_the_critics_on_every_next_observation(env, length,
                                                                               rollouts):
    # v(S_{t+1}) from the rollout's own values (Stable-Baselines3's bootstrap) against the
    # critic on every true next observation: the same wherever γ·v(S_{t+1}) enters a return.
    host = make_host_runner(env, make_config("a2c", num_envs=4, rollout_length=length,
                                             normalize_observations=True))
    state = host.init(jax.random.PRNGKey(0), 10)
    for _ in range(rollouts):  # later rollouts start mid-episode, with moved statistics
        data, _ = host.rollout(state)
        state.agent = state.agent._replace(observation_stats=update_running_mean_std(
            state.agent.observation_stats, data.observations))
    agent_state, batch = jax.jit(host.batch)(state.agent, data)
    shortcut = np.asarray(batch.next_values)
    full = np.asarray(host.agent.model.next_values(agent_state.params, batch))
    needed = ~np.asarray(batch.terminated)
    cuts = np.flatnonzero(np.asarray(batch.truncated).any(axis=1)).tolist()
    assert cuts == {48: [], 50: [length - 1], 60: [19]}[length]
    assert (~needed).any() == (length == 48)
    assert np.ptp(full[needed]) > 1e-3  # the critic is not constant over these states
    np.testing.assert_allclose(shortcut[needed], full[needed], rtol=1e-5, atol=1e-6)
    assert np.isfinite(shortcut).all()


@pytest.mark.parametrize(("env", "length"), [("gymnasium:CartPole-v1", 48),
                                             ("gymnasium:Pendulum-v1", 60)])
def test_impala_bootstraps_from_the_learners_critic_not_the_one_that_acted(env, length):
    # A host batch carries v(S_{t+1}) of the parameters that acted (an IMPALA actor's, on
    # Ray); V-trace's targets need the learner's. Learner and actor differ here, so
    # bootstrapping from the batch's values would move every target by their difference.
    host = make_host_runner(env, make_config("impala", num_envs=4, rollout_length=length))
    state = host.init(jax.random.PRNGKey(0), 10)
    for _ in range(4):  # the Pendulum rollout of 60 steps is cut mid-way
        data, _ = host.rollout(state)
    _, batch = jax.jit(host.batch)(state.agent, data)
    learner = state.agent._replace(params=host.agent.init(jax.random.PRNGKey(7), 10).params)
    from_learner = jax.jit(host.agent.advantages)(learner, batch._replace(next_values=None))
    found = jax.jit(host.agent.advantages)(learner, batch)
    for name, a, b in zip(("advantages", "targets"), found, from_learner, strict=False):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5, err_msg=name)
    # and the two critics differ enough for the test to see which one the targets used
    acted = jax.jit(host.agent.advantages)(learner._replace(params=state.agent.params), batch)
    assert np.max(np.abs(np.asarray(acted[1]) - np.asarray(found[1]))) > 1e-2


@pytest.mark.parametrize(("env", "length"), [("gymnasium:CartPole-v1", 48),
                                             ("gymnasium:Pendulum-v1", 60)])
def test_a_stale_a3c_worker_acts_and_bootstraps_with_the_parameters_it_differentiates(env,
                                                                                       length):
    # A3C with staleness k acts and differentiates at θ' (k updates old), and its n-step
    # returns bootstrap from v_θ'. On the host, the NumPy actor acted with θ, the current
    # parameters, and the batch's v(S_{t+1}) were θ's.
    host = make_host_runner(env, make_config("a3c", num_envs=4, rollout_length=length,
                                             staleness=2))
    state = host.init(jax.random.PRNGKey(0), 10)
    current = host.agent.init(jax.random.PRNGKey(7), 10).params
    state.agent = state.agent._replace(params=current)  # θ ≠ θ' (the ring's)
    worker = host.agent.acting_params(state.agent)
    for _ in range(4):  # the Pendulum rollout of 60 steps is cut mid-way
        data, _ = host.rollout(state)
    _, batch = jax.jit(host.batch)(state.agent, data)
    expected = jax.jit(host.agent.model.next_values)(worker, batch)
    used = ~np.asarray(batch.terminated)  # a terminal step's v(S_{t+1}) is multiplied by 0
    np.testing.assert_allclose(np.asarray(batch.next_values)[used], np.asarray(expected)[used],
                               rtol=1e-5, atol=1e-5)
    outputs, values = jax.jit(host.agent.policy_outputs)(
        worker, batch.observations.reshape((-1, *host.agent.observation_shape)))
    np.testing.assert_allclose(batch.values.reshape(-1), values, rtol=1e-5, atol=1e-5)
    acted = log_prob(host.agent.action_spec, outputs,
                     batch.actions.reshape((outputs.shape[0], *batch.actions.shape[2:])))
    np.testing.assert_allclose(batch.log_probs.reshape(-1), acted, rtol=1e-4, atol=1e-4)
    # and θ's critic is far enough from θ''s for the test to see which one was used
    other = jax.jit(host.agent.model.next_values)(current, batch)
    assert np.max(np.abs(np.asarray(other) - np.asarray(expected))) > 1e-2


def test_unrolled_update_equals_the_looped_one():
    compiled, _ = make_runner("ppo", "CartPole-v1", num_envs=4, rollout_length=16, epochs=2,
                              minibatches=2)
    state = compiled.init(jax.random.PRNGKey(0), 10)
    _, batch, _ = jax.jit(compiled.rollout)(state)
    update = jax.jit(compiled.agent.update, static_argnums=3)
    looped, _ = update(state.agent, batch, jax.random.PRNGKey(1), False)
    unrolled, _ = update(state.agent, batch, jax.random.PRNGKey(1), True)
    for a, b in zip(jax.tree.leaves(looped.params), jax.tree.leaves(unrolled.params),
                    strict=True):
        np.testing.assert_allclose(a, b, atol=1e-6)


@pytest.mark.parametrize(("epochs", "minibatches"), [(1, 1), (2, 2)])
def test_an_unrolled_update_has_no_loop_around_its_gradient_steps(epochs, minibatches):
    # A2C's one epoch of one minibatch included: scan(unroll=True) of length 1 is still a
    # while loop, inside which XLA's CPU backend ran the Nature CNN's kernel gradients ~20×
    # slower (pgax.agents.sgd.loop). Unrolled, no scan holds a gradient (dot_general).
    compiled, _ = make_runner("a2c", "CartPole-v1", num_envs=4, rollout_length=16,
                              epochs=epochs, minibatches=minibatches)
    state = compiled.init(jax.random.PRNGKey(0), 10)
    _, batch, _ = jax.jit(compiled.rollout)(state)

    def inner_jaxprs(params):
        for value in params.values():
            for item in value if isinstance(value, tuple | list) else (value,):
                item = getattr(item, "jaxpr", item)  # a ClosedJaxpr's Jaxpr
                if hasattr(item, "eqns"):
                    yield item

    def loops_with_dots(jaxpr):
        found = 0
        for eqn in jaxpr.eqns:
            for inner in inner_jaxprs(eqn.params):
                if eqn.primitive.name in ("scan", "while") and "dot_general" in str(inner):
                    found += 1
                found += loops_with_dots(inner)
        return found

    for unroll, expected in ((True, 0), (False, 1)):
        jaxpr = jax.make_jaxpr(lambda s, b, k, u=unroll: compiled.agent.update(s, b, k, u))(
            state.agent, batch, jax.random.PRNGKey(1)).jaxpr
        assert (loops_with_dots(jaxpr) == 0) == (expected == 0), unroll


def test_unrolled_steps_do_not_prepare_every_minibatch_before_the_first_step(monkeypatch):
    # Eight steps, each starting with a transform of its own input alone (as the Nature CNN
    # lays out its frames). Untied from the carry, XLA's CPU scheduler did all eight first:
    # 268 MB of scratch memory for TRPO-on-Atari's pattern, against 34 MB tied.
    from pgax.agents import sgd

    def step(w, frames):
        f = jnp.transpose(frames.astype(jnp.float32) / 255.0, (0, 2, 1)).reshape(
            frames.shape[0], -1)
        return w + 1e-3 * jnp.tanh(f @ w[:, None])[:, 0].mean(), jnp.sum(f)

    frames = jax.ShapeDtypeStruct((8, 1024, 64, 64), jnp.uint8)
    weights = jax.ShapeDtypeStruct((64 * 64,), jnp.float32)
    one_transform = 1024 * 64 * 64 * 4

    def scratch():
        program = jax.jit(lambda w, xs: sgd.loop(step, w, xs, unroll=True))
        return program.lower(weights, frames).compile().memory_analysis().temp_size_in_bytes

    assert scratch() <= 3 * one_transform
    monkeypatch.setattr(sgd, "tied_to", lambda xs, carry: xs)
    assert scratch() >= 8 * one_transform  # the test sees the difference


def test_iqm_is_the_mean_of_the_middle_half():
    from pgax.api import Run

    returns = np.array([[[1.0, 2.0, 3.0, 100.0], [-50.0, 4.0, 5.0, 6.0]]])  # [evals, runs, eps]
    run = Run(algo="ppo", env="x", config=make_config("ppo"), seeds=2, sweep={}, steps=1,
              metrics={}, eval_steps=np.array([1]), eval_returns=returns, wall_clock_s=0.0,
              compile_s=0.0, train_s=0.0)
    assert run.eval_return_iqm == pytest.approx(np.mean([2.0, 3.0, 4.0, 5.0]))
    assert run.summary()["eval_episode_returns"] == [[1.0, 2.0, 3.0, 100.0],
                                                     [-50.0, 4.0, 5.0, 6.0]]


def test_a_saved_run_brings_back_its_parameters_and_normalisation_statistics(tmp_path):
    import pgax
    from pgax.errors import CheckpointError

    run = train("ppo", "gymnasium:Pendulum-v1", 2 * 64 * 2, seeds=2, evals=1, eval_episodes=1,
                progress=False, num_envs=2, rollout_length=64, normalize_observations=True,
                normalize_rewards=True)
    run.save(tmp_path)
    agent, state = pgax.load_agent(tmp_path)
    assert agent.config == run.config and agent.action_spec == run.agent.action_spec
    for got, want in zip(jax.tree.leaves(state), jax.tree.leaves(run.final_state.agent),
                         strict=True):
        np.testing.assert_array_equal(got, want)
    # The two runs' statistics differ, and both came back.
    assert not np.array_equal(state.observation_stats.mean[0], state.observation_stats.mean[1])

    path = tmp_path / "agent.safetensors"
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="corrupt"):
        pgax.load_agent(tmp_path)
    from safetensors.numpy import save

    path.write_bytes(save({"w": np.zeros(3, np.float32)}))
    with pytest.raises(CheckpointError, match="not a pgax agent state"):
        pgax.load_agent(tmp_path)
    with pytest.raises(CheckpointError, match="does not exist"):
        pgax.load_agent(tmp_path / "nowhere")


def test_a_compiled_run_saves_its_agent_state_too(tmp_path):
    import pgax

    run = train("a2c", "CartPole-v1", 4 * 16 * 2, seeds=2, evals=1, eval_episodes=1,
                progress=False, num_envs=4, rollout_length=16, hidden_sizes=(8,))
    run.save(tmp_path)
    _, state = pgax.load_agent(tmp_path)
    saved = jax.tree.leaves(run.final_state.agent.params)
    for got, want in zip(jax.tree.leaves(state.params), saved, strict=True):
        np.testing.assert_array_equal(got, want)


def test_a_recurrent_agent_trains_through_the_host_runner():
    run = train("ppo", "gymnasium:CartPole-v1", 4 * 32 * 3, seeds=1, evals=1,
                eval_episodes=2, progress=False, num_envs=4, rollout_length=32, core="gru",
                core_size=16, minibatches=2, epochs=2)
    assert np.isfinite(run.metrics["policy_loss"]).all()
    # The first gradient step of each update sees ratio 1: the stored ln π_old, values and
    # carries are the ones the rollout acted with, so nothing is clipped on the first pass.
    assert np.all(run.metrics["approx_kl"] < 0.05)


def test_a_bare_gymnasium_id_runs_on_gymnasium_whatever_is_installed():
    pytest.importorskip("envpool")
    pytest.importorskip("mujoco")
    from pgax.envs.host import EnvpoolEnvs, SerialEnvs, make_host

    bare = make_host("HalfCheetah-v5", 1)  # envpool has this task too
    asked = make_host("envpool:HalfCheetah-v5", 1)
    try:
        assert isinstance(bare, SerialEnvs) and isinstance(asked, EnvpoolEnvs)
    finally:
        bare.close()
        asked.close()
