"""The package's import graph: no cycle anywhere, counting imports inside functions too."""

import ast
from pathlib import Path

import pgax

SOURCE = Path(pgax.__file__).parent


def _module_name(path: Path) -> str:
    parts = path.relative_to(SOURCE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in SOURCE.rglob("*.py")}


def _imports(path: Path, modules: dict) -> set[str]:
    """Every pgax module `path` imports, at module level or inside a function (the
    `if TYPE_CHECKING:` block excluded: it never runs)."""
    tree = ast.parse(path.read_text())
    skipped = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skipped.update(id(n) for n in ast.walk(node))
    found = set()
    package = _module_name(path) if path.name == "__init__.py" else \
        _module_name(path).rsplit(".", 1)[0]
    for node in ast.walk(tree):
        if id(node) in skipped:
            continue
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name in modules)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package.split(".")[:len(package.split(".")) - node.level + 1]
                                + ([base] if base else []))
            for alias in node.names:
                if f"{base}.{alias.name}" in modules:
                    found.add(f"{base}.{alias.name}")
                elif base in modules:
                    found.add(base)
    return found - {_module_name(path)}


def _cycle(graph: dict) -> list[str] | None:
    state, stack = {}, []

    def visit(node):
        state[node] = "open"
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == "open":
                return [*stack[stack.index(nxt):], nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        state[node] = "done"
        stack.pop()
        return None

    for node in sorted(graph):
        if node not in state:
            found = visit(node)
            if found:
                return found
    return None


def test_no_module_of_pgax_is_part_of_an_import_cycle():
    modules = _modules()
    graph = {name: _imports(path, modules) for name, path in modules.items()}
    # A package's __init__ importing its own submodules is how packages work, not a cycle.
    for name in graph:
        graph[name] = {m for m in graph[name] if not name.startswith(m + ".")}
    assert _cycle(graph) is None, " → ".join(_cycle(graph))


def test_the_cycle_finder_finds_a_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


LAYERS = [  # each may import only those listed after it (and anything outside pgax)
    ("pgax.cli", "pgax.experiments", "pgax.tuning", "pgax.export"), ("pgax.api",),
    ("pgax.training", "pgax.presets"), ("pgax.runners",), ("pgax.agents",),
]


def test_the_arrows_point_down_between_cli_api_training_runners_and_agents():
    modules = _modules()
    graph = {name: _imports(path, modules) for name, path in modules.items()}

    def layer(name):
        for index, prefixes in enumerate(LAYERS):
            if any(name == p or name.startswith(p + ".") for p in prefixes):
                return index
        return len(LAYERS)  # nets, envs, core, mdp, io, ...: below all of these

    upward = sorted((name, target) for name, targets in graph.items() for target in targets
                    if layer(target) < layer(name))
    assert not upward, upward
