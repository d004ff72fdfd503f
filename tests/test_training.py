"""The algorithm registry, the one training loop and its callbacks."""

import dataclasses
import json
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import pgax
import pgax.cli
from pgax import agents
from pgax.agents import terms
from pgax.core.losses import policy_gradient_loss
from pgax.core.returns import gae
from pgax.errors import ConfigError
from pgax.training import Callback


@dataclasses.dataclass(frozen=True)
class VPGConfig(agents.AgentConfig):
    """Vanilla policy gradient: whole-episode returns minus a constant baseline."""

    num_envs: int = 8
    rollout_length: int = 500
    epochs: int = 1
    minibatches: int = 1
    learning_rate: float = 1e-2
    baseline: float = 20.0
    """b in −mean((G_t − b) ln π(A_t|S_t))"""

    SWEEPABLE: ClassVar[tuple[str, ...]] = ("learning_rate", "gamma", "value_coef")
    EPISODIC: ClassVar[bool] = True


@dataclasses.dataclass(frozen=True)
class VPGAgent(agents.ActorCriticAgent):
    config: VPGConfig

    def advantages(self, state, batch):
        b = jnp.full_like(batch.rewards, self.config.baseline)
        discounts = state.hyper["gamma"] * (1.0 - batch.terminated.astype(jnp.float32))
        advantages = gae(batch.rewards, discounts, b, b, 1.0,
                         truncated=batch.truncated.astype(jnp.float32))
        mask = agents.complete_episode_mask(batch.terminated, batch.truncated)
        return advantages, advantages + b, mask

    def loss_terms(self, outputs, values, state, minibatch, params):
        s = terms.samples(self, outputs, values, minibatch, normalize_advantages=False)
        policy_loss = policy_gradient_loss(s.log_probs, s.advantages, s.weights)
        return policy_loss, {"policy_loss": policy_loss, "value_loss": jnp.zeros(()),
                             "mean_advantage": jnp.mean(s.weights * s.advantages)}


@pytest.fixture
def vpg():
    agents.register("vpg", VPGConfig, VPGAgent, "vanilla policy gradient (a test)")
    yield "vpg"
    agents.unregister("vpg")


@pytest.mark.learning
def test_an_algorithm_defined_here_trains_through_train_and_the_cli(vpg, tmp_path, capsys):
    run = pgax.train(vpg, "CartPole-v1", 60_000, seeds=2, evals=3, progress=False)
    assert "mean_advantage" in run.metrics
    # A random policy lasts about 22 steps; the gradient must have moved it well past that.
    assert run.eval_return_mean > 60, run.eval_return_per_seed
    out = tmp_path / "vpg"
    assert pgax.cli.main(["train", vpg, "--steps", "8000", "--seeds", "1", "--evals", "1",
                          "--baseline", "5", "--no-progress", "--out", str(out)]) == 0
    results = json.loads((out / "results.json").read_text())
    assert results["algo"] == "vpg" and results["config"]["baseline"] == 5.0
    capsys.readouterr()
    with pytest.raises(SystemExit) as done:
        pgax.cli.main(["train", vpg, "--help"])
    assert done.value.code == 0
    shown = capsys.readouterr().out
    assert "--baseline FLOAT" in shown and "b in −mean((G_t − b) ln π(A_t|S_t))" in shown


def test_a_field_an_algorithm_lacks_is_refused_naming_it_and_its_fields():
    with pytest.raises(ConfigError, match=r"ppo has no hyper-parameter 'cacla_variance'; its "
                                          r"hyper-parameters are .*clip_eps"):
        pgax.train("ppo", "CartPole-v1", 10_000, cacla_variance=True, progress=False)
    with pytest.raises(ConfigError, match="a2c has no hyper-parameter 'clip_eps'"):
        agents.make_config("a2c", clip_eps=0.2)
    assert "cacla_variance" in agents.fields_of("cacla")
    assert "kl_coef" not in agents.fields_of("ppo") and "clip_eps" in agents.fields_of("ppo")


def test_the_registry_is_the_one_list_the_cli_shows(capsys):
    assert list(agents.algorithms()) == ["ppo", "ppo_kl", "trpo", "kl_pg", "a2c", "reinforce",
                                         "cacla", "impala", "a3c"]
    assert pgax.cli.main(["train", "--help"]) == 0
    shown = capsys.readouterr().out
    for name, algorithm in agents.algorithms().items():
        assert f"{name:10s} {algorithm.summary}" in shown


class Recorder(Callback):
    """Keeps every evaluation's parameters and returns; stops after `stop_after` of them."""

    def __init__(self, stop_after=None):
        self.seen, self.stop_after = [], stop_after

    def on_evaluation(self, event):
        self.seen.append((event.steps, jax.tree.map(np.asarray, event.params),
                          np.asarray(event.returns)))
        if self.stop_after is not None and len(self.seen) >= self.stop_after:
            event.stop()


def test_a_callback_sees_parameters_and_returns_at_every_evaluation_and_can_stop():
    kwargs = dict(num_envs=4, rollout_length=32, seeds=2, eval_episodes=3, progress=False)
    whole = Recorder()
    run = pgax.train("a2c", "CartPole-v1", 4 * 32 * 6, evals=3, callbacks=[whole], **kwargs)
    assert [steps for steps, _, _ in whole.seen] == list(run.eval_steps)
    for (_, params, returns), expected in zip(whole.seen, run.eval_returns, strict=True):
        np.testing.assert_array_equal(returns, expected)  # [runs, episodes]
        assert jax.tree.leaves(params)[0].shape[0] == 2  # stacked over the runs
    for got, final in zip(jax.tree.leaves(whole.seen[-1][1]),
                          jax.tree.leaves(run.final_state.agent.params), strict=True):
        np.testing.assert_array_equal(got, np.asarray(final))
    # The parameters change between evaluations: they are the live ones, not a copy of the first.
    assert not np.array_equal(jax.tree.leaves(whole.seen[0][1])[0],
                              jax.tree.leaves(whole.seen[-1][1])[0])
    stopped = Recorder(stop_after=1)
    short = pgax.train("a2c", "CartPole-v1", 4 * 32 * 6, evals=3, callbacks=[stopped], **kwargs)
    assert len(stopped.seen) == 1 and list(short.eval_steps) == [run.eval_steps[0]]
    np.testing.assert_array_equal(short.eval_returns[0], run.eval_returns[0])


def test_stop_at_return_means_the_mean_over_runs_on_the_host_runner_too():
    kwargs = dict(num_envs=2, rollout_length=16, evals=4, eval_episodes=2, progress=False)
    compiled = pgax.train("a2c", "CartPole-v1", 2 * 16 * 8, seeds=2, stop_at_return=0.0,
                          **kwargs)
    host = pgax.train("a2c", "gymnasium:CartPole-v1", 2 * 16 * 8, seeds=2,
                      stop_at_return=0.0, **kwargs)
    for run in (compiled, host):
        assert len(run.eval_steps) == 1 and run.solved_at_s is not None
    never = pgax.train("a2c", "gymnasium:CartPole-v1", 2 * 16 * 8, seeds=2,
                       stop_at_return=1e9, **kwargs)
    assert len(never.eval_steps) == 4 and never.solved_at_s is None


def test_the_docs_table_of_algorithms_lists_every_registered_one():
    from pathlib import Path

    table = (Path(__file__).parent.parent / "docs" / "agents.md").read_text()
    rows = {line.split("|")[1].strip().strip("`") for line in table.splitlines()
            if line.startswith("| `")}
    assert set(agents.algorithms()) <= rows, set(agents.algorithms()) - rows
