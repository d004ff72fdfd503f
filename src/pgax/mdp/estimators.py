"""The estimator laboratory: pgax's policy-gradient estimators measured against the exact
gradient of a tabular MDP.

For an episodic TabularMDP, a differentiable policy θ ↦ π_θ[S, A] and a critic v[S], each
estimator ĝ is a function of one episode. `measure` samples N episodes and reports, per
estimator, its bias E ĝ − ∇J₁ (norm and cosine to the true gradient) and its variance per
episode E‖ĝ − E ĝ‖², with the noise floor √(variance / N) that the sampled bias of an unbiased
estimator lies near. Where the expectation has a closed form (`expected_gradient`), the bias is
exact and the sampled mean is checked against it.

The estimators are the advantage weightings of the score ∇ ln π_θ(A_t|S_t) that pgax's agents
use, built from `pgax.core`:

- `reinforce_total`:  G_0 Σ_t ∇ln π_t (Williams 1992);
- `reinforce`:        Σ_t γ^t G_t ∇ln π_t, reward-to-go (S&B eq. 13.8);
- `reinforce_baseline`: Σ_t γ^t (G_t − v(S_t)) ∇ln π_t (S&B eq. 13.11);
- `n_step(n)`:        Σ_t γ^t (G^{(n)}_t − v(S_t)) ∇ln π_t (`core.n_step_returns`);
  n = 1 is the one-step actor-critic's TD error δ_t (S&B §13.5);
- `gae(λ)`:           Σ_t γ^t A^{GAE(λ)}_t ∇ln π_t (`core.gae`, Schulman et al. 2016);
- `ppo(λ)`:           the gradient of PPO's clipped surrogate at ratio 1 (`core.ppo_clip_loss`)
  summed over the episode: Σ_t A^{GAE(λ)}_t ∇ln π_t, without γ^t, as PPO and A2C use it;
- off-policy, from episodes of a behaviour policy μ, with ρ_t = π(A_t|S_t)/μ(A_t|S_t):
  `importance_sampled`: Σ_t γ^t (Π_{k<t} ρ_k) ρ_t (R_{t+1} + γ G^{ρ}_{t+1} − v(S_t)) ∇ln π_t,
  per-decision importance sampling (`core.importance_sampled_n_step_returns`, Precup et al.
  2000), unbiased for ∇J₁ of π; `vtrace(ρ̄)`: IMPALA's Σ_t γ^t ρ̄_t (r_t + γ v_{t+1} − v(S_t))
  ∇ln π_t (`core.vtrace`, Espeholt et al. 2018), which leaves the states as μ visits them.

`value_targets` measures the off-policy value targets themselves: E[v_s | S_s = s] of V-trace
and of per-decision IS against v_π and v_μ (V-trace's fixed point with ρ̄ < ∞ is the value of
π_ρ̄ ∝ min(ρ̄ μ, π), Espeholt et al. 2018, Theorem 1 — a policy that mixes μ and π, whose value
need not lie between v_μ and v_π).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from pgax import core
from pgax.errors import ConfigError
from pgax.mdp.sampling import Episodes, sample_episodes
from pgax.mdp.tabular import (
    TabularMDP,
    _theorem_gradient,
    discounted_state_visitation,
    evaluate,
    expected_rewards,
    policy_gradient,
    state_transition_matrix,
)

ON_POLICY = ("reinforce_total", "reinforce", "reinforce_baseline", "n_step", "gae", "ppo")
OFF_POLICY = ("importance_sampled", "vtrace")


@dataclasses.dataclass(frozen=True)
class Estimator:
    """One estimator: `kind` (ON_POLICY or OFF_POLICY) and its parameter (n, λ or ρ̄)."""

    kind: str
    parameter: float | None = None

    @property
    def label(self) -> str:
        if self.kind == "n_step":
            return "n-step, n = ∞" if math.isinf(self.parameter) else \
                f"n-step, n = {int(self.parameter)}"
        if self.kind in ("gae", "ppo"):
            return f"{self.kind}, λ = {self.parameter:g}"
        if self.kind == "vtrace":
            return f"vtrace, ρ̄ = c̄ = {self.parameter:g}"
        return self.kind

    @property
    def off_policy(self) -> bool:
        return self.kind in OFF_POLICY


@dataclasses.dataclass(frozen=True)
class Measurement:
    """An estimator's bias and variance on `episodes` episodes (gradients flattened)."""

    estimator: Estimator
    true_gradient: np.ndarray
    sampled_mean: np.ndarray
    expected: np.ndarray | None  # the closed-form E ĝ, where one exists
    variance: float  # E‖ĝ − E ĝ‖² per episode (the trace of the covariance)
    episodes: int

    @property
    def noise_floor(self) -> float:
        """√(variance / N): about the norm of the sampled mean's error."""
        return math.sqrt(self.variance / self.episodes)

    @property
    def mean(self) -> np.ndarray:
        """E ĝ: exact where a closed form exists, else the sampled mean."""
        return self.sampled_mean if self.expected is None else self.expected

    @property
    def bias(self) -> float:
        return float(np.linalg.norm(self.mean - self.true_gradient))

    @property
    def sampled_bias(self) -> float:
        return float(np.linalg.norm(self.sampled_mean - self.true_gradient))

    @property
    def cosine(self) -> float:
        """cos(E ĝ, ∇J): negative means the expected update descends J."""
        norms = np.linalg.norm(self.mean) * np.linalg.norm(self.true_gradient)
        return float(self.mean @ self.true_gradient / max(norms, 1e-30))

    def row(self) -> dict:
        return {"estimator": self.estimator.label, "bias": self.bias,
                "bias_squared": self.bias ** 2, "sampled_bias": self.sampled_bias,
                "noise_floor": self.noise_floor, "variance": self.variance,
                "cosine": self.cosine, "episodes": self.episodes}


def _flat(tree) -> np.ndarray:
    return np.concatenate([np.ravel(np.asarray(x)) for x in jax.tree.leaves(tree)])


def _critic(mdp: TabularMDP, critic) -> jnp.ndarray:
    """v[S] with v = 0 at terminal states (an episode's return ends there)."""
    v = jnp.asarray(critic, jnp.float64 if jax.config.jax_enable_x64 else jnp.float32)
    if v.shape != (mdp.num_states,):
        raise ConfigError(f"critic has shape {v.shape}; it must be [{mdp.num_states}], one value "
                          "per state.")
    return jnp.where(jnp.asarray(mdp.terminal_states), 0.0, v)


def exact_gradient(mdp: TabularMDP, policy_fn: Callable, theta) -> np.ndarray:
    """∇_θ J₁ = ∇_θ μ₀ᵀ v_π, flattened (pgax.mdp.policy_gradient)."""
    return _flat(policy_gradient(mdp, policy_fn, theta, "start").autodiff)


def _lambda_action_values(mdp: TabularMDP, policy, critic, lambda_: float):
    """E[G^λ_t | S_t = s, A_t = a] for the λ-return bootstrapping on `critic`:
    q_λ = r + γ P [(1 − λ) v + λ u], u = (I − γλ P_π)⁻¹ (r_π + γ (1 − λ) P_π v), where u(s) is
    E[G^λ_t | S_t = s] (from G^λ_t = R_{t+1} + γ [(1 − λ) v(S_{t+1}) + λ G^λ_{t+1}]). λ = 1
    gives q_π, λ = 0 the one-step r + γ P v."""
    transitions = jnp.asarray(mdp.transitions)
    rewards = jnp.asarray(mdp.rewards)
    p_pi = state_transition_matrix(mdp, policy)
    r_pi = expected_rewards(mdp, policy)
    gamma = mdp.discount
    identity = jnp.eye(mdp.num_states)
    u = jnp.linalg.solve(identity - gamma * lambda_ * p_pi,
                         r_pi + gamma * (1.0 - lambda_) * p_pi @ critic)
    return rewards + gamma * transitions @ ((1.0 - lambda_) * critic + lambda_ * u)


def _n_step_action_values(mdp: TabularMDP, policy, critic, n: int):
    """E[G^{(n)}_t | s, a] = r + γ P T_π^{n−1} v, with T_π v = r_π + γ P_π v."""
    p_pi = state_transition_matrix(mdp, policy)
    r_pi = expected_rewards(mdp, policy)
    v = critic
    for _ in range(n - 1):
        v = r_pi + mdp.discount * p_pi @ v
    return jnp.asarray(mdp.rewards) + mdp.discount * jnp.asarray(mdp.transitions) @ v


def _visits(mdp: TabularMDP, policy):
    """Expected undiscounted visits to each state, μ₀ᵀ (I − P_π)⁻¹ (episodic MDPs)."""
    p_pi = state_transition_matrix(mdp, policy)
    return jnp.linalg.solve((jnp.eye(mdp.num_states) - p_pi).T, jnp.asarray(mdp.initial))


def _expected_gradient_flat(mdp: TabularMDP, policy_fn: Callable, theta, critic,
                            estimator: Estimator) -> jnp.ndarray:
    """`expected_gradient` as a traceable function of `critic` (a jnp vector, vmappable)."""
    policy = policy_fn(theta)
    critic = _critic(mdp, critic)
    kind, parameter = estimator.kind, estimator.parameter
    if kind in ("reinforce_total", "reinforce", "reinforce_baseline") or (
            kind == "n_step" and math.isinf(parameter)):
        q = evaluate(mdp, policy)[1]
    elif kind == "n_step":
        q = _n_step_action_values(mdp, policy, critic, int(parameter))
    else:
        q = _lambda_action_values(mdp, policy, critic, parameter)
    weights = _visits(mdp, policy) if kind == "ppo" else discounted_state_visitation(mdp,
                                                                                      policy)
    gradient = _theorem_gradient(policy_fn, theta, weights[:, None] * q)
    return jnp.concatenate([jnp.ravel(x) for x in jax.tree.leaves(gradient)])


def expected_gradient(mdp: TabularMDP, policy_fn: Callable, theta, critic,
                      estimator: Estimator) -> np.ndarray | None:
    """The closed-form E ĝ of an on-policy estimator (flattened), or None where there is none
    here (the off-policy ones). Every on-policy estimator's expectation is
    Σ_s d(s) Σ_a ∇π(a|s) q̂(s, a): the baseline term vanishes (Σ_a ∇π(a|s) = 0), d is the
    discounted visitation d_γ (γ^t weighting) or the undiscounted visits (PPO, no γ^t), and q̂
    the expected target given (s, a)."""
    if estimator.off_policy:
        return None
    return np.asarray(_expected_gradient_flat(mdp, policy_fn, theta, critic, estimator))


def expected_gradients(mdp: TabularMDP, policy_fn: Callable, theta, critics,
                       estimator: Estimator) -> np.ndarray:
    """`expected_gradient` for each row of `critics` [K, S] at once: [K, D]. One vmapped
    evaluation replaces K calls that would each dispatch every operation again (searching
    100 critics took 100× the time of one)."""
    if estimator.off_policy:
        raise ConfigError(f"{estimator.label} is off-policy; its expectation has no closed "
                          "form here.")
    critics = jnp.asarray(critics, jnp.float64 if jax.config.jax_enable_x64 else jnp.float32)
    if critics.ndim != 2 or critics.shape[1] != mdp.num_states:
        raise ConfigError(f"critics has shape {critics.shape}; it must be [K, "
                          f"{mdp.num_states}], one critic per row.")
    return np.asarray(jax.vmap(
        lambda c: _expected_gradient_flat(mdp, policy_fn, theta, c, estimator))(critics))


# ---- per-episode estimates --------------------------------------------------------------------

def _episode_arrays(mdp: TabularMDP, episodes: Episodes, critic):
    """Time-major [T, N] rewards, discounts γ_t, v(S_t) and v(S_{t+1}) of padded episodes."""
    valid = episodes.valid.T
    next_valid = jnp.concatenate([valid[1:], jnp.zeros_like(valid[:1])])
    values = critic[episodes.states.T] * valid
    next_states = jnp.concatenate([episodes.states.T[1:], episodes.states.T[-1:]])
    next_values = critic[next_states] * next_valid
    discounts = mdp.discount * next_valid  # 0 where the episode ended at step t, or earlier
    return episodes.rewards.T, discounts, values, next_values, valid


@functools.partial(jax.jit, static_argnames=("estimator", "discount"))
def _advantages(estimator: Estimator, discount: float, rewards, discounts, values, next_values,
                valid, ratios=None):
    """The per-step weight w_t [T, N] of the score in Σ_t w_t ∇ln π(A_t|S_t), from the
    time-major arrays of `_episode_arrays`."""
    steps = rewards.shape[0]
    gamma_t = (discount ** jnp.arange(steps))[:, None]
    kind, parameter = estimator.kind, estimator.parameter
    returns = core.discounted_returns(rewards, discounts, jnp.zeros_like(next_values))
    if kind == "reinforce_total":
        return jnp.broadcast_to(returns[0], rewards.shape) * valid
    if kind == "reinforce":
        return gamma_t * returns * valid
    if kind == "reinforce_baseline":
        return gamma_t * (returns - values) * valid
    if kind == "n_step":
        if math.isinf(parameter):
            return gamma_t * (returns - values) * valid
        targets = core.n_step_returns(rewards, discounts, next_values, int(parameter))
        return gamma_t * (targets - values) * valid
    if kind == "gae":
        return gamma_t * core.gae(rewards, discounts, values, next_values, parameter) * valid
    if kind == "ppo":
        return core.gae(rewards, discounts, values, next_values, parameter) * valid
    # Off-policy: padded steps get ratio 1, so they change no product.
    ratios = jnp.where(valid, ratios, 1.0)
    if kind == "importance_sampled":
        g = core.importance_sampled_n_step_returns(rewards, discounts, next_values, ratios,
                                                   steps)
        # g_t = ρ_t (R_{t+1} + γ_t g_{t+1}); the state-distribution correction Π_{k<t} ρ_k.
        before = jnp.concatenate([jnp.ones_like(ratios[:1]),
                                  jnp.cumprod(ratios, axis=0)[:-1]])
        return gamma_t * before * (g - ratios * values) * valid
    out = core.vtrace(rewards, discounts, values, next_values, ratios, clip_rho=parameter,
                      clip_c=parameter)
    return gamma_t * out.pg_advantages * valid


def _scores(policy_fn: Callable, theta):
    """∇_θ ln π_θ(a|s) for every (s, a), flattened: [S, A, D]."""
    flat, unravel = ravel_pytree(theta)

    def log_policy(x):
        return jnp.log(policy_fn(unravel(x)))

    return jax.jacobian(log_policy)(flat)


def _ppo_gradients(policy_fn: Callable, theta, episodes: Episodes, advantages, clip_eps=0.2):
    """Per episode, the gradient at θ_old = θ of PPO's clipped surrogate summed over steps,
    Σ_t min(r_t A_t, clip(r_t) A_t), r_t = π_θ(A_t|S_t)/π_old(A_t|S_t) (`core.ppo_clip_loss`
    is its negative mean over the T slots)."""
    flat, unravel = ravel_pytree(theta)
    old = jnp.log(policy_fn(theta))

    def one(states, actions, advantage, valid):
        def surrogate(x):
            log_probs = jnp.log(policy_fn(unravel(x)))[states, actions]
            ratios = jnp.exp(log_probs - old[states, actions])
            # The loss is a mean over all T slots (padding weighted 0): T times it is the sum.
            return -advantage.shape[0] * core.ppo_clip_loss(ratios, advantage, clip_eps, valid)

        return jax.grad(surrogate)(flat)

    return jax.vmap(one)(episodes.states, episodes.actions, advantages.T, episodes.valid)


def episode_gradients(mdp: TabularMDP, policy_fn: Callable, theta, critic,
                      estimator: Estimator, episodes: Episodes, behaviour=None):
    """ĝ of every episode, [N, D] (D = the size of θ). Off-policy estimators need the
    `behaviour` policy μ[S, A] the episodes were sampled from."""
    critic = _critic(mdp, critic)
    policy = policy_fn(theta)
    ratios = None
    if estimator.off_policy:
        if behaviour is None:
            raise ConfigError(f"{estimator.label} is an off-policy estimator; give the "
                              "behaviour policy the episodes were sampled from.")
        log_ratio = jnp.log(policy) - jnp.log(jnp.asarray(behaviour))
        ratios = jnp.exp(log_ratio[episodes.states, episodes.actions]).T
    advantages = _advantages(estimator, float(mdp.discount),
                             *_episode_arrays(mdp, episodes, critic), ratios)
    if estimator.kind == "ppo":
        return np.asarray(_ppo_gradients(policy_fn, theta, episodes, advantages))
    return np.asarray(_weighted_scores(_scores(policy_fn, theta), episodes.states,
                                       episodes.actions, advantages))


@jax.jit
def _weighted_scores(scores, states, actions, advantages):
    """Σ_t w_t ∇ln π(A_t|S_t) per episode: [N, D]."""
    return jnp.einsum("tn,ntd->nd", advantages, scores[states, actions])


def measure(mdp: TabularMDP, policy_fn: Callable, theta, critic, estimators, key,
            episodes: int = 20_000, max_steps: int = 200, behaviour=None) -> list[Measurement]:
    """Bias and variance of each estimator on the same `episodes` sampled episodes (those of
    `behaviour` for the off-policy ones, of π otherwise)."""
    true = exact_gradient(mdp, policy_fn, theta)
    policy = policy_fn(theta)
    on_key, off_key = jax.random.split(key)
    samples = {False: sample_episodes(mdp, policy, on_key, episodes, max_steps)}
    if any(e.off_policy for e in estimators):
        if behaviour is None:
            raise ConfigError("off-policy estimators need the behaviour policy μ[S, A].")
        samples[True] = sample_episodes(mdp, behaviour, off_key, episodes, max_steps)
    for batch in samples.values():
        if not bool(batch.ended.all()):
            raise ConfigError(f"some episodes had not ended after max_steps = {max_steps}; "
                              "raise max_steps so that every return is complete.")
    results = []
    for estimator in estimators:
        g = episode_gradients(mdp, policy_fn, theta, critic, estimator,
                              samples[estimator.off_policy], behaviour)
        mean = g.mean(axis=0)
        variance = float(np.sum((g - mean) ** 2) / (len(g) - 1))
        results.append(Measurement(estimator, true, mean,
                                   expected_gradient(mdp, policy_fn, theta, critic, estimator),
                                   variance, len(g)))
    return results


def value_targets(mdp: TabularMDP, target, behaviour, critic, key, clip: float,
                  episodes: int = 20_000, max_steps: int = 200) -> dict:
    """The off-policy value targets at the start of `behaviour`'s episodes, against v_π and
    v_μ: V-trace's v_0 with ρ̄ = c̄ = `clip` (λ = 1) and the per-decision IS return G^ρ_0, each
    as (mean, standard error). With clip = ∞ both are unbiased for v_π(S_0); with ρ̄ = c̄ = 1
    and the critic at V-trace's fixed point, V-trace's target is the value of π_ρ̄ ∝ min(μ, π),
    not v_π."""
    critic = _critic(mdp, critic)
    batch = sample_episodes(mdp, behaviour, key, episodes, max_steps)
    if not bool(batch.ended.all()):
        raise ConfigError(f"some episodes had not ended after max_steps = {max_steps}.")
    rewards, discounts, values, next_values, valid = _episode_arrays(mdp, batch, critic)
    log_ratio = jnp.log(jnp.asarray(target)) - jnp.log(jnp.asarray(behaviour))
    ratios = jnp.where(valid, jnp.exp(log_ratio[batch.states, batch.actions]).T, 1.0)
    vtrace_start = core.vtrace(rewards, discounts, values, next_values, ratios,
                               clip_rho=clip, clip_c=clip).targets[0]
    is_start = core.importance_sampled_n_step_returns(rewards, discounts, next_values, ratios,
                                                      rewards.shape[0])[0]
    initial = jnp.asarray(mdp.initial)

    def summary(x):
        x = np.asarray(x)
        return float(x.mean()), float(x.std(ddof=1) / math.sqrt(len(x)))

    return {"vtrace": summary(vtrace_start), "importance_sampled": summary(is_start),
            "v_target": float(initial @ evaluate(mdp, target)[0]),
            "v_behaviour": float(initial @ evaluate(mdp, behaviour)[0])}


__all__ = ["OFF_POLICY", "ON_POLICY", "Estimator", "Measurement", "episode_gradients",
           "exact_gradient", "expected_gradient", "expected_gradients", "measure", "value_targets"]
