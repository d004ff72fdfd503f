"""Any JAX-native environment by name, and what an agent must know of its spaces.

`make(name)` finds pgax's own environments first, then gymnax's registry (CartPole-v1,
Acrobot-v1, Pendulum-v1, MountainCarContinuous-v0, the MinAtar games, bsuite, ...).
"""

from __future__ import annotations

import numpy as np
from gymnax.environments import spaces

from pgax.errors import ConfigError
from pgax.spaces import ActionSpec


def gymnax_ids() -> list[str]:
    import gymnax

    return list(gymnax.registered_envs)


def make_gymnax(name: str, **kwargs):
    import gymnax

    return gymnax.make(name, **kwargs)


def box_action_spec(space) -> ActionSpec:
    """ActionSpec of a Box (gymnax's or Gymnasium's): its elements flattened, with bounds."""
    shape = tuple(space.shape) or (1,)
    low = np.broadcast_to(np.asarray(space.low, np.float32), shape).ravel()
    high = np.broadcast_to(np.asarray(space.high, np.float32), shape).ravel()
    return ActionSpec("continuous", action_dim=int(np.prod(shape)),
                      low=tuple(float(x) for x in low), high=tuple(float(x) for x in high))


def action_spec(env, params) -> ActionSpec:
    """ActionSpec of a gymnax action space: Discrete(n) or a Box of continuous actions."""
    space = env.action_space(params)
    if isinstance(space, spaces.Discrete):
        return ActionSpec("discrete", num_actions=int(space.n))
    if isinstance(space, spaces.Box):
        return box_action_spec(space)
    raise ConfigError(
        f"{env.name} has a {type(space).__name__} action space; pgax's agents handle Discrete "
        "and Box action spaces.")


def observation_shape(env, params) -> tuple[int, ...]:
    space = env.observation_space(params)
    shape = getattr(space, "shape", None)
    if shape is None:
        raise ConfigError(
            f"{env.name} has a {type(space).__name__} observation space; pgax's agents need an "
            "array observation (a Box or Discrete space).")
    return tuple(int(s) for s in shape) or (1,)
