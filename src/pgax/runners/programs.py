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

Beside the programs, each run's starting point (its initial state and evaluation keys, for
one seed and set of swept values) is kept as plain arrays with its pytree structure in JSON
(`save_arrays`), so a fresh process repeating a run neither loads nor runs the
initialisation program, nor traces it to learn the state's structure.
"""

from __future__ import annotations

import collections
import contextlib
import functools
import hashlib
import json
import math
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


def path_of(key, name: str, suffix: str = ".jaxexport") -> Path | None:
    folder = directory()
    if key is None or folder is None:
        return None
    digest = hashlib.sha256(repr(key).encode()).hexdigest()[:32]
    return folder / f"{digest}-{name}{suffix}"


def _write_framed(path: Path, magic: bytes, header: bytes, payload: bytes) -> None:
    """magic, the header's length, the header and the payload, written beside `path` and
    renamed over it, so a reader never sees half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(f".{path.name}.{os.getpid()}.partial")
    partial.write_bytes(magic + struct.pack("<Q", len(header)) + header + payload)
    os.replace(partial, path)


def _read_framed(path: Path, magic: bytes) -> tuple[dict, bytes]:
    """(JSON header, payload) of a file `_write_framed` wrote; ValueError for another file."""
    data = path.read_bytes()
    if not data.startswith(magic):
        raise ValueError(f"{path} does not start with {magic!r}")
    offset = len(magic) + 8
    (length,) = struct.unpack("<Q", data[len(magic):offset])
    return json.loads(data[offset:offset + length]), data[offset + length:]


def save(key, name: str, exported, header: dict) -> None:
    """Write `exported` (a jax.export.Exported) and a JSON `header` atomically; a cache that
    cannot be written (read-only, full) is skipped, since it only saves time."""
    path = path_of(key, name)
    if path is None:
        return
    try:
        blob = bytes(exported.serialize())
        text = json.dumps(header).encode()
        _write_framed(path, MAGIC, text, blob)
    except (OSError, ValueError, TypeError, ImportError):  # ImportError: no flatbuffers
        return


def load(key, name: str):
    """(Exported, header) saved under `key` and `name`, or None if absent or unreadable."""
    path = path_of(key, name)
    if path is None or not path.is_file():
        return None
    try:
        from jax import export

        header, payload = _read_framed(path, MAGIC)
        return export.deserialize(bytearray(payload)), header
    except Exception:  # any damage means: trace again, and overwrite the file
        return None


# ---- arrays on disk: a run's starting point ---------------------------------------------------

TREE_MAGIC = b"pgax-arrays-1\n"
MAX_TREE_BYTES = 4 << 20  # bigger starting points (many seeds, wide networks) are recomputed


def _encode_aux(value):
    """A pytree node's auxiliary data as JSON (tuples tagged, since JSON has only lists), or
    Undescribable for anything but plain values."""
    if value is None or isinstance(value, bool | int | float | str):
        return value
    if isinstance(value, tuple):
        return {"tuple": [_encode_aux(v) for v in value]}
    if isinstance(value, list):
        return [_encode_aux(v) for v in value]
    raise Undescribable(repr(value))


def _decode_aux(value):
    if isinstance(value, dict):
        return tuple(_decode_aux(v) for v in value["tuple"])
    if isinstance(value, list):
        return [_decode_aux(v) for v in value]
    return value


def structure_to_json(treedef):
    """A pytree structure as JSON: each node its class (module and qualified name), its
    auxiliary data and its children; a leaf None. jax's own `serialize_using_proto` refuses
    user-defined nodes (NamedTuples, dataclasses), and pickle is not used."""
    node = treedef.node_data()
    if node is None:
        return None
    kind, aux = node
    if "<locals>" in kind.__qualname__:
        raise Undescribable(f"{kind.__qualname__} is defined inside a function")
    return {"class": [kind.__module__, kind.__qualname__], "aux": _encode_aux(aux),
            "children": [structure_to_json(child) for child in treedef.children()]}


def structure_from_json(data):
    """The structure `structure_to_json` wrote. Classes are looked up among the modules
    already imported, never imported from the file, so reading one runs no code it names."""
    from jax.tree_util import PyTreeDef, default_registry

    if data is None:
        return PyTreeDef.from_node_data_and_children(default_registry, None, [])
    module_name, qualname = data["class"]
    kind = sys.modules.get(module_name)
    if kind is None:
        raise ValueError(f"module {module_name} is not imported")
    if (module_name, qualname) == ("builtins", "NoneType"):  # None: a node with no leaves
        kind = type(None)
    else:
        for part in qualname.split("."):
            kind = getattr(kind, part)
    if not isinstance(kind, type):
        raise ValueError(f"{module_name}.{qualname} is not a class")
    children = [structure_from_json(child) for child in data["children"]]
    return PyTreeDef.from_node_data_and_children(
        default_registry, (kind, _decode_aux(data["aux"])), children)


def save_arrays(key, name: str, tree) -> None:
    """Write the arrays of `tree` with its structure, atomically, for `load_arrays`. Skipped
    for trees that cannot be described (a class defined in a function, an array that is not
    plain numbers) or over MAX_TREE_BYTES, and where the cache cannot be written."""
    import jax

    path = path_of(key, name, ".arrays")
    if path is None:
        return
    try:
        leaves, treedef = jax.tree.flatten(tree)
        arrays = [np.asarray(leaf) for leaf in leaves]
        if sum(a.nbytes for a in arrays) > MAX_TREE_BYTES or any(
                a.dtype.kind not in "biuf" for a in arrays):
            return
        payload = b"".join(np.ascontiguousarray(a).tobytes() for a in arrays)
        header = json.dumps({"structure": structure_to_json(treedef),
                             "arrays": [[a.dtype.str, list(a.shape)] for a in arrays],
                             "sha256": hashlib.sha256(payload).hexdigest()}).encode()
        _write_framed(path, TREE_MAGIC, header, payload)
    except (OSError, ValueError, TypeError, Undescribable):
        return


def load_arrays(key, name: str):
    """The tree `save_arrays` wrote under `key` and `name` (NumPy leaves), or None if absent,
    damaged (its arrays' SHA-256 differs), unreadable or of classes this process does not
    have."""
    path = path_of(key, name, ".arrays")
    if path is None or not path.is_file():
        return None
    try:
        header, payload = _read_framed(path, TREE_MAGIC)
        if hashlib.sha256(payload).hexdigest() != header["sha256"]:
            return None  # damaged: a starting point must be exactly the one computed
        leaves, offset = [], 0
        for dtype, shape in header["arrays"]:
            array = np.frombuffer(payload, np.dtype(dtype), math.prod(shape), offset)
            offset += array.nbytes
            # A copy of its own, aligned and writable: the state is donated to the chunk,
            # and XLA must never write into the bytes read from the file.
            leaves.append(array.reshape(shape).copy())
        if offset != len(payload):
            return None
        return structure_from_json(header["structure"]).unflatten(leaves)
    except Exception:  # any damage means: compute it again, and overwrite the file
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


def uses_lapack(exported) -> bool:
    """Whether the exported program calls LAPACK (a QR, a Cholesky: custom calls whose
    targets jaxlib names lapack_*)."""
    return "lapack_" in exported.mlir_module()


_lowering_lock = threading.Lock()


@contextlib.contextmanager
def _lapack_left_alone(needs_lapack: bool):
    """While lowering a call of an exported program, jax initialises LAPACK for the CPU
    whatever the program calls, and that imports SciPy's linalg: about 0.17 s of a fresh
    process, for a training chunk that calls no LAPACK routine. For such a program the
    initialisation is skipped; a program that does call LAPACK (the orthogonal
    initialiser's QR), or a jax without this hook, initialises it as before. Lowerings of
    exported programs take one lock, so no other thread lowers one meanwhile."""
    try:
        from jax._src.export import _export
    except ImportError:  # pragma: no cover - jax's layout changed: initialise as before
        _export = None
    original = getattr(_export, "_ensure_backends_initialized", None)
    with _lowering_lock:
        if needs_lapack or original is None:
            yield
            return
        _export._ensure_backends_initialized = lambda platforms: None
        try:
            yield
        finally:
            _export._ensure_backends_initialized = original


def compile_exported(exported, args: tuple, out_tree, donate_first: bool = False,
                     needs_lapack: bool = True) -> FlatProgram:
    """`exported` compiled for arguments like `args` (XLA's compilation cache answers when
    the same program was compiled before, in any process). `needs_lapack=False` says the
    program calls no LAPACK routine (`uses_lapack`), so it need not be initialised."""
    import jax

    donated = tuple(range(len(jax.tree.leaves(args[0])))) if donate_first else ()
    with _lapack_left_alone(needs_lapack):
        lowered = jax.jit(exported.call, donate_argnums=donated).lower(*jax.tree.leaves(args))
    # Outside the lock: XLA compiles without the GIL, so another thread may compile meanwhile.
    return FlatProgram(lowered.compile(), out_tree)
