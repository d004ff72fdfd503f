"""Pieces shared by the core functions: shape checks (static, so they work under `jit`) and the
continuation that lets every recursion stop and bootstrap at a cut."""

from __future__ import annotations

import jax.numpy as jnp

from pgax.errors import ConfigError


def same_shape(**arrays) -> tuple[int, ...]:
    """Return the common shape of `arrays`, or raise ConfigError naming the first mismatch."""
    names = list(arrays)
    shape = jnp.shape(arrays[names[0]])
    for name in names[1:]:
        if jnp.shape(arrays[name]) != shape:
            raise ConfigError(
                f"{name} has shape {jnp.shape(arrays[name])} but {names[0]} has shape {shape}; "
                "time-major arrays [T, ...] passed together must have the same shape."
            )
    return shape


def time_major(name: str, array) -> int:
    """Return T for a time-major array, or raise ConfigError when it has no time axis."""
    shape = jnp.shape(array)
    if len(shape) < 1 or shape[0] < 1:
        raise ConfigError(f"{name} has shape {shape}; it must be time-major [T, ...] with T >= 1.")
    return shape[0]


def broadcast_per_step(name: str, value, shape: tuple[int, ...]):
    """Broadcast a scalar or [T, ...] parameter (such as λ) to `shape`, or raise ConfigError."""
    value = jnp.asarray(value, dtype=jnp.result_type(float))
    try:
        return jnp.broadcast_to(value, shape)
    except ValueError:
        raise ConfigError(
            f"{name} has shape {value.shape}; it must be a scalar or broadcast to {shape}."
        ) from None


def continuation(truncated, shape: tuple[int, ...]):
    """c_t = 1 − truncated_t, with c_{T−1} = 0 because the data ends there.

    Where c_t = 0 a return stops following the trajectory and bootstraps from `next_values[t]`:
    at the end of the data, and at a time-limit truncation (the next row of the rollout belongs
    to a new episode, but the truncated state is not terminal).
    """
    if truncated is None:
        cont = jnp.ones(shape)
    else:
        if jnp.shape(truncated) != shape:
            raise ConfigError(
                f"truncated has shape {jnp.shape(truncated)}; it must match rewards {shape}."
            )
        cont = 1.0 - jnp.asarray(truncated, dtype=jnp.result_type(float))
    return cont.at[-1].set(0.0)


def as_float(x):
    """`x` as a floating-point array (integers promote to the default float)."""
    return jnp.asarray(x, dtype=jnp.result_type(float, x))


def next_or_bootstrap(sequence, next_values, cont):
    """x_{t+1} where the trajectory continues (c_t > 0), else the bootstrap v(S_{t+1}).

    One shifted copy of the whole sequence, so an n-step recursion costs n vector operations.
    """
    following = jnp.concatenate([sequence[1:], sequence[-1:]], axis=0)
    return jnp.where(cont > 0, following, next_values)
