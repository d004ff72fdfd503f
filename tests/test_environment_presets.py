"""Per-environment presets shipped as data, layered over the family's and under the user's."""

import pytest

import pgax
from pgax import presets


def test_an_environments_own_settings_lie_over_its_familys_and_under_the_users():
    shipped = presets.environment_presets()["Pendulum-v1"]["ppo"]
    chosen = presets.overrides_for("Pendulum-v1", "ppo", None, {"gamma": 0.9})
    assert chosen == dict(shipped, gamma=0.9)  # the user's flag wins
    # The same environment through Gymnasium, and with its family named explicitly.
    assert presets.overrides_for("gymnasium:Pendulum-v1", "ppo", "classic", {}) == shipped
    assert presets.overrides_for("Pendulum-v1", "ppo", "none", {}) == {}
    assert presets.overrides_for("Pendulum-v1", "trpo", None, {}) == {}  # none for trpo
    assert presets.overrides_for("CartPole-v1", "ppo", None, {}) == {}
    for settings in presets.environment_presets().values():  # every field is a real one
        for algo, fields in settings.items():
            pgax.agents.make_config(algo, **fields)


@pytest.mark.learning
def test_ppo_on_pendulum_with_no_flags_reaches_its_documented_return():
    run = pgax.train("ppo", "Pendulum-v1", 300_000, seeds=2, progress=False)
    assert min(run.eval_return_per_seed) >= -250  # random: about −1200; PPO defaults −580
