"""Process-wide settings for pgax's workloads, applied only when a program asks for them.

`import pgax` changes nothing outside pgax: not `os.environ`, not `sys.modules` beyond the
modules it imports, not JAX's configuration, the CPU affinity or JAX's backend, nor
matplotlib's backend. A program that wants pgax's tuned start-up calls, first thing:

    import pgax
    pgax.process.configure()          # or pgax.configure_process(cores=1)

`pgax train` does so when it starts.
"""

from __future__ import annotations

import os
import sys
import warnings
from pathlib import Path

from pgax.errors import ConfigError

__all__ = ["configure", "enable_compilation_cache"]

_CACHE_READY = False
_APPLIED = False  # configure has set XLA's flags or cores in this process
_WARNED = False


def configure(cores: int | None = None, xla_flags: bool = True,
              compilation_cache: bool | str | os.PathLike = True,
              defer_seaborn: bool = True) -> dict:
    """Apply pgax's process-wide settings; returns what it applied.

    Call it before anything starts JAX's backend (importing gymnax does, and so does any JAX
    computation): XLA reads its flags, and sizes its thread pool by the cores the process may
    use, only when the backend starts. When the backend is running already, the flag and core
    part is skipped with a warning (once per process); the rest still applies.

    - `xla_flags=True` adds pgax's flags to XLA_FLAGS (flags already there win;
      PGAX_XLA_FLAGS replaces pgax's, and PGAX_XLA_FLAGS="" keeps XLA's own):
      `--xla_backend_optimization_level=1`, LLVM's cheaper pipeline, with which compiling
      PPO's training chunk takes ~35 % less time and the program runs as fast (compiling is
      most of a short run's wall clock); and `--xla_force_host_platform_device_count=N`, one
      CPU device per usable core (or per core of `cores`), over which `pgax.train` spreads
      vmapped seeds: 8 CartPole PPO seeds ran 1.8× faster on 2 cores; on a CPU with AVX-512,
      `--xla_cpu_prefer_vector_width=512` as well (512-bit vectors in XLA's own loops: PPO
      and A2C on CartPole 1.5–4 % faster, pgax._xla).
    - `cores=N` starts JAX's backend now with the process allowed on N cores, then gives every
      thread its cores back (environments and worker processes keep them all). One core is
      faster for an MLP agent that runs one program at a time, because XLA then runs a
      program's small kernels one after another instead of handing them between threads:
      one compiled PPO seed 163k → 199k steps/s, and a host-runner PPO update on HalfCheetah
      27 ms instead of 35–38 ms; several vmapped seeds, and CNN torsos, want every core
      (8 CartPole PPO seeds: 370k steps/s on all cores, 210k on one). None leaves the
      backend unstarted, to start on every core at first use. PGAX_XLA_CORES=N in the
      environment wins over `cores`.
    - `compilation_cache=True` points JAX's persistent compilation cache at PGAX_CACHE_DIR
      (default ~/.cache/pgax/xla; an empty PGAX_CACHE_DIR switches it off), unless JAX's
      `jax_compilation_cache_dir` is set already, and caches every program however quick
      its compilation: a second run of a configuration skips compiling. A path uses that
      directory instead.
    - `defer_seaborn=True` puts stand-ins for `seaborn` and `matplotlib.pyplot` in
      `sys.modules` that import the real modules on first use: gymnax imports seaborn for
      its Pong renderer and pyplot for bsuite Catch's, which are ~0.7 s and ~0.3 s of a cold
      start (pgax draws its figures without pyplot).

    Returns {"xla_flags": XLA_FLAGS as set (None: not applied), "cores": the cores the
    backend was started on (None: not started here), "cores_from": "cores" or
    "PGAX_XLA_CORES" (which chose them; None), "compilation_cache": the cache
    directory (None: off or not applied), "seaborn_deferred": whether seaborn is now a
    stand-in, "skipped": what was asked for and not applied, and why}.
    """
    global _APPLIED, _WARNED
    from pgax import _lazy, _xla

    if cores is not None and (isinstance(cores, bool) or not isinstance(cores, int)
                              or cores < 1):
        raise ConfigError(f"cores is {cores!r}; it must be None or an integer >= 1.")
    applied: dict = {"xla_flags": None, "cores": None, "cores_from": None,
                     "compilation_cache": None, "seaborn_deferred": False, "skipped": []}
    if defer_seaborn:
        _lazy.defer_import("seaborn")
        _lazy.defer_import("matplotlib.pyplot")
        applied["seaborn_deferred"] = _lazy.is_stand_in(sys.modules.get("seaborn"))

    requested = _xla.requested_cores()
    chosen = requested or cores
    if xla_flags or chosen is not None:
        if _xla.backend_running():
            reason = ("JAX's backend is already running, so XLA keeps the flags and cores it "
                      "started with")
            applied["skipped"].append(reason)
            # A repeated configure() after pgax's flags took effect asks for nothing new.
            if not _WARNED and not (_APPLIED and chosen is None):
                _WARNED = True
                warnings.warn(f"{reason}; call pgax.process.configure before anything imports "
                              "gymnax or runs JAX.", RuntimeWarning, stacklevel=2)
        else:
            _APPLIED = True
            if xla_flags:
                applied["xla_flags"] = _xla.apply_default_flags(chosen)
            if chosen is not None:
                if _xla.start_backend_on_cores(chosen):
                    applied["cores"] = chosen
                    applied["cores_from"] = "PGAX_XLA_CORES" if requested else "cores"
                else:
                    applied["skipped"].append("this platform cannot restrict CPU affinity")

    if compilation_cache is not False:
        directory = None if compilation_cache is True else compilation_cache
        applied["compilation_cache"] = enable_compilation_cache(directory)
    return applied


def enable_compilation_cache(directory: str | os.PathLike | None = None) -> str | None:
    """Point JAX's persistent compilation cache at `directory`; returns the directory in force.

    Without `directory`: PGAX_CACHE_DIR (default ~/.cache/pgax/xla; empty: None, the cache is
    left off), unless `jax_compilation_cache_dir` is set already (by the user, or a test
    suite), which is kept. Every program is cached, however quick to compile or small: pgax's
    programs compile in about a second.
    """
    global _CACHE_READY
    import jax

    if directory is None:
        directory = os.environ.get("PGAX_CACHE_DIR", str(Path.home() / ".cache" / "pgax" / "xla"))
        if not directory:
            return None
        if jax.config.jax_compilation_cache_dir is None:
            jax.config.update("jax_compilation_cache_dir", directory)
    elif not os.fspath(directory):
        return None
    else:
        jax.config.update("jax_compilation_cache_dir", os.fspath(directory))
    if not _CACHE_READY:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
        _CACHE_READY = True
    return jax.config.jax_compilation_cache_dir
