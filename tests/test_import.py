"""`import pgax` changes nothing global; `pgax.process.configure` applies pgax's settings only
when asked. Each check runs in a fresh interpreter: the process state is what is tested."""

import json
import os
import subprocess
import sys

import pytest

STATE = r"""
import json, os, sys, types
import jax, matplotlib
from jax._src import xla_bridge


def stand_ins():
    # Entries that are not real, loaded modules: non-modules, and module subclasses without a
    # file (a deferred import) or of pgax's own making.
    return sorted(name for name, module in list(sys.modules.items())
                  if not isinstance(module, types.ModuleType)
                  or (type(module) is not types.ModuleType and "__file__" not in vars(module))
                  or type(module).__module__.split(".")[0] == "pgax")


def state():
    return {"environ": dict(os.environ), "stand_ins": stand_ins(),
            "cache_dir": jax.config.jax_compilation_cache_dir,
            "cache_min_compile_s": jax.config.jax_persistent_cache_min_compile_time_secs,
            "affinity": sorted(os.sched_getaffinity(0)),
            "backend_started": xla_bridge.backends_are_initialized(),
            "matplotlib_backend": matplotlib.get_backend()}
"""

IMPORT_AND_USE = STATE + r"""
before = state()
import types as _types
import pgax
pgax.agents, pgax.mdp
from pgax.io import plots
import numpy as np
run = _types.SimpleNamespace(
    eval_returns=np.array([[[1.0, 2.0], [2.0, 3.0]], [[3.0, 4.0], [4.0, 5.0]]]),
    eval_steps=np.array([100, 200]), greedy_eval=True, runs=2,
    metrics={"episode_return": np.array([[1.0, 2.0], [2.0, np.nan]])},
    config=_types.SimpleNamespace(steps_per_iteration=100), algo="ppo", env="CartPole-v1")
plots.learning_curve(run, sys.argv[1])
after = state()
print(json.dumps({"before": before, "after": after,
                  "seaborn": type(sys.modules["seaborn"]).__name__
                  if "seaborn" in sys.modules else None}))
"""


def run_python(script, *args, **environment):
    env = {k: v for k, v in os.environ.items()
           if k not in ("XLA_FLAGS", "PGAX_XLA_FLAGS", "PGAX_XLA_CORES")}
    result = subprocess.run([sys.executable, "-c", script, *args], capture_output=True,
                            text=True, env=dict(env, **environment), timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    return json.loads(result.stdout.strip().splitlines()[-1])


needs_affinity = pytest.mark.skipif(not hasattr(os, "sched_getaffinity"),
                                    reason="needs Linux CPU affinity")


@needs_affinity
def test_importing_and_using_pgax_changes_nothing_global(tmp_path):
    # PGAX_XLA_CORES used to start the backend at import, and "svg" would show a switch of
    # matplotlib's backend to Agg.
    found = run_python(IMPORT_AND_USE, str(tmp_path / "curve.png"), PGAX_XLA_CORES="1",
                       MPLBACKEND="svg")
    before, after = found["before"], found["after"]
    assert not before["backend_started"]
    assert after == before
    assert found["seaborn"] in (None, "module")  # never a stand-in
    assert (tmp_path / "curve.png").read_bytes().startswith(b"\x89PNG")


@needs_affinity
def test_configure_applies_the_flags_the_cores_and_the_cache(tmp_path):
    found = run_python(r"""
import json, os, sys
import pgax
applied = pgax.configure_process()
import jax
print(json.dumps({"applied": applied, "flags": os.environ.get("XLA_FLAGS", ""),
                  "devices": jax.local_device_count(),
                  "cache_dir": jax.config.jax_compilation_cache_dir,
                  "min_compile_s": jax.config.jax_persistent_cache_min_compile_time_secs,
                  "seaborn": type(sys.modules["seaborn"]).__name__,
                  "pyplot": type(sys.modules["matplotlib.pyplot"]).__name__}))
""", PGAX_CACHE_DIR=str(tmp_path / "xla"))
    cores = len(os.sched_getaffinity(0))
    assert "--xla_backend_optimization_level=1" in found["flags"]
    assert f"--xla_force_host_platform_device_count={cores}" in found["flags"]
    from pgax._xla import has_avx512  # 512-bit vectors exactly where the CPU has them
    assert ("--xla_cpu_prefer_vector_width=512" in found["flags"]) == has_avx512()
    assert found["devices"] == cores
    assert found["cache_dir"] == str(tmp_path / "xla") == found["applied"]["compilation_cache"]
    assert found["min_compile_s"] == 0
    assert found["seaborn"] == "_Deferred" and found["applied"]["seaborn_deferred"]
    assert found["pyplot"] == "_Deferred"
    assert found["applied"]["xla_flags"] == found["flags"]
    assert found["applied"]["cores"] is None and found["applied"]["skipped"] == []


def test_configure_after_the_backend_started_warns_once_and_applies_the_rest():
    found = run_python(r"""
import json, os, warnings
import jax
jax.devices()
from pgax import process
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    first = process.configure(cores=1, compilation_cache=False)
    second = process.configure(compilation_cache=False)
print(json.dumps({"first": first, "second": second, "warnings": [str(w.message) for w in caught],
                  "flags": os.environ.get("XLA_FLAGS")}))
""")
    assert len(found["warnings"]) == 1 and "already running" in found["warnings"][0]
    assert found["flags"] is None
    for applied in (found["first"], found["second"]):
        assert applied["xla_flags"] is None and applied["cores"] is None
        assert applied["skipped"]


def test_configure_refuses_a_core_count_that_is_not_a_positive_integer():
    from pgax import ConfigError, process

    for cores in (0, -1, 1.5, True, "2"):
        with pytest.raises(ConfigError, match="cores is"):
            process.configure(cores=cores)


def test_a_deferred_pyplot_is_the_real_one_on_first_use_and_pgax_plots_without_it(tmp_path):
    found = run_python(r"""
import json, sys
import pgax
pgax.process.configure(compilation_cache=False)
import gymnax
gymnax.make("Catch-bsuite")  # imports matplotlib.pyplot at module level
from pgax.io import plots
from pgax.io.files import save_figure
figure = plots.new_figure((3, 2))
figure.subplots().plot([0, 1], [1, 0])
save_figure(figure, sys.argv[1])
still = type(sys.modules["matplotlib.pyplot"]).__name__
import matplotlib.pyplot as plt
plt.figure()
print(json.dumps({"still": still, "after": type(sys.modules["matplotlib.pyplot"]).__name__,
                  "figures": len(plt.get_fignums())}))
""", str(tmp_path / "figure.png"))
    assert found == {"still": "_Deferred", "after": "module", "figures": 1}
    assert (tmp_path / "figure.png").stat().st_size > 0
