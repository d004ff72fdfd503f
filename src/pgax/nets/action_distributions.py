"""One action distribution per kind of action space, read from a policy head's output.

    dist = distribution_for(spec)                 # spec: pgax.spaces.ActionSpec
    noise = dist.noise(key, (T, B))               # all of a rollout's randomness at once
    actions = dist.sample(outputs, noise[t])      # A ~ π(·|S) from pre-drawn noise
    dist.log_prob(outputs, actions), dist.entropy(outputs), dist.kl(p_outputs, q_outputs)
    dist.greedy(outputs), dist.env_action(actions)

| spec                                 | class              | head output [..., W]       |
|--------------------------------------|--------------------|----------------------------|
| kind "discrete"                      | `Categorical`      | logits h, W = n            |
| kind "multi_discrete"                | `MultiCategorical` | k·m logits, m = max nvec   |
| kind "continuous", bounds "clip"     | `DiagGaussian`     | [μ, ln σ], W = 2·d         |
| kind "continuous", bounds "tanh"     | `TanhGaussian`     | [μ, ln σ], W = 2·d         |

Sampling is a deterministic map of noise drawn beforehand, so a whole rollout's randomness is
one draw and the compiled and host runners act alike: argmax(h + g) with g ~ Gumbel(0, 1)
(the Gumbel-max trick) for the softmax kinds, u = μ + σ·ε with ε ~ N(0, I) for the Gaussian
ones. Both are `location + scale · noise` followed by a map (argmax, or the identity), which is
what the NumPy twins below are written in.

The JAX methods are what agents differentiate and jit (they also accept NumPy arrays, and
return JAX arrays). The host runner acts through the NumPy twins, which take the head split
into (location, scale): `noise_np`, `sample_np`, `greedy_np`, `env_action_np`; they do
NumPy's arithmetic only, so acting on the host costs microseconds per step.
"""

from __future__ import annotations

import abc
import functools

import jax
import jax.numpy as jnp
import numpy as np

from pgax.errors import ConfigError
from pgax.spaces import ActionSpec


class ActionDistribution(abc.ABC):
    """π(·|s) of one kind of action space, as a function of the policy head's output.

    Instances are immutable and compare by their spec, so an agent may hold one as a static
    field. Subclasses define every abstract method below for their kind.
    """

    def __init__(self, spec: ActionSpec):
        self.spec = spec

    def __eq__(self, other):
        return type(other) is type(self) and other.spec == self.spec

    def __hash__(self):
        return hash((type(self).__name__, self.spec))

    def __repr__(self):
        return f"{type(self).__name__}({self.spec!r})"

    # ---- shapes -----------------------------------------------------------------------------

    @property
    @abc.abstractmethod
    def head_size(self) -> int:
        """W, the width of the policy head's output."""

    @property
    @abc.abstractmethod
    def action_shape(self) -> tuple[int, ...]:
        """The shape of one action as agents store it (before `env_action`)."""

    @property
    @abc.abstractmethod
    def action_dtype(self):
        """The dtype of stored actions: int32 choices or float32 vectors."""

    # ---- JAX --------------------------------------------------------------------------------

    @abc.abstractmethod
    def log_prob(self, outputs, actions):
        """ln π(a|s) of stored actions [..., *action_shape] under head outputs [..., W]: [...]."""

    @abc.abstractmethod
    def entropy(self, outputs):
        """H[π(·|s)] [...]."""

    @abc.abstractmethod
    def kl(self, p_outputs, q_outputs):
        """KL(p‖q) [...] between the policies two head outputs describe, in closed form."""

    @abc.abstractmethod
    def noise(self, key, shape: tuple[int, ...]):
        """The randomness of `shape` actions, [*shape, N], drawn in one call."""

    @abc.abstractmethod
    def sample(self, outputs, noise):
        """A ~ π(·|s) [..., *action_shape] from head outputs and `noise` as `noise` draws it."""

    @abc.abstractmethod
    def greedy(self, outputs):
        """The deterministic action of the policy [..., *action_shape]."""

    @abc.abstractmethod
    def env_action(self, action):
        """What the environment is stepped with, from a stored action."""

    # ---- NumPy twins (host acting) ----------------------------------------------------------

    @abc.abstractmethod
    def location_scale_np(self, outputs: np.ndarray):
        """(location, scale) of a head output [..., W]: what `sample_np` and `greedy_np` take."""

    @abc.abstractmethod
    def noise_np(self, rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
        """`noise`'s distribution drawn by a NumPy generator: float32 [*shape, N]."""

    @abc.abstractmethod
    def sample_np(self, location: np.ndarray, scale, noise: np.ndarray) -> np.ndarray:
        """`sample` in NumPy, from the head split into (location, scale)."""

    @abc.abstractmethod
    def greedy_np(self, location: np.ndarray) -> np.ndarray:
        """`greedy` in NumPy, from the head's location."""

    @abc.abstractmethod
    def env_action_np(self, action: np.ndarray) -> np.ndarray:
        """`env_action` in NumPy (float32 for Gaussians, the stored choices for softmaxes)."""


class Categorical(ActionDistribution):
    """A softmax policy over n actions, π(a|s) = exp h(s, a) / Σ_b exp h(s, b) (Sutton & Barto
    2018, eq. 13.2); the head output is the preferences (logits) h(s, ·)."""

    @property
    def head_size(self) -> int:
        return self.spec.num_actions

    @property
    def action_shape(self) -> tuple[int, ...]:
        return ()

    @property
    def action_dtype(self):
        return jnp.int32

    def log_prob(self, outputs, actions):
        """ln π(a|s) = h(s, a) − ln Σ_b exp h(s, b)."""
        log_pi = jax.nn.log_softmax(outputs, axis=-1)
        return jnp.take_along_axis(log_pi, actions[..., None].astype(jnp.int32), axis=-1)[..., 0]

    def entropy(self, outputs):
        """H = −Σ_a π(a|s) ln π(a|s)."""
        log_pi = jax.nn.log_softmax(outputs, axis=-1)
        return -jnp.sum(jnp.exp(log_pi) * log_pi, axis=-1)

    def kl(self, p_outputs, q_outputs):
        """KL(p‖q) = Σ_a p(a) (ln p(a) − ln q(a))."""
        log_p = jax.nn.log_softmax(p_outputs, axis=-1)
        log_q = jax.nn.log_softmax(q_outputs, axis=-1)
        return jnp.sum(jnp.exp(log_p) * (log_p - log_q), axis=-1)

    def noise(self, key, shape):
        """g ~ Gumbel(0, 1) [*shape, W], one per logit."""
        return jax.random.gumbel(key, (*shape, self.spec.num_actions))

    def sample(self, outputs, noise):
        """A = argmax_a (h(s, a) + g_a) with g_a ~ Gumbel(0, 1) i.i.d., which is distributed as
        softmax(h) (the Gumbel-max trick: Gumbel 1954; Maddison et al. 2014, arXiv 1411.0030)."""
        return jnp.argmax(outputs + noise, axis=-1)

    def greedy(self, outputs):
        """argmax_a π(a|s) = argmax_a h(s, a)."""
        return jnp.argmax(outputs, axis=-1)

    def env_action(self, action):
        """The choice itself (an environment's own offset is the host ActionMap's business)."""
        return action

    def location_scale_np(self, outputs):
        return outputs, None

    def noise_np(self, rng, shape):
        return rng.gumbel(size=(*shape, self.spec.num_actions)).astype(np.float32)

    def sample_np(self, location, scale, noise):
        """argmax(h + g); `scale` is unused (a Gumbel-max sample's scale is 1)."""
        return np.argmax(location + noise, axis=-1)

    def greedy_np(self, location):
        return np.argmax(location, axis=-1)

    def env_action_np(self, action):
        return action


class MultiCategorical(ActionDistribution):
    """k independent softmaxes, one per part of a MultiDiscrete(nvec) action:
    π(a|s) = Π_k π_k(a_k|s). The head output [..., k·m] (m = max nvec) is read as k rows of m
    logits (`part_logits`); the choices a part does not have get logit −1e9 (no probability).
    Stored actions are [..., k] ints."""

    def __init__(self, spec: ActionSpec):
        super().__init__(spec)
        width = max(spec.nvec)
        self._valid_np = np.arange(width)[None, :] < np.asarray(spec.nvec)[:, None]

    @property
    def head_size(self) -> int:
        return self.spec.num_actions

    @property
    def action_shape(self) -> tuple[int, ...]:
        return (self.spec.parts,)

    @property
    def action_dtype(self):
        return jnp.int32

    def part_logits(self, outputs):
        """A head output [..., k·m] as k rows of softmax preferences [..., k, m], −1e9 where
        a part has fewer than m choices."""
        spec = self.spec
        parts, width = len(spec.nvec), max(spec.nvec)
        valid = jnp.arange(width)[None, :] < jnp.asarray(spec.nvec)[:, None]
        logits = outputs.reshape((*outputs.shape[:-1], parts, width))
        return jnp.where(valid, logits, -1e9)

    def log_prob(self, outputs, actions):
        """ln π(a|s) = Σ_k ln π_k(a_k|s), each part's as `Categorical.log_prob`."""
        log_pi = jax.nn.log_softmax(self.part_logits(outputs), axis=-1)
        chosen = jnp.take_along_axis(log_pi, actions[..., None].astype(jnp.int32), axis=-1)
        return jnp.sum(chosen[..., 0], axis=-1)

    def entropy(self, outputs):
        """H = Σ_k H[π_k(·|s)]: the entropy of independent parts adds."""
        log_pi = jax.nn.log_softmax(self.part_logits(outputs), axis=-1)
        return -jnp.sum(jnp.exp(log_pi) * log_pi, axis=(-2, -1))

    def kl(self, p_outputs, q_outputs):
        """KL(p‖q) = Σ_k KL(p_k‖q_k): the KL of product distributions adds over factors."""
        log_p = jax.nn.log_softmax(self.part_logits(p_outputs), axis=-1)
        log_q = jax.nn.log_softmax(self.part_logits(q_outputs), axis=-1)
        return jnp.sum(jnp.exp(log_p) * (log_p - log_q), axis=(-2, -1))

    def noise(self, key, shape):
        """g ~ Gumbel(0, 1) [*shape, k·m], one per logit."""
        return jax.random.gumbel(key, (*shape, self.spec.num_actions))

    def sample(self, outputs, noise):
        """A_k = argmax_j (h_k(s, j) + g_kj) per part (Gumbel-max, as `Categorical.sample`)."""
        noise = noise.reshape((*noise.shape[:-1], self.spec.parts, -1))
        return jnp.argmax(self.part_logits(outputs) + noise, axis=-1)

    def greedy(self, outputs):
        """argmax_j h_k(s, j) per part."""
        return jnp.argmax(self.part_logits(outputs), axis=-1)

    def env_action(self, action):
        return action

    def _part_argmax_np(self, values):
        spec = self.spec
        values = values.reshape((*values.shape[:-1], spec.parts, max(spec.nvec)))
        return np.argmax(np.where(self._valid_np, values, -np.inf), axis=-1)

    def location_scale_np(self, outputs):
        return outputs, None

    def noise_np(self, rng, shape):
        return rng.gumbel(size=(*shape, self.spec.num_actions)).astype(np.float32)

    def sample_np(self, location, scale, noise):
        """argmax per part of h + g; `scale` is unused."""
        return self._part_argmax_np(location + noise)

    def greedy_np(self, location):
        return self._part_argmax_np(location)

    def env_action_np(self, action):
        return action


class DiagGaussian(ActionDistribution):
    """N(μ(s), diag σ(s)²) over u ∈ R^d; the head output is [μ, ln σ] [..., 2d].

    bounds "clip" (this class): agents store and score the unbounded sample u, and the
    environment is stepped with clip(u, low, high) (the usual PPO treatment, Schulman et al.
    2017), so the score is that of u and the clipping is no part of the policy's density.
    """

    def __init__(self, spec: ActionSpec):
        super().__init__(spec)
        self._low_np = np.asarray(spec.low, np.float32)
        self._high_np = np.asarray(spec.high, np.float32)

    @property
    def head_size(self) -> int:
        return 2 * self.spec.action_dim

    @property
    def action_shape(self) -> tuple[int, ...]:
        return (self.spec.action_dim,)

    @property
    def action_dtype(self):
        return jnp.float32

    def log_prob(self, outputs, actions):
        """ln N(u; μ, diag σ²) = −½ Σ_i [((u_i − μ_i)/σ_i)² + 2 ln σ_i + ln 2π]
        (Sutton & Barto 2018, eq. 13.18, per dimension)."""
        mean, log_std = jnp.split(outputs, 2, axis=-1)
        z = (actions - mean) * jnp.exp(-log_std)
        return -0.5 * jnp.sum(z**2 + 2.0 * log_std + jnp.log(2.0 * jnp.pi), axis=-1)

    def entropy(self, outputs):
        """H = Σ_i (ln σ_i + ½ ln 2πe)."""
        _, log_std = jnp.split(outputs, 2, axis=-1)
        return jnp.sum(log_std + 0.5 * jnp.log(2.0 * jnp.pi * jnp.e), axis=-1)

    def kl(self, p_outputs, q_outputs):
        """KL(p‖q) = Σ_i [ln(σ_q/σ_p) + (σ_p² + (μ_p − μ_q)²)/(2σ_q²) − ½] for diagonal
        Gaussians. An invertible map of the sample leaves the KL unchanged, so this is exact for
        `TanhGaussian` too."""
        mean_p, log_std_p = jnp.split(p_outputs, 2, axis=-1)
        mean_q, log_std_q = jnp.split(q_outputs, 2, axis=-1)
        var_p, var_q = jnp.exp(2 * log_std_p), jnp.exp(2 * log_std_q)
        terms = log_std_q - log_std_p + (var_p + (mean_p - mean_q) ** 2) / (2 * var_q) - 0.5
        return jnp.sum(terms, axis=-1)

    def noise(self, key, shape):
        """ε ~ N(0, I) [*shape, d]."""
        return jax.random.normal(key, (*shape, self.spec.action_dim))

    def sample(self, outputs, noise):
        """u = μ + σ·ε (the reparameterisation: u ~ N(μ, diag σ²) for ε ~ N(0, I))."""
        mean, log_std = jnp.split(outputs, 2, axis=-1)
        return mean + jnp.exp(log_std) * noise

    def greedy(self, outputs):
        """The mean μ(s), before any bounds (`env_action` maps it into the box)."""
        return jnp.split(outputs, 2, axis=-1)[0]

    def env_action(self, action):
        """clip(u, low, high)."""
        return jnp.clip(action, jnp.asarray(self.spec.low), jnp.asarray(self.spec.high))

    def location_scale_np(self, outputs):
        """(μ, σ) = (first half, exp(second half))."""
        mean, log_std = np.split(np.asarray(outputs), 2, axis=-1)
        return mean, np.exp(log_std)

    def noise_np(self, rng, shape):
        return rng.standard_normal((*shape, self.spec.action_dim), np.float32)

    def sample_np(self, location, scale, noise):
        """u = μ + σ·ε."""
        return location + scale * noise

    def greedy_np(self, location):
        return location

    def env_action_np(self, action):
        # np.clip costs several µs more per call than this on arrays this small.
        return np.minimum(np.maximum(action, self._low_np), self._high_np)


class TanhGaussian(DiagGaussian):
    """A diagonal Gaussian over u squashed into the box: the environment gets
    a = mid + half·tanh(u), mid = (low + high)/2, half = (high − low)/2 (SAC's squashing,
    Haarnoja et al. 2018, arXiv 1801.01290, appendix C). Agents store u, whose head output,
    sampling, greedy action (μ), entropy and KL are the Gaussian's; only the score (by the
    change of variables) and `env_action` differ.
    """

    def __init__(self, spec: ActionSpec):
        super().__init__(spec)
        self._mid_np = 0.5 * (self._low_np + self._high_np)
        self._half_np = 0.5 * (self._high_np - self._low_np)

    def _half_range(self):
        low, high = jnp.asarray(self.spec.low), jnp.asarray(self.spec.high)
        return 0.5 * (low + high), 0.5 * (high - low)

    def log_abs_det(self, pre_tanh):
        """Σ_i ln |da_i/du_i| = Σ_i [ln half_i + ln(1 − tanh² u_i)] (the Jacobian of
        Haarnoja et al. 2018, appendix C, is diagonal), computed with the identity
        ln(1 − tanh² u) = 2 (ln 2 − u − softplus(−2u)), which stays finite for large |u|."""
        _, half = self._half_range()
        log_dtanh = 2.0 * (jnp.log(2.0) - pre_tanh - jax.nn.softplus(-2.0 * pre_tanh))
        return jnp.sum(jnp.log(half) + log_dtanh, axis=-1)

    def log_prob(self, outputs, actions):
        """ln π(a|s) = ln N(u; μ, diag σ²) − Σ_i ln |da_i/du_i| at the stored u (the density
        of the squashed a = mid + half·tanh(u); Haarnoja et al. 2018, appendix C, eq. 21)."""
        return super().log_prob(outputs, actions) - self.log_abs_det(actions)

    def entropy(self, outputs):
        """The entropy of the Gaussian over u, Σ_i (ln σ_i + ½ ln 2πe): it has a closed form and
        rises with σ as the squashed distribution's does; the squashed one has none (SAC
        estimates it by samples instead)."""
        return super().entropy(outputs)

    def env_action(self, action):
        """a = mid + half·tanh(u)."""
        mid, half = self._half_range()
        return mid + half * jnp.tanh(action)

    def env_action_np(self, action):
        return self._mid_np + self._half_np * np.tanh(action)


@functools.lru_cache(maxsize=64)
def distribution_for(spec: ActionSpec) -> ActionDistribution:
    """The action distribution of `spec` (one shared instance per spec)."""
    if spec.kind == "discrete":
        return Categorical(spec)
    if spec.kind == "multi_discrete":
        return MultiCategorical(spec)
    if spec.kind == "continuous":
        if spec.bounds == "tanh":
            return TanhGaussian(spec)
        if spec.bounds == "clip":
            return DiagGaussian(spec)
        raise ConfigError(f"bounds is {spec.bounds!r}; it must be 'clip' or 'tanh'.")
    raise ConfigError(f"the action kind is {spec.kind!r}; it must be 'discrete', "
                      "'continuous' or 'multi_discrete'.")
