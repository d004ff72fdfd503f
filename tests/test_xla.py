"""pgax's XLA start-up settings (pgax.process.configure, pgax._xla.use_cores), each checked in a
fresh interpreter, because XLA reads them only when its backend starts."""

import json
import os
import subprocess
import sys

import pytest

PROBE = """
import json, os
import pgax
pgax.process.configure(compilation_cache=False)
import jax
threads = [int(t) for t in os.listdir("/proc/self/task")]
print(json.dumps({"devices": len(jax.devices()),
                  "affinity": min(len(os.sched_getaffinity(t)) for t in threads),
                  "threads": len(threads), "flags": os.environ.get("XLA_FLAGS", "")}))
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
def test_configure_makes_one_cpu_device_per_usable_core():
    found, _ = probe(PGAX_XLA_CORES="")
    cores = len(os.sched_getaffinity(0))
    assert found["devices"] == cores
    assert f"--xla_force_host_platform_device_count={cores}" in found["flags"]


@needs_affinity
def test_xla_cores_makes_configure_start_the_backend_on_one_core_and_restore_affinity():
    found, _ = probe(PGAX_XLA_CORES="1")
    assert found["devices"] == 1
    assert found["threads"] > 1  # XLA's own threads are among those checked
    assert found["affinity"] == len(os.sched_getaffinity(0))


@needs_affinity
def test_an_invalid_xla_cores_value_is_named_and_ignored():
    found, stderr = probe(PGAX_XLA_CORES="two")
    assert stderr.count("PGAX_XLA_CORES='two' is not a positive number of cores") == 1
    assert "Traceback" not in stderr
    assert found["devices"] == len(os.sched_getaffinity(0))


def run_python(script: str, **environment):
    env = {k: v for k, v in os.environ.items()
           if k not in ("XLA_FLAGS", "PGAX_XLA_FLAGS", "PGAX_XLA_CORES")}
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                            env=dict(env, **environment), timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    return json.loads(result.stdout.strip().splitlines()[-1])


def test_importing_pgax_leaves_jax_backend_unstarted_until_first_use():
    found = run_python("""
import json
import pgax
from jax._src import xla_bridge
before = xla_bridge.backends_are_initialized()
pgax.envs.make("ShortCorridor")
print(json.dumps([before, xla_bridge.backends_are_initialized(), callable(pgax.train)]))
""")
    assert found == [False, True, True]


@needs_affinity
def test_use_cores_starts_the_backend_on_that_many_cores_and_then_refuses_with_a_warning():
    found = run_python("""
import json, os, warnings
from pgax import _xla
first = _xla.use_cores(1)
import jax
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    again = _xla.use_cores(2)
    quiet = _xla.use_cores(2, warn=False)
print(json.dumps([first, again, quiet, len(jax.devices()), len(caught),
                  len(os.sched_getaffinity(0))]))
""")
    assert found == [True, False, False, 1, 1, len(os.sched_getaffinity(0))]


@needs_affinity
@pytest.mark.parametrize("algo,env,seeds,extra,chosen", [
    ("ppo", "HalfCheetah-v5", 3, [], 1),    # host runner: seeds one after another
    ("ppo", "CartPole-v1", 1, [], 1),       # one compiled program, too small to split
    ("a2c", "CartPole-v1", 1, ["--num-envs", "16", "--rollout-length", "128"], 1),
    # split over the devices (CartPole's preset has 8 minibatches, too small to split)
    ("ppo", "CartPole-v1", 1, ["--num-envs", "16", "--minibatches", "4"], None),
    ("ppo", "CartPole-v1", 3, [], None),    # vmapped seeds over one device per core
    ("ppo", "Breakout-MinAtar", 1, [], None),  # the preset's CNN gains from every core
    ("ppo", "ALE/Pong-v5", 1, [], None),    # the Nature CNN, on the host
])
def test_the_cli_starts_xla_on_one_core_unless_seeds_run_side_by_side(algo, env, seeds, extra,
                                                                      chosen):
    if "--num-envs" in extra and algo == "ppo" and len(os.sched_getaffinity(0)) < 2:
        pytest.skip("one core: nothing to split over")
    arguments = [algo, "--env", env, "--seeds", str(seeds), *extra]
    found = run_python(f"""
import json, os
from pgax.cli import choose_xla_cores, parse_train
chosen = choose_xla_cores(*parse_train({arguments!r}))
import jax
print(json.dumps([chosen, len(jax.devices()), len(os.sched_getaffinity(0))]))
""")
    cores = len(os.sched_getaffinity(0))
    assert found == [chosen, 1 if chosen else cores, cores]


@needs_affinity
def test_the_users_xla_cores_wins_over_the_clis_choice():
    found = run_python("""
import json, os
from pgax.cli import choose_xla_cores, parse_train
chosen = choose_xla_cores(*parse_train(["ppo", "--env", "HalfCheetah-v5", "--seeds", "1"]))
import jax
print(json.dumps([chosen, len(jax.devices())]))
""", PGAX_XLA_CORES=str(len(os.sched_getaffinity(0))))
    assert found == [None, len(os.sched_getaffinity(0))]
