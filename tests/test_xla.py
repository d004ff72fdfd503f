"""pgax's XLA start-up settings (pgax/_xla.py), each checked in a fresh interpreter, because XLA
reads them only when its backend starts."""

import json
import os
import subprocess
import sys

import pytest

PROBE = """
import json, os
import pgax, jax
print(json.dumps({"devices": len(jax.devices()), "affinity": len(os.sched_getaffinity(0)),
                  "flags": os.environ.get("XLA_FLAGS", "")}))
"""


def probe(**environment):
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "PGAX_XLA_FLAGS")}
    result = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True,
                            env=dict(env, **environment), timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    return json.loads(result.stdout.strip().splitlines()[-1]), result.stderr


needs_affinity = pytest.mark.skipif(not hasattr(os, "sched_getaffinity"),
                                    reason="needs Linux CPU affinity")


@needs_affinity
def test_by_default_there_is_one_cpu_device_per_usable_core():
    found, _ = probe(PGAX_XLA_CORES="")
    cores = len(os.sched_getaffinity(0))
    assert found["devices"] == cores
    assert f"--xla_force_host_platform_device_count={cores}" in found["flags"]


@needs_affinity
def test_xla_cores_starts_the_backend_on_one_core_and_gives_the_process_its_cores_back():
    found, _ = probe(PGAX_XLA_CORES="1")
    assert found["devices"] == 1
    assert found["affinity"] == len(os.sched_getaffinity(0))


@needs_affinity
def test_an_invalid_xla_cores_value_is_named_and_ignored():
    found, stderr = probe(PGAX_XLA_CORES="two")
    assert "PGAX_XLA_CORES='two' is not a positive number of cores" in stderr
    assert "Traceback" not in stderr
    assert found["devices"] == len(os.sched_getaffinity(0))
