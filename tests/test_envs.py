"""pgax.envs: gymnax semantics, and sampled dynamics that agree with each env's tabular model."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pgax import envs, mdp
from pgax.errors import ConfigError

STEPS, PARALLEL = 400, 256
# Environments with an exact model (the exploiter remembers the whole history, self-play has
# two learners, the continuous bandit has infinitely many actions, and the memory chain's
# hidden context makes it a POMDP on purpose).
MODELLED = sorted(set(envs.REGISTRY) - {"RockPaperScissors-exploiter",
                                        "RockPaperScissors-self_play", "ContinuousBandit",
                                        "MemoryChain"})


def _rollout(env, params, key):
    """Uniformly random actions in PARALLEL copies for STEPS steps, with auto-reset."""
    num_actions = env.num_actions

    def one(key):
        reset_key, run_key = jax.random.split(key)
        _, state = env.reset(reset_key, params)

        def step(state, key):
            action_key, step_key = jax.random.split(key)
            action = jax.random.randint(action_key, (), 0, num_actions)
            _, next_state, reward, terminated, truncated, _ = env.step(step_key, state, action,
                                                                       params)
            record = (env.state_index(state, params), action, reward, terminated, truncated,
                      env.state_index(next_state, params))
            return next_state, record

        _, records = jax.lax.scan(step, state, jax.random.split(run_key, STEPS))
        return records

    records = jax.jit(jax.vmap(one))(jax.random.split(key, PARALLEL))
    return [np.asarray(x).reshape(-1) for x in records]


@pytest.mark.parametrize("name", MODELLED)
def test_sampled_dynamics_agree_with_the_tabular_model(name):
    env, params = envs.make(name)
    model = env.tabular_mdp(params)
    states, actions, rewards, terminated, truncated, next_states = _rollout(
        env, params, jax.random.PRNGKey(0))
    keep = ~truncated  # a time-limit cut is not part of the model's dynamics
    terminal = np.flatnonzero(model.terminal_states)
    next_model_state = np.where(terminated, terminal[0] if terminal.size else -1, next_states)
    checked = 0
    for s in range(model.num_states):
        for a in range(model.num_actions):
            here = keep & (states == s) & (actions == a)
            count = here.sum()
            if count < 50:
                continue
            checked += 1
            frequencies = np.bincount(next_model_state[here], minlength=model.num_states) / count
            p = np.asarray(model.transitions[s, a])
            if p.sum() == 0:  # the action itself ends the episode
                assert terminated[here].all()
                continue
            tolerance = 5 * np.sqrt(p * (1 - p) / count) + 1e-9
            assert np.all(np.abs(frequencies - p) <= tolerance), (s, a, frequencies, p)
            r = rewards[here]
            assert abs(r.mean() - model.rewards[s, a]) <= 5 * r.std() / np.sqrt(count) + 1e-6
    assert checked >= model.num_actions


@pytest.mark.parametrize("name", MODELLED)
def test_reset_distribution_is_the_initial_distribution(name):
    env, params = envs.make(name)
    model = env.tabular_mdp(params)
    keys = jax.random.split(jax.random.PRNGKey(1), 20_000)
    _, states = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    index = np.asarray(jax.vmap(lambda s: env.state_index(s, params))(states))
    frequencies = np.bincount(index, minlength=model.num_states) / index.size
    p = np.asarray(model.initial)
    assert np.all(np.abs(frequencies - p) <= 5 * np.sqrt(p * (1 - p) / index.size) + 1e-9)


def test_aliasing_grey_cells_and_corridor_cells_look_the_same():
    grid, params = envs.make("AliasedGridworld")
    obs = np.asarray(grid.observations(params))
    np.testing.assert_array_equal(obs[1], obs[3])
    assert len({tuple(row) for row in obs[:5]}) == 4
    corridor, _ = envs.make("ShortCorridor")
    assert len({tuple(row) for row in np.asarray(corridor.observations())[:3]}) == 1
    observed, _ = envs.make("AliasedGridworld-observed")
    assert len({tuple(row) for row in np.asarray(observed.observations(params))[:5]}) == 5


def test_observation_policy_gives_the_exact_value_of_a_memoryless_policy():
    """The best memoryless policy of the aliased gridworld is ½/½ in the grey cells: better than
    any deterministic choice there, which never reaches $ from one side."""
    env, params = envs.make("AliasedGridworld")
    model = env.tabular_mdp(params)
    policy_table = {  # wall bits → action probabilities [N, E, S, W]
        (1, 0, 0, 1): [0.0, 1.0, 0.0, 0.0],  # c0: east
        (1, 0, 0, 0): [0.0, 0.0, 1.0, 0.0],  # c2: south to $
        (1, 1, 0, 0): [0.0, 0.0, 0.0, 1.0],  # c4: west
    }

    def value(grey_east):
        table = {**policy_table, (1, 0, 1, 0): [0.0, grey_east, 0.0, 1.0 - grey_east]}

        def policy_fn(_, obs):
            key = tuple(int(x) for x in np.asarray(obs))
            return jnp.asarray(table.get(key, [0.25] * 4))

        with jax.enable_x64(True):
            policy = np.stack([np.asarray(policy_fn(None, o)) for o in env.observations(params)])
            return float(mdp.objective(model, policy, "start"))

    assert value(0.5) > 0.5
    assert value(0.5) > max(value(0.9), value(0.1))
    # Deterministic in the grey cells: the starts on one side never reach $ (value 0 there).
    assert value(1.0) < 0.65 and value(0.0) < 0.65 < value(0.5)


def test_unknown_environment_names_the_allowed_ones():
    with pytest.raises(ConfigError, match="ShortCorridor"):
        envs.make("LongCorridor")


def test_bandits_terminate_and_are_not_truncated():
    env, params = envs.make("GaussianBandit")
    _, state = env.reset(jax.random.PRNGKey(0), params)
    *_, terminated, truncated, _ = env.step(jax.random.PRNGKey(1), state, 3, params)
    assert bool(terminated) and not bool(truncated)
    means = jax.vmap(lambda k: envs.testbed_params(k, mean=4.0).means)(
        jax.random.split(jax.random.PRNGKey(0), 2000))
    assert float(means.mean()) == pytest.approx(4.0, abs=0.02)
    assert float(means.std()) == pytest.approx(1.0, abs=0.02)


def test_time_limit_truncates_and_reports_the_final_observation():
    env = envs.ShortCorridor(fully_observed=True)
    params = env.default_params.replace(max_steps_in_episode=3)
    _, state = env.reset(jax.random.PRNGKey(0), params)
    flags = []
    for t in range(3):  # left, left, right: s0 → s0 → s0 → s1, cut by the limit at t = 2
        action = [1, 1, 0][t]
        obs, state, _, terminated, truncated, info = env.step(jax.random.PRNGKey(t), state,
                                                              action, params)
        flags.append((bool(terminated), bool(truncated)))
    assert flags == [(False, False), (False, False), (False, True)]
    np.testing.assert_array_equal(info["final_observation"], [0.0, 1.0, 0.0])  # true s1
    np.testing.assert_array_equal(obs, [1.0, 0.0, 0.0])  # already reset to s0


def test_models_are_refused_where_none_exists():
    for name in ("RockPaperScissors-exploiter", "RockPaperScissors-self_play"):
        env, params = envs.make(name)
        with pytest.raises(ConfigError, match="no tabular model"):
            env.tabular_mdp(params)


def test_rock_paper_scissors_payoff_is_zero_sum_and_cyclic():
    payoff = np.asarray(envs.PAYOFF)
    np.testing.assert_array_equal(payoff, -payoff.T)
    rock, paper, scissors = 0, 1, 2
    assert payoff[paper, rock] == payoff[scissors, paper] == payoff[rock, scissors] == 1
    # Against the uniform policy every move earns 0: uniform is the equilibrium.
    np.testing.assert_allclose(payoff @ np.full(3, 1 / 3), 0.0, atol=1e-7)


def test_exploiter_beats_a_deterministic_player_and_self_play_is_zero_sum():
    env, params = envs.make("RockPaperScissors-exploiter")

    def play(action, key, rounds=200):
        _, state = env.reset(key, params)

        def step(state, key):
            _, state, reward, _, _, info = env.step(key, state, action, params)
            return state, (reward, info["opponent_action"])

        return jax.lax.scan(step, state, jax.random.split(key, rounds))[1]

    for action in range(3):
        rewards, replies = play(jnp.int32(action), jax.random.PRNGKey(action))
        assert float((rewards[1:] == -1).mean()) == 1.0  # after round 1 it always wins
        assert np.all(np.asarray(replies[1:]) == (action + 1) % 3)
    self_play, sp_params = envs.make("RockPaperScissors-self_play")
    _, state = self_play.reset(jax.random.PRNGKey(0), sp_params)
    for a, b in [(0, 1), (1, 0), (2, 2)]:
        _, _, reward, *_ = self_play.step(jax.random.PRNGKey(1), state, jnp.array([a, b]),
                                          sp_params)
        assert float(reward) == float(envs.PAYOFF[a, b])


def test_best_response_breaks_ties_uniformly_on_the_first_round():
    replies = jax.vmap(lambda k: envs.best_response(k, jnp.zeros(3)))(
        jax.random.split(jax.random.PRNGKey(0), 30_000))
    frequencies = np.bincount(np.asarray(replies), minlength=3) / 30_000
    np.testing.assert_allclose(frequencies, 1 / 3, atol=5 * np.sqrt(2 / 9 / 30_000))


def test_continuous_bandit_expected_reward_is_the_closed_form():
    env, params = envs.make("ContinuousBandit")
    mean, std = 1.2, 0.7
    keys = jax.random.split(jax.random.PRNGKey(0), 40_000)

    def pull(key):
        action_key, step_key = jax.random.split(key)
        action = mean + std * jax.random.normal(action_key, (1,))
        _, state = env.reset(key, params)
        return env.step(step_key, state, action, params)[2]

    rewards = np.asarray(jax.vmap(pull)(keys))
    exact = env.expected_reward(params, mean, std)
    assert abs(rewards.mean() - exact) <= 5 * rewards.std() / np.sqrt(rewards.size)


def test_memory_chain_shows_the_context_first_the_query_last_and_pays_only_for_memory():
    env, params = envs.make("MemoryChain", num_bits=3, memory_length=5)
    keys = jax.random.split(jax.random.PRNGKey(0), 2000)
    obs, state = jax.vmap(env.reset_env, (0, None))(keys, params)
    context, query = np.asarray(state.context), np.asarray(state.query)
    np.testing.assert_array_equal(obs[:, 2:], 2 * context - 1)
    seen, total_oracle, total_blind = [obs], 0.0, 0.0
    oracle_state = blind_state = state
    for t in range(5):
        oracle_action = jnp.asarray(context[np.arange(2000), query])
        o, oracle_state, r_oracle, done, _ = jax.vmap(env.step_env, (0, 0, 0, None))(
            keys, oracle_state, oracle_action, params)
        _, blind_state, r_blind, _, _ = jax.vmap(env.step_env, (0, 0, 0, None))(
            keys, blind_state, jnp.zeros(2000, jnp.int32), params)
        total_oracle += np.asarray(r_oracle)
        total_blind += np.asarray(r_blind)
        assert bool(jnp.all(done)) == (t == 4)
        if t < 4:
            seen.append(o)
    for t, o in enumerate(seen):
        np.testing.assert_allclose(o[:, 0], 1 - t / 5)
        np.testing.assert_array_equal(o[:, 1], query if t == 4 else 0)
        if t > 0:
            np.testing.assert_array_equal(o[:, 2:], 0)  # the context is never shown again
    np.testing.assert_array_equal(total_oracle, 1.0)
    assert abs(total_blind.mean()) < 0.1  # a fixed answer is right half the time: E = 0
    assert set(np.unique(total_blind)) == {-1.0, 1.0}
