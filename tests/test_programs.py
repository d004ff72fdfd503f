"""Compiled programs reused: in the process (no re-tracing) and across processes (on disk)."""

import functools
import json
import os
import subprocess
import sys
import threading

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gymnax.environments.classic_control.cartpole import CartPole, EnvParams

import pgax
from pgax.runners import programs


class Wrapped(CartPole):
    def __init__(self, transform):
        super().__init__()
        self.transform = transform


TINY = dict(steps=2048, seeds=2, evals=2, progress=False, num_envs=4, rollout_length=32,
            minibatches=2, epochs=1)


@pytest.fixture
def fresh_programs(tmp_path, monkeypatch):
    """An empty in-memory cache and an empty on-disk one (as a fresh process would have)."""
    monkeypatch.setattr(programs, "directory", lambda: tmp_path / "pgax-programs")
    programs.clear()
    yield tmp_path
    programs.clear()


def _same_run(a, b):
    np.testing.assert_array_equal(a.eval_returns, b.eval_returns)
    for name in a.metrics:
        np.testing.assert_array_equal(a.metrics[name], b.metrics[name])


def test_equal_configurations_have_equal_keys_and_others_do_not():
    def key(env=None, params=None, **config):
        return programs.program_key(pgax.agents.make_config("ppo", **config),
                                    env or CartPole(), params or EnvParams())

    assert key() == key() and key() is not None
    assert key(learning_rate=3e-3) != key()
    assert key(params=EnvParams(max_steps_in_episode=200)) != key()
    assert key(params=EnvParams(gravity=jnp.asarray(9.0))) != key(
        params=EnvParams(gravity=jnp.asarray(9.5)))

    assert key(env=Wrapped(lambda x: x)) is None  # behaviour in a closure: never reused
    assert key(env=Wrapped(functools.partial(abs))) is None
    assert key(env=Wrapped(3)) == key(env=Wrapped(3)) != key(env=Wrapped(4))


def test_a_second_run_of_a_configuration_reuses_its_programs_and_matches(fresh_programs,
                                                                         monkeypatch):
    traced, threads = [], set()
    export_flat = programs.export_flat

    def spy(fn, *a, **k):
        traced.append(fn)
        threads.add(threading.current_thread().name.split("_")[0])
        return export_flat(fn, *a, **k)

    monkeypatch.setattr(programs, "export_flat", spy)
    first = pgax.train("ppo", "CartPole-v1", **TINY)
    assert len(traced) == 2 and len(programs._programs) == 1  # init and chunk, kept
    # The chunk was exported and compiled on a thread of its own while the initialisation
    # compiled (its results are the ones the warm run below matches bit for bit).
    assert threads == {"MainThread", "pgax-compile"}, threads
    second = pgax.train("ppo", "CartPole-v1", **TINY)
    assert len(traced) == 2 and len(programs._programs) == 1  # reused, not traced again
    _same_run(first, second)
    other = pgax.train("ppo", "CartPole-v1", **dict(TINY, learning_rate=3e-3))
    assert len(programs._programs) == 2
    assert not np.array_equal(other.metrics["policy_loss"], first.metrics["policy_loss"])


def test_a_run_of_another_length_or_evaluation_count_reuses_the_programs(fresh_programs,
                                                                         monkeypatch):
    traced = []
    export_flat = programs.export_flat
    monkeypatch.setattr(programs, "export_flat",
                        lambda fn, *a, **k: traced.append(fn) or export_flat(fn, *a, **k))
    pgax.train("ppo", "CartPole-v1", **TINY)  # 16 iterations in chunks of 8
    longer = dict(TINY, steps=6144, evals=3)  # 48 iterations in chunks of 16
    reused = pgax.train("ppo", "CartPole-v1", **longer)
    assert len(traced) == 2 and len(programs._programs) == 1  # neither traced again
    assert reused.metrics["policy_loss"].shape == (48, 2) and len(reused.eval_steps) == 3
    # The step size anneals over this run's 48 iterations, not the first run's 16.
    updates = 48 * TINY["epochs"] * TINY["minibatches"]
    np.testing.assert_array_equal(reused.final_state.agent.hyper["total_updates"], updates)

    programs.clear()  # traced for this length alone, the run is the same
    monkeypatch.setattr(programs, "directory", lambda: fresh_programs / "cold")
    _same_run(reused, pgax.train("ppo", "CartPole-v1", **longer))
    assert len(traced) == 4


def test_a_fresh_process_loads_the_programs_from_disk_instead_of_tracing(fresh_programs,
                                                                         monkeypatch):
    first = pgax.train("ppo", "CartPole-v1", **TINY)
    saved = sorted(p.name.split("-")[1] for p in (fresh_programs / "pgax-programs").iterdir())
    assert saved == ["chunk.jaxexport", "init.jaxexport", "start"]
    programs.clear()  # what a new process starts with

    def no_export(*args, **kwargs):
        raise AssertionError("traced again instead of loading the saved program")

    loaded = []
    load = programs.load
    monkeypatch.setattr(programs, "export_flat", no_export)
    monkeypatch.setattr(programs, "load", lambda key, name: loaded.append(name) or load(key, name))
    _same_run(first, pgax.train("ppo", "CartPole-v1", **TINY))
    # The seed's starting point was saved too, so the initialisation is not even loaded.
    assert loaded == ["chunk"]

    programs.clear()  # another seed has no saved start: its initialisation is loaded and run
    other_seed = pgax.train("ppo", "CartPole-v1", seed=7, **TINY)
    # (the chunk on another thread meanwhile, so in either order)
    assert loaded[0] == "chunk" and sorted(loaded[1:]) == ["chunk", "init"]
    monkeypatch.undo()
    programs.clear()
    cold = fresh_programs / "cold"
    monkeypatch.setattr(programs, "directory", lambda: cold)
    _same_run(other_seed, pgax.train("ppo", "CartPole-v1", seed=7, **TINY))


def test_a_pytree_structure_is_written_as_json_and_read_back():
    run = pgax.train("ppo", "CartPole-v1", **dict(TINY, steps=256, evals=1))
    structure = jax.tree.structure(run.final_state)
    text = json.dumps(programs.structure_to_json(structure))
    assert programs.structure_from_json(json.loads(text)) == structure
    assert "RunnerState" in text and "ScaleByAdamState" in text
    plain = jax.tree.structure({"a": None, "b": (1, [2, None]), "c": {}})
    assert programs.structure_from_json(json.loads(json.dumps(
        programs.structure_to_json(plain)))) == plain

    # A class is only looked up among modules already imported: the file imports nothing.
    foreign = json.loads(text)
    foreign["class"] = ["a_module_nobody_imported", "RunnerState"]
    with pytest.raises(ValueError, match="not imported"):
        programs.structure_from_json(foreign)
    with pytest.raises(programs.Undescribable):  # auxiliary data that is not plain values
        programs.structure_to_json(jax.tree.structure(
            jax.tree_util.Partial(functools.partial(abs))))


def test_a_damaged_saved_program_is_ignored_and_replaced(fresh_programs):
    first = pgax.train("ppo", "CartPole-v1", **TINY)
    folder = fresh_programs / "pgax-programs"
    for path in folder.iterdir():
        data = bytearray(path.read_bytes())
        data[len(data) // 2:] = b"\xff" * (len(data) - len(data) // 2)
        path.write_bytes(bytes(data))
    programs.clear()
    _same_run(first, pgax.train("ppo", "CartPole-v1", **TINY))
    for path in folder.iterdir():  # rewritten whole
        assert path.read_bytes().startswith((programs.MAGIC, programs.TREE_MAGIC))
        assert b"\xff" * 64 not in path.read_bytes()


class _Scaled:
    scale = 1.0


def test_classes_defined_in_functions_or_changed_at_run_time_are_not_confused():
    def local_class(fault):
        class Faulty(CartPole):
            def step_env(self, key, state, action, params):  # closes over `fault`
                return fault
        return Faulty()

    # Two such classes look alike by name and source; they must never share a program.
    assert programs.program_key(local_class("reward"), EnvParams()) is None
    before = programs.program_key(_Scaled())
    try:
        _Scaled.scale = 2.0
        assert programs.program_key(_Scaled()) != before
    finally:
        _Scaled.scale = 1.0
    assert programs.program_key(_Scaled()) == before


@pytest.mark.parametrize("seeds,points,split,lanes", [(3, 2, 1, 8), (1, 1, 2, 2), (3, 1, 1, 3)])
def test_the_keys_of_a_run_are_those_made_call_by_call(seeds, points, split, lanes):
    """One program makes a training call's keys (so that a fresh process lowers one, not
    ten); they must be the keys the runner made with one JAX call at a time."""
    from pgax.runners import devices
    from pgax.runners.compiled import host_key, run_keys

    for seed in (0, 7, 2**31, 2**33 + 5, -3):
        np.testing.assert_array_equal(host_key(seed), np.asarray(jax.random.PRNGKey(seed)))
    keys, eval_keys, per_chunk = run_keys(host_key(3), host_key(4), seeds, points, split,
                                          lanes, 5)
    expected = jnp.tile(jax.random.split(jax.random.PRNGKey(3), seeds), (points, 1))
    expected = devices.pad_runs(jnp.repeat(expected, split, axis=0), lanes)
    expected_eval = devices.pad_runs(jax.random.split(jax.random.PRNGKey(4), seeds * points),
                                     lanes)
    np.testing.assert_array_equal(keys, expected)
    np.testing.assert_array_equal(eval_keys, expected_eval)
    assert per_chunk.shape == (5, lanes, 2)
    for index in range(5):
        np.testing.assert_array_equal(
            per_chunk[index],
            jax.vmap(jax.random.fold_in, in_axes=(0, None))(expected_eval, index))


_FRESH_PROCESS = """
import json, sys
import pgax
pgax.process.configure()  # what the CLI does: the on-disk caches, seaborn deferred
run = pgax.train("ppo", "CartPole-v1", steps=2048, seeds=2, evals=2, progress=False,
                 num_envs=4, rollout_length=32, minibatches=2, epochs=1)
print(json.dumps({"returns": run.eval_returns.tolist(), "scipy": "scipy.linalg" in sys.modules}))
"""


def test_a_warm_fresh_process_neither_initialises_nor_loads_lapack(tmp_path):
    """The second process starts from the saved starting point and chunk: the same returns,
    and SciPy's linalg (which jax imports to initialise LAPACK for any exported call) is not
    imported, since the chunk calls no LAPACK routine and the QR's initialisation is not run."""
    env = dict(os.environ, PGAX_CACHE_DIR=str(tmp_path))

    def fresh():
        done = subprocess.run([sys.executable, "-c", _FRESH_PROCESS], capture_output=True,
                              text=True, env=env, timeout=300)
        assert done.returncode == 0, done.stderr[-2000:]
        return json.loads(done.stdout.strip().splitlines()[-1])

    cold, warm = fresh(), fresh()
    assert cold["scipy"]  # the cold process ran the orthogonal initialiser's QR
    assert not warm["scipy"]
    assert warm["returns"] == cold["returns"]
