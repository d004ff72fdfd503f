"""pgax.learners: each update is the book's, estimators match pgax.mdp's exact gradient, and
each learner learns what a random policy cannot."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pgax import envs, learners, mdp, nets
from pgax.errors import ConfigError
from pgax.experiments.short_corridor import corridor_policy


def _vmapped(learner, n, keys, env_params, batched_params=False):
    state = jax.vmap(learner.init, (0, 0 if batched_params else None))(keys, env_params)
    run = jax.jit(jax.vmap(learner.run, (0, 0 if batched_params else None, None)),
                  static_argnums=2)
    return run(state, env_params, n)


def test_gradient_bandit_update_is_sutton_barto_2_12_with_the_running_mean():
    env, params = envs.make("GaussianBandit")
    policy = nets.TabularSoftmax(1, 10, state_of=lambda obs: 0)
    learner = learners.BanditLearner(env, policy, learners.BanditConfig(learning_rate=0.25))
    state = learner.init(jax.random.PRNGKey(0), params)
    h = np.linspace(-1, 1, 10)
    state = state._replace(policy_params=jnp.asarray(h[None], jnp.float32),
                           baseline=jnp.float32(2.0), count=jnp.int32(3))
    action, reward = 4, 5.0
    new = learner.update(state, jnp.ones(1), action, reward)
    r_bar = 2.0 + (reward - 2.0) / 4  # the baseline includes R_t (Fig 2.5)
    pi = np.exp(h) / np.exp(h).sum()
    expected = h - 0.25 * (reward - r_bar) * pi
    expected[action] = h[action] + 0.25 * (reward - r_bar) * (1 - pi[action])
    np.testing.assert_allclose(new.policy_params[0], expected, rtol=1e-5)
    assert float(new.baseline) == pytest.approx(r_bar)


def _book_reinforce(theta, w, observations, actions, rewards, alpha, alpha_w, gamma, in_episode):
    """A plain-Python transcription of S&B §13.3/§13.4's boxes for the corridor features
    (`in_episode`), and of the fixed-θ form, whose baseline is the w the episode began with."""
    theta = np.array(theta, dtype=np.float64)
    theta0 = theta.copy()
    total = np.zeros_like(theta)
    T = len(rewards)
    w0 = w
    for t in range(T):
        g = sum(gamma ** (k - t) * rewards[k] for k in range(t, T))
        delta = g - (w if alpha_w else 0.0)
        if alpha_w:
            w = w + alpha_w * delta
            if not in_episode:  # the policy's δ uses the w the episode began with
                delta = g - w0
        at = theta if in_episode else theta0
        pi = np.exp(at - at.max())
        pi /= pi.sum()
        score = np.eye(2)[actions[t]] - pi
        step = alpha * gamma**t * delta * score
        if in_episode:
            theta = theta + step
        else:
            total = total + step
    return (theta if in_episode else theta0 + total), w


@pytest.mark.parametrize("update", ["in_episode", "end_of_episode"])
@pytest.mark.parametrize("with_baseline", [False, True])
def test_reinforce_episode_update_matches_the_books_pseudocode(update, with_baseline):
    env = envs.ShortCorridor()
    policy = corridor_policy()
    config = learners.ReinforceConfig(
        learning_rate=0.05, gamma=0.9, update=update, max_steps=32,
        baseline_learning_rate=0.1 if with_baseline else None)
    learner = learners.Reinforce(env, policy, config,
                                 value=nets.LinearValue() if with_baseline else None)
    actions = [1, 0, 0, 1, 0, 0, 0, 1]
    rewards = [-1.0] * len(actions)
    T = len(actions)
    pad = lambda x, dtype: jnp.zeros(32, dtype).at[:T].set(jnp.asarray(x, dtype))  # noqa: E731
    episode = learners.Episode(jnp.ones((32, 1)), pad(actions, jnp.int32),
                               pad(rewards, jnp.float32), jnp.int32(T), jnp.bool_(True),
                               jnp.ones(1))
    theta0 = policy.init(None)
    w0 = {"weights": jnp.array([-3.0])}
    returns = learners.reward_to_go(episode.rewards, episode.length, 0.9)
    theta, w = learner._update(theta0, w0 if with_baseline else (), episode, returns)
    expected_theta, expected_w = _book_reinforce(
        theta0, -3.0, actions, actions, rewards, 0.05, 0.1 if with_baseline else 0.0, 0.9,
        update == "in_episode")
    np.testing.assert_allclose(theta, expected_theta, rtol=1e-5, atol=1e-6)
    if with_baseline:
        np.testing.assert_allclose(w["weights"][0], expected_w, rtol=1e-5)


def test_reward_to_go_matches_a_direct_sum():
    rewards = jnp.array([1.0, -2.0, 0.5, 3.0, 9.0, 9.0])
    returns = learners.reward_to_go(rewards, jnp.int32(4), 0.8)
    expected = [sum(0.8 ** (k - t) * float(rewards[k]) for k in range(t, 4)) for t in range(4)]
    np.testing.assert_allclose(returns[:4], expected, rtol=1e-6)
    np.testing.assert_array_equal(returns[4:], 0.0)


def _one_episode_updates(learner, theta_keys):
    """Δθ/α of a single episode from the same θ, over many independent episodes."""
    env_params = learner.env.default_params
    states, _ = _vmapped(learner, 1, theta_keys, env_params)
    theta0 = learner.policy.init(None)
    return (np.asarray(states.policy_params) - np.asarray(theta0)) / learner.config.learning_rate


def test_reinforce_is_unbiased_and_a_baseline_cuts_variance_without_moving_the_mean():
    env = envs.ShortCorridor()
    policy = corridor_policy()
    alpha = 1e-6  # one episode's step, small enough that in-episode and fixed-θ agree
    keys = jax.random.split(jax.random.PRNGKey(3), 20_000)
    plain = learners.Reinforce(env, policy, learners.ReinforceConfig(
        learning_rate=alpha, update="end_of_episode"))
    p = 0.05
    theta = policy.init(None)
    exact = mdp.policy_gradient(env.tabular_mdp(), lambda th: jnp.stack(
        [jax.nn.softmax(th)] * 4), theta).autodiff
    value = float(mdp.short_corridor_start_value(p))
    # A baseline fixed at v(s0) (α_w ≈ 0, w starting at v): the variance-reducing choice.
    baseline = learners.Reinforce(env, policy, learners.ReinforceConfig(
        learning_rate=alpha, baseline_learning_rate=1e-12, update="end_of_episode"),
        value=nets.LinearValue())
    plain_updates = _one_episode_updates(plain, keys)

    state = jax.vmap(baseline.init, (0, None))(keys, env.default_params)
    state = state._replace(value_params={"weights": jnp.full((keys.shape[0], 1), value)})
    run = jax.jit(jax.vmap(baseline.run, (0, None, None)), static_argnums=2)
    after, _ = run(state, env.default_params, 1)
    baseline_updates = (np.asarray(after.policy_params) - np.asarray(theta)) / alpha
    for updates in (plain_updates, baseline_updates):
        se = updates.std(axis=0) / math.sqrt(updates.shape[0])
        assert np.all(np.abs(updates.mean(axis=0) - np.asarray(exact)) <= 4 * se), (
            updates.mean(axis=0), exact, se)
    assert baseline_updates.var(axis=0).sum() < 0.5 * plain_updates.var(axis=0).sum()


def test_a_baseline_learned_inside_the_episode_biases_the_books_form_but_not_the_fixed_theta_form():
    """The corridor's one weight w is shared by every state, so when w moves during the
    episode (the book's box) the baseline at step t has already seen G_k, k < t, which
    contain the rewards that followed A_t: δ_t then loses part of A_t's effect. The
    fixed-θ form uses the w the episode began with and stays unbiased."""
    env = envs.ShortCorridor()
    policy = corridor_policy()
    alpha = 1e-6  # one episode's step, small enough that θ hardly moves inside it
    keys = jax.random.split(jax.random.PRNGKey(4), 20_000)
    theta = policy.init(None)
    exact = np.asarray(mdp.policy_gradient(env.tabular_mdp(), lambda th: jnp.stack(
        [jax.nn.softmax(th)] * 4), theta).autodiff)
    means = {}
    for update in ("end_of_episode", "in_episode"):
        learner = learners.Reinforce(env, policy, learners.ReinforceConfig(
            learning_rate=alpha, baseline_learning_rate=2.0**-3, update=update),
            value=nets.LinearValue())
        state = jax.vmap(learner.init, (0, None))(keys, env.default_params)
        state = state._replace(value_params={"weights": jnp.full((keys.shape[0], 1), -40.0)})
        after, _ = jax.jit(jax.vmap(learner.run, (0, None, None)), static_argnums=2)(
            state, env.default_params, 1)
        updates = (np.asarray(after.policy_params) - np.asarray(theta)) / alpha
        se = updates.std(axis=0) / math.sqrt(updates.shape[0])
        means[update] = updates.mean(axis=0)
        if update == "end_of_episode":
            assert np.all(np.abs(means[update] - exact) <= 4 * se), (means, exact, se)
    # Measured: about 0.1 of the exact gradient at α_w = 2⁻³ (0.47 at the figure's 2⁻⁶).
    assert 0 < means["in_episode"][0] < 0.3 * exact[0], (means, exact)


def test_actor_critic_learns_the_fully_observed_corridor():
    env, params = envs.make("ShortCorridor-observed")
    policy = nets.TabularSoftmax(3, 2, state_of=nets.argmax_index)
    value = nets.TabularValue(3, state_of=nets.argmax_index)
    learner = learners.ActorCritic(env, policy, value, learners.ActorCriticConfig(
        actor_learning_rate=0.1, critic_learning_rate=0.2, gamma=1.0, max_steps=500))
    _, metrics = _vmapped(learner, 300, jax.random.split(jax.random.PRNGKey(0), 16), params)
    final = float(np.asarray(metrics.returns)[:, -50:].mean())
    # Uniform random scores −12 (the closed form at p = ½); the optimum is −3.
    assert final > -5.0, final


def test_actor_critic_bootstraps_on_the_final_observation_at_a_time_limit():
    env = envs.ShortCorridor()
    params = env.default_params.replace(max_steps_in_episode=1)
    policy = nets.ActionFeatureSoftmax(lambda o: jnp.eye(2), 2, initial_theta=(0.0, 0.0))
    value = nets.LinearValue()
    learner = learners.ActorCritic(env, policy, value, learners.ActorCriticConfig(
        actor_learning_rate=1e-9, critic_learning_rate=0.5, gamma=0.5))
    state = learner.init(jax.random.PRNGKey(0), params)
    state = state._replace(value_params={"weights": jnp.array([-2.0])})
    after, metrics = learner.run(state, params, 1)
    # One step, cut by the time limit from a non-terminal cell: δ = −1 + 0.5·(−2) − (−2) = 0.
    assert int(metrics.lengths[0]) == 1 and not bool(metrics.terminated[0])
    np.testing.assert_allclose(after.value_params["weights"], [-2.0], atol=1e-6)


def test_contextual_bandit_policy_gradient_learns_the_best_arm_per_context():
    env, params = envs.make("ContextualBandit")
    policy = nets.LinearSoftmax(num_actions=env.num_arms)
    learner = learners.BanditLearner(env, policy, learners.BanditConfig(
        learning_rate=0.2, baseline="learned", baseline_learning_rate=0.1),
        value=nets.LinearValue())
    _, pulls = _vmapped(learner, 3000, jax.random.split(jax.random.PRNGKey(0), 8), params)
    contexts = np.asarray(pulls.observations).argmax(-1)
    best = np.asarray(params.means).argmax(-1)[contexts]
    optimal = float((np.asarray(pulls.actions) == best)[:, -500:].mean())
    assert optimal > 0.8, optimal  # random: 1/4


@pytest.mark.parametrize(("std", "learning_rate", "pulls"),
                         [("fixed", 0.005, 4000), ("state_independent", 0.003, 6000)])
def test_gaussian_policy_finds_the_optimum_of_a_continuous_bandit(std, learning_rate, pulls):
    env, params = envs.make("ContinuousBandit")
    initial_log_std = -0.7 if std == "fixed" else 0.0
    policy = nets.GaussianPolicy(action_dim=1, std=std, initial_log_std=initial_log_std)
    learner = learners.BanditLearner(env, policy, learners.BanditConfig(
        learning_rate=learning_rate, baseline="average", baseline_learning_rate=0.05))
    state, _ = _vmapped(learner, pulls, jax.random.split(jax.random.PRNGKey(0), 16), params)
    mean = np.asarray(state.policy_params["mean"][:, 0, 0] + state.policy_params["bias"][:, 0])
    # μ started at 0; the optimum is c = 2 and a run's μ keeps a noise floor from the rewards.
    assert abs(mean.mean() - params.target) < 0.1, mean
    assert np.all(np.abs(mean - params.target) < 0.4), mean
    if std == "state_independent":  # σ shrinks: J = −(μ − c)² − σ² rewards certainty
        assert np.all(np.asarray(state.policy_params["log_std"]) < -1.0)


def test_hill_climbing_es_and_the_ga_ascend_the_exact_and_the_sampled_objective():
    env, params = envs.make("ShortCorridor")
    policy = corridor_policy()
    keys = jax.random.split(jax.random.PRNGKey(0), 8)
    theta0 = jnp.broadcast_to(policy.init(None), (8, 2))
    exact = learners.ExactObjective(env, policy)
    start = float(exact(policy.init(None), params))
    assert start == pytest.approx(float(mdp.short_corridor_start_value(0.05)), rel=1e-4)
    for search in (learners.HillClimbing(exact, learners.HillClimbingConfig(noise_std=0.5)),
                   learners.EvolutionStrategy(exact),
                   learners.EvolutionStrategy(learners.SampledReturn(env, policy, episodes=2)),
                   learners.GeneticAlgorithm(exact),
                   learners.GeneticAlgorithm(learners.SampledReturn(env, policy, episodes=2))):
        state = jax.vmap(search.init, (0, None, 0))(keys, params, theta0)
        run = jax.jit(jax.vmap(search.run, (0, None, None)), static_argnums=2)
        final, _ = run(state, params, 60)
        values = jax.vmap(lambda th: exact(th, params))(final.policy_params)
        assert float(values.mean()) > -14.0, (search, values)  # from −82.1; optimum −11.66


def test_a_generation_keeps_its_elites_and_breeds_from_the_best_parents_only():
    config = learners.GeneticAlgorithmConfig(population=6, parents=2, elites=1,
                                             crossover_rate=1.0, mutation_std=1e-6)
    population = jnp.arange(6.0)[:, None] * jnp.ones((6, 50))  # member i has every gene = i
    fitness = jnp.array([0.0, 5.0, 1.0, 4.0, 2.0, 3.0])  # best: member 1, then member 3
    children = np.asarray(learners.next_generation(jax.random.PRNGKey(0), population, fitness,
                                                   config))
    assert children.shape == (6, 50)
    np.testing.assert_array_equal(children[0], np.full(50, 1.0))  # the elite, unchanged
    genes = np.round(children[1:])
    assert set(np.unique(genes)) <= {1.0, 3.0}  # only the two best breed
    mixed = [(row == 1.0).any() and (row == 3.0).any() for row in genes]
    assert any(mixed)  # uniform crossover mixed the parents' genes
    assert np.abs(children[1:] - genes).max() < 1e-4  # and mutation moved them by ~σ
    with pytest.raises(ConfigError, match="elites is 6"):
        learners.GeneticAlgorithmConfig(population=6, elites=6)
    with pytest.raises(ConfigError, match="crossover_rate is 2"):
        learners.GeneticAlgorithmConfig(crossover_rate=2)


def test_centered_ranks_are_invariant_to_monotone_transforms():
    values = jnp.array([3.0, -1.0, 10.0, 0.5])
    np.testing.assert_allclose(learners.centered_ranks(values),
                               learners.centered_ranks(jnp.exp(values)))
    np.testing.assert_allclose(learners.centered_ranks(values), [1 / 6, -0.5, 0.5, -1 / 6],
                               atol=1e-6)


def test_bad_learner_configs_name_the_field():
    with pytest.raises(ConfigError, match="learning_rate"):
        learners.ReinforceConfig(learning_rate=-0.1)
    with pytest.raises(ConfigError, match="gamma"):
        learners.ActorCriticConfig(gamma=1.5)
    with pytest.raises(ConfigError, match="population"):
        learners.EvolutionStrategyConfig(population=7)
    with pytest.raises(ConfigError, match="baseline"):
        learners.BanditConfig(baseline="learned")
    with pytest.raises(ConfigError, match="value function"):
        learners.Reinforce(envs.ShortCorridor(), corridor_policy(),
                           learners.ReinforceConfig(baseline_learning_rate=0.1))


def test_one_step_actor_critic_matches_a_hand_computed_two_step_episode():
    # S&B §13.5's box, step by step by hand on a two-step episode of the observed corridor
    # (cut by a time limit of 2, so the second step bootstraps on its last state), with
    # non-zero starting θ and w so that every term of both updates matters.
    env, params = envs.make("ShortCorridor-observed")
    params = params.replace(max_steps_in_episode=2)
    policy = nets.TabularSoftmax(3, 2, state_of=nets.argmax_index)
    value = nets.TabularValue(3, state_of=nets.argmax_index)
    alpha, beta, gamma = 0.3, 0.5, 0.9
    learner = learners.ActorCritic(env, policy, value, learners.ActorCriticConfig(
        actor_learning_rate=alpha, critic_learning_rate=beta, gamma=gamma))
    theta0 = np.array([[0.2, -0.1], [0.4, 0.0], [-0.3, 0.1]], np.float32)
    w0 = np.array([-2.0, -1.5, -0.5], np.float32)
    seen = set()
    for seed in range(12):
        state = learner.init(jax.random.PRNGKey(seed), params)
        state = state._replace(policy_params=jnp.asarray(theta0), value_params=jnp.asarray(w0))
        # The learner's own draws, replayed: its key, then (key, action, step) per step.
        key, reset_key = jax.random.split(state.key)
        obs, env_state = env.reset(reset_key, params)
        theta, w = theta0.astype(np.float64), w0.astype(np.float64)
        discount_power = 1.0
        cells = []
        for _ in range(2):
            key, action_key, step_key = jax.random.split(key, 3)
            s = int(np.argmax(np.asarray(obs)))
            a = int(policy.distribution(jnp.asarray(theta, jnp.float32), obs).sample(
                seed=action_key))
            obs, env_state, reward, terminated, _ = env.step_env(step_key, env_state, a, params)
            s_next = int(np.argmax(np.asarray(obs)))
            delta = float(reward) + (0.0 if bool(terminated) else gamma * w[s_next]) - w[s]
            pi = np.exp(theta[s]) / np.exp(theta[s]).sum()
            score = np.eye(2)[a] - pi  # ∇_θ[s] ln softmax(θ[s])[a]
            w[s] += beta * delta
            theta[s] += alpha * discount_power * delta * score
            discount_power *= gamma
            cells.append((s, a))
        seen.add(tuple(cells))
        after, metrics = learner.run(state, params, 1)
        assert int(metrics.lengths[0]) == 2
        np.testing.assert_allclose(after.value_params, w, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(after.policy_params, theta, rtol=1e-5, atol=1e-6)
    assert len(seen) >= 3  # several action sequences were checked, not one


@pytest.mark.parametrize("critic_loss", ["semi_gradient", "residual"])
def test_semi_gradient_and_residual_critics_reach_their_closed_form_fixed_points(critic_loss):
    # The aliased corridor with one constant feature, π(right) = 0.6 held fixed: TD's fixed
    # point is v(s0) = −E[T] = −11.67, the residual gradient's the minimiser of E[δ²], −1
    # (every step has δ = −1 but the last, δ = −1 − w).
    from pgax.learners.actor_critic import residual_fixed_point, td_fixed_point

    env, params = envs.make("ShortCorridor")
    policy = nets.ActionFeatureSoftmax(lambda o: jnp.eye(2), 2,
                                       initial_theta=(0.0, -math.log(1.5)))
    pi = np.asarray(mdp.short_corridor_policy(jnp.array([0.0, -math.log(1.5)])))
    with jax.enable_x64(True):
        fixed = {"semi_gradient": float(td_fixed_point(mdp.short_corridor(), pi,
                                                        np.ones((4, 1)))[0]),
                 "residual": float(residual_fixed_point(mdp.short_corridor(), pi,
                                                        np.ones((4, 1)))[0])}
    assert fixed["semi_gradient"] == pytest.approx(-35 / 3)  # E[T] at p = 0.6
    assert fixed["residual"] == pytest.approx(-1.0)
    learner = learners.ActorCritic(env, policy, nets.LinearValue(), learners.ActorCriticConfig(
        actor_learning_rate=1e-12, critic_learning_rate=0.01, gamma=1.0,
        critic_loss=critic_loss))
    keys = jax.random.split(jax.random.PRNGKey(0), 16)
    state = jax.vmap(learner.init, (0, None))(keys, params)
    final, _ = jax.jit(jax.vmap(learner.run, (0, None, None)), static_argnums=2)(
        state, params, 400)
    learned = float(np.mean(final.value_params["weights"]))
    assert learned == pytest.approx(fixed[critic_loss], abs=0.6), learned
    other = fixed["residual" if critic_loss == "semi_gradient" else "semi_gradient"]
    assert abs(learned - other) > 5
