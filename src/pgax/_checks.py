"""The validators every config shares: one sentence naming the field, its value and what is
allowed, raised as ConfigError."""

from __future__ import annotations

import contextlib
import contextvars
import functools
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


@functools.cache
def _flag_fields(config_class) -> tuple[str, ...]:
    import typing

    hints = typing.get_type_hints(config_class)
    return tuple(name for name, hint in hints.items() if hint is bool)


def check_flags(config) -> None:
    """Every field of the dataclass `config` annotated `bool` holds True or False (1 or
    "no" would otherwise pass as a truth value)."""
    for name in _flag_fields(type(config)):
        value = getattr(config, name)
        if not isinstance(value, bool):
            raise ConfigError(f"{name} is {value!r}; it must be True or False.")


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


def available_memory_bytes() -> int | None:
    """Memory this process can still take: the kernel's MemAvailable, capped by a cgroup's
    limit where one is set; None where neither can be read (then no size is refused)."""
    import os

    known = []
    try:
        with open("/proc/meminfo") as meminfo:
            for line in meminfo:
                if line.startswith("MemAvailable:"):
                    known.append(int(line.split()[1]) * 1024)
    except (OSError, ValueError):
        try:
            known.append(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
        except (OSError, ValueError, AttributeError):
            pass
    try:
        with open("/sys/fs/cgroup/memory.max") as limit, \
                open("/sys/fs/cgroup/memory.current") as used:
            known.append(int(limit.read()) - int(used.read()))
    except (OSError, ValueError):  # no cgroup v2 limit ("max" is not an integer)
        pass
    return min(known) if known else None


def _size(count: float) -> str:
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if count >= scale:
            return f"{count / scale:.3g} {unit}"
    return f"{count / 1e3:.3g} kB"


def check_fits_in_memory(needed_bytes: float, what: str, advice: str) -> None:
    """ConfigError when `needed_bytes` (a lower bound of what the work will hold at once)
    exceed the memory available, before any of it is computed: `what` says what needs it
    ("runs is 100000000: gradient-bandit keeps 54 kB per run"), `advice` what to lower (or a
    function of the bytes available that says it)."""
    available = available_memory_bytes()
    if available is not None and needed_bytes > available:
        advice = advice(available) if callable(advice) else advice
        raise ConfigError(f"{what}, {_size(needed_bytes)} in all, and this machine has "
                          f"{_size(available)} available; {advice}.")


def import_named(spec: str, unloadable: str, not_callable: str):
    """The callable that `spec` ('module:attribute') names. `unloadable` and `not_callable`
    are the ConfigError sentences when it cannot be imported or is not callable; they may use
    {spec}, {error} and {kind} (the attribute's type name)."""
    import importlib

    module_name, _, attribute = spec.partition(":")
    try:
        found = getattr(importlib.import_module(module_name), attribute)
    except (ImportError, AttributeError) as error:
        raise ConfigError(unloadable.format(spec=repr(spec), error=error)) from None
    if not callable(found):
        raise ConfigError(not_callable.format(spec=repr(spec), kind=type(found).__name__))
    return found
