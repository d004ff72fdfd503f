"""Any combination of overrides either trains a tiny run or is refused with a ConfigError,
never another exception (hypothesis over every algorithm's configuration space).

Each field's values are drawn from its annotated type (every choice of a Literal, booleans,
small and boundary numbers, NaN and infinities, None) and from values of the wrong type, so
that both sides are explored: the validators' refusals, and the combinations they let through,
which must then build, compile and train on CartPole-v1.
"""

import dataclasses
import math
import os
import types
import typing

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

import pgax
from pgax.agents import registry
from pgax.nets.networks import NetworkConfig

WRONG_TYPE = st.sampled_from([None, "x", "", -1, 10**12, 1e308, [1], {}, (), True])
# Sizes are kept small so that a combination the validators accept trains in seconds.
SMALL_INTS = {"num_envs": (1, 4), "rollout_length": (1, 32), "epochs": (1, 3),
              "minibatches": (1, 4), "sequence_length": (1, 8), "core_size": (1, 8),
              "cg_iterations": (1, 4), "line_search_steps": (1, 4), "policy_lag": (0, 2),
              "staleness": (0, 2)}
TINY = {"num_envs": 2, "rollout_length": 16}
BOUNDARY_FLOATS = st.sampled_from([-1.0, 0.0, 1e-8, 0.5, 1.0, 2.0, math.nan, math.inf,
                                   -math.inf])


def values_of(name: str, annotation) -> st.SearchStrategy:
    """Values for a field annotated `annotation`: mostly of its type, sometimes not."""
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin is typing.Literal:
        right = st.sampled_from(args)
    elif origin in (typing.Union, types.UnionType):
        right = st.one_of([values_of(name, a) for a in args if a is not type(None)]
                          + [st.none()])
    elif origin is tuple:
        item = values_of(name, args[0])
        right = st.lists(item, max_size=3).map(tuple)
    elif annotation is bool:
        right = st.booleans()
    elif annotation is int:
        low, high = SMALL_INTS.get(name, (-2, 8))
        right = st.one_of(st.integers(low, high), st.sampled_from([0, -1]))
    elif annotation is str:  # state_lambda's 'module:function'
        right = st.sampled_from(["pgax.envs.gridworld:follow_aliased_cells",
                                 "pgax.envs.gridworld:no_such", "no_such_module:f", "a:b:c"])
    elif annotation is float:
        right = st.one_of(st.floats(0.0, 1.0), BOUNDARY_FLOATS)
    else:
        raise AssertionError(f"no strategy for {name}: {annotation!r}")
    return st.one_of(right, right, right, WRONG_TYPE)  # 3 : 1 for the right type


def annotations_of(algo: str) -> dict:
    config = registry.get(algo).config
    hints = typing.get_type_hints(config) | typing.get_type_hints(NetworkConfig)
    names = {f.name for f in dataclasses.fields(config)} | {
        f.name for f in dataclasses.fields(NetworkConfig)}
    return {name: hints[name] for name in sorted(names - {"network"})}


@st.composite
def overrides(draw):
    """(algorithm, environment, overrides)."""
    algo = draw(st.sampled_from(sorted(registry.algorithms())))
    env = draw(st.sampled_from(["CartPole-v1", "Pendulum-v1"]))  # discrete and Box actions
    fields = annotations_of(algo)
    chosen = draw(st.lists(st.sampled_from(sorted(fields)), max_size=4, unique=True))
    return algo, env, {name: draw(values_of(name, fields[name])) for name in chosen}


def steps_for(algo: str, drawn: dict) -> int:
    """At least one rollout of the drawn sizes (a smaller `steps` is refused, correctly,
    but would hide the combination behind that refusal)."""
    # The tiny run's own sizes where the draw leaves them (the defaults' 8 × 64 and more
    # would make every run of the test a long one).
    sizes = [drawn.get(name, TINY[name]) for name in ("num_envs", "rollout_length")]
    if all(isinstance(s, int) and not isinstance(s, bool) and 1 <= s <= 64 for s in sizes):
        return max(sizes[0] * sizes[1], 128)
    return 128


# PGAX_CONFIG_EXAMPLES=N searches N fresh random examples (a longer hunt, done by hand);
# CI replays the same 30 every time (60 took 95 s of a fresh-clone CI run on 2 cores).
EXAMPLES = os.environ.get("PGAX_CONFIG_EXAMPLES")


@settings(max_examples=int(EXAMPLES or 30), deadline=None, derandomize=not EXAMPLES,
          suppress_health_check=[HealthCheck.too_slow])
@given(overrides())
def test_any_overrides_train_a_tiny_run_or_raise_config_error(drawn):
    algo, env, values = drawn
    try:
        run = pgax.train(algo, env, steps_for(algo, values), progress=False,
                         evals=1, eval_episodes=1, stop_on_divergence=False, preset="none",
                         **(TINY | values))
    except pgax.ConfigError as error:
        sentence = str(error)
        event("refused: " + sentence.split(" is ")[0][:40])
        assert sentence.endswith(".") and "\n" not in sentence, sentence
        return
    event("trained")
    assert run.eval_returns.shape[0] == 1  # it trained and evaluated


@pytest.mark.parametrize("algo", sorted(registry.algorithms()))
def test_every_field_has_a_strategy(algo):
    for name, annotation in annotations_of(algo).items():
        values_of(name, annotation)  # raises for a field type the test does not cover


@pytest.mark.parametrize("algo, env", [("trpo", "CartPole-v1"),
                                       ("ppo", "gymnasium:CartPole-v1")])
def test_a_linear_policy_trains(algo, env):
    # hidden_sizes=() (found by the search above): no torso parameters at all, which TRPO's
    # actor split and the host runner's NumPy actor used to look up by name.
    run = pgax.train(algo, env, 256, hidden_sizes=(), num_envs=2, rollout_length=64,
                     evals=1, eval_episodes=1, progress=False)
    assert run.eval_returns.shape == (1, 1, 1)
