"""Shared test set-up: float64 where a test asks for it, and a persistent compilation cache."""

import os
from pathlib import Path

import jax
import pytest
from hypothesis import settings

import pgax.process

# Applied here, before any test module imports gymnax (which starts JAX's backend): pgax's XLA
# flags (one CPU device per core) then apply, and the tests run the multi-device paths. The
# suite's own compilation cache is set below.
pgax.process.configure(compilation_cache=False)

# A second run of the suite reuses compiled programs instead of compiling them again. Every
# program is cached, however quick (as pgax.process.configure does): compiling is about two
# thirds of the suite's time, tests build the same programs in new closures, and the two
# workers build many of the same ones; a threshold of 0.5 s took a fresh 135-test slice 247 s
# on 2 cores against 207 s with none (2026-12-25).
_CACHE = Path(os.environ.get("PGAX_TEST_JAX_CACHE", Path(__file__).parent.parent / ".jax_cache"))
jax.config.update("jax_compilation_cache_dir", str(_CACHE))
# The pgax processes tests start use it too (pgax.process.configure reads PGAX_CACHE_DIR), so
# they share the suite's programs and leave the user's ~/.cache/pgax alone; a test that needs
# a cache of its own sets one.
os.environ.setdefault("PGAX_CACHE_DIR", str(_CACHE))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)

settings.register_profile("pgax", deadline=None, max_examples=15, derandomize=True)
settings.load_profile("pgax")


def pytest_collection_modifyitems(config, items):
    """The order in which the two test workers take the tests (pyproject's addopts keep it:
    `--dist loadgroup --no-loadscope-reorder`): the long learning runs first, so that the
    workers end together on short tests; and Ray's tests last, together on one worker
    (their xdist_group), while the other finishes. Ray's actors and learner wait on one
    another, so they run several times slower beside a busy worker: 90 s alone, 450 s in
    the suite's middle (2026-12-25, 2 cores)."""
    def rank(item):
        marker = item.get_closest_marker("xdist_group")
        if marker is not None and marker.args and marker.args[0] == "ray":
            return 2
        return 0 if item.get_closest_marker("learning") is not None else 1

    items.sort(key=rank)


@pytest.fixture
def x64():
    """Run the test body with 64-bit floats (exact-MDP comparisons to 1e-5 and below)."""
    with jax.enable_x64(True):
        yield
