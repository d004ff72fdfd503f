"""Which runner an environment id goes to, decided without importing gymnax.

Importing gymnax starts JAX's backend, and the CLI wants to choose XLA's cores before that
(pgax._xla.use_cores). `pgax.envs.REGISTRY` must list exactly PGAX_IDS, and
`gymnax_builtin_ids()` must equal gymnax's own `registered_envs` (both tested);
`pgax.api.runs_on_host` applies the same rule, and falls back on the imported registries
where this module cannot tell.
"""

from __future__ import annotations

import ast
import functools
import importlib.util
from pathlib import Path

PGAX_IDS = ("GaussianBandit", "ContextualBandit", "ShortCorridor", "ShortCorridor-observed",
            "AliasedGridworld", "AliasedGridworld-observed", "RockPaperScissors",
            "RockPaperScissors-exploiter", "RockPaperScissors-self_play", "ContinuousBandit",
            "MemoryChain")


@functools.cache
def gymnax_builtin_ids() -> tuple[str, ...] | None:
    """The literal `_BUILTIN_ENV_IDS` list of gymnax/registration.py, read from its source;
    None when gymnax is missing or its source no longer has that list."""
    spec = importlib.util.find_spec("gymnax")
    if spec is None or not spec.submodule_search_locations:
        return None
    source = Path(next(iter(spec.submodule_search_locations))) / "registration.py"
    try:
        tree = ast.parse(source.read_text())
    except (OSError, SyntaxError):
        return None
    for node in tree.body:
        targets = node.targets if isinstance(node, ast.Assign) else (
            [node.target] if isinstance(node, ast.AnnAssign) else [])
        if any(isinstance(t, ast.Name) and t.id == "_BUILTIN_ENV_IDS" for t in targets):
            try:
                return tuple(ast.literal_eval(node.value))
            except ValueError:
                return None
    return None


def runs_on_host(env: str) -> bool | None:
    """True for the host runner, False for the compiled one, None when it cannot be told here."""
    if env.startswith(("envpool:", "gymnasium:")):
        return True
    if env in PGAX_IDS:
        return False
    gymnax_ids = gymnax_builtin_ids()
    if gymnax_ids is None:
        return None
    return env not in gymnax_ids
