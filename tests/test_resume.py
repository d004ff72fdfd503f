"""Training checkpoints: written after every evaluation, resumed exactly (compiled runs) or with
the agent and step count kept (host runs), refused when they belong to another run."""

import json
import subprocess
import sys

import jax
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pgax import train
from pgax.errors import CheckpointError, ConfigError
from pgax.io.checkpoint import TRAINING_FORMAT, load_training_state, read_metadata


class Interrupted(Exception):
    pass


def progress_of(path) -> dict:
    return read_metadata(path, TRAINING_FORMAT)["progress"]


def checkpointed_state(directory, runs: int = 3):
    """The compiled runner state (`runs` runs) stored in a training checkpoint."""
    from pgax.api import make_runner

    runner, _ = make_runner("ppo", "CartPole-v1", num_envs=4, rollout_length=32)
    one = runner.init(jax.random.PRNGKey(0), 1)
    template = jax.tree.map(lambda x: np.zeros((runs, *np.shape(x)), np.asarray(x).dtype), one)
    states, _, _ = load_training_state(directory / "checkpoint.safetensors",
                                       {"state": template}, {})
    return states["state"]


def _stop_after(evaluations: int):
    seen = []

    def on_eval(steps, returns):
        seen.append(steps)
        if len(seen) == evaluations:
            raise Interrupted

    return on_eval


def _leaves_equal(a, b) -> bool:
    return all(np.array_equal(np.asarray(x), np.asarray(y))
               for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True))


COMPILED = dict(seeds=3, evals=4, eval_episodes=4, progress=False, num_envs=4, rollout_length=32)


def test_a_resumed_compiled_run_ends_exactly_as_an_uninterrupted_one(tmp_path):
    whole = train("ppo", "CartPole-v1", 4096, **COMPILED)
    with pytest.raises(Interrupted):
        train("ppo", "CartPole-v1", 4096, checkpoint=tmp_path, on_eval=_stop_after(2),
              **COMPILED)
    halfway = checkpointed_state(tmp_path).agent.params
    progress = progress_of(tmp_path / "checkpoint.safetensors")
    assert (progress["chunks"], progress["steps"], progress["finished"]) == (2, 2048, False)
    resumed = train("ppo", "CartPole-v1", 4096, checkpoint=tmp_path, resume=True, **COMPILED)
    assert _leaves_equal(whole.final_state, resumed.final_state)
    assert list(whole.metrics) == list(resumed.metrics)  # metrics.csv keeps its columns
    for name, values in whole.metrics.items():
        np.testing.assert_array_equal(values, resumed.metrics[name], err_msg=name)
    np.testing.assert_array_equal(whole.eval_returns, resumed.eval_returns)
    np.testing.assert_array_equal(whole.eval_steps, resumed.eval_steps)
    # The resumed run trained the second half: the checkpoint it started from (the state
    # after two of four chunks, same schedule) is not the final state.
    assert not _leaves_equal(halfway, whole.final_state.agent.params)


def test_a_run_that_reached_its_target_stays_stopped_and_an_unfinished_one_is_not_overwritten(
        tmp_path):
    solved = train("ppo", "CartPole-v1", 4096, checkpoint=tmp_path / "solved",
                   stop_at_return=0.0, **COMPILED)
    assert len(solved.eval_steps) == 1 and solved.solved_at_s is not None
    again = train("ppo", "CartPole-v1", 4096, checkpoint=tmp_path / "solved", resume=True,
                  stop_at_return=0.0, **COMPILED)
    np.testing.assert_array_equal(again.eval_steps, solved.eval_steps)
    assert again.solved_at_s == solved.solved_at_s
    before = progress_of(tmp_path / "solved" / "checkpoint.safetensors")["train_s"]
    assert before > 0 and again.train_s >= before  # the time trained before it counts
    with pytest.raises(Interrupted):
        train("ppo", "CartPole-v1", 4096, checkpoint=tmp_path / "cut", on_eval=_stop_after(1),
              **COMPILED)
    with pytest.raises(CheckpointError, match="unfinished run"):
        train("ppo", "CartPole-v1", 4096, checkpoint=tmp_path / "cut", **COMPILED)


def test_a_checkpoint_of_another_run_is_refused_by_name(tmp_path, monkeypatch):
    import pgax.api

    train("ppo", "CartPole-v1", 1024, checkpoint=tmp_path, **dict(COMPILED, evals=1))

    def no_runner(*args, **kwargs):
        raise AssertionError("a runner was built (and compiled) for a refused checkpoint")

    # Each refusal comes from the checkpoint's description alone, before anything compiles.
    monkeypatch.setattr(pgax.api, "training_runner", no_runner)
    differs = r"its learning_rate is 0\.002, this run's is 0\.0005"  # CartPole's preset: 2e-3
    with pytest.raises(CheckpointError, match=differs):
        train("ppo", "CartPole-v1", 1024, checkpoint=tmp_path, resume=True,
              learning_rate=5e-4, **dict(COMPILED, evals=1))
    with pytest.raises(CheckpointError, match="its sweep is"):
        train("ppo", "CartPole-v1", 1024, checkpoint=tmp_path, resume=True,
              sweep={"learning_rate": [1e-3]}, **dict(COMPILED, evals=1))
    with pytest.raises(CheckpointError, match="its steps is 1024, this run's is 512"):
        train("ppo", "CartPole-v1", 512, checkpoint=tmp_path, resume=True,
              **dict(COMPILED, evals=1))
    with pytest.raises(CheckpointError, match="its seeds is 3, this run's is 2"):
        train("ppo", "CartPole-v1", 1024, checkpoint=tmp_path, resume=True,
              **dict(COMPILED, evals=1, seeds=2))
    with pytest.raises(CheckpointError, match="no checkpoint"):
        train("ppo", "CartPole-v1", 1024, checkpoint=tmp_path / "elsewhere", resume=True,
              **dict(COMPILED, evals=1))
    with pytest.raises(ConfigError, match="checkpoint=DIR"):
        train("ppo", "CartPole-v1", 1024, resume=True, **dict(COMPILED, evals=1))
    (tmp_path / "checkpoint.safetensors").write_bytes(b"\x00" * 64)
    with pytest.raises(CheckpointError, match="corrupt"):
        train("ppo", "CartPole-v1", 1024, checkpoint=tmp_path, resume=True,
              **dict(COMPILED, evals=1))


def test_resume_with_more_steps_extends_a_finished_run(tmp_path):
    # Without annealing, extending 2 chunks to 4 is the 4-chunk run, bit for bit.
    fixed = dict(COMPILED, anneal_lr=False)
    whole = train("ppo", "CartPole-v1", 4096, **fixed)
    train("ppo", "CartPole-v1", 2048, checkpoint=tmp_path / "a", **dict(fixed, evals=2))
    extended = train("ppo", "CartPole-v1", 4096, checkpoint=tmp_path / "a", resume=True,
                     **dict(fixed, evals=2))
    assert list(extended.eval_steps) == list(whole.eval_steps) == [1024, 2048, 3072, 4096]
    assert _leaves_equal(whole.final_state, extended.final_state)
    np.testing.assert_array_equal(whole.eval_returns, extended.eval_returns)
    assert progress_of(tmp_path / "a" / "checkpoint.safetensors")["finished"]

    # Annealed: the step size is stretched over the new total, α₀(1 − t/T_new), so the
    # extension continues from α₀/2 rather than from 0.
    train("ppo", "CartPole-v1", 2048, checkpoint=tmp_path / "b", **dict(COMPILED, evals=2))
    before = checkpointed_state(tmp_path / "b")
    longer = train("ppo", "CartPole-v1", 4096, checkpoint=tmp_path / "b", resume=True,
                   **dict(COMPILED, evals=2))
    old_total = np.asarray(before.agent.hyper["total_updates"])
    new_total = np.asarray(longer.final_state.agent.hyper["total_updates"])
    np.testing.assert_array_equal(new_total, 2 * old_total)
    np.testing.assert_array_equal(np.asarray(longer.final_state.agent.updates), new_total)
    assert not _leaves_equal(before.agent.params, longer.final_state.agent.params)
    assert list(longer.eval_steps) == [1024, 2048, 3072, 4096]
    cut = tmp_path / "c"
    with pytest.raises(Interrupted):
        train("ppo", "CartPole-v1", 4096, checkpoint=cut, on_eval=_stop_after(1),
              **dict(COMPILED, evals=2))
    with pytest.raises(CheckpointError, match="unfinished run of 4096 steps"):
        train("ppo", "CartPole-v1", 8192, checkpoint=cut, resume=True,
              **dict(COMPILED, evals=2))


HOST = dict(seeds=2, evals=4, eval_episodes=3, progress=False, num_envs=4, rollout_length=32)


def test_a_resumed_host_run_keeps_its_agent_and_steps_and_starts_new_episodes(tmp_path):
    env = "gymnasium:CartPole-v1"
    with pytest.raises(Interrupted):  # both runs' first two of four evaluations
        train("ppo", env, 2048, checkpoint=tmp_path, on_eval=_stop_after(2), **HOST)
    progress = progress_of(tmp_path / "checkpoint.safetensors")
    assert (progress["chunks"], progress["finished"]) == (2, False)
    saved = load_training_state(tmp_path / "checkpoint.safetensors", {}, {})
    resumed = train("ppo", env, 2048, checkpoint=tmp_path, resume=True, **HOST)
    whole = train("ppo", env, 2048, **HOST)
    assert resumed.eval_returns.shape == whole.eval_returns.shape == (4, 2, 3)
    assert resumed.metrics["policy_loss"].shape == (16, 2)
    # Both runs went on from the checkpoint's agents: the same first half, their optimisers
    # (and so their annealed step sizes) counting on, and new episodes in the second half.
    np.testing.assert_array_equal(resumed.metrics["policy_loss"][:8],
                                  whole.metrics["policy_loss"][:8])
    np.testing.assert_array_equal(resumed.eval_returns[:2], whole.eval_returns[:2])
    assert saved[2]["progress"]["runner"]["rng"][1] != saved[2]["progress"]["runner"]["rng"][0]
    for run in range(2):
        agent = jax.tree.map(lambda x, r=run: np.asarray(x)[r], resumed.final_state.agent)
        # 16 iterations × 4 epochs × CartPole's preset's 8 minibatches
        assert int(agent.opt_state.count) == 2 * 8 * 4 * 8
        assert not np.array_equal(resumed.metrics["policy_loss"][8:, run],
                                  whole.metrics["policy_loss"][8:, run])


def test_the_cli_checkpoints_into_out_and_resumes(tmp_path):
    args = [sys.executable, "-m", "pgax.cli", "train", "ppo", "--env", "CartPole-v1",
            "--steps", "1024", "--num-envs", "4", "--rollout-length", "32", "--seeds", "1",
            "--evals", "2", "--no-progress", "--out", str(tmp_path)]
    done = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "checkpoint.safetensors").is_file()
    first = json.loads((tmp_path / "results.json").read_text())
    # Resuming a finished run trains no further and writes the same results again.
    again = subprocess.run([*args, "--resume"], capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    second = json.loads((tmp_path / "results.json").read_text())
    assert second["eval_return_per_seed"] == first["eval_return_per_seed"]
    assert second["eval_episode_returns"] == first["eval_episode_returns"]
    foreign = subprocess.run([*args, "--resume", "--learning-rate", "0.01"],
                             capture_output=True, text=True, timeout=300)
    assert foreign.returncode == 2
    assert "its --learning-rate is 0.002" in foreign.stderr and "Traceback" not in foreign.stderr


def test_identity_ignores_config_fields_newer_than_the_checkpoint(tmp_path):
    from pgax.io.checkpoint import load_training_state, save_training_state

    path = tmp_path / "checkpoint.safetensors"
    state = {"w": np.arange(3.0, dtype=np.float32)}
    save_training_state(path, {"state": state}, {"eval_steps": np.array([1])}, {
        "identity": {"algo": "ppo", "config": {"learning_rate": 0.001}}, "progress": {}})
    newer = {"algo": "ppo", "config": {"learning_rate": 0.001, "a_new_field": 3}}
    states, history, _ = load_training_state(path, {"state": state}, newer)
    np.testing.assert_array_equal(states["state"]["w"], state["w"])
    assert history["eval_steps"].tolist() == [1]
    with pytest.raises(CheckpointError, match=r"its learning_rate is 0\.001"):
        load_training_state(path, {"state": state},
                            {"algo": "ppo", "config": {"learning_rate": 0.01}})
    with pytest.raises(CheckpointError, match="its algo is 'ppo'"):
        load_training_state(path, {"state": state}, {"algo": "a2c", "config": {}})
    # The network is a nested config: its new fields are tolerated, a changed one is named.
    nested = {"algo": "ppo", "config": {"network": {"hidden_sizes": [64, 64]}}}
    save_training_state(path, {"state": state}, {"eval_steps": np.array([1])}, {
        "identity": nested, "progress": {}})
    load_training_state(path, {"state": state}, {"algo": "ppo", "config": {"network": {
        "hidden_sizes": [64, 64], "a_new_network_field": 1}}})
    with pytest.raises(CheckpointError, match=r"its hidden_sizes is \[64, 64\], this run's is "
                                              r"\[32\]"):
        load_training_state(path, {"state": state},
                            {"algo": "ppo", "config": {"network": {"hidden_sizes": [32]}}})


def test_atomic_writes_replace_whole_files_with_the_usual_permissions(tmp_path):
    import os
    import stat

    from pgax.io.files import write_atomic

    path = tmp_path / "results.json"
    write_atomic(path, b"first")
    write_atomic(path, b"second")
    assert path.read_bytes() == b"second"
    assert [p.name for p in tmp_path.iterdir()] == ["results.json"]  # no temporary left over
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~mask  # not mkstemp's 0600


def test_a_checkpoint_whose_bytes_changed_is_refused_by_its_checksum(tmp_path):
    from pgax.io.checkpoint import save_agent_state

    path = tmp_path / "agent.safetensors"
    state = {"params": {"w": np.arange(6.0, dtype=np.float32)}, "other": np.ones(2)}
    save_agent_state(path, state, {"algo": "ppo"})
    data = bytearray(path.read_bytes())
    data[-3] ^= 0x40  # an exponent bit of the last float: still a well-formed file
    path.write_bytes(bytes(data))
    from pgax.io.checkpoint import load_agent_state

    with pytest.raises(CheckpointError, match="fails its checksum"):
        load_agent_state(path, state)
    nan = {"params": {"w": np.array([0.0, np.nan, 1, 2, 3, 4], np.float32)}, "other": np.ones(2)}
    save_agent_state(path, nan, {"algo": "ppo"})
    with pytest.raises(CheckpointError, match="'params/w' holds NaN or infinite values"):
        load_agent_state(path, state)


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_any_flipped_byte_is_refused_or_cannot_matter(tmp_path_factory, data):
    # Every mutation of a training checkpoint is either refused with a CheckpointError or
    # (a byte of the header's padding, say) loads exactly what was saved.
    from pgax.io.checkpoint import load_training_state, save_training_state

    path = tmp_path_factory.mktemp("flip") / "checkpoint.safetensors"
    state = {"params": {"w": np.linspace(-1, 1, 8, dtype=np.float32)},
             "opt_state": {"mu": np.full(8, 0.5, np.float32)}, "steps": np.array(7)}
    history = {"eval_steps": np.array([128, 256]), "eval_returns": np.ones((2, 3, 4))}
    identity = {"algo": "ppo", "steps": 256}
    save_training_state(path, {"state": state}, history, {"identity": identity,
                                                          "progress": {"chunks": 2}})
    original = bytearray(path.read_bytes())
    position = data.draw(st.integers(0, len(original) - 1))
    bit = data.draw(st.integers(0, 7))
    mutated = bytearray(original)
    mutated[position] ^= 1 << bit
    path.write_bytes(bytes(mutated))
    try:
        states, loaded_history, _ = load_training_state(path, {"state": state}, identity)
    except CheckpointError:
        return
    for name, value in {"w": states["state"]["params"]["w"],
                        "mu": states["state"]["opt_state"]["mu"]}.items():
        want = state["params"]["w"] if name == "w" else state["opt_state"]["mu"]
        np.testing.assert_array_equal(np.asarray(value), want)
    assert int(np.asarray(states["state"]["steps"])) == 7
    np.testing.assert_array_equal(loaded_history["eval_returns"], history["eval_returns"])
    np.testing.assert_array_equal(loaded_history["eval_steps"], history["eval_steps"])
