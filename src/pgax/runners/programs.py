"""Compiled programs kept for the life of the process, so that a second run of the same
configuration starts training at once.

`jax.jit` caches compiled programs by the identity of the function it wraps. The compiled
runner builds its functions afresh for every run (they close over the agent, the environment
and the schedule), so without this cache a second `pgax.train` with the same configuration
traced and lowered the whole program again: about a second for CartPole PPO, spent before its
first step, in every sweep, tuning trial and notebook cell. Here the compiled executables are
stored under a key made of everything the program depends on: the agent (its config, action
space and observation shape), the environment's class (with its module's source and the plain
values its classes hold), attributes and parameters, the schedule, the evaluation settings,
the lanes and devices, the swept names, JAX's precision, pgax's source and the versions of the
libraries traced into it. Two runs
with equal keys trace to the same program, so the second one reuses the first one's
executables. Anything that cannot be described by value (a lambda, an open file) makes the key
None (so does a class defined inside a function, which may close over its variables), and
that run compiles for itself, as before.

A fresh process starts with an empty cache, so the programs are also kept on disk beside JAX's
persistent compilation cache (`pgax.process.enable_compilation_cache`), as `jax.export`
serialisations (StableHLO in a flatbuffer; no pickle) under the SHA-256 of the key. A fresh
process with the same configuration deserialises them instead of tracing, and XLA's compiled
executable comes from the compilation cache, so neither tracing nor compiling is repeated.
A file that cannot be read back (corrupt, or from another jax) is ignored and replaced.
"""

from __future__ import annotations

import collections
import functools
import hashlib
import json
import os
import struct
import sys
import threading
import types
from pathlib import Path

import numpy as np

MAX_PROGRAMS = 16  # executables of the most recent configurations; older ones are dropped
_programs: collections.OrderedDict = collections.OrderedDict()
_lock = threading.Lock()


class Undescribable(Exception):
    """An object whose value cannot be written into a cache key."""


def describe(value, depth: int = 0):
    """A hashable description of `value` by value: equal descriptions mean equal objects for
    the purpose of building a program. Raises Undescribable for callables and other objects
    whose behaviour their attributes do not pin down."""
    if depth > 8:
        raise Undescribable("too deep")
    if value is None or isinstance(value, bool | int | float | str | bytes):
        return (type(value).__name__, value)
    if isinstance(value, tuple | list):
        return (type(value).__name__, tuple(describe(v, depth + 1) for v in value))
    if isinstance(value, dict):
        return ("dict", tuple(sorted((str(k), describe(v, depth + 1))
                                     for k, v in value.items())))
    if isinstance(value, np.ndarray | np.generic) or _is_jax_array(value):
        array = np.asarray(value)
        return ("array", array.dtype.str, array.shape, array.tobytes())
    if isinstance(value, type):
        return ("type", *_describe_class(value, depth))
    if isinstance(value, types.FunctionType | types.MethodType | types.BuiltinFunctionType
                  | functools.partial):
        raise Undescribable(repr(value))  # its behaviour is its code and closure
    fields = getattr(value, "__dict__", None)
    if fields is None:
        slots = getattr(type(value), "__slots__", None)
        if slots is None:
            raise Undescribable(repr(value))
        fields = {name: getattr(value, name) for name in slots if hasattr(value, name)}
    return (*_describe_class(type(value), depth),
            tuple(sorted((name, describe(v, depth + 1)) for name, v in fields.items())))


def _describe_class(kind: type, depth: int) -> tuple:
    """A class by its module, name and the source of its module, with the plain values its
    classes hold (a class attribute changed at run time changes the key). A class defined
    inside a function can close over that function's variables, which no name or source
    shows, so it has no description."""
    if "<locals>" in kind.__qualname__:
        raise Undescribable(f"{kind.__qualname__} is defined inside a function")
    values = []
    for base in kind.__mro__:
        if base.__module__ == "builtins":
            continue
        for name, attribute in vars(base).items():
            if not name.startswith("__") and (attribute is None or isinstance(
                    attribute, bool | int | float | str | tuple)):
                values.append((base.__qualname__, name, describe(attribute, depth + 1)))
    return (kind.__module__, kind.__qualname__, _module_digest(kind.__module__), tuple(values))


@functools.cache
def _module_digest(name: str) -> str | None:
    """The SHA-256 of a module's source file: an environment class edited in place makes
    another program, so it must make another key."""
    module = sys.modules.get(name)
    path = getattr(module, "__file__", None)
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16] if path else None
    except OSError:
        return None


@functools.cache
def _code_digest() -> tuple:
    """pgax's own source (every module, since any of them may be traced into a program) and
    the versions of the libraries whose code is: a program saved by other code is not used."""
    from importlib import metadata

    digest = hashlib.sha256()
    package = Path(__file__).resolve().parents[1]
    for path in sorted(package.rglob("*.py")):  # relative names: two clones of one commit agree
        digest.update(path.relative_to(package).as_posix().encode() + b"\0" + path.read_bytes())
    versions = []
    for name in ("jax", "jaxlib", "flax", "optax", "gymnax", "numpy"):
        try:
            versions.append((name, metadata.version(name)))
        except metadata.PackageNotFoundError:
            versions.append((name, None))
    return digest.hexdigest()[:32], tuple(versions)


def _is_jax_array(value) -> bool:
    try:
        import jax

        return isinstance(value, jax.Array)
    except ImportError:  # pragma: no cover - jax is a dependency
        return False


def program_key(*parts):
    """The key of a program built from `parts`, or None if one of them cannot be described
    or PGAX_PROGRAM_CACHE=0 switches the cache off (every run then traces and compiles for
    itself, with JAX's compilation cache only)."""
    import jax

    if os.environ.get("PGAX_PROGRAM_CACHE", "").strip() == "0":
        return None
    try:
        return (describe(parts), bool(jax.config.jax_enable_x64), _code_digest())
    except Undescribable:
        return None


def lookup(key):
    """The program under `key`, or None."""
    if key is None:
        return None
    with _lock:
        program = _programs.get(key)
        if program is not None:
            _programs.move_to_end(key)
        return program


def store(key, program) -> None:
    """Keep `program` under `key` (None: not kept), dropping the least recently used beyond
    MAX_PROGRAMS."""
    if key is None:
        return
    with _lock:
        _programs[key] = program
        while len(_programs) > MAX_PROGRAMS:
            _programs.popitem(last=False)


def clear() -> None:
    """Forget every stored program (tests; freeing memory)."""
    with _lock:
        _programs.clear()


# ---- on disk ----------------------------------------------------------------------------------

MAGIC = b"pgax-program-1\n"


def directory() -> Path | None:
    """Where exported programs live: `pgax-programs/` in JAX's compilation cache directory, or
    None when that cache is off (then nothing is written)."""
    import jax

    base = jax.config.jax_compilation_cache_dir
    return Path(base) / "pgax-programs" if base else None


def path_of(key, name: str) -> Path | None:
    folder = directory()
    if key is None or folder is None:
        return None
    digest = hashlib.sha256(repr(key).encode()).hexdigest()[:32]
    return folder / f"{digest}-{name}.jaxexport"


def save(key, name: str, exported, header: dict) -> None:
    """Write `exported` (a jax.export.Exported) and a JSON `header` atomically; a cache that
    cannot be written (read-only, full) is skipped, since it only saves time."""
    path = path_of(key, name)
    if path is None:
        return
    try:
        blob = bytes(exported.serialize())
        text = json.dumps(header).encode()
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = path.with_name(f".{path.name}.{os.getpid()}.partial")
        partial.write_bytes(MAGIC + struct.pack("<Q", len(text)) + text + blob)
        os.replace(partial, path)
    except (OSError, ValueError, TypeError, ImportError):  # ImportError: no flatbuffers
        return


def load(key, name: str):
    """(Exported, header) saved under `key` and `name`, or None if absent or unreadable."""
    path = path_of(key, name)
    if path is None or not path.is_file():
        return None
    try:
        from jax import export

        data = path.read_bytes()
        if not data.startswith(MAGIC):
            return None
        offset = len(MAGIC) + 8
        (length,) = struct.unpack("<Q", data[len(MAGIC):offset])
        header = json.loads(data[offset:offset + length])
        return export.deserialize(bytearray(data[offset + length:])), header
    except Exception:  # any damage means: trace again, and overwrite the file
        return None


# ---- programs over flat leaves ----------------------------------------------------------------

class FlatProgram:
    """A compiled program over the leaves of its arguments, called with and returning pytrees:
    jax.export serialises arrays and the containers it knows, not pgax's or optax's NamedTuples,
    so the exported function takes and returns flat lists and this puts the trees back."""

    def __init__(self, compiled, out_tree):
        self.compiled, self.out_tree = compiled, out_tree

    def __call__(self, *args):
        import jax

        return jax.tree.unflatten(self.out_tree, self.compiled(*jax.tree.leaves(args)))


def export_flat(fn, args: tuple, sharding=None, donate_first: bool = False):
    """(Exported, out_tree): `fn(*args)` traced once and exported as a function of the leaves
    of `args`, returning the leaves of its result. With `donate_first`, the leaves of args[0]
    are donated (the runner state a chunk replaces)."""
    import jax
    from jax import export

    leaves, in_tree = jax.tree.flatten(args)
    out_trees = []

    def flat(*leaves):
        out = fn(*jax.tree.unflatten(in_tree, leaves))
        out_leaves, out_tree = jax.tree.flatten(out)
        out_trees.append(out_tree)
        return out_leaves

    donated = tuple(range(len(jax.tree.leaves(args[0])))) if donate_first else ()
    placed = {} if sharding is None else dict(in_shardings=(sharding,) * len(leaves),
                                              out_shardings=sharding)
    exported = export.export(jax.jit(flat, donate_argnums=donated, **placed))(*leaves)
    return exported, out_trees[0]


def compile_exported(exported, args: tuple, out_tree, donate_first: bool = False) -> FlatProgram:
    """`exported` compiled for arguments like `args` (XLA's compilation cache answers when
    the same program was compiled before, in any process)."""
    import jax

    donated = tuple(range(len(jax.tree.leaves(args[0])))) if donate_first else ()
    compiled = jax.jit(exported.call, donate_argnums=donated).lower(
        *jax.tree.leaves(args)).compile()
    return FlatProgram(compiled, out_tree)
