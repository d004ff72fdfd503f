"""config.yaml: every run writes it, `pgax train --config FILE` / `--from RUN_DIR` repeat it."""

import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest
import yaml

import pgax


def _pgax(*args, cwd):
    command = [str(Path(sys.executable).with_name("pgax")), *args]
    return subprocess.run(command, capture_output=True, text=True, cwd=cwd)


def test_run_save_writes_the_fully_resolved_config(tmp_path):
    run = pgax.train("a2c", "CartPole-v1", 2048, seeds=2, evals=1, progress=False,
                     learning_rate=1e-3, hidden_sizes=(32, 32))
    run.save(tmp_path)
    described = yaml.safe_load((tmp_path / "config.yaml").read_text())
    assert described["algo"] == "a2c" and described["env"] == "CartPole-v1"
    assert described["pgax_version"] == pgax.__version__
    assert (described["steps"], described["seeds"], described["seed"]) == (2048, 2, 0)
    assert described["config"]["learning_rate"] == 1e-3
    assert described["config"]["network"]["hidden_sizes"] == [32, 32]
    from pgax.agents import config_from_dict

    assert config_from_dict("a2c", described["config"]) == run.config  # every field


def test_from_a_run_directory_repeats_it_bit_for_bit_and_flags_override_the_file(tmp_path):
    first = _pgax("train", "ppo", "--steps", "4096", "--seeds", "2", "--evals", "1",
                  "--learning-rate", "1e-3", "--out", "a", "--no-progress", cwd=tmp_path)
    assert first.returncode == 0, first.stderr[-2000:]
    again = _pgax("train", "--from", "a", "--out", "b", "--no-progress", cwd=tmp_path)
    assert again.returncode == 0, again.stderr[-2000:]
    a, b = pgax.load_agent(tmp_path / "a"), pgax.load_agent(tmp_path / "b")
    assert all(np.array_equal(x, y) for x, y in
               zip(jax.tree.leaves(a.state.params), jax.tree.leaves(b.state.params), strict=True))
    other = _pgax("train", "--config", "a/config.yaml", "--out", "c", "--learning-rate", "5e-4",
                  "--seeds", "1", "--no-progress", cwd=tmp_path)
    assert other.returncode == 0, other.stderr[-2000:]
    described = yaml.safe_load((tmp_path / "c" / "config.yaml").read_text())
    assert described["config"]["learning_rate"] == 5e-4 and described["seeds"] == 1
    assert described["steps"] == 4096  # the rest from the file


@pytest.mark.parametrize("text, message", [
    (None, "does not exist"),
    ("algo: [unclosed", "not readable YAML"),
    ("- a list", "not a pgax run config"),
    ("algo: dqn\nenv: CartPole-v1\nconfig: {}\n", "algo 'dqn'"),
    ("algo: ppo\nenv: CartPole-v1\nlearning_rat: 1\nconfig: {}\n", "learning_rat"),
    ("algo: ppo\nenv: CartPole-v1\nconfig: {learning_rate: -1}\n", "learning_rate is -1"),
    ("algo: ppo\nenv: CartPole-v1\nsweep: {learning_rate: [1e-3, 3e-4]}\nconfig: {}\n",
     "sweep"),
])
def test_a_bad_config_file_exits_2_with_one_sentence(tmp_path, text, message):
    path = tmp_path / "config.yaml"
    if text is not None:
        path.write_text(text)
    done = _pgax("train", "--config", str(path), "--steps", "4096", cwd=tmp_path)
    assert done.returncode == 2, done.stderr[-2000:]
    assert message in done.stderr and "Traceback" not in done.stderr


def test_results_say_which_seed_and_sweep_value_each_run_had():
    run = pgax.train("a2c", "CartPole-v1", 1024, seeds=2, evals=1, progress=False,
                     sweep={"learning_rate": [1e-3, 3e-4, 1e-4]})
    settings = run.summary()["run_settings"]
    assert [s["seed_index"] for s in settings] == [0, 1, 0, 1, 0, 1]
    assert [s["sweep"]["learning_rate"] for s in settings] == [1e-3, 1e-3, 3e-4, 3e-4,
                                                               1e-4, 1e-4]
    # ... and it is the value each run trained with (the learning rate its state holds).
    rates = np.asarray(run.final_state.agent.hyper["learning_rate"])
    np.testing.assert_allclose(rates, [s["sweep"]["learning_rate"] for s in settings],
                               rtol=1e-6)


def test_a_config_flag_after_the_algorithm_reads_the_file_as_if_it_came_first(tmp_path):
    # `pgax train ppo --env CartPole-v1 --config F` was tyro's "Unrecognized options".
    from pgax.cli import parse_train
    from pgax.errors import ConfigError

    path = tmp_path / "config.yaml"
    path.write_text("algo: ppo\nenv: CartPole-v1\nsteps: 8192\nconfig: {learning_rate: 7.0e-4}\n")
    first = parse_train(["--config", str(path), "--seeds", "2"])[1]
    for argv in (["ppo", "--seeds", "2", "--config", str(path)],
                 ["ppo", f"--config={path}", "--seeds", "2"],
                 ["--seeds", "2", "--from", str(path)]):
        algo, options = parse_train(argv)
        assert algo == "ppo" and repr(options) == repr(first), argv  # (a class per parse: no ==)
    assert first.config.learning_rate == 7e-4 and first.steps == 8192 and first.seeds == 2
    with pytest.raises(ConfigError, match="is a run of ppo, but the command names a2c"):
        parse_train(["a2c", "--config", str(path)])
    with pytest.raises(ConfigError, match="--config needs a path"):
        parse_train(["ppo", "--config"])


def test_a_results_file_given_as_the_config_names_the_config_beside_it(tmp_path):
    from pgax.cli import parse_train
    from pgax.errors import ConfigError

    (tmp_path / "config.yaml").write_text("algo: ppo\nenv: CartPole-v1\nconfig: {}\n")
    (tmp_path / "results.json").write_text(
        '{"algo": "ppo", "env": "CartPole-v1", "config": {}, "eval_curve": {}, "train_s": 1}')
    with pytest.raises(ConfigError, match=r"a run's results, not its config; give .*config\.yaml"):
        parse_train(["--config", str(tmp_path / "results.json")])


def test_a_killed_run_resumes_from_its_own_directory(tmp_path):
    # config.yaml is written at the first evaluation, so `--from DIR --resume` carries on a
    # run that died before Run.save; its first evaluation is kept.
    import signal
    import time

    command = [str(Path(sys.executable).with_name("pgax")), "train", "a2c", "--steps",
               "2000000", "--evals", "200", "--seeds", "1", "--learning-rate", "1e-3",
               "--out", "run", "--no-progress", "--no-tensorboard"]
    learner = subprocess.Popen(command, cwd=tmp_path, stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE)
    config = tmp_path / "run" / "config.yaml"
    while not config.exists():
        assert learner.poll() is None, learner.stderr.read().decode()[-2000:]
        time.sleep(0.05)
    learner.send_signal(signal.SIGKILL)
    learner.wait()
    assert not (tmp_path / "run" / "results.json").exists()
    described = yaml.safe_load(config.read_text())
    assert (described["steps"], described["evals"], described["config"]["learning_rate"]) == \
        (2_000_000, 200, 1e-3)
    from pgax.io.checkpoint import load_training_state

    _, saved, _ = load_training_state(tmp_path / "run" / "checkpoint.safetensors", {}, {})
    resumed = _pgax("train", "--from", "run", "--out", "run", "--resume", "--steps", "20000",
                    "--evals", "2", "--no-progress", cwd=tmp_path)
    # A different --steps and --evals is another run, refused in one sentence...
    assert resumed.returncode == 2 and "Traceback" not in resumed.stderr
    resumed = _pgax("train", "--from", "run", "--out", "run", "--resume", "--stop-at-return",
                    "0", "--no-progress", cwd=tmp_path)
    # ...and the same run (stopping at its next evaluation) carries on from the checkpoint.
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    results = yaml.safe_load((tmp_path / "run" / "results.json").read_text())
    assert results["eval_curve"]["return_per_run"][0] == saved["eval_returns"][0].mean(
        axis=-1).tolist()
