"""The `pgax` command: the README's main job and its error handling."""

import json
import re
import subprocess
import sys

import pytest

from pgax.cli import main


def _pgax(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "pgax.cli", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=300)


def test_solve_short_corridor_reaches_the_closed_form_optimum(tmp_path):
    done = _pgax("solve", "short-corridor", "--out", str(tmp_path / "run"))
    assert done.returncode == 0, done.stderr
    assert "0.585786" in done.stdout and "-11.656854" in done.stdout
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["final_right_probability"] == pytest.approx(2 - 2**0.5, abs=1e-5)
    assert summary["final_start_value"] == pytest.approx(-11.656854, abs=1e-5)
    assert summary["theorem_autodiff_max_abs_difference"] < 1e-10
    assert summary["epsilon_greedy_right"] == pytest.approx(-44.21, abs=0.01)
    png = (tmp_path / "run" / "value_curve.png").read_bytes()
    assert png.startswith(b"\x89PNG") and len(png) > 10_000


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["solve", "--learning-rate", "-1"], "learning-rate"),
        (["solve", "--steps", "0"], "steps"),
        (["solve", "long-corridor"], "long-corridor"),
        (["train"], "train"),
        (["train", "ppo", "--env", "NoSuchEnv-v0"], "NoSuchEnv-v0"),
        (["train", "dqn"], "dqn"),
        (["train", "ppo", "--learning-rate", "-1"], "--learning-rate is -1.0"),
        (["train", "ppo", "--cacla-variance"], "--cacla-variance"),
        (["train", "cacla"], "Box action spaces"),
        (["train", "ppo", "--steps", "10"], "steps"),
        (["train", "ppo", "--torso", "nature_cnn"], "image observations"),
        (["train", "ppo", "--actors", "2"], "ppo has none; use one of impala, a3c"),
        (["train", "a3c", "--staleness", "-1"], "--staleness is -1"),
        (["train", "impala", "--actors", "0"], "--actors is 0"),
        (["train", "impala", "--actors", "2", "--seeds", "2"], "seeds must be 1"),
        (["experiment", "figure-99"], "figure-99"),
        (["experiment", "gradient-bandit", "--runs", "1"], "runs"),
    ],
)
def test_bad_input_exits_2_with_one_message_and_no_traceback(args, message, tmp_path):
    # In an empty directory: a finished run in the default runs/ALGO-ENV (the README's main
    # job leaves one in the checkout) is refused first, before the input is checked.
    done = _pgax(*args, cwd=tmp_path)
    assert done.returncode == 2
    assert message in done.stderr + done.stdout
    assert "Traceback" not in done.stderr


def test_few_steps_do_not_reach_the_optimum(tmp_path, capsys):
    """The ascent, not a hard-coded answer, produces the optimum."""
    assert main(["solve", "--steps", "3", "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["final_right_probability"] < 0.2
    assert summary["final_start_value"] < -30


def test_experiment_command_writes_its_three_files(tmp_path):
    done = _pgax("experiment", "rock-paper-scissors", "--runs", "4", "--out", str(tmp_path))
    assert done.returncode == 0, done.stderr
    assert "self_play_average_kl_to_uniform" in done.stdout
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["runs"] == 4 and summary["experiment"] == "rock-paper-scissors"
    assert (tmp_path / "rock-paper-scissors.png").read_bytes().startswith(b"\x89PNG")
    assert (tmp_path / "curves.csv").read_text().startswith("curve,x,mean,stderr")


def test_train_command_writes_results_metrics_and_the_curve(tmp_path):
    tmp_path = tmp_path / "run[video]"  # printed as it is, not read as Rich's markup
    done = _pgax("train", "ppo", "--env", "CartPole-v1", "--steps", "4096", "--num-envs", "4",
                 "--rollout-length", "32", "--seeds", "2", "--evals", "2", "--no-progress",
                 "--out", str(tmp_path))
    assert done.returncode == 0, done.stderr
    assert "run[video]/results.json" in "".join(done.stdout.split()), done.stdout
    results = json.loads((tmp_path / "results.json").read_text())
    # The table prints the returns the run saved, seed by seed.
    for seed, value in enumerate(results["eval_return_per_seed"]):
        assert re.search(rf"│\s*{seed}\s*│\s*{value:.1f}\s*│", done.stdout), done.stdout
    assert results["algo"] == "ppo" and results["env"] == "CartPole-v1"
    assert results["seeds"] == 2 and results["steps"] >= 4096
    assert results["config"]["num_envs"] == 4 and results["config"]["rollout_length"] == 32
    assert (tmp_path / "metrics.csv").read_text().startswith("steps,run,")
    assert (tmp_path / "learning_curve.png").read_bytes().startswith(b"\x89PNG")


def test_an_interrupted_train_says_where_its_checkpoint_is(tmp_path, monkeypatch, capsys):
    from pgax import cli

    def interrupted(algo, options):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "run_train", interrupted)
    monkeypatch.setattr(cli, "choose_xla_cores", lambda algo, options: None)
    args = ["train", "ppo", "--out", str(tmp_path)]
    assert main(args) == 130
    assert "no checkpoint had been written yet" in capsys.readouterr().err
    (tmp_path / "checkpoint.safetensors").write_bytes(b"")
    assert main(args) == 130
    assert f"the last checkpoint is in {tmp_path}" in capsys.readouterr().err


def test_version_and_whole_numbers_written_in_scientific_notation(capsys):
    from importlib.metadata import version

    from pgax.cli import parse_train

    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"pgax {version('pgax')}"
    _, options = parse_train(["ppo", "--steps", "1e6"])
    assert options.steps == 1_000_000 and isinstance(options.steps, int)
    assert parse_train(["ppo", "--steps", "300_000"])[1].steps == 300_000
    done = _pgax("train", "ppo", "--steps", "2.5e-3")
    assert done.returncode == 2 and "not a whole number" in done.stdout + done.stderr


def test_every_config_field_is_a_flag_with_its_default_and_the_preset_applies():
    from pgax.cli import parse_train

    _, options = parse_train(["ppo", "--max-grad-norm", "None", "--optimizer", "rmsprop",
                              "--no-anneal-lr", "--activation", "relu", "--value-clip-eps",
                              "0.2", "--no-normalize-advantages", "--initial-log-std", "-1"])
    config = options.config
    assert config.max_grad_norm is None and config.optimizer == "rmsprop"
    assert not config.anneal_lr and config.network.activation == "relu"
    assert config.value_clip_eps == 0.2 and not config.normalize_advantages
    assert config.network.initial_log_std == -1.0
    _, cacla = parse_train(["cacla", "--env", "Pendulum-v1", "--cacla-variance"])
    assert cacla.config.cacla_variance and cacla.config.network.std == "fixed"
    _, mujoco = parse_train(["ppo", "--env", "HalfCheetah-v5", "--epochs", "3"])
    assert mujoco.config.epochs == 3  # the flag wins over the preset ...
    assert mujoco.config.num_envs == 1 and mujoco.config.normalize_observations  # ... the rest
    shown = _pgax("train", "ppo", "--env", "HalfCheetah-v5", "--help").stdout
    assert "(default: 2048)" in shown and "--kl-coef" not in shown


def test_kl_pg_takes_a_trained_run_as_its_reference(tmp_path, monkeypatch):
    import jax
    import numpy as np

    from pgax import api, cli, load_agent

    first = tmp_path / "first"
    assert main(["train", "ppo", "--steps", "2048", "--seeds", "1", "--evals", "1",
                 "--no-progress", "--no-tensorboard", "--out", str(first)]) == 0
    given = {}

    def train(*args, **kwargs):
        given.update(kwargs)
        raise KeyboardInterrupt

    monkeypatch.setattr(api, "train", train)
    monkeypatch.setattr(cli, "choose_xla_cores", lambda algo, options: None)
    assert main(["train", "kl_pg", "--reference", str(first), "--out",
                 str(tmp_path / "second")]) == 130
    _, state = load_agent(first)
    for got, saved in zip(jax.tree.leaves(given["reference_params"]),
                          jax.tree.leaves(state.params), strict=True):
        np.testing.assert_array_equal(np.asarray(got), np.asarray(saved)[0])
    done = _pgax("train", "ppo", "--reference", str(first))
    assert done.returncode == 2 and "--reference" in done.stdout + done.stderr


def test_pgax_help_lists_every_command_on_one_line_each():
    from pgax.cli import main

    shown = _pgax("--help")
    assert shown.returncode == 0
    lines = shown.stdout.splitlines()
    for command in ("train ALGO", "eval RUN", "experiment NAME", "solve", "--version"):
        assert sum(line.strip().startswith(command) for line in lines) == 1, command
    assert all(len(line) <= 100 for line in lines)
    assert main([]) == 2  # no command: the same help, as an error


def test_help_text_is_reflowed_not_wrapped_mid_sentence(capsys):
    from pgax.cli import main, reflow

    assert reflow("one line\n    and its continuation\n    4 epochs on\n\n    - an item\n"
                  "    1. another") == "one line and its continuation 4 epochs on\n\n- an item\n" \
                                       "1. another"
    from tyro import _docstrings

    from pgax.agents.ppo import PPOConfig
    from pgax.cli import TrainOptions, use_reflowed_help

    use_reflowed_help()
    for cls, name in ((TrainOptions, "env"), (TrainOptions, "steps"), (PPOConfig, "epochs")):
        assert "\n" not in _docstrings.get_field_docstring(cls, name, ())
    with pytest.raises(SystemExit):
        main(["train", "ppo", "--help"])
    text = " ".join(re.sub(r"[│╭╮╰╯─]", " ", capsys.readouterr().out).split())
    assert "PPO with the clip objective. Defaults: PureJaxRL's CartPole settings (128 steps, 4 " \
           "epochs × 4 minibatches" in text
