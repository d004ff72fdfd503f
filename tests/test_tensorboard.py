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


def test_crc32c_and_its_mask_are_tfrecords():
    from pgax.io.tensorboard import crc32c, masked_crc32c

    assert crc32c(b"123456789") == 0xE3069283  # RFC 3720's check value
    assert crc32c(b"") == 0
    from tensorboardX.crc32c import crc32c as other_crc32c

    for data in (b"a", b"\x00" * 32, bytes(range(256)), b"brain.Event:2"):
        crc = other_crc32c(data)
        assert crc32c(data) == crc
        assert masked_crc32c(data) == (((crc >> 15) | (crc << 17)) + 0xA282EAD8) % 2 ** 32


def test_event_files_read_and_write_as_tensorboardx_does(tmp_path):
    # pgax's writer against tensorboardX's protocol buffers and CRCs, and tensorboardX's
    # writer against pgax's reader: the same records either way.
    from tensorboardX.proto import event_pb2
    from tensorboardX.proto.summary_pb2 import Summary
    from tensorboardX.record_writer import masked_crc32c as other_mask
    from tensorboardX.writer import FileWriter

    from pgax.io.tensorboard import TensorBoardLog

    ours = tmp_path / "ours"
    with TensorBoardLog(ours, steps_per_iteration=128, runs=2) as log:
        log.iterations(0, {"policy_loss": np.array([[0.5, -1.25], [np.nan, 3.0]])})
        log.evaluation(256, np.array([[10.0, 12.0], [20.0, 22.0]]))
    (path,) = ours.glob("events.out.tfevents.*")
    data, events, position = path.read_bytes(), [], 0
    while position < len(data):
        header = data[position:position + 8]
        length = int.from_bytes(header, "little")
        record = data[position + 12:position + 12 + length]
        assert int.from_bytes(data[position + 8:position + 12], "little") == other_mask(header)
        assert int.from_bytes(data[position + 12 + length:position + 16 + length],
                              "little") == other_mask(record)
        events.append(event_pb2.Event.FromString(record))
        position += 16 + length
    assert events[0].file_version == "brain.Event:2" and events[0].wall_time > 0
    first = {v.tag: v.simple_value for v in events[1].summary.value}
    assert events[1].step == 128 and first == {
        "train/policy_loss": -0.375, "train_runs/policy_loss/run_0": 0.5,
        "train_runs/policy_loss/run_1": -1.25}
    second = {v.tag: v.simple_value for v in events[2].summary.value}
    assert events[2].step == 256 and second == {  # the NaN of run 0 is left out
        "train/policy_loss": 3.0, "train_runs/policy_loss/run_1": 3.0}
    third = {v.tag: v.simple_value for v in events[3].summary.value}
    assert events[3].step == 256 and third == {
        "eval/return_mean": 16.0, "eval/return_std": 5.0, "eval/return_run_0": 11.0,
        "eval/return_run_1": 21.0}
    assert len(events) == 4

    theirs = tmp_path / "theirs"
    writer = FileWriter(str(theirs))
    for step, value in ((1, 0.25), (2, -7.5), (2 ** 40, 1e30)):
        writer.add_summary(Summary(value=[Summary.Value(tag="x", simple_value=value),
                                          Summary.Value(tag="y", simple_value=-value)]), step)
    writer.close()
    scalars = read_scalars(theirs)
    assert scalars["x"] == [(1, 0.25), (2, -7.5), (2 ** 40, pytest.approx(1e30, rel=1e-7))]
    assert [v for _, v in scalars["y"]][:2] == [-0.25, 7.5]


def test_a_cut_event_file_reads_to_its_last_whole_record_and_a_damaged_one_is_refused(
        tmp_path):
    from pgax.io.tensorboard import TensorBoardLog

    with TensorBoardLog(tmp_path, steps_per_iteration=10, runs=1) as log:
        log.iterations(0, {"loss": np.arange(5.0).reshape(5, 1)})
    (path,) = tmp_path.glob("events.out.tfevents.*")
    data = path.read_bytes()
    path.write_bytes(data[:-7])  # a run killed while writing its last record
    assert read_scalars(tmp_path)["train/loss"] == [(10, 0.0), (20, 1.0), (30, 2.0), (40, 3.0)]
    damaged = bytearray(data)
    damaged[-10] ^= 0xFF
    path.write_bytes(bytes(damaged))
    with pytest.raises(ValueError, match="damaged at byte"):
        read_scalars(tmp_path)
