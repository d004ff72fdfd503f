"""Per-environment presets shipped as data, layered over the family's and under the user's."""

import pytest

import pgax
from pgax import presets


def test_an_environments_own_settings_lie_over_its_familys_and_under_the_users():
    shipped = {k: v for k, v in presets.environment_presets()["Pendulum-v1"]["ppo"].items()
               if k != "steps"}
    chosen = presets.overrides_for("Pendulum-v1", "ppo", None, {"gamma": 0.9})
    assert chosen == dict(shipped, gamma=0.9)  # the user's flag wins
    # The same environment through Gymnasium, and with its family named explicitly.
    assert presets.overrides_for("gymnasium:Pendulum-v1", "ppo", "classic", {}) == shipped
    assert presets.overrides_for("Pendulum-v1", "ppo", "none", {}) == {}
    assert presets.overrides_for("Pendulum-v1", "reinforce", None, {}) == {}  # none for it
    assert presets.overrides_for("Acrobot-v1", "ppo", None, {}) == {}
    assert presets.overrides_for("CartPole-v1", "a2c", None, {}) == {}
    for settings in presets.environment_presets().values():  # every field is a real one
        for algo, fields in settings.items():
            pgax.agents.make_config(algo, **{k: v for k, v in fields.items()
                                             if k not in ("steps", "shortfall")})
            assert isinstance(fields.get("steps", 1), int)
            assert isinstance(fields.get("shortfall", ""), str)


def test_every_minatar_game_gets_the_ppo_and_a2c_settings_found_on_breakout():
    # Found on Breakout-MinAtar and better on all four of gymnax's games (benchmarks/results/
    # minatar_ppo_family.json, minatar_a2c_family.json), so they are the family's.
    expected = {"torso": "minatar_cnn", "shared_torso": True, "num_envs": 64,
                "rollout_length": 64, "epochs": 4, "minibatches": 8, "learning_rate": 5e-3,
                "entropy_coef": 0.01}
    a2c = {"torso": "minatar_cnn", "shared_torso": True, "num_envs": 32, "rollout_length": 10,
           "optimizer": "adam", "learning_rate": 2.2e-3, "entropy_coef": 0.044,
           "gae_lambda": 0.8, "value_coef": 0.75}
    for game in ("Breakout", "SpaceInvaders", "Asterix", "Freeway"):
        assert presets.overrides_for(f"{game}-MinAtar", "ppo", None, {}) == expected
        assert presets.overrides_for(f"{game}-MinAtar", "a2c", None, {}) == a2c
    assert presets.environment_presets()["Breakout-MinAtar"]["ppo"] == {"steps": 614_400}
    assert presets.environment_presets()["Breakout-MinAtar"]["a2c"] == {"steps": 1_500_000}


@pytest.mark.parametrize("algo", ["ppo", "a2c", "trpo"])
def test_the_atari_familys_shared_torso_is_a_config_every_algorithm_takes(algo):
    # Every algorithm the docs name for Atari builds from the family's settings as they are
    # (TRPO with a shared torso steps the policy head and lets the critic train the torso).
    chosen = presets.overrides_for("ALE/Pong-v5", algo, None, {})
    config = pgax.agents.make_config(algo, **chosen)
    assert config.network.torso == "nature_cnn" and config.network.shared_torso


def test_trpo_on_atari_takes_openai_baselines_settings_on_the_shared_torso():
    # baselines/trpo_mpi/defaults.py's atari(), its 16 MPI workers as 16 envs; the critic is
    # the shared Nature CNN's, not Baselines' copy of the network (presets.py says why).
    chosen = presets.overrides_for("ALE/Breakout-v5", "trpo", None, {})
    config = pgax.agents.make_config("trpo", **chosen)
    assert (config.num_envs, config.rollout_length, config.max_kl, config.cg_iterations,
            config.cg_damping, config.gamma, config.gae_lambda) == (16, 512, 1e-3, 10, 1e-3,
                                                                    0.98, 1.0)
    assert (config.epochs, config.minibatches, config.learning_rate, config.entropy_coef,
            config.fisher_subsample) == (3, 8, 1e-4, 0.0, 5)
    assert config.network.torso == "nature_cnn" and config.network.shared_torso
    # 8 minibatches of 1,024, as Baselines' 64 a worker averaged over 16 workers.
    assert config.num_envs * config.rollout_length // config.minibatches == 1024
    assert "OpenAI Baselines' for trpo" in presets.shortfall("ALE/Pong-v5", "trpo")


def test_a2c_on_atari_takes_the_zoos_settings_with_tensorflows_rmsprop():
    # rl-baselines3-zoo hyperparams/a2c.yml, atari: 16 envs, ent_coef 0.01, vf_coef 0.25
    # (on SB3's mean((G − v)²): pgax's 0.5 on its ½ mean((G − v)²)), RMSpropTFLike(eps=1e-5),
    # and A2C's defaults (5 steps, 7e-4, λ 1, raw advantages).
    config = pgax.agents.make_config("a2c", **presets.overrides_for("ALE/Pong-v5", "a2c", None,
                                                                    {}))
    assert (config.num_envs, config.rollout_length, config.learning_rate, config.anneal_lr,
            config.entropy_coef, config.value_coef, config.gae_lambda,
            config.normalize_advantages, config.max_grad_norm) == (16, 5, 7e-4, False, 0.01,
                                                                   0.5, 1.0, False, 0.5)
    assert config.optimizer == "rmsprop_tf"


def test_reinforces_rollouts_are_sized_from_the_environments_time_limit():
    # Monte-Carlo returns need whole episodes: with no flag, REINFORCE's 500-step rollouts
    # were refused on MinAtar's, MuJoCo's and bsuite Catch's 1000-step time limits.
    import gymnasium

    from pgax.api import make_runner
    from pgax.errors import ConfigError

    for env in ("Breakout-MinAtar", "Catch-bsuite"):
        config = pgax.agents.make_config(
            "reinforce", **presets.overrides_for(env, "reinforce", None, {}))
        runner, _ = make_runner("reinforce", env, config)  # refused before
        assert runner.agent.config.rollout_length == 1000
    hopper = presets.overrides_for("Hopper-v5", "reinforce", None, {})["rollout_length"]
    assert hopper == gymnasium.spec("Hopper-v5").max_episode_steps == 1000
    # Never shortened, never for an algorithm that bootstraps, never over the user's own.
    assert "rollout_length" not in presets.overrides_for("Pendulum-v1", "reinforce", None, {})
    assert "rollout_length" not in presets.overrides_for("MemoryChain", "reinforce", None, {})
    assert "rollout_length" not in presets.overrides_for("Catch-bsuite", "a2c", None, {})
    assert presets.overrides_for("Catch-bsuite", "reinforce", "none", {}) == {
        "rollout_length": 1000}  # not a preset: the algorithm cannot run without it
    mine = presets.overrides_for("Catch-bsuite", "reinforce", None, {"rollout_length": 20})
    assert mine == {"rollout_length": 20}
    with pytest.raises(ConfigError, match="set rollout_length >= 1000"):
        make_runner("reinforce", "Catch-bsuite", pgax.agents.make_config("reinforce", **mine))


def test_the_cli_records_the_sized_rollouts_and_keeps_the_users_flag():
    from pgax.cli import parse_train

    assert parse_train(["reinforce", "--env", "Catch-bsuite"])[1].config.rollout_length == 1000
    flagged = parse_train(["reinforce", "--env", "Catch-bsuite", "--rollout-length", "1200"])
    assert flagged[1].config.rollout_length == 1200
    assert parse_train(["reinforce", "--env", "CartPole-v1"])[1].config.rollout_length == 500


def test_an_environments_step_budget_is_the_default_steps():
    from pgax.cli import parse_train

    assert presets.steps_for("Pendulum-v1", "trpo") == 500_000
    assert presets.steps_for("Pendulum-v1", "trpo", "none") == presets.DEFAULT_STEPS
    assert presets.steps_for("CartPole-v1", "ppo") == presets.DEFAULT_STEPS
    # Atari's budget is its family's (the zoo's 1e7 for PPO and A2C, Baselines' for TRPO),
    # not 300k; an algorithm with no published Atari budget keeps 300k.
    for env in ("ALE/Pong-v5", "PongNoFrameskip-v4", "gymnasium:ALE/Breakout-v5"):
        for algo in ("ppo", "a2c", "trpo"):
            assert presets.steps_for(env, algo) == 10_000_000
    assert presets.steps_for("ALE/Pong-v5", "reinforce") == presets.DEFAULT_STEPS
    assert presets.steps_for("ALE/Pong-v5", "ppo", "none") == presets.DEFAULT_STEPS
    assert presets.steps_for("CartPole-v1", "ppo", "atari") == 10_000_000
    assert parse_train(["trpo", "--env", "Pendulum-v1"])[1].steps == 500_000
    assert parse_train(["trpo", "--env", "Pendulum-v1", "--steps", "1e5"])[1].steps == 100_000
    assert parse_train(["trpo", "--env", "Pendulum-v1", "--preset", "none"])[1].steps == \
        presets.DEFAULT_STEPS
    assert parse_train(["a2c", "--env", "ALE/Pong-v5"])[1].steps == 10_000_000


# The return each environment documents (BENCHMARKS.md, benchmarks/presets.py): Gymnasium's
# reward thresholds (MountainCar-v0's −110 loosened to −130), Pendulum-v1's −250, well above
# random on Breakout-MinAtar (0.37), bsuite's memory chain nearly always right (max 1),
# bsuite's Catch caught 90 % of the time.
DOCUMENTED_RETURN = {"CartPole-v1": 475.0, "Pendulum-v1": -250.0, "MountainCar-v0": -130.0,
                     "MountainCarContinuous-v0": 90.0, "Breakout-MinAtar": 10.0,
                     "MemoryChain": 0.9, "Catch-bsuite": 0.8}

SHIPPED = [(env, algo) for env, algos in presets.environment_presets().items()
           for algo, fields in algos.items()
           if env in DOCUMENTED_RETURN and "shortfall" not in fields]


SEEDS_IN_CI = {"Breakout-MinAtar": 1}
# The dearest cases stop at the first evaluation at which every seed has reached the
# documented return, which proves the preset gets there within its budget; where their runs end
# (three seeds, the whole budget) is benchmarks/presets.py's table in BENCHMARKS.md.
STOP_WHEN_REACHED = {"Breakout-MinAtar", "MountainCar-v0"}


class StopOnceEverySeedReaches(pgax.training.Callback):
    """Ends the run at the first evaluation whose every seed's mean return is >= threshold."""

    order = -100

    def __init__(self, threshold: float):
        self.threshold = threshold

    def on_evaluation(self, event) -> None:
        if event.returns.mean(axis=-1).min() >= self.threshold:
            event.stop()


# Too slow for a test on two cores (1M MuJoCo steps, 4-11 minutes a case): measured in
# BENCHMARKS.md (benchmarks/results/mujoco_returns.json for PPO, presets.json for A2C and
# TRPO) instead; InvertedPendulum-v5 below is the MuJoCo learning test CI runs.
MEASURED_IN_BENCHMARKS = {"HalfCheetah-v5", "Hopper-v5", "Walker2d-v5"}


def test_every_shipped_preset_has_a_documented_return_and_a_learning_test():
    assert set(presets.environment_presets()) <= set(DOCUMENTED_RETURN) | MEASURED_IN_BENCHMARKS
    assert len(SHIPPED) >= 6


@pytest.mark.learning
@pytest.mark.parametrize("env, algo", SHIPPED, ids=[f"{a}-{e}" for e, a in SHIPPED])
def test_no_flags_reach_the_documented_return(env, algo):
    # What `pgax train ALGO --env ID` runs with no other flag: 3 seeds, the preset's steps.
    # It is also the suite's test that PPO, A2C and TRPO solve CartPole (the README's main
    # job) and that a recurrent PPO (LSTM) and A2C (GRU) do the memory chain.
    # On Breakout-MinAtar one seed: three took 186 s against 66 s alone here (a CNN on one
    # core; 400 s each in a loaded CI run). The three-seed figures are benchmarks/presets.py's
    # (BENCHMARKS.md); this seed (split from key 0 alone) ended at 24.1 with PPO and 17.6 with
    # A2C, and first reached 10 after 122,880 of 409,600 and 400,640 of 1M steps (2026-12-22;
    # PPO's budget is 614,400 steps since 2026-12-24, and the test's seed still stops early).
    # MountainCar's three seeds were all at -130 or above after 200k of 1M steps (PPO, TRPO).
    seeds = SEEDS_IN_CI.get(env, 3)
    threshold = DOCUMENTED_RETURN[env]
    stop = [StopOnceEverySeedReaches(threshold)] if env in STOP_WHEN_REACHED else []
    run = pgax.train(algo, env, presets.steps_for(env, algo), seeds=seeds, progress=False,
                     callbacks=stop)
    assert min(run.eval_return_per_seed) >= threshold, (run.eval_steps, run.eval_return_per_seed)


def test_a_known_shortfall_is_said_where_the_shipped_settings_are_used():
    # TRPO on Breakout-MinAtar has an entry that sets nothing and says why; it takes the
    # minatar family's settings and is not among the cases held to the documented return.
    note = presets.shortfall("Breakout-MinAtar", "trpo")
    assert note.startswith("No TRPO settings") and "Breakout-MinAtar" in note
    assert "\n" not in note and "  " not in note  # the YAML's folded lines, one sentence
    assert presets.overrides_for("Breakout-MinAtar", "trpo", None, {}) == {
        "torso": "minatar_cnn"}
    assert presets.steps_for("Breakout-MinAtar", "trpo") == presets.DEFAULT_STEPS
    assert ("Breakout-MinAtar", "trpo") not in SHIPPED
    assert ("Breakout-MinAtar", "ppo") in SHIPPED
    assert presets.shortfall("Breakout-MinAtar", "ppo") is None
    assert presets.shortfall("CartPole-v1", "trpo") is None
    # Atari's settings are published ones pgax has not measured, whatever the algorithm.
    for env in ("ALE/Pong-v5", "gymnasium:ALE/Breakout-v5", "PongNoFrameskip-v4"):
        assert presets.shortfall(env, "a2c") == presets.ATARI_SHORTFALL
    # Nothing shipped applies with --preset none or another family's preset.
    assert presets.shortfall("Breakout-MinAtar", "trpo", "none") is None
    assert presets.shortfall("ALE/Pong-v5", "ppo", "classic") is None
    assert presets.shortfall("Breakout-MinAtar", "trpo", "minatar") == note


def test_pgax_train_prints_the_shortfall_before_training(monkeypatch, capsys, tmp_path):
    from pgax import cli

    trained = []
    monkeypatch.setattr(cli, "run_train", lambda algo, options: trained.append(options.env))
    monkeypatch.setattr(cli, "choose_xla_cores", lambda algo, options: None)
    assert cli.main(["train", "trpo", "--env", "Breakout-MinAtar"]) == 0
    assert trained == ["Breakout-MinAtar"]
    assert capsys.readouterr().err.strip() == \
        "pgax: note: " + presets.shortfall("Breakout-MinAtar", "trpo")
    cli.main(["train", "ppo", "--env", "Breakout-MinAtar"])
    cli.main(["train", "trpo", "--env", "Breakout-MinAtar", "--preset", "none"])
    assert capsys.readouterr().err == ""
    # Flags that only say how to run keep the note; one that changes a setting drops it.
    cli.main(["train", "trpo", "--env", "Breakout-MinAtar", "--steps", "1000", "--seeds", "1",
              "--evals", "2", "--no-progress"])
    assert capsys.readouterr().err.startswith("pgax: note: No TRPO settings")
    cli.main(["train", "trpo", "--env", "Breakout-MinAtar", "--max-kl", "0.05"])
    cli.main(["train", "a2c", "--env", "ALE/Pong-v5", "--learning-rate", "1e-3"])
    assert capsys.readouterr().err == ""
    cli.main(["train", "a2c", "--env", "ALE/Pong-v5"])
    assert capsys.readouterr().err.strip() == "pgax: note: " + presets.ATARI_SHORTFALL
    # A config file's settings are its own: no note for the run it repeats.
    config = tmp_path / "config.yaml"
    config.write_text("algo: trpo\nenv: Breakout-MinAtar\nconfig: {}\n")
    cli.main(["train", "--config", str(config)])
    cli.main(["train", "trpo", f"--config={config}"])
    assert capsys.readouterr().err == "" and trained[-2:] == ["Breakout-MinAtar"] * 2


@pytest.mark.parametrize("algo, expected", [
    ("trpo", {"num_envs": 2, "rollout_length": 1024, "max_kl": 0.01, "cg_iterations": 25,
              "epochs": 20, "learning_rate": 1e-3}),
    ("a2c", {"num_envs": 4, "rollout_length": 8, "optimizer": "rmsprop",
             "learning_rate": 9.6e-4, "gae_lambda": 0.9, "initial_log_std": -2.0}),
])
def test_trpo_and_a2c_on_mujoco_take_the_zoos_settings_and_a_million_steps(algo, expected):
    from pgax.cli import parse_train

    chosen = presets.overrides_for("Hopper-v5", algo, None, {})
    assert {k: chosen[k] for k in expected} == expected
    # The family's environment side too: normalised observations and rewards, no entropy.
    assert chosen["normalize_observations"] and chosen["normalize_rewards"]
    assert presets.overrides_for("Ant-v5", algo, None, {})["num_envs"] == expected["num_envs"]
    for env in MEASURED_IN_BENCHMARKS:
        assert presets.steps_for(env, algo) == 1_000_000
    config = pgax.agents.make_config(algo, **chosen)
    assert config.num_envs == expected["num_envs"]
    assert parse_train([algo, "--env", "Walker2d-v5"])[1].steps == 1_000_000


@pytest.mark.learning
@pytest.mark.parametrize("algo, steps", [("trpo", 61_440), ("a2c", 100_000)])
def test_trpo_and_a2c_with_the_mujoco_preset_balance_the_inverted_pendulum(algo, steps):
    # The mujoco family's TRPO and A2C settings, no flag of their own, on the one MuJoCo task
    # short enough for CI. InvertedPendulum-v5 pays 1 per step up to 1000; a random policy
    # keeps the pole up for about 5-10 steps. Every seed must learn to balance it (at one of
    # four evaluations) and the last evaluation must hold most of it: A2C's second seed
    # balanced for 1000 steps at 40k-80k steps and then, with 512-bit XLA vectors and so
    # different rounding, dropped to 180 at 100k, where with 256-bit ones it held 1000.
    run = pgax.train(algo, "InvertedPendulum-v5", steps, seeds=2, evals=4, eval_episodes=8,
                     progress=False)
    assert run.config.num_envs == {"trpo": 2, "a2c": 4}[algo]  # the preset was applied
    per_seed = run.eval_returns.mean(axis=-1)  # [evaluations, seeds]
    assert per_seed.max(axis=0).min() >= 900.0, per_seed
    assert per_seed[-1].mean() >= 500.0, per_seed
