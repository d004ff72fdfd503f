"""A trained agent after training: acting, evaluation episodes, and videos.

    trained = pgax.load_agent("runs/ppo-CartPole-v1")     # the directory or its agent.safetensors
    action = trained.act(observation)                     # greedy, saved normalisation applied
    report = pgax.evaluate(trained, episodes=32)          # returns and lengths, mean, IQM
    pgax eval runs/ppo-CartPole-v1 --episodes 32 --video cartpole.gif

Episodes on a JAX environment run as one compiled program (all of them vmapped); on a
Gymnasium or envpool environment through the host runner. A video is rendered by Gymnasium's
environment of the same id (`render_mode="rgb_array"`): Gymnasium's own for a Gymnasium id,
and for a pgax or gymnax id (CartPole-v1, Pendulum-v1, ...) Gymnasium's twin of it, which has
the same observations and actions.
"""

from __future__ import annotations

import os
import warnings
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from pgax import env_ids
from pgax._xla import compiler_options
from pgax.errors import ConfigError
from pgax.training.compare import iqm


class _AgentAndState(NamedTuple):
    agent: object
    state: object


class TrainedAgent(_AgentAndState):
    """A saved agent and its final state stacked over runs; unpacks as `(agent, state)`.

    `description` is what the run saved with it: the algorithm, the environment, the number
    of runs, the config."""

    def __new__(cls, agent, state, description: dict):
        self = super().__new__(cls, agent, state)
        self.description = description
        self._policy = {}
        return self

    @property
    def env(self) -> str:
        return self.description["env"]

    @property
    def algo(self) -> str:
        return self.description["algo"]

    @property
    def runs(self) -> int:
        return int(self.description["runs"])

    def run_state(self, run: int = 0):
        """The AgentState of run `run` (0 ≤ run < runs)."""
        if isinstance(run, bool) or not isinstance(run, int) or not 0 <= run < self.runs:
            raise ConfigError(f"run is {run!r}; this agent has runs 0..{self.runs - 1}.")
        return jax.tree.map(lambda x: x[run], self.state)

    def params(self, run: int = 0):
        return self.run_state(run).params

    def act(self, observation, greedy: bool = True, run: int = 0, key=None) -> np.ndarray:
        """The action for `observation` (one, shaped like the environment's observations, or
        a batch of them) as the environment takes it: the observation normalised with the
        run's saved statistics where it trained with them, then the greedy action (argmax,
        or the Gaussian's mean) or, with `greedy=False`, a sample drawn with `key`; a Box
        action is clipped or squashed into the bounds as in training."""
        if self.agent.recurrent:
            raise ConfigError("act() is for feed-forward agents; a recurrent agent needs its "
                              "carry: use agent.act_step(state, carry, observations, starts, "
                              "noise) with agent.initial_carry(batch).")
        shape = tuple(self.agent.observation_shape)
        observation = np.asarray(observation, np.float32)
        single = observation.shape == shape
        if observation.shape[observation.ndim - len(shape):] != shape:
            raise ConfigError(f"observation has shape {observation.shape}; this agent takes "
                              f"{shape} or a batch [N, {', '.join(map(str, shape))}].")
        batch = observation[None] if single else observation.reshape((-1, *shape))
        if not greedy and key is None:
            raise ConfigError("act(greedy=False) samples; give it a key "
                              "(jax.random.PRNGKey(seed)).")
        policy = self._policy.get(greedy)
        if policy is None:
            policy = self._policy[greedy] = jax.jit(
                _policy(self.agent, greedy),
                compiler_options=compiler_options(self.agent.config.network))
        actions = np.asarray(policy(self.run_state(run), jnp.asarray(batch),
                                    jax.random.PRNGKey(0) if key is None else key))
        return actions[0] if single else actions.reshape((*observation.shape[:-len(shape)],
                                                          *actions.shape[1:]))


def _policy(agent, greedy: bool):
    """The agent's actions as the environment takes them (clipped or squashed Box actions)."""
    from pgax.nets.action_distributions import distribution_for

    raw, distribution = _raw_policy(agent, greedy), distribution_for(agent.action_spec)
    return lambda agent_state, observations, key: distribution.env_action(
        raw(agent_state, observations, key))


def check_same_spaces(trained: TrainedAgent, agent, name: str) -> None:
    """ConfigError unless `agent` (built for environment `name`) has the saved agent's
    observation shape and action space."""
    saved = trained.agent
    if (tuple(agent.observation_shape) != tuple(saved.observation_shape)
            or agent.action_spec != saved.action_spec):
        raise ConfigError(
            f"{name} observes {tuple(agent.observation_shape)} and takes "
            f"{agent.action_spec.describe()}, but the agent was trained on {trained.env}, "
            f"observing {tuple(saved.observation_shape)} and taking "
            f"{saved.action_spec.describe()}; evaluate it on an environment with the same "
            "spaces.")


def evaluate(trained: TrainedAgent, episodes: int = 16, env=None, greedy: bool = True,
             run: int = 0, seed: int = 0) -> dict:
    """Returns and lengths of `episodes` fresh episodes of run `run` on `env` (default: the
    environment it trained on), with their mean, standard deviation and IQM."""
    from pgax.training.setup import check_counts

    check_counts(episodes=episodes)
    env = trained.env if env is None else env
    agent_state = trained.run_state(run)
    if env_ids.parse(env).on_host:
        returns, lengths = _host_episodes(trained, agent_state, env, episodes, greedy, seed)
    else:
        returns, lengths = _compiled_episodes(trained, agent_state, env, episodes, greedy,
                                              seed)
    returns, lengths = np.asarray(returns, np.float64), np.asarray(lengths, np.int64)
    return {"algo": trained.algo, "env": env if isinstance(env, str) else trained.env,
            "trained_on": trained.env, "run": run,
            "policy": "greedy" if greedy else "stochastic", "seed": seed,
            "episodes": episodes, "returns": returns.tolist(), "lengths": lengths.tolist(),
            "return_mean": float(returns.mean()), "return_std": float(returns.std()),
            "return_iqm": float(iqm(returns)),
            "length_mean": float(lengths.mean())}


def _compiled_episodes(trained, agent_state, env, episodes, greedy, seed):
    from pgax.runners.build import make_runner

    runner, name = make_runner(env, trained.agent.config)
    check_same_spaces(trained, runner.agent, name)
    returns, lengths = jax.jit(lambda s, k: runner.evaluate(
        s, k, episodes, greedy=greedy, lengths=True),
        compiler_options=compiler_options(runner.agent.config.network))(
            agent_state, jax.random.PRNGKey(seed))
    return jax.device_get(returns), jax.device_get(lengths)


def _host_episodes(trained, agent_state, env, episodes, greedy, seed):
    from pgax.runners.build import make_host_runner

    runner = make_host_runner(env, trained.agent.config, count=episodes, seed=seed)
    try:
        check_same_spaces(trained, runner.agent, runner.envs.name)
        return runner.evaluate(agent_state, runner.envs, greedy=greedy,
                               rng=np.random.default_rng(seed), lengths=True)
    finally:
        runner.envs.close()


GIF_WIDTH = 320  # GIF frames wider than this are shrunk (MuJoCo draws 480 × 480)


def shrink_for_gif(frame: np.ndarray) -> np.ndarray:
    """`frame` shrunk by the smallest whole factor that makes it at most GIF_WIDTH wide, each
    pixel the mean of its block. A GIF stores every frame's pixels with at most LZW's
    compression, so 1000 frames of HalfCheetah at 480 × 480 made a 30 MB file."""
    factor = -(-frame.shape[1] // GIF_WIDTH)
    if factor == 1:
        return frame
    height, width = (frame.shape[0] // factor) * factor, (frame.shape[1] // factor) * factor
    blocks = frame[:height, :width].reshape(height // factor, factor, width // factor, factor,
                                             *frame.shape[2:])
    return blocks.mean(axis=(1, 3)).round().astype(frame.dtype)


def record_video(trained: TrainedAgent, path, env=None, episodes: int = 1,
                 greedy: bool = True, run: int = 0, seed: int = 0,
                 fps: float | None = None) -> dict:
    """Render `episodes` episodes of run `run` to `path` (.gif, or .mp4 with imageio's ffmpeg
    plugin) with Gymnasium's environment of the same id; returns their returns and frames.
    Played at `fps` frames per second, by default the environment's own `render_fps` (real
    time) or 30. GIF frames are shrunk to at most GIF_WIDTH pixels wide; an .mp4 keeps them
    whole and is far smaller for long episodes."""
    from pathlib import Path

    from pgax.envs.host import ActionMap, gymnasium_factory, gymnasium_id_known

    path = Path(path)
    if path.suffix.lower() not in (".gif", ".mp4"):
        raise ConfigError(f"video is {str(path)!r}; give a .gif or .mp4 file name.")
    try:
        import imageio.v2 as imageio
    except ImportError as error:
        raise ConfigError("videos need imageio; install it with pip install "
                          "'pgax[video]'.") from error
    env = trained.env if env is None else env
    if not isinstance(env, str):
        raise ConfigError("a video needs an environment id; this agent was trained on an "
                          "environment object.")
    name = env_ids.parse(env).name
    if not gymnasium_id_known(name):
        raise ConfigError(f"{name!r} has no Gymnasium environment to render it; videos are "
                          "drawn by Gymnasium's environment of the same id (classic control, "
                          "Box2D, MuJoCo, Atari).")
    from gymnasium.error import DependencyNotInstalled

    # Gymnasium draws classic control with pygame, which would otherwise look for a sound
    # card and a display that an off-screen render needs neither of.
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        # Without a display Gymnasium tries GLFW first for MuJoCo, which cannot make a
        # context there; EGL renders off-screen (MUJOCO_GL=osmesa, if set, is kept).
        os.environ.setdefault("MUJOCO_GL", "egl")
    make = gymnasium_factory(name, render_mode="rgb_array")
    agent_state = trained.run_state(run)
    frames, returns = [], []
    environment = make()
    try:
        try:
            environment.reset(seed=seed)
            environment.render()
        except DependencyNotInstalled as error:
            raise ConfigError(f"{name} cannot be drawn here ({error}); install the renderers "
                              "with pip install 'pgax[video]'.") from error
        except Exception as error:  # no OpenGL context (MuJoCo), no display: one sentence
            raise ConfigError(
                f"{name} cannot be drawn here ({type(error).__name__}: "
                f"{str(error).splitlines()[0] if str(error) else 'no detail'}); MuJoCo renders "
                "off-screen with MUJOCO_GL=egl or MUJOCO_GL=osmesa and that library "
                "installed.") from error
        action_map = ActionMap(trained.agent.action_spec, environment.action_space)
        policy = jax.jit(_raw_policy(trained.agent, greedy),
                         compiler_options=compiler_options(trained.agent.config.network))
        for episode in range(episodes):
            observation, _ = environment.reset(seed=seed + episode)
            frames.append(environment.render())
            total, done, step = 0.0, False, 0
            while not done:
                key = jax.random.fold_in(jax.random.PRNGKey(seed), episode * 100_003 + step)
                raw = np.asarray(policy(agent_state, jnp.asarray(
                    np.asarray(observation, np.float32).reshape(
                        (1, *trained.agent.observation_shape))), key))
                observation, reward, terminated, truncated, _ = environment.step(
                    action_map(raw)[0])
                frames.append(environment.render())
                total, done, step = total + float(reward), terminated or truncated, step + 1
            returns.append(total)
        fps = float(fps or environment.metadata.get("render_fps") or 30)
    finally:
        environment.close()
    if path.suffix.lower() == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError as error:
            raise ConfigError("MP4 videos need imageio's ffmpeg plugin; install it with pip "
                              "install 'pgax[video]', or give a .gif file name.") from error
    # Written beside the target and renamed over it: a video a user had is never half
    # overwritten.
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".{path.stem}.partial{path.suffix}")
    try:
        if path.suffix.lower() == ".gif":
            imageio.mimsave(temporary, [shrink_for_gif(frame) for frame in frames],
                            format="GIF", duration=1000 / fps, loop=0)
        else:
            with warnings.catch_warnings():  # ffmpeg is a subprocess: fork, then exec at once
                warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called",
                                        category=RuntimeWarning)
                # H.264 needs even sides only; imageio's default 16 would resize most frames.
                imageio.mimsave(temporary, frames, format="FFMPEG", fps=fps,
                                macro_block_size=2)
        os.replace(temporary, path)
    finally:
        temporary.unlink(missing_ok=True)
    return {"video": str(path), "episodes": episodes, "returns": returns,
            "frames": len(frames), "fps": fps}


def _raw_policy(agent, greedy: bool):
    """The agent's own actions (before any mapping into the environment's space)."""
    from pgax.core.normalization import normalize
    from pgax.nets.action_distributions import distribution_for

    distribution = distribution_for(agent.action_spec)

    def act(agent_state, observations, key):
        if agent.config.normalize_observations:
            observations = normalize(agent_state.observation_stats, observations)
        outputs, values = agent.policy_outputs(agent_state.params, observations)
        if greedy:
            return distribution.greedy(outputs)
        return agent.sample_actions(outputs, values,
                                    agent.action_noise(key, (observations.shape[0],)))[0]

    return act
