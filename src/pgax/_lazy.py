"""Deferred imports of heavy modules, so that a first training run starts fast.

Importing this module changes nothing. Two tools:

- `lazy_module(name)` returns a module object of pgax's own whose real import runs on the
  first attribute access (pgax uses it for distrax). It is not put in `sys.modules`, so every
  other importer of `name` gets the real module, imported as usual.
- `defer_import(name)` puts a stand-in module in `sys.modules`, so that a *third-party*
  `import name` is cheap until something touches the module; the real import runs on the
  first attribute access and the stand-in then forwards to the real module. gymnax imports
  seaborn at import time for its Pong renderer only, which costs about 0.7 s of a cold start
  (BENCHMARKS.md), and matplotlib.pyplot for bsuite Catch's;
  `pgax.process.configure(defer_seaborn=True)` is the only caller.
  (importlib.util.LazyLoader cannot do this: the import statement itself touches
  `__spec__`, which makes LazyLoader load at once.)
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
import types


class _Deferred(types.ModuleType):
    """A stand-in in `sys.modules` (see `defer_import`)."""

    def __getattr__(self, attribute):
        real = _load(self.__name__)
        return getattr(real, attribute)


class _Proxy(types.ModuleType):
    """A module object of pgax's own, outside `sys.modules` (see `lazy_module`)."""

    def __getattr__(self, attribute):
        real = _load(self.__name__)
        self.__dict__.update(real.__dict__)
        return getattr(real, attribute)


def _load(name: str):
    stand_in = sys.modules.get(name)
    if isinstance(stand_in, _Deferred):
        del sys.modules[name]
        try:
            real = importlib.import_module(name)
        except BaseException:
            sys.modules[name] = stand_in
            raise
        stand_in.__dict__.update(real.__dict__)
        return real
    return importlib.import_module(name)


def lazy_module(name: str):
    """`name`, imported on first use; the real module if it was imported already, None if it
    is not installed (using it then fails as its import would have)."""
    if name in sys.modules:
        return sys.modules[name]
    if importlib.util.find_spec(name) is None:
        return None
    return _Proxy(name)


def defer_import(name: str) -> bool:
    """Put a stand-in for `name` in `sys.modules`, imported for real on first use. False (and
    nothing changed) when `name` is imported already or is not installed."""
    if name in sys.modules or importlib.util.find_spec(name) is None:
        return False
    stand_in = _Deferred(name)
    stand_in.__spec__ = None  # the import statement then treats it as an initialised module
    sys.modules[name] = stand_in
    return True


def is_stand_in(module) -> bool:
    """Whether `module` is a stand-in of `defer_import` that has not loaded yet."""
    return isinstance(module, _Deferred) and "__file__" not in module.__dict__
