"""benchmarks/gpu.sh keeps working without a GPU (`--quick` on the CPU), and what it checks
before timing — that the compiled loop needs nothing from the host — can fail."""

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _gpu_module():
    spec = importlib.util.spec_from_file_location("gpu_benchmark", ROOT / "benchmarks" / "gpu.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_host_ties_are_found_where_they_are_and_not_in_ppos_program():
    gpu = _gpu_module()

    def with_callback(x):
        jax.debug.callback(lambda v: None, x)
        return x * 2

    assert gpu.host_ties(jax.jit(with_callback).lower(jnp.ones(3)).as_text())
    with jax.enable_x64(True):
        doubles = jax.jit(lambda x: x * 2).lower(jnp.ones(3, jnp.float64)).as_text()
    assert gpu.host_ties(doubles) == ["float64 values"]
    assert gpu.host_ties(jax.jit(lambda x: x * 2).lower(jnp.ones(3)).as_text()) == []
    assert gpu.check_cartpole_program(seeds=2) == {"seeds": 2, "host_ties": [], "ok": True}


@pytest.mark.learning  # about 80 s on 2 CPU cores: every case at one or two rollouts
def test_gpu_sh_quick_writes_one_result_per_case(tmp_path):
    done = subprocess.run(["bash", str(ROOT / "benchmarks" / "gpu.sh"), "--quick", "--out",
                           str(tmp_path)], capture_output=True, text=True, timeout=900,
                          env={"PYTHON": sys.executable, "PATH": "/usr/bin:/bin",
                               "PGAX_CACHE_DIR": os.environ["PGAX_CACHE_DIR"]})
    assert done.returncode == 0, done.stderr[-3000:]
    cases = ["cartpole-ppo-1", "cartpole-ppo-8", "cartpole-ppo-64", "cartpole-ppo-512",
             "breakout-minatar-ppo-256", "pong-envpool-ppo"]
    for case in cases:
        record = json.loads((tmp_path / f"gpu-{case}.json").read_text())
        assert record["device"] and record["platform"] == "cpu"
        if "skipped" in record:  # only an optional environment may be missing
            assert case == "pong-envpool-ppo" and "not installed" in record["skipped"]
            continue
        assert record["steps_per_s"] > 0 and record["compile_s"] >= 0
    assert json.loads((tmp_path / "gpu-host-ties.json").read_text())["ok"]
    assert json.loads((tmp_path / "gpu-cartpole-ppo-512.json").read_text())["seeds"] == 512
