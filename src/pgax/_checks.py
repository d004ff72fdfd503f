"""The validators every config shares: one sentence naming the field, its value and what is
allowed, raised as ConfigError."""

from __future__ import annotations

import contextlib
import contextvars
import math

from pgax.errors import ConfigError


def _number(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def check_count(name: str, value) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value < 1:
        raise ConfigError(f"{name} is {value!r}; it must be an integer >= 1.")


def check_count_or_zero(name: str, value) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value < 0:
        raise ConfigError(f"{name} is {value!r}; it must be an integer >= 0.")


def check_step_size(name: str, value, allow_none: bool = False) -> None:
    """A finite number > 0 (a step size, a clip range, a norm bound), or None if allowed."""
    if value is None and allow_none:
        return
    if not _number(value) or not math.isfinite(value) or value <= 0:
        allowed = "a finite number > 0" + (" or None" if allow_none else "")
        raise ConfigError(f"{name} is {value!r}; it must be {allowed}.")


def check_discount(name: str, value) -> None:
    """A number in [0, 1] (a discount, a λ)."""
    if not _number(value) or not 0.0 <= value <= 1.0:
        raise ConfigError(f"{name} is {value!r}; it must be a number in [0, 1].")


def check_non_negative(name: str, value) -> None:
    if not _number(value) or not math.isfinite(value) or value < 0:
        raise ConfigError(f"{name} is {value!r}; it must be a finite number >= 0.")


def check_choice(name: str, value, allowed) -> None:
    if value not in allowed:
        raise ConfigError(
            f"{name} is {value!r}; it must be one of {', '.join(repr(a) for a in allowed)}.")


_DEFERRED = contextvars.ContextVar("pgax_validation_deferred", default=False)


@contextlib.contextmanager
def validation_deferred():
    """Inside, configs skip their checks: the CLI builds them while parsing (where a parser
    would report the error its own way) and checks them afterwards with `validated`."""
    token = _DEFERRED.set(True)
    try:
        yield
    finally:
        _DEFERRED.reset(token)


def validating() -> bool:
    """Whether a config's __post_init__ should check its fields now."""
    return not _DEFERRED.get()


def validated(config):
    """`config` built again with every check, nested dataclass configs first."""
    import dataclasses

    nested = {f.name: validated(getattr(config, f.name)) for f in dataclasses.fields(config)
              if dataclasses.is_dataclass(getattr(config, f.name))}
    return dataclasses.replace(config, **nested)
