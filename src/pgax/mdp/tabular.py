"""Exact objectives and exact policy gradients of tabular MDPs: pgax's ground truth.

Everything here is a linear solve, differentiable with JAX. For float64 answers run inside
``with jax.enable_x64(True):`` (the tests do). Validation runs on concrete values; inside
`jit`/`grad` traces it is skipped, and `policy_gradient` validates before it differentiates.

Notation (Sutton & Barto 2018, ch. 13): P[s, a, s'] transition probabilities, r[s, a] expected
rewards, γ the discount, μ₀ the start distribution, π[s, a] the policy,
P_π[s, s'] = Σ_a π(a|s) P(s'|s,a), r_π[s] = Σ_a π(a|s) r(s,a).
"""

from __future__ import annotations

import dataclasses
from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from pgax.errors import ConfigError

ObjectiveKind = Literal["start", "average_reward", "average_value"]
OBJECTIVE_KINDS: tuple[str, ...] = ("start", "average_reward", "average_value")
_ROW_TOLERANCE = 1e-5


def _concrete(x) -> np.ndarray | None:
    """The value of `x` as a numpy array, or None when `x` is being traced."""
    if isinstance(x, jax.core.Tracer):
        return None
    return np.asarray(x, dtype=np.float64)


@jax.tree_util.register_pytree_node_class
@dataclasses.dataclass(frozen=True)
class TabularMDP:
    """A finite MDP: transitions[S, A, S'], rewards[S, A], discount γ, initial[S].

    Each row transitions[s, a, :] sums to 1, or to 0 when taking a in s ends the episode.
    A state whose rows are all 0 is terminal (absorbing, value 0 when its rewards are 0); an
    episode that enters it is over. A *continuing* MDP has every row summing to 1.
    """

    transitions: jax.Array
    rewards: jax.Array
    discount: float
    initial: jax.Array

    def __post_init__(self):
        arrays = {f.name: _concrete(getattr(self, f.name)) for f in dataclasses.fields(self)}
        if any(value is None for value in arrays.values()):
            return  # rebuilt inside a trace; validated when it was built concretely
        _validate_mdp(**arrays)
        for name, value in arrays.items():
            object.__setattr__(self, name, value if name != "discount" else float(value))

    @property
    def num_states(self) -> int:
        return int(np.shape(self.transitions)[0])

    @property
    def num_actions(self) -> int:
        return int(np.shape(self.transitions)[1])

    @property
    def is_continuing(self) -> bool:
        """True when no (s, a) ends the episode: every transition row sums to 1."""
        sums = np.asarray(self.transitions).sum(axis=-1)
        return bool(np.all(np.abs(sums - 1.0) <= _ROW_TOLERANCE))

    @property
    def terminal_states(self) -> np.ndarray:
        """Boolean [S]: states whose transition rows are all zero."""
        return np.all(np.asarray(self.transitions).sum(axis=-1) <= _ROW_TOLERANCE, axis=-1)

    def tree_flatten(self):
        return (self.transitions, self.rewards, self.discount, self.initial), None

    @classmethod
    def tree_unflatten(cls, _aux, children):
        mdp = object.__new__(cls)
        for field, value in zip(dataclasses.fields(cls), children, strict=True):
            object.__setattr__(mdp, field.name, value)
        return mdp


def _validate_mdp(transitions, rewards, discount, initial) -> None:
    if transitions.ndim != 3 or transitions.shape[0] != transitions.shape[2]:
        raise ConfigError(
            f"transitions has shape {transitions.shape}; it must be [S, A, S] "
            "(next-state probabilities for every state and action)."
        )
    num_states, num_actions = transitions.shape[:2]
    if num_states < 1 or num_actions < 1:
        raise ConfigError(f"transitions has shape {transitions.shape}; S and A must be >= 1.")
    if rewards.shape != (num_states, num_actions):
        raise ConfigError(
            f"rewards has shape {rewards.shape}; it must be [S, A] = {(num_states, num_actions)}."
        )
    if initial.shape != (num_states,):
        raise ConfigError(f"initial has shape {initial.shape}; it must be [S] = ({num_states},).")
    if not np.all(np.isfinite(transitions)) or np.any(transitions < 0):
        raise ConfigError("transitions has negative or non-finite entries; probabilities are "
                          "finite and >= 0.")
    sums = transitions.sum(axis=-1)
    bad = ~((np.abs(sums - 1.0) <= _ROW_TOLERANCE) | (np.abs(sums) <= _ROW_TOLERANCE))
    if np.any(bad):
        s, a = np.argwhere(bad)[0]
        raise ConfigError(
            f"transitions[{s}, {a}, :] sums to {sums[s, a]:.6g}; each row must sum to 1, or to 0 "
            "when the action ends the episode."
        )
    if not np.all(np.isfinite(rewards)):
        raise ConfigError("rewards has non-finite entries; rewards must be finite numbers.")
    if discount.shape != () or not 0.0 <= float(discount) <= 1.0:
        raise ConfigError(f"discount is {discount}; it must be a number with 0 <= discount <= 1.")
    if np.any(initial < 0) or abs(initial.sum() - 1.0) > _ROW_TOLERANCE:
        raise ConfigError(
            f"initial sums to {initial.sum():.6g} or has negative entries; it must be a "
            "probability distribution over the S states."
        )


def check_policy(mdp: TabularMDP, policy) -> None:
    """Raise ConfigError unless `policy` is a stochastic matrix [S, A] for `mdp` (when concrete):
    π(a|s) ≥ 0 and Σ_a π(a|s) = 1 for every s (Sutton & Barto 2018, §3.5)."""
    value = _concrete(policy)
    if value is None:
        return
    expected = (mdp.num_states, mdp.num_actions)
    if value.shape != expected:
        raise ConfigError(f"policy has shape {value.shape}; it must be [S, A] = {expected}.")
    if not np.all(np.isfinite(value)) or np.any(value < -_ROW_TOLERANCE):
        raise ConfigError("policy has negative or non-finite entries; π(a|s) must be in [0, 1].")
    sums = value.sum(axis=-1)
    bad = np.abs(sums - 1.0) > _ROW_TOLERANCE
    if np.any(bad):
        s = int(np.argmax(bad))
        raise ConfigError(f"policy[{s}, :] sums to {sums[s]:.6g}; each row π(·|s) must sum to 1.")


def state_transition_matrix(mdp: TabularMDP, policy):
    """P_π[s, s'] = Σ_a π(a|s) P(s'|s, a), the state chain under π (S&B eq. 3.4 marginalised)."""
    return jnp.einsum("sa,sat->st", policy, jnp.asarray(mdp.transitions))


def expected_rewards(mdp: TabularMDP, policy):
    """r_π[s] = Σ_a π(a|s) r(s, a), the expected reward under π (S&B eq. 3.5)."""
    return jnp.sum(policy * jnp.asarray(mdp.rewards), axis=-1)


def _check_terminates(mdp: TabularMDP, policy) -> None:
    """With γ = 1 the values are finite only if every episode ends with probability 1."""
    value, discount = _concrete(policy), _concrete(mdp.discount)
    if value is None or discount is None or discount < 1.0 or _concrete(mdp.transitions) is None:
        return
    p_pi = np.einsum("sa,sat->st", value, np.asarray(mdp.transitions))
    radius = np.max(np.abs(np.linalg.eigvals(p_pi))) if p_pi.size else 0.0
    if radius > 1.0 - 1e-9:
        raise ConfigError(
            "discount is 1 but under this policy some episodes never end (I − P_π is singular); "
            "with discount 1 every state must reach a terminal state with probability 1, so "
            "use discount < 1 or a policy and MDP that terminate."
        )


def evaluate(mdp: TabularMDP, policy):
    """Exact v_π and q_π by a linear solve.

        v_π = (I − γ P_π)⁻¹ r_π,     q_π(s, a) = r(s, a) + γ Σ_{s'} P(s'|s, a) v_π(s').

    Source: Sutton & Barto (2018) eqs. 3.14 and 4.4 (Bellman expectation equations).
    Returns (v [S], q [S, A]).
    """
    check_policy(mdp, policy)
    _check_terminates(mdp, policy)
    policy = jnp.asarray(policy)
    num_states = mdp.num_states
    p_pi = state_transition_matrix(mdp, policy)
    v = jnp.linalg.solve(jnp.eye(num_states) - mdp.discount * p_pi, expected_rewards(mdp, policy))
    q = jnp.asarray(mdp.rewards) + mdp.discount * jnp.einsum(
        "sat,t->sa", jnp.asarray(mdp.transitions), v
    )
    return v, q


def discounted_state_visitation(mdp: TabularMDP, policy):
    """d_γ(s) = Σ_t γ^t Pr(S_t = s | S_0 ~ μ₀, π), i.e. d_γᵀ = μ₀ᵀ (I − γ P_π)⁻¹ (unnormalised).

    Source: Sutton & Barto (2018) §13.2 (on-policy distribution, episodic case, eq. 9.2).
    """
    check_policy(mdp, policy)
    _check_terminates(mdp, policy)
    p_pi = state_transition_matrix(mdp, jnp.asarray(policy))
    system = jnp.eye(mdp.num_states) - mdp.discount * p_pi
    return jnp.linalg.solve(system.T, jnp.asarray(mdp.initial))


def _require_unique_stationary(mdp: TabularMDP, policy, kind: str) -> None:
    if _concrete(mdp.transitions) is None:
        return
    if not mdp.is_continuing:
        sums = np.asarray(mdp.transitions).sum(axis=-1)
        s, a = np.argwhere(np.abs(sums - 1.0) > _ROW_TOLERANCE)[0]
        raise ConfigError(
            f"objective '{kind}' needs a continuing MDP with a unique stationary distribution, "
            f"but transitions[{s}, {a}, :] ends the episode; use kind='start' for episodic MDPs."
        )
    value = _concrete(policy)
    if value is None:
        return
    p_pi = np.einsum("sa,sat->st", value, np.asarray(mdp.transitions))
    rank = np.linalg.matrix_rank(np.eye(mdp.num_states) - p_pi, tol=1e-8)
    if rank != mdp.num_states - 1:
        raise ConfigError(
            f"objective '{kind}' needs a unique stationary distribution, but under this policy "
            f"the chain has {mdp.num_states - rank} closed classes; use a policy and MDP with "
            "a single recurrent class, or kind='start'."
        )


def stationary_distribution(mdp: TabularMDP, policy):
    """d_π with d_πᵀ P_π = d_πᵀ and Σ_s d_π(s) = 1 (one balance equation replaced by Σ = 1).

    Needs a continuing MDP whose chain under π has a single recurrent class (then the
    replaced system is non-singular). Source: Sutton & Barto (2018) §10.3, eq. 10.7.
    """
    check_policy(mdp, policy)
    _require_unique_stationary(mdp, policy, "stationary_distribution")
    p_pi = state_transition_matrix(mdp, jnp.asarray(policy))
    num_states = mdp.num_states
    system = (jnp.eye(num_states) - p_pi).T.at[-1].set(1.0)
    rhs = jnp.zeros(num_states).at[-1].set(1.0)
    return jnp.linalg.solve(system, rhs)


def differential_values(mdp: TabularMDP, policy):
    """Average reward J and differential values ṽ, q̃ (Sutton & Barto §10.3, eqs. 10.6–10.9).

        J = d_πᵀ r_π,   ṽ = (I − P_π + 1 d_πᵀ)⁻¹ (r_π − J 1)   (so d_πᵀ ṽ = 0),
        q̃(s, a) = r(s, a) − J + Σ_{s'} P(s'|s, a) ṽ(s').

    Returns (J, ṽ [S], q̃ [S, A]).
    """
    d = stationary_distribution(mdp, policy)
    policy = jnp.asarray(policy)
    r_pi = expected_rewards(mdp, policy)
    average = d @ r_pi
    num_states = mdp.num_states
    fundamental = jnp.eye(num_states) - state_transition_matrix(mdp, policy) + jnp.outer(
        jnp.ones(num_states), d
    )
    v = jnp.linalg.solve(fundamental, r_pi - average)
    q = jnp.asarray(mdp.rewards) - average + jnp.einsum(
        "sat,t->sa", jnp.asarray(mdp.transitions), v
    )
    return average, v, q


def _check_kind(kind: str) -> None:
    if kind not in OBJECTIVE_KINDS:
        raise ConfigError(f"kind is {kind!r}; it must be one of {', '.join(OBJECTIVE_KINDS)}.")


def _check_average_value_discount(mdp: TabularMDP) -> None:
    discount = _concrete(mdp.discount)
    if discount is not None and not discount < 1.0:
        raise ConfigError(
            "objective 'average_value' is d_πᵀv_π = J_avR/(1 − γ), infinite for discount 1; "
            "use discount < 1 or kind='average_reward'."
        )


def objective(mdp: TabularMDP, policy, kind: ObjectiveKind = "start"):
    """The lecture's three objectives, computed exactly.

    - ``"start"``:          J₁(θ)   = μ₀ᵀ v_π                    (start-state value)
    - ``"average_reward"``: J_avR(θ) = Σ_s d_π(s) Σ_a π(a|s) r(s,a) (reward per step)
    - ``"average_value"``:  J_avV(θ) = Σ_s d_π(s) v_π(s)          (= J_avR / (1 − γ))

    d_π is the stationary distribution; the average objectives need a continuing MDP with a
    unique one. Source: Lecture 6 (policy objective functions); Silver's UCL lecture 7.
    """
    _check_kind(kind)
    if kind == "start":
        v, _ = evaluate(mdp, policy)
        return jnp.asarray(mdp.initial) @ v
    d = stationary_distribution(mdp, policy)
    if kind == "average_reward":
        return d @ expected_rewards(mdp, jnp.asarray(policy))
    _check_average_value_discount(mdp)
    v, _ = evaluate(mdp, policy)
    return d @ v


class ExactPolicyGradient(NamedTuple):
    """The exact ∇_θ J computed two independent ways; they must agree."""

    autodiff: object  # a pytree shaped like θ: jax.grad through the linear solves
    theorem: object  # the same pytree from the policy gradient theorem


def _theorem_gradient(policy_fn, theta, weights):
    """Σ_s Σ_a weights[s, a] ∇_θ π_θ(a|s): one vector-Jacobian product of `policy_fn`."""
    _, pullback = jax.vjp(policy_fn, theta)
    (gradient,) = pullback(jax.lax.stop_gradient(weights))
    return gradient


def _concrete_policy(mdp: TabularMDP, policy_fn, theta):
    policy = policy_fn(theta)
    check_policy(mdp, policy)
    return jnp.asarray(policy)


def _theorem_weights(mdp: TabularMDP, policy, kind: str):
    """The weights w[s, a] with ∇J = Σ_{s,a} w[s, a] ∇π(a|s), from the PG theorem for `kind`."""
    if kind == "start":
        # ∇J₁ = Σ_s d_γ(s) Σ_a ∇π(a|s) q_γ(s, a)   (Sutton et al. 2000, Theorem 1; S&B eq. 13.5)
        _, q = evaluate(mdp, policy)
        return discounted_state_visitation(mdp, policy)[:, None] * q
    # ∇J_avR = Σ_s d_π(s) Σ_a ∇π(a|s) q̃(s, a), differential q̃   (Sutton et al. 2000, Thm 1)
    d = stationary_distribution(mdp, policy)
    _, _, q_diff = differential_values(mdp, policy)
    weights = d[:, None] * q_diff
    if kind == "average_value":
        # J_avV = J_avR / (1 − γ) when d_π is stationary, so the gradients scale alike.
        weights = weights / (1.0 - mdp.discount)
    return weights


def policy_gradient(mdp: TabularMDP, policy_fn, theta, kind: ObjectiveKind = "start"):
    """The exact policy gradient ∇_θ J(θ), two independent ways.

    ``autodiff``: `jax.grad` of `objective(mdp, policy_fn(θ), kind)` through the linear solves.
    ``theorem``: the policy gradient theorem, Σ_s d(s) Σ_a ∇π(a|s) Q(s, a), with
      - start:          d = d_γ (μ₀ᵀ(I − γP_π)⁻¹), Q = q_γ;
      - average_reward: d = d_π (stationary), Q = q̃ (differential action values);
      - average_value:  the average-reward gradient divided by (1 − γ).
    Source: Sutton, McAllester, Singh & Mansour (2000), Theorem 1; S&B eq. 13.5 and §13.6.

    Args:
      policy_fn: θ ↦ π[S, A], differentiable (tabular, linear or neural softmax, ...).
      theta: any pytree of parameters.
    Returns:
      ExactPolicyGradient(autodiff, theorem), each a pytree shaped like θ.
    """
    _check_kind(kind)
    policy = _concrete_policy(mdp, policy_fn, theta)
    if kind == "start":
        _check_terminates(mdp, policy)
    else:
        _require_unique_stationary(mdp, policy, kind)
        if kind == "average_value":
            _check_average_value_discount(mdp)
    autodiff = jax.grad(lambda th: objective(mdp, policy_fn(th), kind))(theta)
    theorem = _theorem_gradient(policy_fn, theta, _theorem_weights(mdp, policy, kind))
    return ExactPolicyGradient(autodiff=autodiff, theorem=theorem)


class GradientBias(NamedTuple):
    """How far the usual average-value estimator is from the true gradient."""

    true_gradient: object  # ∇(d_πᵀ v_π), a pytree like θ
    naive_gradient: object  # Σ_s d_π(s) Σ_a ∇π(a|s) q_γ(s, a), a pytree like θ
    bias: object  # naive − true, a pytree like θ
    relative_error: float  # ‖naive − true‖ / ‖true‖
    cosine: float  # cosine of the angle between naive and true


def gradient_bias(mdp: TabularMDP, policy_fn, theta) -> GradientBias:
    """The gap between ∇J_avV and the estimator people use for it, as numbers.

    J_avV = d_πᵀ v_π has gradient ∇J_avR / (1 − γ). The update usually derived for it,
    Σ_s d_π(s) Σ_a ∇π(a|s) q_γ(s, a) (discounted q, on-policy state weighting, no γ^t), is not
    the gradient of this or of any objective in general.
    Source: Nota & Thomas (2020), "Is the policy gradient a gradient?", AAMAS.
    """
    exact = policy_gradient(mdp, policy_fn, theta, "average_value")
    policy = _concrete_policy(mdp, policy_fn, theta)
    _, q = evaluate(mdp, policy)
    d = stationary_distribution(mdp, policy)
    naive = _theorem_gradient(policy_fn, theta, d[:, None] * q)
    true = exact.autodiff
    bias = jax.tree_util.tree_map(jnp.subtract, naive, true)

    def flat(tree):
        return jnp.concatenate([jnp.ravel(x) for x in jax.tree_util.tree_leaves(tree)])

    t, n = flat(true), flat(naive)
    true_norm = jnp.linalg.norm(t)
    relative = float(jnp.linalg.norm(n - t) / jnp.maximum(true_norm, 1e-30))
    cosine = float(n @ t / jnp.maximum(jnp.linalg.norm(n) * true_norm, 1e-30))
    return GradientBias(true, naive, bias, relative, cosine)
