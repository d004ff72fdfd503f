"""pgax export (a Hub model folder that load_agent reads back), --push without a token, and
the W&B callback in offline mode."""

import json

import numpy as np
import pytest
import yaml

import pgax
from pgax.cli import main
from pgax.errors import ConfigError
from pgax.export import export, push


@pytest.fixture(scope="module")
def saved_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    run = pgax.train("ppo", "CartPole-v1", 2 * 4096, seeds=2, evals=1, progress=False)
    run.save(out)
    return run, out


def test_the_folder_loads_back_and_its_card_states_the_measured_return(saved_run, tmp_path):
    run, out = saved_run
    folder = tmp_path / "hub"
    written = export(out, folder, episodes=8, video=True)
    names = {p.name for p in folder.iterdir()}
    assert {"agent.safetensors", "config.yaml", "results.json", "eval.json", "README.md",
            "replay.mp4"} <= names
    assert (folder / "replay.mp4").stat().st_size > 1000
    report = json.loads((folder / "eval.json").read_text())
    assert report["episodes"] == 8 and written["eval"]["returns"] == report["returns"]
    # The folder is an agent: load_agent reads it and acts as the run's own agent does.
    trained, original = pgax.load_agent(folder), pgax.load_agent(out)
    observations = np.random.default_rng(0).normal(size=(16, 4)).astype(np.float32)
    np.testing.assert_array_equal(trained.act(observations), original.act(observations))
    card = (folder / "README.md").read_text()
    metadata = yaml.safe_load(card.split("---")[1])
    assert metadata["library_name"] == "pgax" and "ppo" in metadata["tags"]
    metric = metadata["model-index"][0]["results"][0]["metrics"][0]
    assert metric["type"] == "mean_reward"
    assert metric["value"] == f"{report['return_mean']:.2f} +/- {report['return_std']:.2f}"
    assert metadata["model-index"][0]["results"][0]["dataset"]["name"] == "CartPole-v1"
    # The card's learning rate is CartPole-v1's PPO preset's.
    assert "| learning_rate | 0.002 |" in card and "![replay](replay.mp4)" in card
    assert pgax.train  # the card's config is the run's, which pgax train --config reads
    from pgax.training.results import read_run_config

    assert read_run_config(folder)["config"]["num_envs"] == run.config.num_envs


def test_export_refuses_what_it_cannot_do_in_one_sentence(saved_run, tmp_path):
    _, out = saved_run
    with pytest.raises(ConfigError, match="not a finished run directory"):
        export(tmp_path / "nothing", tmp_path / "hub")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "keep.txt").write_text("mine")
    with pytest.raises(ConfigError, match="--overwrite"):
        export(out, tmp_path / "full")
    assert (tmp_path / "full" / "keep.txt").read_text() == "mine"
    (tmp_path / "file").write_text("x")
    with pytest.raises(ConfigError, match="is a file"):
        export(out, tmp_path / "file")
    with pytest.raises(ConfigError, match="USER/NAME"):
        push(tmp_path, "no-slash")


def test_push_without_a_token_says_how_to_log_in(saved_run, tmp_path, monkeypatch, capsys):
    pytest.importorskip("huggingface_hub")
    _, out = saved_run
    monkeypatch.delenv("HF_TOKEN", raising=False)
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf-home"))
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    status = main(["export", str(out), str(tmp_path / "hub"), "--no-video", "--episodes", "2",
                   "--push", "someone/ppo-cartpole"])
    assert status == 2
    assert "no Hugging Face token" in capsys.readouterr().err
    assert (tmp_path / "hub" / "README.md").is_file()  # the folder was written first


def test_wandb_offline_records_the_config_and_every_evaluation(tmp_path, monkeypatch):
    pytest.importorskip("wandb")
    from pgax.training import WandB

    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_SILENT", "true")
    logger = WandB("pgax-test", "offline-run", {"algo": "ppo", "learning_rate": 0.001},
                   tmp_path)
    run = pgax.train("ppo", "CartPole-v1", 3 * 1024, evals=3, progress=False,
                     callbacks=[logger], num_envs=4, rollout_length=32)
    files = list((tmp_path / "wandb").glob("offline-run-*/run-*.wandb"))
    assert len(files) == 1
    data = files[0].read_bytes()
    assert b"eval/return_mean" in data and b"train/policy_loss" in data
    assert b"learning_rate" in data
    assert len(run.eval_steps) == 3
