"""One run split over two CPU devices (pgax.core.data_parallel): the update is the whole
batch's, the devices keep equal parameters, and the run reads, saves and resumes as one run."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import pgax
from pgax.core import data_parallel
from pgax.core.normalization import running_mean_std, update_running_mean_std
from pgax.runners import devices
from pgax.runners.build import make_runner

pytestmark = pytest.mark.skipif(len(jax.local_devices()) < 2,
                                reason="needs two CPU devices (pgax.process.configure)")


def _over_two_devices(fn, inputs: int):
    """fn traced as one device's share, over a leading axis of 2 split over 2 devices."""
    sharding = devices.run_sharding(2)
    return jax.jit(devices.over_device_runs(data_parallel.traced_over(fn, "runs"), 2,
                                            sharding, inputs))


def _halves(tree, axis: int):
    """[.., B, ..] → [2, .., B/2, ..]: the two devices' blocks along `axis`."""
    return jax.tree.map(lambda x: jnp.stack(jnp.split(x, 2, axis=axis)), tree)


def test_outside_a_split_every_statistic_is_the_local_one():
    x = jnp.arange(6.0)
    assert data_parallel.mean(x) is x and data_parallel.total(x) is x
    assert data_parallel.size() == 1 and int(data_parallel.index()) == 0
    key = jax.random.PRNGKey(3)
    assert data_parallel.own_key(key) is key


def test_split_moments_are_the_whole_batch_moments():
    batch = jax.random.normal(jax.random.PRNGKey(0), (10, 3)) * jnp.array([1.0, 5.0, 0.1]) + 2
    prior = update_running_mean_std(running_mean_std((3,)), batch[:4] * 3)
    whole = update_running_mean_std(prior, batch)
    split = _over_two_devices(lambda b: update_running_mean_std(prior, b), 1)(_halves(batch, 0))
    for mine, expected in zip(split, whole, strict=True):
        np.testing.assert_allclose(mine[0], expected, rtol=1e-5)
        np.testing.assert_array_equal(mine[0], mine[1])  # both devices hold the same


def test_split_explained_variance_is_the_whole_batch_one():
    from pgax.agents.base import explained_variance

    key_v, key_g = jax.random.split(jax.random.PRNGKey(4))
    targets = jax.random.normal(key_g, (16, 6)) * 3 + 1
    values = targets + jax.random.normal(key_v, (16, 6))
    whole = explained_variance(values, targets)
    split = _over_two_devices(explained_variance, 2)(_halves(values, 1), _halves(targets, 1))
    np.testing.assert_allclose(split, [whole, whole], rtol=1e-5)
    assert 0.5 < float(whole) < 1.0


def _rollout(config, envs: int):
    runner, _ = make_runner("CartPole-v1", dataclasses.replace(config, num_envs=envs))
    state = runner.init(jax.random.PRNGKey(1), 10)
    state, batch, _ = jax.jit(runner.rollout)(state)
    return runner, state, batch


@pytest.mark.parametrize("algo, normalize_advantages", [("ppo", True), ("ppo", False),
                                                        ("trpo", True)])
def test_a_split_update_is_the_whole_batch_update(algo, normalize_advantages):
    # Two epochs of one minibatch each: no shuffle, so the split update must be the whole
    # batch's gradient steps exactly (up to float summation order); TRPO's natural step
    # (gradient, Fisher-vector products, line search) comes before them.
    config = pgax.agents.make_config(algo, num_envs=8, rollout_length=16, epochs=2,
                                     minibatches=1, normalize_advantages=normalize_advantages)
    runner, state, batch = _rollout(config, 8)
    key = jax.random.PRNGKey(2)
    whole, _ = jax.jit(runner.agent.update)(state.agent, batch, key)

    local = dataclasses.replace(runner.agent, config=dataclasses.replace(config, num_envs=4))
    shares = jax.tree.map(lambda x: jnp.broadcast_to(x, (2, *jnp.shape(x))), state.agent)
    split_batch = _halves(batch, 1)  # every Batch field is [T, B, ...]
    split, _ = _over_two_devices(lambda s, b: local.update(s, b, key), 2)(shares, split_batch)

    for mine, expected in zip(jax.tree.leaves(split.params), jax.tree.leaves(whole.params),
                              strict=True):
        np.testing.assert_array_equal(mine[0], mine[1])
        np.testing.assert_allclose(mine[0], expected, rtol=2e-4, atol=2e-6)
    moved = max(float(jnp.max(jnp.abs(a - b))) for a, b in zip(
        jax.tree.leaves(whole.params), jax.tree.leaves(state.agent.params), strict=True))
    assert moved > 1e-4  # the update did change the parameters


def test_the_first_fault_is_numbered_among_all_the_runs_environments():
    # Two devices of 2 environments each. Codes are 2·(t·B + b) + kind.
    fn = _over_two_devices(lambda f: compiled_first_fault(f, 2), 1)
    local = jnp.array([2 * (3 * 2 + 0) + 0, 2 * (1 * 2 + 1) + 1], jnp.int32)  # t=3; t=1, b=1
    first = fn(local)
    # Device 1's fault (step 1, its environment 1 = the run's 3, a reward) comes first.
    np.testing.assert_array_equal(first, [2 * (1 * 4 + 3) + 1] * 2)
    np.testing.assert_array_equal(fn(jnp.array([-1, -1], jnp.int32)), [-1, -1])


def compiled_first_fault(fault, envs_per_device):
    from pgax.runners.compiled import first_fault_over_devices

    return first_fault_over_devices(fault, envs_per_device)


def test_which_runs_are_split():
    def agent(algo, **fields):
        return pgax.agents.make_config(algo, **fields)

    ppo = agent("ppo", num_envs=16, rollout_length=128, minibatches=4)
    assert devices.data_parallel_split(ppo, 1, devices=2) == 2
    assert devices.data_parallel_split(ppo, 1, devices=4) == 2  # 4 × 128 / 4 is too few
    wide = agent("ppo", num_envs=32, rollout_length=128, minibatches=4)
    assert devices.data_parallel_split(wide, 1, devices=4) == 4
    assert devices.data_parallel_split(agent("ppo"), 1, devices=2) == 1  # 8 envs: too few
    assert devices.data_parallel_split(ppo, 2, devices=2) == 1  # several runs: one per device
    assert devices.data_parallel_split(ppo, 1, devices=1) == 1
    odd = agent("ppo", num_envs=3, rollout_length=128, minibatches=4)
    assert devices.data_parallel_split(odd, 1, devices=2) == 1  # 3 envs do not halve
    # 2 × 1026 samples make 4 minibatches, but one device's 1026 do not; its 1024 would.
    uneven = agent("ppo", num_envs=2, rollout_length=1026, minibatches=4)
    assert devices.data_parallel_split(uneven, 1, devices=2) == 1
    assert devices.data_parallel_split(agent("ppo", num_envs=2, rollout_length=1024,
                                             minibatches=4), 1, devices=2) == 2
    even = agent("ppo", num_envs=8, rollout_length=1024, minibatches=8)
    assert devices.data_parallel_split(even, 1, devices=4) == 4
    assert devices.data_parallel_split(agent("ppo", num_envs=12, rollout_length=256,
                                             minibatches=4), 1, devices=4) == 3
    assert devices.data_parallel_split(agent("a2c", num_envs=16, rollout_length=128), 1,
                                       devices=2) == 1  # not declared
    assert devices.data_parallel_split(agent("trpo"), 1, devices=2) == 2  # 8 × 256 / 4 / 2
    recurrent = agent("ppo", num_envs=16, network={"core": "gru"})
    assert devices.data_parallel_split(recurrent, 1, devices=2) == 1


def test_a_subclass_of_a_split_algorithm_is_not_split_unless_it_says_so():
    # It may adapt to the batch (a KL penalty, an early stop), which a split would make
    # differ between the devices.
    from pgax.agents.ppo import PPOConfig

    @dataclasses.dataclass(frozen=True)
    class AdaptivePPOConfig(PPOConfig):
        pass

    config = AdaptivePPOConfig(num_envs=16)
    assert devices.data_parallel_split(config, 1, devices=2) == 1
    assert devices.data_parallel_split(PPOConfig(num_envs=16), 1, devices=2) == 2


def test_the_env_variable_keeps_a_run_on_one_device(monkeypatch):
    config = pgax.agents.make_config("ppo", num_envs=16)
    assert devices.data_parallel_split(config, 1, devices=2) == 2
    monkeypatch.setenv("PGAX_DATA_PARALLEL", "0")
    assert devices.data_parallel_split(config, 1, devices=2) == 1


class _LaneParameters(pgax.training.Callback):
    def __init__(self):
        self.lanes = []

    def on_evaluation(self, event):
        runner = event.trainer.runner
        self.lanes.append((runner.split, jax.tree.map(np.asarray, runner.state.agent.params)))


SPLIT = dict(seeds=1, evals=2, eval_episodes=4, progress=False, num_envs=8, rollout_length=256,
             minibatches=4)


def test_a_split_run_keeps_equal_parameters_and_reads_as_one_run():
    lanes = _LaneParameters()
    run = pgax.train("ppo", "CartPole-v1", 8192, callbacks=[lanes], **SPLIT)
    for split, params in lanes.lanes:
        assert split == 2
        for leaf in jax.tree.leaves(params):
            assert leaf.shape[0] == 2
            np.testing.assert_array_equal(leaf[0], leaf[1])
    assert run.eval_returns.shape == (2, 1, 4)
    final = run.final_state
    assert final.observations.shape == (1, 8, 4)  # both devices' environments, in order
    assert jax.tree.leaves(final.agent.params)[0].shape[0] == 1
    # Every step is in an episode that ended (counted in the metrics) or is still running
    # (in the final state): only so when both devices' episodes are counted.
    ended = np.nansum(run.metrics["episode_length"] * run.metrics["episodes"])
    running = final.episode_length.sum()
    assert ended + running == pytest.approx(8192, rel=1e-5)
    assert ended > 8192 / 2


def test_a_resumed_split_run_ends_exactly_as_an_uninterrupted_one(tmp_path):
    class Interrupted(Exception):
        pass

    seen = []

    def stop_after_one(steps, returns):
        seen.append(steps)
        if len(seen) == 1:
            raise Interrupted

    whole = pgax.train("ppo", "CartPole-v1", 8192, **SPLIT)
    with pytest.raises(Interrupted):
        pgax.train("ppo", "CartPole-v1", 8192, checkpoint=tmp_path, on_eval=stop_after_one,
                   **SPLIT)
    resumed = pgax.train("ppo", "CartPole-v1", 8192, checkpoint=tmp_path, resume=True, **SPLIT)
    for a, b in zip(jax.tree.leaves(whole.final_state), jax.tree.leaves(resumed.final_state),
                    strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    np.testing.assert_array_equal(whole.eval_returns, resumed.eval_returns)
