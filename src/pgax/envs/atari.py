"""Atari 2600 games (ale-py) with the standard DQN/PPO preprocessing (Mnih et al. 2015, Nature
518; Machado et al. 2018, JAIR 61), as Gymnasium wrappers:

1. up to 30 no-op actions after a reset, a random number of them;
2. each action repeated for 4 frames, the last two max-pooled;
3. frames turned grey and resized to 84 × 84 (uint8);
4. episodic life: losing a life ends the learner's episode (terminated), but the game goes on;
   `info["game_over"]` says which, and the whole game's unclipped return is reported by
   Gymnasium's RecordEpisodeStatistics under everything else (`info["episode"]`);
5. FIRE pressed after a reset in games that wait for it;
6. rewards clipped to their sign, {−1, 0, +1};
7. the last 4 frames stacked along the channels: observations [84, 84, 4] uint8, which the
   Nature CNN torso reads as an image.

`ALE/...-v5` ids keep their sticky actions (repeat probability 0.25, as Machado et al.
recommend); `...NoFrameskip-v4` ids have none (the setting of the published PPO/DQN scores).
"""

from __future__ import annotations

import numpy as np

FRAME_STACK = 4
SCREEN = 84


def _wrapper_base():
    import gymnasium as gym

    return gym.Wrapper


class EpisodicLife(_wrapper_base()):
    """A lost life ends the learner's episode; a reset then continues the same game."""

    def __init__(self, env):
        super().__init__(env)
        self.lives = 0
        self.game_over = True

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.game_over = bool(terminated or truncated)
        lives = self.env.unwrapped.ale.lives()
        if 0 < lives < self.lives and not self.game_over:
            terminated = True
            info["game_over"] = False
        self.lives = lives
        return obs, reward, terminated, truncated, info

    def reset(self, **kwargs):
        if self.game_over:
            obs, info = self.env.reset(**kwargs)
        else:  # the game goes on: one no-op step into the next life
            obs, _, terminated, truncated, info = self.env.step(0)
            if terminated or truncated:
                obs, info = self.env.reset(**kwargs)
        self.lives = self.env.unwrapped.ale.lives()
        self.game_over = False
        return obs, info


class FireReset(_wrapper_base()):
    """Press FIRE (then RIGHT) after a reset, for games that wait for it to start."""

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        for action in (1, 2):
            obs, _, terminated, truncated, info = self.env.step(action)
            if terminated or truncated:
                obs, info = self.env.reset(**kwargs)
        return obs, info


class ClipReward(_wrapper_base()):
    """r ↦ sign(r): every game's rewards on one scale (Mnih et al. 2015)."""

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, float(np.sign(reward)), terminated, truncated, info


class FrameStack(_wrapper_base()):
    """The last `count` frames [H, W] as one observation [H, W, count] (oldest first)."""

    def __init__(self, env, count: int = FRAME_STACK):
        import gymnasium as gym

        super().__init__(env)
        height, width = env.observation_space.shape[:2]
        self.frames = np.zeros((height, width, count), np.uint8)
        self.observation_space = gym.spaces.Box(0, 255, self.frames.shape, np.uint8)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.frames[:] = obs[..., None]
        return self.frames.copy(), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.frames[..., :-1] = self.frames[..., 1:]
        self.frames[..., -1] = obs
        return self.frames.copy(), reward, terminated, truncated, info


def make_atari(name: str, render_mode: str | None = None):
    """One preprocessed Atari environment (see the module docstring); `render_mode` as
    Gymnasium takes it (render() then draws the full-colour screen)."""
    import gymnasium as gym
    from gymnasium.wrappers import AtariPreprocessing, RecordEpisodeStatistics

    kwargs = {"frameskip": 1} if name.startswith("ALE/") else {}
    if render_mode is not None:
        kwargs["render_mode"] = render_mode
    env = RecordEpisodeStatistics(gym.make(name, **kwargs))
    env = AtariPreprocessing(env, noop_max=30, frame_skip=4, screen_size=SCREEN,
                             terminal_on_life_loss=False, grayscale_obs=True)
    env = EpisodicLife(env)
    if "FIRE" in env.unwrapped.get_action_meanings():
        env = FireReset(env)
    return FrameStack(ClipReward(env))
