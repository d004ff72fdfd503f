"""XLA settings for pgax's workloads, applied when `pgax` is imported before JAX starts a backend.

- `--xla_backend_optimization_level=1`: LLVM's cheaper pipeline. Measured on the 2-core CI
  machine (BENCHMARKS.md): compiling PPO's training chunk takes ~35 % less time and the
  compiled program runs as fast, and compilation is most of a short run's wall clock.
- `--xla_force_host_platform_device_count=N` (N = usable cores): the CPU appears as N devices.
  `pgax.train` spreads vmapped seeds over them, and each device runs its share on its own
  thread: 8 seeds of CartPole PPO ran 1.8× faster on 2 cores. One run still uses one device.

Set PGAX_XLA_FLAGS to replace these defaults ("" keeps XLA's own); flags already present in
XLA_FLAGS win. Nothing changes when JAX's backend is already running, because XLA reads its
flags only when it starts.
"""

from __future__ import annotations

import os


def default_flags() -> str:
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return (f"--xla_backend_optimization_level=1 "
            f"--xla_force_host_platform_device_count={max(1, cores or 1)}")


def apply_default_flags() -> str:
    """Add pgax's defaults to XLA_FLAGS unless set there already; returns the flags in force."""
    try:
        from jax._src import xla_bridge

        if xla_bridge.backends_are_initialized():
            return os.environ.get("XLA_FLAGS", "")
    except (ImportError, AttributeError):  # a JAX without this helper: assume not started
        pass
    wanted = os.environ.get("PGAX_XLA_FLAGS", default_flags()).split()
    present = os.environ.get("XLA_FLAGS", "").split()
    names = {flag.split("=")[0] for flag in present}
    added = [flag for flag in wanted if flag.split("=")[0] not in names]
    if added:
        os.environ["XLA_FLAGS"] = " ".join(present + added)
    return os.environ.get("XLA_FLAGS", "")


apply_default_flags()
