"""TensorBoard event files: written while training, and holding the run's own numbers."""

import numpy as np
import pytest

from pgax import train
from pgax.io.tensorboard import read_scalars


def test_a_compiled_run_logs_its_metrics_and_evaluations(tmp_path):
    run = train("ppo", "CartPole-v1", 4096, seeds=2, evals=2, eval_episodes=3, progress=False,
                num_envs=4, rollout_length=32, tensorboard=tmp_path)
    scalars = read_scalars(tmp_path)
    steps, losses = zip(*scalars["train/policy_loss"], strict=True)
    assert list(steps) == [128 * (i + 1) for i in range(32)]
    np.testing.assert_allclose(losses, run.metrics["policy_loss"].mean(axis=1), rtol=1e-6)
    per_run = [value for _, value in scalars["train_runs/policy_loss/run_1"]]
    np.testing.assert_allclose(per_run, run.metrics["policy_loss"][:, 1], rtol=1e-6)
    evals = scalars["eval/return_mean"]
    assert [s for s, _ in evals] == list(run.eval_steps)
    np.testing.assert_allclose([v for _, v in evals], run.eval_returns.mean(axis=(1, 2)),
                               rtol=1e-6)
    assert {"eval/return_std", "eval/return_run_0", "train/entropy"} <= set(scalars)


def test_a_host_run_logs_as_a_compiled_one_does(tmp_path):
    run = train("ppo", "gymnasium:CartPole-v1", 512, seeds=2, evals=2, eval_episodes=2,
                progress=False, num_envs=4, rollout_length=32, tensorboard=tmp_path)
    scalars = read_scalars(tmp_path)
    for seed in (0, 1):
        assert [v for _, v in scalars[f"train_runs/value_loss/run_{seed}"]] == pytest.approx(
            list(run.metrics["value_loss"][:, seed]), rel=1e-6)
    assert [v for _, v in scalars["train/value_loss"]] == pytest.approx(
        list(run.metrics["value_loss"].mean(axis=1)), rel=1e-6)
    assert [s for s, _ in scalars["eval/return_mean"]] == [256, 512]
    np.testing.assert_allclose([v for _, v in scalars["eval/return_run_1"]],
                               run.eval_returns[:, 1].mean(axis=1), rtol=1e-6)


@pytest.mark.parametrize("killed", ["before the checkpoint", "after the checkpoint"])
def test_a_resumed_run_holds_every_evaluation_exactly_once(tmp_path, monkeypatch, killed):
    # Interrupted at the second evaluation, after TensorBoard flushed it (it runs before the
    # checkpoint) and either before the checkpoint holds it or after: the resumed run's
    # events have every point exactly once.
    from pgax.training.trainer import Trainer

    small = dict(evals=4, eval_episodes=2, progress=False, num_envs=4, rollout_length=32,
                 checkpoint=tmp_path, tensorboard=tmp_path / "tb")
    seen = []

    class Stop(Exception):
        pass

    def stop_at_second(steps, returns):
        seen.append(steps)
        if len(seen) == 2:
            raise Stop

    if killed == "before the checkpoint":
        save = Trainer.save_checkpoint

        def save_once(trainer, *args, **kwargs):
            if seen:
                raise Stop
            seen.append(1)
            save(trainer, *args, **kwargs)

        with monkeypatch.context() as patch:
            patch.setattr(Trainer, "save_checkpoint", save_once)
            with pytest.raises(Stop):
                train("ppo", "CartPole-v1", 4096, **small)
    else:
        with pytest.raises(Stop):
            train("ppo", "CartPole-v1", 4096, on_eval=stop_at_second, **small)
    assert [s for s, _ in read_scalars(tmp_path / "tb")["eval/return_mean"]] == [1024, 2048]
    run = train("ppo", "CartPole-v1", 4096, resume=True, **small)
    scalars = read_scalars(tmp_path / "tb")
    points = scalars["eval/return_mean"]
    assert [s for s, _ in points] == [1024, 2048, 3072, 4096]
    np.testing.assert_allclose([v for _, v in points], run.eval_returns.mean(axis=(1, 2)),
                               rtol=1e-6)
    iterations = [s for s, _ in scalars["train/policy_loss"]]
    assert iterations == sorted(set(iterations)) and len(iterations) == 32  # each once
