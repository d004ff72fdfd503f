"""Published default hyper-parameters per environment family, applied by `pgax.train`.

    presets.family("HalfCheetah-v5")                       # "mujoco"
    presets.overrides_for("ALE/Pong-v5", "ppo", None, {})  # the Atari preset for PPO

A family is recognised from the environment id (or named with `preset=`/`--preset`); its
settings are applied under the user's own overrides, which always win. "none" applies nothing
(the algorithm's own defaults, which are PPO's for CartPole).

- classic (CartPole, Acrobot, MountainCar, Pendulum, LunarLander, ...): the algorithm
  defaults, for PPO 8 envs × 128 steps, 4 epochs × 4 minibatches, Adam 1e-3 annealed
  (PureJaxRL's CartPole settings with more envs and a larger step; Huang et al. 2022, arXiv
  2205.09123).
- mujoco (any Gymnasium MuJoCo id: HalfCheetah, Hopper, Walker2d, Ant, Humanoid, ...): PPO
  with 1 env × 2048 steps, 10 epochs × 32 minibatches (64 samples), Adam 3e-4 annealed,
  γ 0.99, λ 0.95, clip 0.2, no entropy bonus, observation and reward normalisation, 64-64 tanh,
  separate torsos (Schulman et al. 2017, arXiv 1707.06347, §6.1; CleanRL
  ppo_continuous_action.py).
- atari (ALE/…-v5, …NoFrameskip-v4, envpool's Atari tasks such as envpool:Pong-v5): PPO
  with 8 envs × 128 steps, 4 epochs × 4 minibatches, Adam 2.5e-4 annealed, clip 0.1, entropy
  0.01, one Nature CNN torso under both heads (Schulman et al. 2017, table 5; CleanRL
  ppo_atari.py).
- minatar (…-MinAtar, gymnax): PPO with 64 envs × 64 steps, 4 epochs × 8 minibatches,
  Adam 5e-3 annealed, entropy 0.01, one MinAtar CNN (Young & Tian 2019) under both heads.
  Tuned on Breakout-MinAtar, these beat PureJaxRL's and rejax's MinAtar settings (128 steps,
  Adam 5e-4, separate torsos) on each of gymnax's four games at 614k steps
  (benchmarks/minatar_ppo_family.py). A2C there: 32 envs × 10 steps, Adam 2.2e-3, entropy
  0.044, λ 0.8, value weight 0.75, one shared CNN (tuned on Breakout, ahead of A2C's defaults
  on all four games).

Over a family's settings lie an environment's own where pgax ships them
(environment_presets.yaml: PPO and TRPO on CartPole-v1, PPO on Pendulum-v1, ...), skipped
with preset "none".

Other algorithms take the family's environment-side settings (normalisation, torso, entropy)
and keep their own optimisation defaults, except A2C on Atari (16 envs × 5 steps,
TensorFlow-style RMSprop 7e-4, the zoo's value weight 0.25 on SB3's loss; Mnih et al. 2016,
SB3 zoo) and TRPO and A2C on MuJoCo (the SB3 zoo's: TRPO 2 envs × 1024 steps, δ 0.01, 25
conjugate-gradient iterations, damping 0.1, the critic by 20 passes of Adam 1e-3; A2C 4 envs
× 8 steps, RMSprop 9.6e-4 annealed, λ 0.9, value coefficient 0.4, raw advantages, σ starting
at e^-2).

An algorithm whose rollouts must hold whole episodes (Monte-Carlo returns: REINFORCE) gets
rollouts as long as the environment's time limit wherever its own are shorter and the user set
no rollout_length (`whole_episode_rollouts`): 1000 steps on MuJoCo, MinAtar and bsuite's Catch.
"""

from __future__ import annotations

import dataclasses
import functools

from pgax.env_ids import is_envpool_atari, parse
from pgax.errors import ConfigError

FAMILIES = ("classic", "mujoco", "atari", "minatar", "none")

_MUJOCO_NAMES = ("HalfCheetah", "Hopper", "Walker2d", "Ant", "Humanoid", "HumanoidStandup",
                 "Swimmer", "Reacher", "Pusher", "InvertedPendulum", "InvertedDoublePendulum")
_CLASSIC_NAMES = ("CartPole", "Acrobot", "MountainCar", "MountainCarContinuous", "Pendulum",
                  "LunarLander", "LunarLanderContinuous")

# Environment-side settings: every algorithm takes these.
_ENVIRONMENT = {
    "classic": {},
    "mujoco": {"normalize_observations": True, "normalize_rewards": True,
               "entropy_coef": 0.0},
    "atari": {"torso": "nature_cnn", "shared_torso": True},
    "minatar": {"torso": "minatar_cnn"},
}

# Optimisation settings of one algorithm in one family.
_ALGORITHM = {
    ("mujoco", "ppo"): {"num_envs": 1, "rollout_length": 2048, "epochs": 10,
                        "minibatches": 32, "learning_rate": 3e-4, "anneal_lr": True,
                        "gamma": 0.99, "gae_lambda": 0.95, "clip_eps": 0.2,
                        "value_coef": 0.5, "max_grad_norm": 0.5, "hidden_sizes": (64, 64),
                        "activation": "tanh", "shared_torso": False},
    ("atari", "ppo"): {"num_envs": 8, "rollout_length": 128, "epochs": 4, "minibatches": 4,
                       "learning_rate": 2.5e-4, "anneal_lr": True, "gamma": 0.99,
                       "gae_lambda": 0.95, "clip_eps": 0.1, "entropy_coef": 0.01,
                       "value_coef": 0.5, "max_grad_norm": 0.5},
    # The zoo's Atari A2C runs Stable-Baselines3's RMSpropTFLike (TensorFlow's RMSProp, as in
    # OpenAI Baselines' A2C): its mean square starts at 1, so the first few hundred updates
    # are far smaller than PyTorch-style RMSProp's (pgax.agents.sgd.optimizer). Its vf_coef
    # 0.25 weighs SB3's value loss mean((G − v)²), which has no ½: pgax's ½ mean((G − v)²)
    # takes 0.5 for the same critic gradient, which on the shared torso sets how much the
    # critic moves the features the policy reads.
    ("atari", "a2c"): {"num_envs": 16, "rollout_length": 5, "optimizer": "rmsprop_tf",
                       "learning_rate": 7e-4, "entropy_coef": 0.01, "value_coef": 0.5},
    ("minatar", "ppo"): {"num_envs": 64, "rollout_length": 64, "epochs": 4,
                         "minibatches": 8, "learning_rate": 5e-3, "entropy_coef": 0.01,
                         "shared_torso": True},
    # Found by `pgax tune a2c` on Breakout-MinAtar (environment_presets.yaml) and ahead of
    # A2C's defaults on all four games at 1M steps (benchmarks/minatar_ppo_family.py --algo a2c).
    ("minatar", "a2c"): {"num_envs": 32, "rollout_length": 10, "optimizer": "adam",
                         "learning_rate": 2.2e-3, "entropy_coef": 0.044, "gae_lambda": 0.8,
                         "value_coef": 0.75, "shared_torso": True},
}
# TRPO on MuJoCo: the RL Baselines3 Zoo's tuned settings for sb3-contrib's TRPO (2 envs ×
# 1024 steps, δ 0.01, 25 CG iterations, damping 0.1, the critic by 20 passes of Adam 1e-3 over
# minibatches of 128; Raffin 2020, rl-baselines3-zoo hyperparams/trpo.yml), with sb3-contrib's
# line search (10 steps shrunk by 0.8 each).
_ALGORITHM[("mujoco", "trpo")] = {
    "num_envs": 2, "rollout_length": 1024, "epochs": 20, "minibatches": 16,
    "learning_rate": 1e-3, "gamma": 0.99, "gae_lambda": 0.95, "max_kl": 0.01,
    "cg_iterations": 25, "cg_damping": 0.1, "line_search_steps": 10, "line_search_shrink": 0.8,
    "hidden_sizes": (64, 64), "activation": "tanh", "shared_torso": False}
# A2C on MuJoCo: the zoo's tuned A2C for the PyBullet locomotion tasks without its
# state-dependent exploration (4 envs × 8 steps, RMSprop 9.6e-4 annealed, λ 0.9, value
# coefficient 0.4, gradient norm 0.5, raw advantages, σ starting at e^-2; rl-baselines3-zoo
# hyperparams/a2c.yml). pgax's value loss has a ½ that SB3's lacks, so its 0.4 is half the
# zoo's critic weight; SB3 itself with the zoo's 0.4 did no better on three seeds
# (benchmarks/mujoco_parity.py, BENCHMARKS.md).
_ALGORITHM[("mujoco", "a2c")] = {
    "num_envs": 4, "rollout_length": 8, "optimizer": "rmsprop", "learning_rate": 9.6e-4,
    "anneal_lr": True, "gamma": 0.99, "gae_lambda": 0.9, "value_coef": 0.4,
    "max_grad_norm": 0.5, "normalize_advantages": False, "initial_log_std": -2.0,
    "hidden_sizes": (64, 64), "activation": "tanh", "shared_torso": False}
# TRPO on Atari: OpenAI Baselines' trpo_mpi settings for Atari (baselines/trpo_mpi/defaults.py,
# run as 16 MPI workers × 512 steps: a natural step every 8,192 steps, δ 0.001, 10 CG
# iterations, damping 1e-3, γ 0.98, λ 1, the critic by 3 passes of Adam 1e-4 in minibatches
# of 64 a worker, the Fisher-vector products on every 5th sample, no entropy bonus). Baselines'
# critic is a copy of the policy's network; here it is the family's shared Nature CNN, which
# the critic trains and the natural step leaves alone (trpo.py): on 2 CPU cores three natural
# steps over a whole Nature CNN had not finished in 421 s (14 GB), where the shared torso took
# 81 s (benchmarks/trpo_atari_torso.py).
_ALGORITHM[("atari", "trpo")] = {
    "num_envs": 16, "rollout_length": 512, "max_kl": 0.001, "cg_iterations": 10,
    "cg_damping": 1e-3, "gamma": 0.98, "gae_lambda": 1.0, "epochs": 3, "minibatches": 8,
    "learning_rate": 1e-4, "entropy_coef": 0.0, "fisher_subsample": 5}
_ALGORITHM[("mujoco", "ppo_kl")] = {k: v for k, v in _ALGORITHM[("mujoco", "ppo")].items()
                                 if k != "clip_eps"}


def family(env) -> str:
    """The family of an environment id ("classic", "mujoco", "atari", "minatar"), or "none"
    for an id it does not recognise or an environment given as an object."""
    if not isinstance(env, str):
        return "none"
    parsed = parse(env)
    name = parsed.name
    if name.startswith("ALE/") or name.endswith("NoFrameskip-v4"):
        return "atari"
    if parsed.source == "envpool" and is_envpool_atari(name):  # imports envpool, for its ids
        return "atari"
    if name.endswith("-MinAtar"):
        return "minatar"
    base = name.rsplit("-v", 1)[0]
    if base in _MUJOCO_NAMES:
        return "mujoco"
    if base in _CLASSIC_NAMES:
        return "classic"
    return "none"


@functools.cache
def environment_presets() -> dict:
    """{environment id: {algorithm: settings}}: the per-environment settings shipped with
    pgax as data (environment_presets.yaml), applied over the family's."""
    from importlib.resources import files

    import yaml

    return yaml.safe_load(files("pgax").joinpath("environment_presets.yaml").read_text()) or {}


def preset(name: str, algo: str) -> dict:
    """The settings of family `name` for `algo`."""
    if name not in FAMILIES:
        raise ConfigError(f"preset is {name!r}; choose one of {', '.join(FAMILIES)}.")
    if name == "none":
        return {}
    return dict(_ENVIRONMENT[name], **_ALGORITHM.get((name, algo), {}))


DEFAULT_STEPS = 300_000
# A family's training budget for one algorithm, where its published settings come with one:
# the RL Baselines3 Zoo's n_timesteps for PPO and A2C on Atari (1e7 agent steps, 4e7 frames),
# as in the runs its benchmark table reports and CleanRL's ppo_atari.py, and OpenAI Baselines'
# num_timesteps for its TRPO on Atari (the same 1e7).
_FAMILY_STEPS = {("atari", "ppo"): 10_000_000, ("atari", "a2c"): 10_000_000,
                 ("atari", "trpo"): 10_000_000}


def _own_presets_apply(env, name: str | None) -> bool:
    """An environment's own settings apply with the automatic preset, or with its family's
    named, never with --preset none (an id of no family, like MemoryChain, has them too)."""
    return isinstance(env, str) and (name is None or (name == family(env) and name != "none"))


def steps_for(env, algo: str, name: str | None = None) -> int:
    """The training budget `pgax train ALGO --env ID` uses without --steps: the
    environment's own (environment_presets.yaml's `steps`), else its family's for the
    algorithm (Atari's 10M for ppo, a2c and trpo; with --preset FAMILY, that family's), else
    DEFAULT_STEPS."""
    if _own_presets_apply(env, name):
        steps = environment_presets().get(parse(env).name, {}).get(algo, {}).get("steps")
        if steps is not None:
            return int(steps)
    chosen = name if name is not None else family(env)
    return _FAMILY_STEPS.get((chosen, algo), DEFAULT_STEPS)


def overrides_for(env, algo: str, name: str | None, overrides: dict) -> dict:
    """The preset of `name` (or of `env`'s family) with the user's `overrides` on top."""
    chosen = preset(name if name is not None else family(env), algo)
    if _own_presets_apply(env, name):
        # The environment's own settings, where it has them, over its family's.
        chosen.update(environment_presets().get(parse(env).name, {}).get(algo, {}))
    # Settings for a field the algorithm's config does not have are dropped, not errors.
    from pgax.agents import algorithms, fields_of

    if algo in algorithms():
        fields = set(fields_of(algo))
        chosen = {k: v for k, v in chosen.items() if k in fields}
    chosen.update(overrides)
    if "rollout_length" not in overrides:
        chosen.update(whole_episode_rollouts(env, algo, chosen))
    return chosen


ATARI_SHORTFALL = (
    "pgax's settings for Atari (the RL Baselines3 Zoo's published ones for ppo and a2c, "
    "OpenAI Baselines' for trpo) have "
    "not yet been measured with pgax to a game's published score (10M steps; see "
    "BENCHMARKS.md in pgax's repository).")


def shortfall(env, algo: str, name: str | None = None) -> str | None:
    """One sentence on what `pgax train ALGO --env ID` is known to lack with its shipped
    settings, or None. From environment_presets.yaml's `shortfall` entry of the environment
    and algorithm (TRPO on Breakout-MinAtar: no settings tried reach the documented return),
    and for the atari family, whose settings pgax has not measured to a game's score. None
    with --preset none (nothing shipped applies) and wherever no shortfall is recorded."""
    if not _own_presets_apply(env, name):
        return None
    recorded = environment_presets().get(parse(env).name, {}).get(algo, {}).get("shortfall")
    if recorded:
        return " ".join(str(recorded).split())
    if family(env) == "atari":
        return ATARI_SHORTFALL
    return None


def whole_episode_rollouts(env, algo: str, chosen: dict) -> dict:
    """{"rollout_length": L} where `algo` learns from whole episodes (its config's EPISODIC)
    and its rollouts, as `chosen` sets them or by default, are shorter than `env`'s time limit
    L; else {}. A Monte-Carlo return needs the episode's end inside the rollout, so a shorter
    rollout would never learn from an episode that runs to the limit (the runner refuses it)."""
    from pgax.agents import algorithms

    known = algorithms().get(algo)
    if known is None or not known.config.EPISODIC:
        return {}
    own = next(f.default for f in dataclasses.fields(known.config) if f.name == "rollout_length")
    limit = episode_limit(env)
    if limit is None or chosen.get("rollout_length", own) >= limit:
        return {}
    return {"rollout_length": limit}


def episode_limit(env) -> int | None:
    """The time limit of environment `env` in steps, where it can be read without making
    environments or starting JAX (the command line asks before it configures XLA): a pgax or
    gymnax id's (pgax.env_ids.EPISODE_LIMITS), an (env, params) pair's
    `max_steps_in_episode`, a Gymnasium id's registered `max_episode_steps`, an envpool
    task's; None for anything else (a factory, an Atari game, an id registered with gymnax at
    run time), where the runner's own check speaks."""
    from pgax.env_ids import EPISODE_LIMITS

    parsed = parse(env)
    if parsed.source == "pair":
        limit = getattr(env[1], "max_steps_in_episode", None)
    elif parsed.source in ("pgax", "gymnax"):
        limit = EPISODE_LIMITS.get(parsed.name)
    elif parsed.source == "gymnasium":  # (an Atari id: not registered yet, or no limit)
        import gymnasium

        spec = gymnasium.registry.get(parsed.name)
        limit = None if spec is None else spec.max_episode_steps
    elif parsed.source == "envpool":
        try:
            import envpool

            limit = envpool.make_spec(parsed.name).config.max_episode_steps
        except Exception:  # not installed, or no such task: the runner names either
            limit = None
    else:
        limit = None
    try:
        limit = int(limit)
    except (TypeError, ValueError, OverflowError):  # None, or an infinite limit
        return None
    return limit if limit > 0 else None
