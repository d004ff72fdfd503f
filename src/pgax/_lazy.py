"""Deferred imports of heavy modules, so `import pgax` and a first training run start fast.

`lazy_module("seaborn")` puts a stand-in module in `sys.modules`; the real import runs on the
first attribute access and the stand-in then forwards to the real module. gymnax imports
seaborn at import time for its Pong renderer only, which costs about 0.7 s of every start.
(importlib.util.LazyLoader cannot do this: the import statement itself touches `__spec__`,
which makes LazyLoader load at once.)
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
import types


class _Deferred(types.ModuleType):
    def __getattr__(self, attribute):
        real = _load(self.__name__)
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
    """`name`, imported on first use; the real module if it was imported already."""
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.find_spec(name)
    if spec is None:
        return None  # absent: an import of it fails later exactly as it would have
    stand_in = _Deferred(name)
    stand_in.__spec__ = None  # the import statement then treats it as an initialised module
    sys.modules[name] = stand_in
    return stand_in


# gymnax imports seaborn at import time for its Pong renderer only.
lazy_module("seaborn")
