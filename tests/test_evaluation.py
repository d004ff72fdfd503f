"""After training: load_agent(...).act, pgax.evaluate, and `pgax eval` with a video."""

import json
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import pgax
from pgax.errors import CheckpointError, ConfigError


@pytest.fixture(scope="module")
def saved_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    run = pgax.train("ppo", "CartPole-v1", 2 * 4096, seeds=2, evals=1, progress=False,
                     normalize_observations=True)
    run.save(out)
    return run, out


def test_act_applies_the_saved_normalisation_and_takes_the_greedy_action(saved_run):
    from pgax.core.normalization import normalize

    _, out = saved_run
    trained = pgax.load_agent(out)
    again = pgax.load_agent(out / "agent.safetensors")  # the file works as well as its folder
    agent, state = trained  # and it still unpacks as before
    assert trained.env == again.env == "CartPole-v1" and trained.runs == 2
    observations = np.asarray(jax.random.normal(jax.random.PRNGKey(0), (32, 4)))
    for seed in (0, 1):
        stats = jax.tree.map(lambda x, s=seed: x[s], state.observation_stats)
        outputs, _ = agent.policy_outputs(trained.params(seed), normalize(stats, observations))
        want = np.asarray(jnp.argmax(outputs, axis=-1))
        np.testing.assert_array_equal(trained.act(observations, run=seed), want)
        assert trained.act(observations[3], run=seed) == want[3]  # one observation
    # Without the normalisation the actions would differ somewhere: it is really applied.
    raw, _ = agent.policy_outputs(trained.params(0), jnp.asarray(observations))
    assert not np.array_equal(np.asarray(jnp.argmax(raw, axis=-1)), trained.act(observations))
    sampled = trained.act(observations, greedy=False, key=jax.random.PRNGKey(1))
    assert set(np.unique(sampled)) <= {0, 1}
    with pytest.raises(ConfigError, match="give it a key"):
        trained.act(observations, greedy=False)
    with pytest.raises(ConfigError, match="shape"):
        trained.act(np.zeros(5))
    with pytest.raises(ConfigError, match=r"runs 0\.\.1"):
        trained.act(observations, run=2)


def test_evaluation_episodes_compiled_and_on_gymnasium_count_returns_and_lengths(saved_run):
    _, out = saved_run
    compiled = pgax.evaluate(out, episodes=8, seed=3)
    host = pgax.evaluate(out, episodes=8, env="gymnasium:CartPole-v1", seed=3)
    for report in (compiled, host):
        # CartPole pays 1 per step: every episode's return is its length.
        assert report["returns"] == [float(n) for n in report["lengths"]]
        assert len(report["returns"]) == 8 and all(1 <= n <= 500 for n in report["lengths"])
        assert report["return_mean"] == pytest.approx(np.mean(report["returns"]))
        middle = np.sort(report["returns"])[2:6]
        assert report["return_iqm"] == pytest.approx(np.mean(middle))
    assert host["env"] == "gymnasium:CartPole-v1" and host["trained_on"] == "CartPole-v1"
    assert pgax.evaluate(out, episodes=8, seed=3) == compiled  # seeded: the same episodes
    with pytest.raises(ConfigError, match="same spaces"):
        pgax.evaluate(out, episodes=2, env="Acrobot-v1")


def _pgax(*args, cwd):
    command = [str(Path(sys.executable).with_name("pgax")), *args]
    return subprocess.run(command, capture_output=True, text=True, cwd=cwd)


def test_pgax_eval_writes_eval_json_and_a_gif_of_the_episodes(saved_run, tmp_path):
    pytest.importorskip("imageio")
    _, out = saved_run
    done = _pgax("eval", str(out), "--episodes", "4", "--video", str(tmp_path / "cart.gif"),
                 "--video-episodes", "1", "--out", str(tmp_path / "eval.json"), cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    report = json.loads((tmp_path / "eval.json").read_text())
    assert report["episodes"] == 4 and len(report["lengths"]) == 4
    video = report["video"]
    # One frame after the reset and one per step.
    assert video["frames"] == int(video["returns"][0]) + 1
    import imageio.v2 as imageio

    frames = imageio.mimread(tmp_path / "cart.gif")
    # (the GIF writer folds identical consecutive frames into one)
    assert video["frames"] // 2 < len(frames) <= video["frames"]
    assert frames[0].shape[-1] in (3, 4)
    # Gymnasium draws CartPole at 600 × 400 and 50 frames a second: the GIF is shrunk to
    # 300 × 200 and plays in real time.
    assert frames[0].shape[:2] == (200, 300) and video["fps"] == 50
    assert not list(tmp_path.glob(".*partial*"))  # written atomically, nothing left over


def test_a_gif_frame_is_shrunk_by_a_whole_factor_to_block_means():
    from pgax.training.evaluation import shrink_for_gif

    frame = np.zeros((481, 480, 3), np.uint8)
    frame[:2, :2] = [[[10, 0, 0], [20, 0, 0]], [[30, 0, 0], [41, 0, 0]]]
    small = shrink_for_gif(frame)
    assert small.shape == (240, 240, 3) and small.dtype == np.uint8  # the odd row dropped
    assert small[0, 0].tolist() == [25, 0, 0] and small[1:, 1:].max() == 0  # 101 / 4 rounded
    pong = np.ones((210, 160, 3), np.uint8)
    assert shrink_for_gif(pong) is pong  # narrow enough already


def test_a_mujoco_agent_is_filmed_off_screen(tmp_path):
    # MuJoCo draws through OpenGL: with no display pgax asks for EGL (MUJOCO_GL), in the
    # process that trained the agent too. InvertedPendulum-v5's untrained episodes are short.
    pytest.importorskip("mujoco")
    pytest.importorskip("imageio_ffmpeg")
    run = pgax.train("ppo", "InvertedPendulum-v5", 1024, evals=1, eval_episodes=1,
                     progress=False, num_envs=1, rollout_length=512, minibatches=4)
    run.save(tmp_path / "run")
    report = pgax.evaluate(tmp_path / "run", episodes=2, video=tmp_path / "pendulum.mp4")
    video = report["video"]
    # InvertedPendulum-v5 pays 1 per step that does not end it (0 for the one that falls):
    # frames are the reset's and one per step.
    assert video["frames"] in (int(video["returns"][0]) + 1, int(video["returns"][0]) + 2)
    import imageio.v2 as imageio

    first = imageio.get_reader(tmp_path / "pendulum.mp4").get_data(0)
    assert first.ndim == 3 and first.shape[-1] == 3 and first.std() > 0  # a real picture


@pytest.mark.learning  # not learning, but a whole game of Pong through the Nature CNN (~40 s)
def test_an_atari_agent_is_filmed_from_the_raw_screen_while_it_sees_preprocessed_frames(
        tmp_path):
    pytest.importorskip("ale_py")
    run = pgax.train("ppo", "ALE/Pong-v5", 2 * 32, evals=1, eval_episodes=1, progress=False,
                     num_envs=2, rollout_length=32, minibatches=2, epochs=1)
    run.save(tmp_path / "run")
    report = pgax.evaluate(tmp_path / "run", episodes=1, video=tmp_path / "pong.gif")
    video = report["video"]
    # A whole game: an untrained policy loses nearly every point, so the score is a whole
    # number far below zero, as in the evaluation the run itself made.
    score = video["returns"][0]
    assert float(score).is_integer() and -21 <= score <= -15, score
    assert video["frames"] > 500  # one per agent step of a game of 21 points, and the reset
    import imageio.v2 as imageio

    frames = imageio.mimread(tmp_path / "pong.gif", memtest=False)
    # Pillow merges a frame identical to the one before it into that one's duration.
    assert 0.98 * video["frames"] <= len(frames) <= video["frames"]
    assert frames[0].shape[:2] == (210, 160) and frames[0].std() > 0  # the game's own screen


@pytest.mark.parametrize("args, message", [
    (["--episodes", "0"], "--episodes is 0"),
    (["--env", "Acrobot-v1"], "Acrobot-v1 observes (6,) and takes 3 discrete actions, but the "
     "agent was trained on CartPole-v1, observing (4,) and taking 2 discrete actions; "
     "evaluate it on an environment with the same spaces."),
    (["--video", "out.avi"], ".gif or .mp4"),
    (["--seed-index", "5"], "runs 0..1"),
])
def test_bad_eval_input_exits_2_with_one_sentence(saved_run, tmp_path, args, message):
    _, out = saved_run
    done = _pgax("eval", str(out), *args, cwd=tmp_path)
    assert done.returncode == 2, done.stderr[-2000:]
    assert message in done.stderr and "Traceback" not in done.stderr


def test_a_missing_or_foreign_agent_file_is_a_checkpoint_error(tmp_path):
    with pytest.raises(CheckpointError, match="does not exist"):
        pgax.load_agent(tmp_path / "nowhere")
    done = _pgax("eval", str(tmp_path / "nowhere"), cwd=tmp_path)
    assert done.returncode == 2 and "does not exist" in done.stderr
