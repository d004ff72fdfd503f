"""XLA settings for pgax's workloads: the implementation of `pgax.process.configure`.

Importing this module changes nothing; `pgax.process.configure` (or `use_cores`) applies:

- `--xla_backend_optimization_level=1`: LLVM's cheaper pipeline. Measured on the 2-core CI
  machine (BENCHMARKS.md): compiling PPO's training chunk takes ~35 % less time and the
  compiled program runs as fast, and compilation is most of a short run's wall clock.
- `--xla_force_host_platform_device_count=N` (N = usable cores): the CPU appears as N devices.
  `pgax.train` spreads vmapped seeds over them, and each device runs its share on its own
  thread: 8 seeds of CartPole PPO ran 1.8× faster on 2 cores. One run still uses one device.
- `--xla_cpu_prefer_vector_width=512`, on a CPU with AVX-512 only: XLA's CPU backend asks
  LLVM for 256-bit vectors by default, and the elementwise fusions of a small network's
  update are a third of its time. The same chunk compiled both ways in one process and timed
  alternately (benchmarks/xla_flag_ab.py, BENCHMARKS.md): CartPole PPO 2–4 % faster for one
  seed, 1.5 % for 8 vmapped seeds, A2C 1.8 %, Pendulum PPO 1 %; a MinAtar CNN and a
  host-runner update of 64-sample minibatches unchanged. Never slower; results differ from
  256-bit code in the last bits (the rounding of vectorised reductions), as between CPUs.

Set PGAX_XLA_FLAGS to replace these defaults ("" keeps XLA's own); flags already present in
XLA_FLAGS win. Nothing changes when JAX's backend is already running, because XLA reads its
flags only when it starts.

`start_backend_on_cores(N)` starts JAX's CPU backend with the process allowed on N cores
only, then gives every thread its cores back. XLA sizes its thread pool, and the device
count above, by the cores it may use when it starts; no flag sets them. With N = 1, XLA runs
each program's independent kernels one after another on one thread instead of handing them
between cores. That is the better trade for the host runner's small updates (a PPO update of
SB3's defaults on HalfCheetah-v5: 27 ms against 35–38 ms, BENCHMARKS.md) and for one compiled
MLP seed (PPO 163k → 199k steps/s), and the worse one for several compiled seeds, which run
side by side on one device per core (8 CartPole PPO seeds: 210k against 370k steps/s).
Environments and worker processes keep every core. PGAX_XLA_CORES=N in the environment makes
this choice for the user and wins over any choice a program makes (`use_cores`, `configure`).
"""

from __future__ import annotations

import functools
import os
import warnings


def usable_cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


@functools.cache
def requested_cores() -> int | None:
    """PGAX_XLA_CORES as a positive core count; None when unset, empty or invalid (an invalid
    value is reported once, as a warning, not raised: it is read while the CLI starts, where
    an exception would end it with a traceback)."""
    text = os.environ.get("PGAX_XLA_CORES", "").strip()
    if not text:
        return None
    try:
        cores = int(text)
    except ValueError:
        cores = 0
    if cores < 1:
        warnings.warn(f"PGAX_XLA_CORES={text!r} is not a positive number of cores, so it is "
                      "ignored; set it to 1, 2, ... or leave it unset.",
                      RuntimeWarning, stacklevel=2)
        return None
    return cores


@functools.cache
def has_avx512() -> bool:
    """Whether this CPU has AVX-512 (its foundation, avx512f), as Linux reports it."""
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as cpuinfo:
            return any(line.startswith("flags") and "avx512f" in line.split()
                       for line in cpuinfo)
    except OSError:
        return False


# XLA's CPU backend hands dots, reductions and convolutions to YNNPACK by default. Its
# convolutions, and above all the dilated ones in a strided convolution's gradient, were
# several times slower than XLA's own here: the Nature CNN's gradient on 256 frames took
# 269–283 ms with YNNPACK's and 73–84 ms with XLA's (space-to-depth layers;
# benchmarks/cnn_gradient.py, BENCHMARKS.md).
# These options keep YNNPACK's dots and reductions and leave convolutions to XLA. They are
# given per program (jax.jit's compiler_options), to the programs of networks with such
# layers only, so no other program changes.
CONVOLUTION_COMPILER_OPTIONS = {
    "xla_cpu_experimental_ynn_fusion_type": "LIBRARY_FUSION_TYPE_DOT,LIBRARY_FUSION_TYPE_REDUCE"}


def compiler_options(network) -> dict:
    """`jax.jit`'s compiler_options for the programs of a network (a `NetworkConfig`):
    CONVOLUTION_COMPILER_OPTIONS for the Nature CNN when JAX runs on the CPU and its XLA
    knows them, else none."""
    if getattr(network, "torso", None) != "nature_cnn":
        return {}
    return dict(CONVOLUTION_COMPILER_OPTIONS) if _convolution_options_apply() else {}


@functools.cache
def _convolution_options_apply() -> bool:
    """Whether the backend is the CPU and its XLA accepts CONVOLUTION_COMPILER_OPTIONS (an
    experimental option, which a later jaxlib may rename: the programs then compile as XLA
    would, slower, instead of failing)."""
    import jax
    import jax.numpy as jnp

    if jax.default_backend() != "cpu":
        return False
    try:
        jax.jit(jnp.sin).lower(jnp.zeros(2)).compile(
            compiler_options=CONVOLUTION_COMPILER_OPTIONS)
    except Exception:  # any refusal means: compile without them
        return False
    return True


def default_flags(cores: int | None = None) -> str:
    """pgax's XLA flags for a backend on `cores` cores (default: every usable one)."""
    cores = min(usable_cores() or 1, cores or usable_cores() or 1)
    flags = ["--xla_backend_optimization_level=1",
             f"--xla_force_host_platform_device_count={cores}"]
    if has_avx512():
        flags.append("--xla_cpu_prefer_vector_width=512")
    return " ".join(flags)


def apply_default_flags(cores: int | None = None) -> str:
    """Add pgax's defaults to XLA_FLAGS unless set there already; returns the flags in force."""
    if backend_running():
        return os.environ.get("XLA_FLAGS", "")
    wanted = os.environ.get("PGAX_XLA_FLAGS", default_flags(cores)).split()
    present = [flag for flag in os.environ.get("XLA_FLAGS", "").split()
               if flag not in _added]  # pgax's own earlier defaults give way to the new ones
    names = {flag.split("=")[0] for flag in present}
    added = [flag for flag in wanted if flag.split("=")[0] not in names]
    _added[:] = added
    if present or added:
        os.environ["XLA_FLAGS"] = " ".join(present + added)
    return os.environ.get("XLA_FLAGS", "")


_added: list[str] = []  # the flags pgax put in XLA_FLAGS (the user's own are never touched)


def start_backend_on_cores(cores: int) -> bool:
    """Start JAX's CPU backend while this process may use only `cores` cores (see the module
    docstring), then restore its affinity. False when the backend is already running or the
    platform cannot restrict affinity."""
    if not hasattr(os, "sched_setaffinity"):
        return False
    if backend_running():
        return False
    allowed = os.sched_getaffinity(0)
    os.sched_setaffinity(0, set(sorted(allowed)[:cores]))
    try:
        import jax

        jax.devices()
    finally:
        # sched_setaffinity sets one thread; the threads XLA started meanwhile inherited the
        # narrow set, so every thread of the process gets the full set back.
        for thread in _thread_ids():
            try:
                os.sched_setaffinity(thread, allowed)
            except OSError:  # a thread that ended meanwhile
                pass
    return True


def _thread_ids() -> list[int]:
    try:
        return [int(name) for name in os.listdir("/proc/self/task")]
    except OSError:  # no /proc: only this thread is known
        return [0]


def backend_running() -> bool:
    """Whether JAX's backend has started (False for a JAX without the helper that tells)."""
    try:
        from jax._src import xla_bridge

        return bool(xla_bridge.backends_are_initialized())
    except (ImportError, AttributeError):
        return False


def use_cores(cores: int, warn: bool = True) -> bool:
    """Start JAX's backend on `cores` cores now, with pgax's default flags for that many.

    False, with nothing changed, when the backend is running already (with a warning unless
    `warn` is False); False too when PGAX_XLA_CORES is set, whose choice is applied instead.
    """
    requested = requested_cores()
    if requested is not None:  # the user's choice wins; it needs no warning
        if not backend_running():
            apply_default_flags(requested)
            start_backend_on_cores(requested)
        return False
    if backend_running():
        if warn:
            warnings.warn(f"JAX's backend is already running, so XLA keeps its cores instead of "
                          f"{cores}; call use_cores before anything else from pgax or JAX runs.",
                          RuntimeWarning, stacklevel=2)
        return False
    apply_default_flags(cores)
    return start_backend_on_cores(cores)
