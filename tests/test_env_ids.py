"""pgax.env_ids: the one rule that routes an environment, and its id lists kept in step with
the registries they copy."""

import json
import subprocess
import sys

import pytest

from pgax import ConfigError
from pgax.env_ids import EPISODE_LIMITS, GYMNAX_IDS, PGAX_IDS, EnvId, parse


def test_the_id_lists_equal_pgaxs_registry_and_the_installed_gymnaxs():
    import gymnax

    from pgax import envs

    assert set(PGAX_IDS) == set(envs.REGISTRY) and len(PGAX_IDS) == len(envs.REGISTRY)
    assert list(GYMNAX_IDS) == list(gymnax.registered_envs)


def test_the_episode_limits_are_the_environments_own():
    from gymnax.environments.bsuite import mnist

    from pgax import envs

    assert list(EPISODE_LIMITS) == [*PGAX_IDS, *GYMNAX_IDS]
    for env in EPISODE_LIMITS:
        # MNISTBandit downloads MNIST when made: its params' class says the same.
        params = mnist.EnvParams() if env == "MNISTBandit-bsuite" else envs.make(env)[1]
        assert EPISODE_LIMITS[env] == params.max_steps_in_episode, env


@pytest.mark.parametrize("env,source,name", [
    ("envpool:HalfCheetah-v5", "envpool", "HalfCheetah-v5"),
    ("gymnasium:CartPole-v1", "gymnasium", "CartPole-v1"),  # Gymnasium though gymnax has it
    ("ShortCorridor", "pgax", "ShortCorridor"),
    ("MemoryChain", "pgax", "MemoryChain"),
    ("MemoryChain-bsuite", "gymnax", "MemoryChain-bsuite"),
    ("CartPole-v1", "gymnax", "CartPole-v1"),
    ("Breakout-MinAtar", "gymnax", "Breakout-MinAtar"),
    ("HalfCheetah-v5", "gymnasium", "HalfCheetah-v5"),
    ("ALE/Pong-v5", "gymnasium", "ALE/Pong-v5"),
])
def test_ids_route_by_prefix_then_pgax_then_gymnax_then_gymnasium(env, source, name):
    parsed = parse(env)
    assert parsed == EnvId(source, name, prefixed=":" in env)
    assert parsed.on_host == (source in ("envpool", "gymnasium"))


def test_factories_and_pairs_route_to_the_host_and_the_compiled_runner():
    def make_pendulum():
        raise AssertionError("parse must not call the factory")

    assert parse(make_pendulum) == EnvId("factory", "make_pendulum")
    assert parse(make_pendulum).on_host

    class Environment:
        pass

    assert parse((Environment(), None)) == EnvId("pair", "Environment")
    assert not parse((Environment(), None)).on_host


def test_compiled_ids_are_exactly_those_the_registries_make():
    import gymnax

    from pgax import envs

    compiled = set(envs.REGISTRY) | set(gymnax.registered_envs)
    for env in (*compiled, "HalfCheetah-v5", "ALE/Pong-v5", "LunarLander-v3"):
        assert parse(env).on_host == (env not in compiled)


def test_ids_registered_with_an_imported_gymnax_are_gymnaxs(monkeypatch):
    import gymnax

    assert parse("Custom-v0").source == "gymnasium"
    monkeypatch.setattr(gymnax, "registered_envs", [*gymnax.registered_envs, "Custom-v0"])
    assert parse("Custom-v0") == EnvId("gymnax", "Custom-v0")


@pytest.mark.parametrize("env", ["envpool:", "gymnasium:", (1, 2, 3), 3, None])
def test_what_names_no_environment_is_refused_in_one_sentence(env):
    with pytest.raises(ConfigError):
        parse(env)


def test_an_envid_is_frozen():
    with pytest.raises(AttributeError):
        parse("CartPole-v1").name = "other"


def test_parsing_imports_neither_gymnax_nor_jax():
    script = """
import json, sys
from pgax.env_ids import parse
found = [parse(e).source for e in ("CartPole-v1", "HalfCheetah-v5", "ShortCorridor")]
print(json.dumps([found, "gymnax" in sys.modules, "jax" in sys.modules]))
"""
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]
    found = json.loads(result.stdout.strip().splitlines()[-1])
    assert found == [["gymnax", "gymnasium", "pgax"], False, False]


def test_sizing_reinforces_rollouts_on_the_command_line_leaves_jax_unstarted():
    # The CLI parses before it configures XLA (cores, flags): reading a gymnax time limit must
    # not import gymnax or start JAX's backend.
    script = """
import json, sys
from jax._src import xla_bridge
from pgax.cli import parse_train
options = parse_train(["reinforce", "--env", "Catch-bsuite"])[1]
print(json.dumps([options.config.rollout_length, "gymnax" in sys.modules,
                  xla_bridge.backends_are_initialized()]))
"""
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]
    assert json.loads(result.stdout.strip().splitlines()[-1]) == [1000, False, False]
