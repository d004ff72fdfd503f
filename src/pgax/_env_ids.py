"""Compatibility alias of `pgax.env_ids` for code that still imports `pgax._env_ids`."""

from __future__ import annotations

from pgax.env_ids import GYMNAX_IDS, PGAX_IDS, EnvId, parse

__all__ = ["GYMNAX_IDS", "PGAX_IDS", "EnvId", "gymnax_builtin_ids", "parse", "runs_on_host"]


def gymnax_builtin_ids() -> tuple[str, ...]:
    return GYMNAX_IDS


def runs_on_host(env) -> bool:
    """`parse(env).on_host`: True for the host runner, False for the compiled one."""
    return parse(env).on_host
