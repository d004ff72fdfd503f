"""The lecture's and the textbook's figures, reproducible by name.

    pgax experiment gradient-bandit --runs 2000 --out runs/gradient-bandit

Each experiment writes NAME.png, curves.csv and summary.json ({"curves": {LABEL: {"first",
"final"}}, ...} plus its own keys) to its output directory and prints a table.
"""

from __future__ import annotations

from collections.abc import Callable

from pgax.experiments import (
    aliased_gridworld,
    estimator_bias_variance,
    gradient_bandit,
    off_policy_lag,
    rock_paper_scissors,
    short_corridor,
    td_fixed_points,
)

EXPERIMENTS: dict[str, tuple[Callable, int, str]] = {
    # name: (function, default runs, one line for --help)
    "gradient-bandit": (gradient_bandit.run, 2000,
                        "S&B Fig 2.5: gradient bandit, α 0.1/0.4, with and without baseline"),
    "short-corridor-reinforce": (short_corridor.run_reinforce, 100,
                                 "S&B Fig 13.1: REINFORCE on the short corridor, α = 2^-12..2^-14"),
    "short-corridor-baseline": (short_corridor.run_baseline, 100,
                                "S&B Fig 13.2: REINFORCE against REINFORCE with a baseline"),
    "aliased-gridworld": (aliased_gridworld.run, 100,
                          "the lecture's aliased gridworld: a stochastic policy beats every "
                          "deterministic one"),
    "rock-paper-scissors": (rock_paper_scissors.run, 100,
                            "self-play, an exploiter and a fixed opponent"),
    "gradient-free": (short_corridor.run_gradient_free, 100,
                      "hill climbing and ES against REINFORCE on the same episode budget"),
    "estimator-bias-variance": (estimator_bias_variance.run, 20_000,
                                "bias² and variance of n-step and GAE advantages against the "
                                "exact gradient; --runs is episodes per estimator"),
    "td-fixed-points": (td_fixed_points.run, 100,
                        "semi-gradient TD against the residual gradient on the corridor: "
                        "each reaches its closed-form fixed point"),
    "off-policy-lag": (off_policy_lag.run, 4,
                       "IMPALA with the behaviour policy k updates behind: V-trace, "
                       "importance sampling, no correction"),
}


# Peak memory per run, the slope of the peak resident size between 64 and 512 runs (2 and 6
# for off-policy-lag, 64 and 1024 for td-fixed-points; 2000 and 8000 episodes for
# estimator-bias-variance, whose runs are episodes) measured on Linux with jaxlib 0.10: what
# `runs` is checked against before anything is computed (--runs 100000000 of gradient-bandit
# used to compute for 89 s and die out of memory).
BYTES_PER_RUN = {
    "gradient-bandit": 55e3,
    "short-corridor-reinforce": 146e3,
    "short-corridor-baseline": 214e3,
    "aliased-gridworld": 72e3,
    "rock-paper-scissors": 1.07e6,
    "gradient-free": 279e3,
    "off-policy-lag": 5.6e6,
    "estimator-bias-variance": 304e3,
    "td-fixed-points": 6e3,
}


def run(name: str, runs: int | None = None, out=None, seed: int = 0, show_progress: bool = True):
    """Run experiment `name` and return its summary (also written to `out` when given)."""
    from pgax._checks import check_fits_in_memory
    from pgax.errors import ConfigError

    if name not in EXPERIMENTS:
        raise ConfigError(
            f"experiment {name!r} does not exist; choose one of {', '.join(EXPERIMENTS)}."
        )
    function, default_runs, _ = EXPERIMENTS[name]
    runs = default_runs if runs is None else runs
    if not isinstance(runs, int) or runs < 2:
        raise ConfigError(f"runs is {runs!r}; it must be an integer >= 2 (a mean and a band).")
    per_run = BYTES_PER_RUN[name]
    check_fits_in_memory(runs * per_run, f"runs is {runs:,}: {name} holds about "
                         f"{per_run / 1e3:,.0f} kB per run",
                         lambda available: f"at most {int(available // per_run):,} runs fit")
    return function(runs=runs, seed=seed, out=out, show_progress=show_progress)


__all__ = ["EXPERIMENTS", "run"]
