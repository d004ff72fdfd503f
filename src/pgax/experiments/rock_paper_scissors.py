"""Rock–paper–scissors: why stochastic policies matter, and what self-play does.

1. Self-play: two softmax policies, each updated by the score-function gradient of its own
   payoff (the gradient bandit update, no baseline), simultaneously. The last iterate does not
   settle — it cycles and drifts away from the uniform Nash equilibrium — while the time
   average of the policies approaches uniform (Mertikopoulos, Papadimitriou & Piliouras 2018;
   Freund & Schapire 1999).
2. An exploiter that best-responds to the empirical frequency of the agent's past moves wins
   almost every round against a deterministic player, and only about a third of the rounds
   against a learner whose policy stays mixed.
3. Against a fixed, rock-heavy opponent the learner converges to the deterministic best
   response (paper): with a fixed opponent the problem is a bandit, and a bandit has a
   deterministic optimum.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from pgax.envs import PAYOFF, RockPaperScissors
from pgax.envs.games import PAPER, ROCK
from pgax.experiments._report import Curve, finish, moving_average, new_figure, plot_curves
from pgax.io.progress import run_in_chunks
from pgax.learners import BanditConfig, BanditLearner
from pgax.nets import TabularSoftmax

WINDOW = 100  # rounds in the moving averages of win rates and rewards


def kl_to_uniform(probs):
    """KL(π ‖ uniform) = Σ_a π(a) ln(3 π(a)), along the last axis."""
    probs = jnp.asarray(probs)
    return jnp.sum(jnp.where(probs > 0, probs * jnp.log(3.0 * probs), 0.0), axis=-1)


def _game(opponent: str, rounds: int, learning_rate: float, baseline: str):
    """The game, with one episode spanning all `rounds` (so the exploiter remembers them all),
    and a softmax learner over the three moves."""
    env = RockPaperScissors(opponent=opponent)
    params = env.default_params.replace(max_steps_in_episode=rounds + 1)
    policy = TabularSoftmax(1, 3, state_of=lambda obs: 0)
    learner = BanditLearner(env, policy, BanditConfig(learning_rate=learning_rate,
                                                      baseline=baseline))
    return env, params, policy, learner


def _self_play(runs, rounds, seed, learning_rate, show):
    env, params, policy, learner = _game("self_play", rounds, learning_rate, "none")
    observation = jnp.ones(1)

    def init(key):
        k1, k2, k3, k4 = jax.random.split(key, 4)
        # Start off equilibrium, so there is something to converge (or not).
        first = learner.init(k1, params)._replace(
            policy_params=0.5 * jax.random.normal(k3, (1, 3)))
        second = learner.init(k2, params)._replace(
            policy_params=0.5 * jax.random.normal(k4, (1, 3)))
        _, env_state = env.reset(key, params)
        return first, second, env_state, jnp.zeros((2, 3))

    def play(carry, n):
        def one_round(carry, _):
            first, second, env_state, probability_sum = carry
            key, k1, k2, k3 = jax.random.split(first.key, 4)
            p1 = policy.distribution(first.policy_params, observation)
            p2 = policy.distribution(second.policy_params, observation)
            a1, a2 = p1.sample(seed=k1), p2.sample(seed=k2)
            _, env_state, reward, _, _, _ = env.step(k3, env_state, jnp.stack([a1, a2]), params)
            first = learner.update(first._replace(key=key), observation, a1, reward)
            second = learner.update(second, observation, a2, -reward)
            probability_sum = probability_sum + jnp.stack([p1.probs, p2.probs])
            last = jnp.stack([p1.probs, p2.probs])
            return (first, second, env_state, probability_sum), (last, probability_sum)

        return jax.lax.scan(one_round, carry, length=n)

    carry = jax.vmap(init)(jax.random.split(jax.random.PRNGKey(seed), runs))
    step = jax.jit(jax.vmap(play, (0, None)), static_argnums=1)
    _, (last, sums) = run_in_chunks(step, carry, rounds, max(1, rounds // 10), "self-play",
                                    show=show)
    counts = np.arange(1, rounds + 1)[None, :, None, None]
    average = sums / counts
    return np.asarray(kl_to_uniform(last))[..., 0], np.asarray(kl_to_uniform(average))[..., 0], \
        np.asarray(last)[:, -1, 0]


def _against(opponent, runs, rounds, seed, learning_rate, show, deterministic=False):
    """Returns per-round (agent reward, opponent won) [runs, rounds] and final policies."""
    env, params, policy, learner = _game(opponent, rounds, learning_rate, "average")
    observation = jnp.ones(1)

    def init(key):
        state = learner.init(key, params)
        if deterministic:  # always rock, and never learns
            state = state._replace(policy_params=jnp.array([[50.0, 0.0, 0.0]]))
        _, env_state = env.reset(key, params)
        return state, env_state

    def play(carry, n):
        def one_round(carry, _):
            state, env_state = carry
            key, k1, k2 = jax.random.split(state.key, 3)
            action = policy.distribution(state.policy_params, observation).sample(seed=k1)
            _, env_state, reward, _, _, _ = env.step(k2, env_state, action, params)
            state = state._replace(key=key)
            if not deterministic:
                state = learner.update(state, observation, action, reward)
            return (state, env_state), (reward, reward < 0)

        return jax.lax.scan(one_round, carry, length=n)

    carry = jax.vmap(init)(jax.random.split(jax.random.PRNGKey(seed), runs))
    step = jax.jit(jax.vmap(play, (0, None)), static_argnums=1)
    (state, _), (rewards, opponent_won) = run_in_chunks(
        step, carry, rounds, max(1, rounds // 10), f"vs {opponent}", show=show)
    final = jax.vmap(lambda theta: policy.distribution(theta, observation).probs)(
        state.policy_params)
    return np.asarray(rewards), np.asarray(opponent_won, dtype=np.float64), np.asarray(final)


def run(runs: int = 100, rounds: int = 5000, seed: int = 0, out=None, show_progress=True,
        learning_rate: float = 0.1):
    x = np.arange(1, rounds + 1)
    last_kl, average_kl, last_policies = _self_play(runs, rounds, seed, learning_rate,
                                                    show_progress)
    _, deterministic_lost, _ = _against("exploiter", runs, rounds, seed, learning_rate,
                                        show_progress, deterministic=True)
    _, learner_lost, learner_final = _against("exploiter", runs, rounds, seed, learning_rate,
                                              show_progress)
    fixed_rewards, _, fixed_final = _against("fixed", runs, rounds, seed, learning_rate,
                                             show_progress)
    curves = [
        Curve.over_runs("self-play: last iterate KL(π ‖ uniform)", x, last_kl),
        Curve.over_runs("self-play: time-average KL(π̄ ‖ uniform)", x, average_kl),
        Curve.over_runs("exploiter win rate vs always-rock", x,
                        moving_average(deterministic_lost, WINDOW)),
        Curve.over_runs("exploiter win rate vs learner", x,
                        moving_average(learner_lost, WINDOW)),
        Curve.over_runs("learner reward vs fixed (0.5, 0.3, 0.2) opponent", x,
                        moving_average(fixed_rewards, WINDOW)),
    ]
    tail = max(1, rounds // 10)
    expected_best = float(np.max(PAYOFF @ np.array([0.5, 0.3, 0.2])))
    extras = {
        "runs": runs, "rounds": rounds, "seed": seed, "learning_rate": learning_rate,
        "self_play_average_kl_to_uniform": float(average_kl[:, -1].mean()),
        "self_play_last_kl_to_uniform": float(last_kl[:, -1].mean()),
        "self_play_last_policy_example": last_policies[0].round(3).tolist(),
        "exploiter_win_rate_vs_deterministic": float(deterministic_lost[:, -tail:].mean()),
        "exploiter_win_rate_vs_learned": float(learner_lost[:, -tail:].mean()),
        "exploiter_learner_final_kl_to_uniform": float(kl_to_uniform(learner_final).mean()),
        "fixed_opponent_final_reward": float(fixed_rewards[:, -tail:].mean()),
        "fixed_opponent_best_response_reward": expected_best,
        "fixed_opponent_final_prob_paper": float(fixed_final[:, PAPER].mean()),
        "fixed_opponent_final_prob_rock": float(fixed_final[:, ROCK].mean()),
    }
    figure, axes = new_figure(columns=2)
    plot_curves(axes[0], curves[:2], "round", "KL to uniform (nats)",
                f"Self-play, softmax policy gradient, {runs} runs")
    plot_curves(axes[1], curves[2:], "round", f"moving average over {WINDOW} rounds",
                "Against an exploiter and a fixed opponent")
    rows = {key: extras[key] for key in (
        "self_play_average_kl_to_uniform", "self_play_last_kl_to_uniform",
        "exploiter_win_rate_vs_deterministic", "exploiter_win_rate_vs_learned",
        "fixed_opponent_final_prob_paper")}
    return finish("rock-paper-scissors", out, curves, figure, extras, extra_rows=rows)
