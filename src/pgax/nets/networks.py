"""Deep actor-critic networks: torsos, policy heads, a value head, shared or separate torsos.

Every module here maps a *batch* of observations [N, *obs_shape] to outputs [N, ...]:

- torsos: `MLPTorso` (tanh or relu hidden layers) and `CNNTorso` ("nature": the DQN/Atari
  network of Mnih et al. 2015; "minatar": one 3×3 conv layer and a dense layer, Young & Tian
  2019);
- heads: `CategoricalHead` (logits of a softmax policy over preferences), `GaussianHead` (mean
  and ln σ, σ fixed, learned state-independent or learned state-dependent), `ValueHead` (v(s));
- `ActorCriticNetwork`: a policy head and a value head on one shared torso (A3C/A2C's usual
  shape, Mnih et al. 2016) or on two separate torsos (PPO's usual shape for control).

`log_prob`, `entropy` and `greedy_action` read a policy head's output for either action space,
so agents differentiate ln π without knowing which they act in.
Initialisation follows Andrychowicz et al. (2021, arXiv 2006.05990): orthogonal weights, gain √2
in the torso, 0.01 on the policy output (a near-uniform / near-zero-mean first policy) and 1 on
the value output.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Literal

import flax.linen as nn
import jax
import jax.numpy as jnp

from pgax.errors import ConfigError

_ACTIVATIONS = {"tanh": jnp.tanh, "relu": nn.relu}
STD_MODES = ("fixed", "state_independent", "state_dependent")
CORES = ("none", "gru", "lstm")
AUXILIARY_TARGETS = ("reward", "next_observation")


def _orthogonal(gain: float):
    return nn.initializers.orthogonal(gain)


@dataclasses.dataclass(frozen=True)
class ActionSpec:
    """What the policy must output: `num_actions` choices, an `action_dim`-vector in a box, or
    one choice from each of `nvec` sets (MultiDiscrete: independent softmaxes, one per part)."""

    kind: Literal["discrete", "continuous", "multi_discrete"]
    num_actions: int = 0  # head outputs of a softmax policy: n, or len(nvec)·max(nvec)
    action_dim: int = 0
    low: tuple[float, ...] = ()
    high: tuple[float, ...] = ()
    # How a Gaussian sample u reaches the box: "clip" steps the environment with clip(u) and
    # scores u; "tanh" steps it with a = mid + half·tanh(u) and scores a by change of variables.
    bounds: Literal["clip", "tanh"] = "clip"
    nvec: tuple[int, ...] = ()  # MultiDiscrete: the number of choices of each part

    @staticmethod
    def multi_discrete(nvec) -> ActionSpec:
        nvec = tuple(int(n) for n in nvec)
        return ActionSpec("multi_discrete", num_actions=len(nvec) * max(nvec), nvec=nvec)

    @property
    def discrete(self) -> bool:
        """A softmax policy over finitely many actions (Discrete or MultiDiscrete)."""
        return self.kind in ("discrete", "multi_discrete")

    @property
    def parts(self) -> int:
        """Independent categorical parts of an action: len(nvec), else 1."""
        return len(self.nvec) if self.kind == "multi_discrete" else 1


class MLPTorso(nn.Module):
    """x ↦ φ(W_k … φ(W_1 x)): the observation flattened, then dense hidden layers."""

    hidden_sizes: Sequence[int] = (64, 64)
    activation: str = "tanh"
    observation_ndim: int = 1

    @nn.compact
    def __call__(self, observations):
        x = observations.astype(jnp.float32)
        x = x.reshape((*x.shape[: x.ndim - self.observation_ndim], -1))
        act = _ACTIVATIONS[self.activation]
        for size in self.hidden_sizes:
            x = act(nn.Dense(size, kernel_init=_orthogonal(2**0.5))(x))
        return x


class SlicedConv(nn.Module):
    """A VALID convolution, y[n, p, q] = Σ_{i,j,c} x[n, s·p + i, s·q + j, c] K[i, j, c] + b,
    computed as one matmul of the stacked strided slices x[:, i::s, j::s, :] (im2col) with K
    reshaped to [k·k·C, F]. Its parameters are nn.Conv's ("kernel" [k, k, C, F], "bias").

    Why: XLA's CPU backend computes this matmul and its gradient faster than its own
    convolution; the Nature CNN's gradient on 256 frames took 0.28–0.34 s against 0.44–0.48 s
    for lax.conv (the same numbers to float32 rounding; `tests/test_nets.py`).
    """

    features: int
    size: int
    stride: int
    kernel_init: Callable = nn.initializers.lecun_normal()

    @nn.compact
    def __call__(self, x):
        k, s = self.size, self.stride
        channels = x.shape[-1]
        kernel = self.param("kernel", self.kernel_init, (k, k, channels, self.features))
        bias = self.param("bias", nn.initializers.zeros, (self.features,))
        rows = (x.shape[-3] - k) // s + 1
        cols = (x.shape[-2] - k) // s + 1
        patches = jnp.concatenate(
            [x[..., i:i + s * (rows - 1) + 1:s, j:j + s * (cols - 1) + 1:s, :]
             for i in range(k) for j in range(k)], axis=-1)
        return patches @ kernel.reshape(k * k * channels, self.features) + bias


class CNNTorso(nn.Module):
    """Convolutions over [N, H, W, C] images, then a dense layer; relu throughout.

    "nature": 32×8×8/4, 64×4×4/2, 64×3×3/1, dense 512 (Mnih et al. 2015, Nature 518).
    "minatar": 16×3×3/1, dense 128 (Young & Tian 2019, arXiv 1903.03176).
    """

    kind: Literal["nature", "minatar"] = "nature"

    @nn.compact
    def __call__(self, observations):
        x = observations.astype(jnp.float32)
        if self.kind == "nature":
            # Atari frames arrive as uint8 in [0, 255].
            x = x / 255.0
            layers = ((32, 8, 4), (64, 4, 2), (64, 3, 1))
            dense = 512
        else:
            layers = ((16, 3, 1),)
            dense = 128
        for index, (features, size, stride) in enumerate(layers):
            # Named as nn.Conv names them, so parameters and checkpoints keep their paths.
            x = SlicedConv(features, size, stride, kernel_init=_orthogonal(2**0.5),
                           name=f"Conv_{index}")(x)
            x = nn.relu(x)
        x = x.reshape((*x.shape[:-3], -1))
        return nn.relu(nn.Dense(dense, kernel_init=_orthogonal(2**0.5))(x))


class CategoricalHead(nn.Module):
    """Preferences h(s, ·) for a softmax policy π(a|s) ∝ exp h(s, a)."""

    num_actions: int

    @nn.compact
    def __call__(self, features):
        return nn.Dense(self.num_actions, kernel_init=_orthogonal(0.01))(features)


class GaussianHead(nn.Module):
    """Mean μ(s) and ln σ for N(μ(s), diag σ²).

    std "fixed": ln σ = initial_log_std, not learned; "state_independent": one learned ln σ per
    action dimension; "state_dependent": ln σ(s) is a second linear output of the features.
    Returns [N, 2·action_dim]: μ then ln σ.
    """

    action_dim: int
    std: str = "state_independent"
    initial_log_std: float = 0.0

    @nn.compact
    def __call__(self, features):
        mean = nn.Dense(self.action_dim, kernel_init=_orthogonal(0.01))(features)
        if self.std == "state_dependent":
            log_std = nn.Dense(self.action_dim, kernel_init=_orthogonal(0.01),
                               bias_init=nn.initializers.constant(self.initial_log_std))(features)
        elif self.std == "state_independent":
            log_std = self.param("log_std", nn.initializers.constant(self.initial_log_std),
                                 (self.action_dim,))
            log_std = jnp.broadcast_to(log_std, mean.shape)
        else:
            log_std = jnp.full(mean.shape, self.initial_log_std, mean.dtype)
        return jnp.concatenate([mean, log_std], axis=-1)


class ValueHead(nn.Module):
    """v(s) = wᵀφ(s) + b, one scalar per observation."""

    @nn.compact
    def __call__(self, features):
        return nn.Dense(1, kernel_init=_orthogonal(1.0))(features)[..., 0]


@dataclasses.dataclass(frozen=True)
class NetworkConfig:
    """The shape of an actor-critic network; validated on construction."""

    torso: Literal["mlp", "nature_cnn", "minatar_cnn"] = "mlp"
    hidden_sizes: tuple[int, ...] = (64, 64)
    activation: Literal["tanh", "relu"] = "tanh"
    shared_torso: bool = False
    std: Literal["fixed", "state_independent", "state_dependent"] = "state_independent"
    initial_log_std: float = 0.0
    action_bounds: Literal["clip", "tanh"] = "clip"
    core: Literal["none", "gru", "lstm"] = "none"
    core_size: int = 128
    auxiliary: tuple[str, ...] = ()  # any of AUXILIARY_TARGETS

    @property
    def recurrent(self) -> bool:
        return self.core != "none"

    def __post_init__(self):
        if self.torso not in ("mlp", "nature_cnn", "minatar_cnn"):
            raise ConfigError(
                f"torso is {self.torso!r}; it must be 'mlp', 'nature_cnn' or 'minatar_cnn'.")
        sizes = tuple(self.hidden_sizes)
        if any(not isinstance(s, int) or isinstance(s, bool) or s < 1 for s in sizes):
            raise ConfigError(
                f"hidden_sizes is {self.hidden_sizes!r}; it must be a sequence of integers >= 1.")
        object.__setattr__(self, "hidden_sizes", sizes)
        if self.activation not in _ACTIVATIONS:
            raise ConfigError(f"activation is {self.activation!r}; it must be 'tanh' or 'relu'.")
        if self.std not in STD_MODES:
            raise ConfigError(f"std is {self.std!r}; it must be one of {', '.join(STD_MODES)}.")
        if self.core not in CORES:
            raise ConfigError(f"core is {self.core!r}; it must be one of {', '.join(CORES)}.")
        if not isinstance(self.core_size, int) or isinstance(self.core_size, bool) \
                or self.core_size < 1:
            raise ConfigError(f"core_size is {self.core_size!r}; it must be an integer >= 1.")
        if isinstance(self.auxiliary, str):
            object.__setattr__(self, "auxiliary", (self.auxiliary,))
        object.__setattr__(self, "auxiliary", tuple(self.auxiliary))
        unknown = [t for t in self.auxiliary if t not in AUXILIARY_TARGETS]
        if unknown or len(set(self.auxiliary)) != len(self.auxiliary):
            raise ConfigError(
                f"auxiliary is {self.auxiliary!r}; it must list distinct targets from "
                f"{', '.join(AUXILIARY_TARGETS)}.")
        if self.auxiliary and self.recurrent:
            raise ConfigError(
                "auxiliary heads are not implemented on a recurrent core yet; use core='none' "
                "or auxiliary=().")
        if "next_observation" in self.auxiliary and self.torso != "mlp":
            raise ConfigError(
                "auxiliary 'next_observation' predicts the whole observation, which is meant "
                "for vector observations; with an image torso use auxiliary=('reward',).")
        if self.action_bounds not in ("clip", "tanh"):
            raise ConfigError(
                f"action_bounds is {self.action_bounds!r}; it must be 'clip' or 'tanh'.")


def _torso(config: NetworkConfig, observation_ndim: int) -> nn.Module:
    if config.torso == "mlp":
        return MLPTorso(config.hidden_sizes, config.activation, observation_ndim)
    return CNNTorso("nature" if config.torso == "nature_cnn" else "minatar")


class RecurrentCore(nn.Module):
    """`count` independent GRU or LSTM cells (the actor's and the critic's) stepped as one.

    GRU (Cho et al. 2014, as in PyTorch and flax): with [x_r, x_z, x_n] = W_x x + b_x and
    [h_r, h_z, h_n] = W_h h + b_h,
        r = σ(x_r + h_r),  z = σ(x_z + h_z),  n = tanh(x_n + r ⊙ h_n),  h' = (1 − z) ⊙ n + z ⊙ h.
    LSTM (Hochreiter & Schmidhuber 1997): [i, f, g, o] = W_x x + b_x + W_h h,
        c' = σ(f) ⊙ c + σ(i) ⊙ tanh(g),  h' = σ(o) ⊙ tanh(c'),  forget bias starting at 1
        (Jozefowicz et al. 2015).
    `project` computes every cell's W_x x + b_x, which needs no carry, so a whole sequence's
    projections are batched matmuls; only W_h h stays inside the scan over time (the cuDNN
    arrangement). The cells' W_h are stored stacked [count, H, gates·H], and the carries are
    [batch, count, H] (GRU) or a pair of them (LSTM), so the elementwise gate arithmetic of
    both cells is one set of XLA ops per step.
    """

    kind: Literal["gru", "lstm"]
    size: int
    count: int = 1

    def setup(self):
        gates = 3 if self.kind == "gru" else 4
        bias = nn.initializers.zeros
        if self.kind == "lstm":
            def bias(key, shape, dtype=jnp.float32):
                return jnp.zeros(shape, dtype).at[self.size:2 * self.size].set(1.0)
        self.input_projections = [nn.Dense(gates * self.size, bias_init=bias)
                                  for _ in range(self.count)]

        def orthogonal_per_gate(key, shape, dtype=jnp.float32):
            # An orthogonal H×H block per gate and cell, as flax's and PyTorch's cells start;
            # one orthogonal H×(gates·H) matrix would shrink each gate's recurrence by √gates.
            # A Python loop, not vmap: a batched QR inside pgax's lax.map over runs deadlocked
            # jaxlib's CPU runtime (see pgax.api).
            init = nn.initializers.orthogonal()
            keys = iter(jax.random.split(key, self.count * gates))
            return jnp.stack([
                jnp.concatenate([init(next(keys), (self.size, self.size), dtype)
                                 for _ in range(gates)], axis=-1)
                for _ in range(self.count)])

        self.hidden_kernel = self.param("hidden_kernel", orthogonal_per_gate,
                                        (self.count, self.size, gates * self.size))
        if self.kind == "gru":
            self.hidden_bias = self.param("hidden_bias", nn.initializers.zeros,
                                          (self.count, gates * self.size))

    def project(self, features):
        """[..., count, gates·H] from one feature array per cell."""
        return jnp.stack([dense(x) for dense, x in zip(self.input_projections, features,
                                                       strict=True)], axis=-2)

    def _gates(self, carry, projected, hidden):
        """(carry', h') from the projected input W_x x + b_x and the recurrent part W_h h
        (+ b_h), for one cell or all of them at once."""
        if self.kind == "gru":
            x_r, x_z, x_n = jnp.split(projected, 3, axis=-1)
            h_r, h_z, h_n = jnp.split(hidden, 3, axis=-1)
            r = jax.nn.sigmoid(x_r + h_r)
            z = jax.nn.sigmoid(x_z + h_z)
            n = jnp.tanh(x_n + r * h_n)
            h = (1.0 - z) * n + z * carry
            return h, h
        c, _ = carry
        i, f, g, o = jnp.split(projected + hidden, 4, axis=-1)
        c = jax.nn.sigmoid(f) * c + jax.nn.sigmoid(i) * jnp.tanh(g)
        h = jax.nn.sigmoid(o) * jnp.tanh(c)
        return (c, h), h

    def _recurrent_part(self, h, cell: int):
        hidden = h @ self.hidden_kernel[cell]
        return hidden + self.hidden_bias[cell] if self.kind == "gru" else hidden

    def __call__(self, carry, projected):
        """(carry', h'): one step of every cell from the carry and this step's projected input.
        One GEMM per cell: XLA's CPU batched dot (an einsum over cells) and a block-diagonal
        GEMM both measured slower, forward and backward through a 128-step scan."""
        h = carry if self.kind == "gru" else carry[1]
        hidden = jnp.stack([self._recurrent_part(h[..., i, :], i) for i in range(self.count)],
                           axis=-2)
        return self._gates(carry, projected, hidden)

    def step_cell(self, cell: int, carry, features):
        """(carry', h') of one cell alone, from its carry [..., H] (or pair) and its
        features: what a value of the critic's cell needs, without the actor's."""
        h = carry if self.kind == "gru" else carry[1]
        return self._gates(carry, self.input_projections[cell](features),
                           self._recurrent_part(h, cell))


def initial_carry(config: NetworkConfig, batch: int):
    """The zero agent state of `batch` fresh episodes: a GRU's h, or an LSTM's (c, h),
    [batch, cells, H] with one cell (shared torso) or two (the actor's, then the critic's)."""
    zeros = jnp.zeros((batch, 1 if config.shared_torso else 2, config.core_size), jnp.float32)
    return (zeros, zeros) if config.core == "lstm" else zeros


def reset_carry(carry, starts):
    """The recurrent state with every row whose episode starts now (starts[i]) set to zero."""
    def reset(x):
        return jnp.where(starts.reshape(starts.shape + (1,) * (x.ndim - starts.ndim)), 0.0, x)

    return jax.tree.map(reset, carry)


class ActorCriticNetwork(nn.Module):
    """observations [N, *obs] ↦ (policy head output [N, ...], v [N]).

    With a recurrent core (config.core "gru" or "lstm") each torso feeds a GRU (Cho et al.
    2014) or LSTM (Hochreiter & Schmidhuber 1997) cell, so the agent state is
    s_t = f(s_{t−1}, φ(o_t)) (Lecture 6, "agent state"), and the heads read s_t. `step` is one
    time step from a carry; `__call__` and `value` are for feed-forward networks only.
    """

    config: NetworkConfig
    action: ActionSpec
    observation_ndim: int = 1
    observation_size: int = 0  # elements of one observation (for a next-observation head)

    def setup(self):
        if self.action.discrete:
            self.policy_head = CategoricalHead(self.action.num_actions)
        else:
            self.policy_head = GaussianHead(self.action.action_dim, self.config.std,
                                            self.config.initial_log_std)
        self.value_head = ValueHead()
        self.actor_torso = _torso(self.config, self.observation_ndim)
        if not self.config.shared_torso:
            self.critic_torso = _torso(self.config, self.observation_ndim)
        if "reward" in self.config.auxiliary:
            self.reward_head = nn.Dense(1, kernel_init=_orthogonal(1.0))
        if "next_observation" in self.config.auxiliary:
            # Starts near Ŝ_{t+1} = S_t: it predicts the change, which is small and well scaled.
            self.next_observation_head = nn.Dense(self.observation_size,
                                                  kernel_init=_orthogonal(0.01))
        if self.config.recurrent:
            self.core = RecurrentCore(self.config.core, self.config.core_size,
                                      1 if self.config.shared_torso else 2)

    def _features(self, observations):
        actor_features = self.actor_torso(observations)
        critic_features = (actor_features if self.config.shared_torso
                           else self.critic_torso(observations))
        return actor_features, critic_features

    def __call__(self, observations):
        actor_features, critic_features = self._features(observations)
        return self.policy_head(actor_features), self.value_head(critic_features)

    def value(self, observations):
        torso = self.actor_torso if self.config.shared_torso else self.critic_torso
        return self.value_head(torso(observations))

    def with_auxiliary(self, observations, actions):
        """(policy head output, v, predictions): the auxiliary heads read the policy torso's
        features φ(S_t) with the action A_t (one-hot if discrete) and predict R_{t+1} and/or
        the flattened S_{t+1} as S_t + Δ̂(φ, A_t) (Jaderberg et al. 2017, arXiv 1611.05397,
        "UNREAL"; a residual next-state model as in Chua et al. 2018, arXiv 1805.12114;
        Lecture 6, "shared torsos"). Their losses train the torso alongside L_π."""
        actor_features, critic_features = self._features(observations)
        if self.action.kind == "multi_discrete":
            action_input = jax.nn.one_hot(actions, max(self.action.nvec))
            action_input = action_input.reshape((*actions.shape[:-1], -1))
        elif self.action.discrete:
            action_input = jax.nn.one_hot(actions, self.action.num_actions)
        else:
            action_input = actions.reshape((*actions.shape[:-1], -1))
        x = jnp.concatenate([actor_features, jax.lax.stop_gradient(action_input)], axis=-1)
        predictions = {}
        if "reward" in self.config.auxiliary:
            predictions["reward"] = self.reward_head(x)[..., 0]
        if "next_observation" in self.config.auxiliary:
            flat = observations.reshape((*observations.shape[: observations.ndim
                                                             - self.observation_ndim], -1))
            predictions["next_observation"] = (flat.astype(jnp.float32)
                                               + self.next_observation_head(x))
        return self.policy_head(actor_features), self.value_head(critic_features), predictions

    def _torsos(self):
        return (self.actor_torso,) if self.config.shared_torso else (self.actor_torso,
                                                                      self.critic_torso)

    def project(self, observations):
        """The cores' projected inputs W_x φ(o) + b_x [..., cells, gates·H], for any leading
        batch/time dims."""
        return self.core.project([torso(observations) for torso in self._torsos()])

    def recur(self, carry, projected, starts):
        """One step of the cores: (carry', hidden [..., cells, H]); rows with starts[i] begin
        an episode, so their carry is reset to zero before this step's input is read."""
        return self.core(reset_carry(carry, starts), projected)

    def heads(self, hidden):
        """(policy head output, v) from the cores' outputs, for any leading dims."""
        return self.policy_head(hidden[..., 0, :]), self.value_head(hidden[..., -1, :])

    def step(self, carry, observations, starts):
        """One time step: (carry', (policy head output, v))."""
        carry, hidden = self.recur(carry, self.project(observations), starts)
        return carry, self.heads(hidden)

    def step_value(self, carry, observations):
        """v of observations that continue the carry's episodes (no reset), e.g. the true
        final observation of an episode cut by a time limit; batched over any leading dims."""
        torso = self.actor_torso if self.config.shared_torso else self.critic_torso
        critic_carry = jax.tree.map(lambda c: c[..., -1, :], carry)
        _, hidden = self.core.step_cell(self.core.count - 1, critic_carry, torso(observations))
        return self.value_head(hidden)


def _half_range(spec: ActionSpec):
    low, high = jnp.asarray(spec.low), jnp.asarray(spec.high)
    return 0.5 * (low + high), 0.5 * (high - low)


def log_abs_det_squash(spec: ActionSpec, pre_tanh):
    """Σ_i ln |da_i/du_i| for a = mid + half·tanh(u): ln half_i + ln(1 − tanh² u_i), with
    ln(1 − tanh² u) = 2 (ln 2 − u − softplus(−2u)) so that it stays finite for large |u|."""
    _, half = _half_range(spec)
    log_dtanh = 2.0 * (jnp.log(2.0) - pre_tanh - jax.nn.softplus(-2.0 * pre_tanh))
    return jnp.sum(jnp.log(half) + log_dtanh, axis=-1)


def part_logits(spec: ActionSpec, outputs):
    """A MultiDiscrete head output [..., k·m] as k softmax preferences [..., k, m] (m = max
    nvec); the choices a part does not have get −1e9, so they carry no probability."""
    parts, width = len(spec.nvec), max(spec.nvec)
    valid = jnp.arange(width)[None, :] < jnp.asarray(spec.nvec)[:, None]
    logits = outputs.reshape((*outputs.shape[:-1], parts, width))
    return jnp.where(valid, logits, -1e9)


def sample_categorical(spec: ActionSpec, outputs, gumbel_noise):
    """A ~ softmax(h) by Gumbel-max, argmax_a(h(s, a) + g_a) (Gumbel 1954): an int per row,
    or per part [..., k] for MultiDiscrete; `gumbel_noise` has the head output's shape."""
    if spec.kind == "multi_discrete":
        noise = gumbel_noise.reshape((*gumbel_noise.shape[:-1], spec.parts, -1))
        return jnp.argmax(part_logits(spec, outputs) + noise, axis=-1)
    return jnp.argmax(outputs + gumbel_noise, axis=-1)


def log_prob(spec: ActionSpec, outputs, actions):
    """ln π(a|s) from the policy head's output.

    Softmax: ln π(a|s) = h(s, a) − ln Σ_b exp h(s, b) (S&B eq. 13.2). Gaussian:
    ln N(u; μ, diag σ²) = −½ Σ_i [((u_i − μ_i)/σ_i)² + 2 ln σ_i + ln 2π] (S&B eq. 13.18), of
    the unbounded sample u that agents store as their action. With `spec.bounds == "clip"`
    that is the whole score and the runner clips u only when stepping the environment (the
    usual PPO treatment, Schulman et al. 2017). With "tanh" the environment receives
    a = mid + half·tanh(u), and ln π(a|s) = ln N(u; μ, σ²) − Σ_i ln |da_i/du_i| (change of
    variables; Haarnoja et al. 2018, arXiv 1801.01290, appendix C). MultiDiscrete: the parts
    are independent, so ln π(a|s) = Σ_k ln π_k(a_k|s).
    """
    if spec.kind == "multi_discrete":
        log_pi = jax.nn.log_softmax(part_logits(spec, outputs), axis=-1)
        chosen = jnp.take_along_axis(log_pi, actions[..., None].astype(jnp.int32), axis=-1)
        return jnp.sum(chosen[..., 0], axis=-1)
    if spec.discrete:
        log_pi = jax.nn.log_softmax(outputs, axis=-1)
        return jnp.take_along_axis(log_pi, actions[..., None].astype(jnp.int32), axis=-1)[..., 0]
    mean, log_std = jnp.split(outputs, 2, axis=-1)
    z = (actions - mean) * jnp.exp(-log_std)
    gaussian = -0.5 * jnp.sum(z**2 + 2.0 * log_std + jnp.log(2.0 * jnp.pi), axis=-1)
    if spec.bounds == "tanh":
        return gaussian - log_abs_det_squash(spec, actions)
    return gaussian


def entropy(spec: ActionSpec, outputs):
    """H[π(·|s)]: −Σ_a π(a|s) ln π(a|s), or Σ_i (ln σ_i + ½ ln 2πe) for a Gaussian.

    With tanh bounds this is the entropy of the Gaussian over u, which has a closed form and
    rises with σ as the squashed distribution's does; the squashed one has none (SAC
    estimates it by samples instead). MultiDiscrete: the sum of the parts' entropies."""
    if spec.kind == "multi_discrete":
        log_pi = jax.nn.log_softmax(part_logits(spec, outputs), axis=-1)
        return -jnp.sum(jnp.exp(log_pi) * log_pi, axis=(-2, -1))
    if spec.discrete:
        log_pi = jax.nn.log_softmax(outputs, axis=-1)
        return -jnp.sum(jnp.exp(log_pi) * log_pi, axis=-1)
    _, log_std = jnp.split(outputs, 2, axis=-1)
    return jnp.sum(log_std + 0.5 * jnp.log(2.0 * jnp.pi * jnp.e), axis=-1)


def kl_divergence(spec: ActionSpec, p_outputs, q_outputs):
    """KL(p‖q) between the policies two head outputs describe, in closed form.

    An invertible map of the sample (tanh bounds) leaves the KL unchanged, so the Gaussian
    formula is exact for squashed policies too.

    Softmax: Σ_a p(a) (ln p(a) − ln q(a)). Diagonal Gaussians:
    Σ_i [ ln(σ_q/σ_p) + (σ_p² + (μ_p − μ_q)²)/(2σ_q²) − ½ ]. MultiDiscrete: the sum over
    the independent parts.
    """
    if spec.kind == "multi_discrete":
        log_p = jax.nn.log_softmax(part_logits(spec, p_outputs), axis=-1)
        log_q = jax.nn.log_softmax(part_logits(spec, q_outputs), axis=-1)
        return jnp.sum(jnp.exp(log_p) * (log_p - log_q), axis=(-2, -1))
    if spec.discrete:
        log_p = jax.nn.log_softmax(p_outputs, axis=-1)
        log_q = jax.nn.log_softmax(q_outputs, axis=-1)
        return jnp.sum(jnp.exp(log_p) * (log_p - log_q), axis=-1)
    mean_p, log_std_p = jnp.split(p_outputs, 2, axis=-1)
    mean_q, log_std_q = jnp.split(q_outputs, 2, axis=-1)
    var_p, var_q = jnp.exp(2 * log_std_p), jnp.exp(2 * log_std_q)
    terms = log_std_q - log_std_p + (var_p + (mean_p - mean_q) ** 2) / (2 * var_q) - 0.5
    return jnp.sum(terms, axis=-1)


def greedy_action(spec: ActionSpec, outputs):
    """argmax_a π(a|s) for a softmax policy (per part for MultiDiscrete); the mean μ(s)
    (before any bounds) for a Gaussian."""
    if spec.kind == "multi_discrete":
        return jnp.argmax(part_logits(spec, outputs), axis=-1)
    if spec.discrete:
        return jnp.argmax(outputs, axis=-1)
    return jnp.split(outputs, 2, axis=-1)[0]


def env_action(spec: ActionSpec, action):
    """What the environment is stepped with: a discrete action as it is, a Gaussian sample u
    clipped to the box ("clip") or mapped into it by mid + half·tanh(u) ("tanh")."""
    if spec.discrete:
        return action
    if spec.bounds == "tanh":
        mid, half = _half_range(spec)
        return mid + half * jnp.tanh(action)
    return jnp.clip(action, jnp.asarray(spec.low), jnp.asarray(spec.high))


def count_parameters(params) -> int:
    return int(sum(x.size for x in jax.tree.leaves(params)))
