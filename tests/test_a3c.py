"""A3C: workers' gradients at stale parameters, applied by a parameter server."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import pgax
from pgax import agents
from pgax.errors import ConfigError
from pgax.spaces import ActionSpec

SPEC = ActionSpec("discrete", num_actions=3)


def _agent(**overrides):
    return agents.make_agent(agents.make_config("a3c", num_envs=2, rollout_length=5,
                                                **overrides), SPEC, (4,))


def _batch(agent, params, key):
    keys = jax.random.split(key, 4)
    obs = jax.random.normal(keys[0], (5, 2, 4))
    outputs, values = agent.policy_outputs(params, obs.reshape(-1, 4))
    outputs = outputs.reshape(5, 2, 3)
    actions = jax.random.categorical(keys[1], outputs)
    log_pi = jax.nn.log_softmax(outputs)[jnp.arange(5)[:, None], jnp.arange(2)[None], actions]
    terminated = jnp.zeros((5, 2), bool).at[2, 0].set(True)
    # S_{t+1} is the next step's observation, except after the episode that ends at t = 2
    # and after the rollout's last step.
    next_obs = jnp.concatenate([obs[1:], jax.random.normal(keys[3], (1, 2, 4))])
    next_obs = next_obs.at[2, 0].set(jax.random.normal(keys[3], (4,)))
    return agents.Batch(obs, actions, log_pi, values.reshape(5, 2),
                        jax.random.normal(keys[2], (5, 2)), terminated, jnp.zeros((5, 2), bool),
                        next_obs, outputs)


def _leaves_equal(a, b) -> bool:
    return all(np.array_equal(x, y) for x, y in
               zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True))


def test_without_staleness_a3c_is_a2c_with_one_step_per_rollout():
    settings = dict(num_envs=8, rollout_length=8, learning_rate=1e-3, anneal_lr=True,
                    entropy_coef=0.01, optimizer="rmsprop", seeds=2, evals=2, progress=False)
    a2c = pgax.train("a2c", "CartPole-v1", 4096, **settings)
    a3c = pgax.train("a3c", "CartPole-v1", 4096, **settings)
    assert _leaves_equal(a2c.params(), a3c.params())  # bit for bit
    assert not _leaves_equal(a3c.params(), pgax.train(
        "a3c", "CartPole-v1", 4096, staleness=3, **settings).params())


def test_a_stale_gradient_is_taken_at_old_parameters_and_applied_to_the_current_ones():
    agent = _agent(staleness=2, learning_rate=0.05, max_grad_norm=None)
    state = agent.init(jax.random.PRNGKey(0), 10)
    seen = [state.params]
    for step in range(4):
        batch = _batch(agent, agent.acting_params(state), jax.random.PRNGKey(10 + step))
        before = state
        state, metrics = agent.update(state, batch, jax.random.PRNGKey(20 + step))
        seen.append(state.params)
        assert float(metrics["gradient_staleness"]) == 2
        # θ_{n+1} = θ_n − α·d(g(θ')) with g taken at the worker's copy θ' = θ_{n−2}:
        worker = before._replace(params=agent.acting_params(before))
        grads, _ = agent.gradient(worker, batch)
        applied, _ = agent.apply(before, grads)
        np.testing.assert_allclose(jax.tree.leaves(applied.params)[0],
                                   jax.tree.leaves(state.params)[0], rtol=1e-6, atol=1e-7)
        want = seen[max(step - 2, 0)]
        assert _leaves_equal(agent.acting_params(before), want)
        # ... and it differs from the gradient at the current θ_n once the lag has opened.
        fresh, _ = agent.gradient(before, batch)
        assert (step < 1) == bool(jnp.allclose(fresh, grads))


def test_a_workers_gradient_is_the_gradient_of_the_n_step_actor_critic_loss():
    agent = _agent(entropy_coef=0.0, value_coef=0.5, gamma=0.9)
    state = agent.init(jax.random.PRNGKey(0), 10)
    batch = _batch(agent, state.params, jax.random.PRNGKey(3))
    grads, _ = agent.gradient(state, batch)

    def loss(params):  # by hand: n-step returns to the rollout's end, bootstrapped
        outputs, values = agent.policy_outputs(params, batch.observations.reshape(-1, 4))
        values = values.reshape(5, 2)
        _, next_values = agent.policy_outputs(params, batch.next_observations.reshape(-1, 4))
        next_values = jax.lax.stop_gradient(next_values.reshape(5, 2))
        returns, g = [], next_values[-1]
        for t in reversed(range(5)):
            g = batch.rewards[t] + 0.9 * (1.0 - batch.terminated[t]) * g
            returns.append(g)
        returns = jnp.stack(returns[::-1])
        advantages = jax.lax.stop_gradient(returns - batch.values)
        log_pi = jax.nn.log_softmax(outputs.reshape(5, 2, 3))
        log_pi = log_pi[jnp.arange(5)[:, None], jnp.arange(2)[None], batch.actions]
        return -jnp.mean(advantages * log_pi) + 0.5 * 0.5 * jnp.mean((returns - values) ** 2)

    want = jax.flatten_util.ravel_pytree(jax.grad(loss)(state.params))[0]
    np.testing.assert_allclose(grads, want, rtol=1e-4, atol=1e-6)


def test_bad_a3c_settings_name_the_field():
    for overrides, field in [({"staleness": -1}, "staleness"), ({"staleness": 1.5}, "staleness"),
                             ({"epochs": 2}, "epochs"), ({"gae_lambda": 2.0}, "gae_lambda")]:
        with pytest.raises(ConfigError, match=field):
            agents.make_config("a3c", **overrides)


@pytest.mark.learning
def test_a3c_learns_cartpole_with_stale_gradients():
    # A3C's defaults climb to 300-500 within 75k steps on CartPole and then wander (so does
    # synchronous A3C, staleness 0): over 48 seeds (2026-12-23) every one's best of four
    # evaluations was 286 or more and its last 111-500, and every pair's mean of the last 128
    # or more. A random policy scores about 22.
    run = pgax.train("a3c", "CartPole-v1", 300_000, seeds=2, evals=4, eval_episodes=8,
                     progress=False, staleness=4)
    per_evaluation = run.eval_returns.mean(axis=-1)  # [evaluations, seeds]
    assert per_evaluation.max(axis=0).min() >= 250, per_evaluation
    assert run.eval_return_mean >= 100, per_evaluation


def test_without_ray_asking_for_actors_is_one_sentence_naming_the_extra(monkeypatch, capsys,
                                                                       tmp_path):
    import sys

    monkeypatch.chdir(tmp_path)
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    with pytest.raises(ConfigError, match=r"needs Ray; install it with pip install "
                                          r"'pgax\[distributed\]'"):
        pgax.train("a3c", "CartPole-v1", 4096, actors=2, progress=False)
    from pgax.cli import main

    assert main(["train", "impala", "--actors", "2", "--steps", "4096"]) == 2
    err = capsys.readouterr().err
    assert "pgax[distributed]" in err and "Traceback" not in err
