"""The one actor-critic code path that A2C, REINFORCE-with-baseline and PPO share.

An agent is a frozen `ActorCriticConfig` plus pure functions (DESIGN.md, "agents"):

    agent = ActorCriticAgent(config, action_spec, observation_shape)
    state = agent.init(key, total_iterations)
    action, extras = agent.act(state, observations, noise)
    state, metrics = agent.update(state, batch, key)

The update, for a rollout of T steps from B environments (Lecture 6, "advantage actor-critic";
Schulman et al. 2016 and 2017):

1. v(S_{t+1}) of every *true* next observation, so a time-limit cut bootstraps instead of
   ending the return (DESIGN.md conventions);
2. advantages A_t by GAE(λ) (`returns="gae"`; λ = 1 over the rollout is A2C's n-step return)
   or the Monte-Carlo return minus the baseline (`returns="monte_carlo"`: only steps whose
   episode ends inside the rollout are used, so every G_t is a full return), and value targets
   G_t = A_t + v(S_t);
3. `epochs` passes over the batch in `minibatches` shuffled minibatches, each one gradient step
   on  L = L_π + c_v L_v − c_H H[π],  with
   L_π = −mean(sg(A) ln π(A|S))                 (`surrogate="log_prob"`, A2C / REINFORCE), or
   L_π = −mean(min(r A, clip(r, 1±ε) A))         (`surrogate="ratio"`, PPO; ε=None: −mean(r A)),
   r = π(A|S)/π_old(A|S), plus β·mean KL(π_old(·|S)‖π(·|S)) when `kl_coef` β > 0 (PPO's KL
   penalty; with `kl_target` d_targ, β halves or doubles after each update by the adaptive
   rule of Schulman et al. 2017, §4). At r = 1 the gradients of the two surrogates are
   equal, which is why PPO with one epoch, one minibatch and no clipping performs exactly
   A2C's update (Huang et al. 2022, arXiv 2205.09123).

Numeric hyper-parameters that may differ between vmapped runs (a sweep) live in the state
(`Hyper`), not in the static config.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp
import optax
from jax.flatten_util import ravel_pytree

from pgax._checks import (
    check_choice,
    check_count,
    check_discount,
    check_non_negative,
    check_step_size,
)
from pgax.core.losses import (
    adaptive_kl_coefficient,
    entropy_loss,
    policy_gradient_loss,
    ppo_clip_loss,
    td_value_loss,
)
from pgax.core.normalization import RunningMeanStd, running_mean_std
from pgax.core.returns import gae
from pgax.errors import ConfigError
from pgax.nets.networks import (
    ActionSpec,
    ActorCriticNetwork,
    NetworkConfig,
    entropy,
    initial_carry,
    kl_divergence,
    log_prob,
    sample_categorical,
)

SWEEPABLE = ("learning_rate", "gamma", "gae_lambda", "entropy_coef", "value_coef")


@dataclasses.dataclass(frozen=True)
class ActorCriticConfig(NetworkConfig):
    """Every hyper-parameter of the shared actor-critic path (PPO's defaults for CartPole);
    the network's fields (torso, hidden_sizes, activation, shared_torso, std,
    initial_log_std) come from NetworkConfig, so all of them are flat overrides."""

    num_envs: int = 16
    rollout_length: int = 128
    epochs: int = 4
    minibatches: int = 4
    learning_rate: float = 2.5e-4
    anneal_lr: bool = True
    optimizer: Literal["adam", "rmsprop", "sgd"] = "adam"
    gamma: float = 0.99
    gae_lambda: float = 0.95
    returns: Literal["gae", "monte_carlo"] = "gae"
    surrogate: Literal["ratio", "log_prob"] = "ratio"
    clip_eps: float | None = 0.2
    value_clip_eps: float | None = None
    normalize_advantages: bool = True
    entropy_coef: float = 0.01
    value_coef: float = 0.5
    max_grad_norm: float | None = 0.5
    normalize_observations: bool = False
    normalize_rewards: bool = False
    kl_coef: float = 0.0
    kl_target: float | None = None
    kl_reference: Literal["old", "fixed"] = "old"
    cacla_variance: bool = False
    cacla_variance_rate: float = 0.001
    auxiliary_coef: float = 1.0
    sequence_length: int | None = None  # recurrent training sequences; None: whole rollouts

    def __post_init__(self):
        super().__post_init__()
        for name in ("num_envs", "rollout_length", "epochs", "minibatches"):
            check_count(name, getattr(self, name))
        check_step_size("learning_rate", self.learning_rate)
        check_discount("gamma", self.gamma)
        check_discount("gae_lambda", self.gae_lambda)
        check_choice("optimizer", self.optimizer, ("adam", "rmsprop", "sgd"))
        check_choice("returns", self.returns, ("gae", "monte_carlo"))
        check_choice("surrogate", self.surrogate, ("ratio", "log_prob", "cacla", "trpo"))
        if self.surrogate == "trpo" and (self.shared_torso or self.clip_eps is not None):
            raise ConfigError(
                "surrogate='trpo' takes a natural-gradient step on the actor alone and "
                "regresses the critic apart; it needs shared_torso=False and clip_eps=None.")
        if self.surrogate == "cacla" and (self.clip_eps is not None
                                          or self.normalize_advantages):
            raise ConfigError(
                "surrogate='cacla' moves the mean towards actions whose TD error is positive; "
                "it needs clip_eps=None and normalize_advantages=False.")
        check_step_size("cacla_variance_rate", self.cacla_variance_rate)
        check_step_size("clip_eps", self.clip_eps, allow_none=True)
        check_step_size("value_clip_eps", self.value_clip_eps, allow_none=True)
        check_step_size("max_grad_norm", self.max_grad_norm, allow_none=True)
        check_non_negative("entropy_coef", self.entropy_coef)
        check_non_negative("value_coef", self.value_coef)
        check_non_negative("kl_coef", self.kl_coef)
        check_non_negative("auxiliary_coef", self.auxiliary_coef)
        check_step_size("kl_target", self.kl_target, allow_none=True)
        check_choice("kl_reference", self.kl_reference, ("old", "fixed"))
        if self.kl_target is not None and self.kl_coef <= 0:
            raise ConfigError(
                f"kl_target is {self.kl_target!r} with kl_coef {self.kl_coef!r}; the adaptive "
                "rule halves or doubles β, so it needs a starting kl_coef > 0.")
        if self.surrogate == "log_prob" and self.clip_eps is not None:
            raise ConfigError(
                f"clip_eps is {self.clip_eps!r} with surrogate='log_prob'; clipping acts on the "
                "probability ratio, so it needs surrogate='ratio' (or set clip_eps=None).")
        if self.recurrent and self.surrogate in ("trpo", "cacla"):
            raise ConfigError(
                f"core is {self.core!r}; recurrent cores are for the policy-gradient surrogates "
                "(ppo, ppo_kl, a2c, reinforce, kl_pg), not surrogate="
                f"{self.surrogate!r}; use core='none'.")
        if self.sequence_length is not None:
            check_count("sequence_length", self.sequence_length)
            if self.rollout_length % self.sequence_length:
                raise ConfigError(
                    f"sequence_length is {self.sequence_length}; it must divide rollout_length "
                    f"= {self.rollout_length} so that the rollout cuts into whole sequences.")
        sequences = self.num_envs * (self.rollout_length // (self.sequence_length
                                                             or self.rollout_length))
        if self.recurrent and sequences % self.minibatches:
            raise ConfigError(
                f"minibatches is {self.minibatches} with a recurrent core; a minibatch is a set "
                f"of whole sequences, so it must divide their number, num_envs × "
                f"rollout_length / sequence_length = {sequences}.")
        batch = self.num_envs * self.rollout_length
        if batch % self.minibatches:
            raise ConfigError(
                f"minibatches is {self.minibatches}; it must divide num_envs × rollout_length "
                f"= {batch} so that every minibatch has the same size.")

    @property
    def network(self) -> NetworkConfig:
        return NetworkConfig(self.torso, self.hidden_sizes, self.activation, self.shared_torso,
                             self.std, self.initial_log_std, self.action_bounds, self.core,
                             self.core_size, self.auxiliary)

    @property
    def steps_per_iteration(self) -> int:
        return self.num_envs * self.rollout_length

    @property
    def hyper(self) -> dict[str, float]:
        return {name: float(getattr(self, name)) for name in SWEEPABLE}


class Hyper(NamedTuple):
    """Per-run numeric hyper-parameters (arrays, so runs with different values vmap together)."""

    learning_rate: jax.Array
    gamma: jax.Array
    gae_lambda: jax.Array
    entropy_coef: jax.Array
    value_coef: jax.Array
    total_updates: jax.Array


class AgentState(NamedTuple):
    params: object
    opt_state: object
    observation_stats: RunningMeanStd
    return_stats: RunningMeanStd
    updates: jax.Array  # gradient steps taken so far
    hyper: Hyper
    kl_coef: jax.Array  # β of the KL penalty; changes when the adaptive rule is on
    td_variance: jax.Array  # CACLA+Var's running variance of the TD error
    reference_params: object  # the fixed reference policy of kl_reference="fixed", else ()


class Minibatch(NamedTuple):
    """What one gradient step reads: flat [N, ...] samples, or for a recurrent agent whole
    sequences [T, b, ...] with their starts and the carries they began from [b, ...]."""

    observations: jax.Array
    actions: jax.Array
    log_probs: jax.Array  # ln π_old(A|S)
    values: jax.Array  # v_old(S)
    advantages: jax.Array
    targets: jax.Array
    weights: jax.Array
    policy_outputs: jax.Array  # π_old's head output
    starts: jax.Array | None = None
    initial_carry: object = ()
    rewards: jax.Array | None = None  # targets of the auxiliary heads
    next_observations: jax.Array | None = None


def _flat(x, sequences: bool):
    """[T, b, ...] → [T·b, ...] for sequence minibatches; flat ones pass through."""
    return x.reshape((-1, *x.shape[2:])) if sequences else x


class Batch(NamedTuple):
    """A rollout, time-major [T, B, ...]; observations already normalised as the agent saw them."""

    observations: jax.Array
    actions: jax.Array
    log_probs: jax.Array
    values: jax.Array
    rewards: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    next_observations: jax.Array  # the true S_{t+1}, before any automatic reset
    policy_outputs: jax.Array  # π_old's head output at S_t (for the exact KL to π_old)
    # Recurrent agents only: S_t begins an episode (the carry was reset before reading it),
    # the carry after S_t [T, B, ...] (before any reset), and the carry entering the
    # rollout [B, ...].
    starts: jax.Array | None = None
    carries: object = ()
    initial_carry: object = ()
    # 0 where the slot holds no transition: an environment that resets on the step after an
    # episode ends (envpool) spends that step returning its first observation. The runner
    # marks such a step terminated, so no return crosses it, and it gets weight 0.
    valid: jax.Array | None = None


def complete_episode_mask(terminated, truncated):
    """1 where the step's episode ends (terminates or is cut) at or after it, inside the rollout.

    m_t = max(d_t, m_{t+1}) with m_T = 0: a reverse cumulative "or" of the episode ends, so a
    Monte-Carlo return G_t is used only when all of it was observed.
    """
    ends = jnp.logical_or(terminated, truncated).astype(jnp.float32)
    return jax.lax.cummax(ends, axis=0, reverse=True)


def epoch_orders(key, epochs: int, size: int):
    """[epochs, size] sample orders: each row a permutation, each minibatch a uniform subset.

    One uniformly random permutation π (an argsort of random bits; ties have probability
    about size²/2³³) is read with a random stride per epoch: row e is
    π[(s_e·i + o_e) mod size] with s_e coprime to size. Any fixed set of distinct positions of
    a uniform permutation is a uniform random subset, so every minibatch of every epoch is
    one, and each row still partitions the batch. One sort per update instead of one per
    epoch: XLA's CPU sort is the dearest op of a small PPO update.
    """
    perm_key, stride_key, offset_key = jax.random.split(key, 3)
    permutation = jnp.argsort(jax.random.bits(perm_key, (size,), jnp.uint32))
    coprime = jnp.asarray([s for s in range(1, size + 1) if math.gcd(s, size) == 1][:4096])
    strides = jax.random.choice(stride_key, coprime, (epochs,))
    offsets = jax.random.randint(offset_key, (epochs,), 0, size)
    positions = (strides[:, None] * jnp.arange(size)[None, :] + offsets[:, None]) % size
    return permutation[positions]


def explained_variance(values, targets):
    """1 − Var[G − v]/Var[G]: 1 for a perfect critic, 0 for a constant one."""
    var = jnp.var(targets)
    return jnp.where(var > 0, 1.0 - jnp.var(targets - values) / var, jnp.nan)


@dataclasses.dataclass(frozen=True)
class ActorCriticAgent:
    config: ActorCriticConfig
    action_spec: ActionSpec
    observation_shape: tuple[int, ...]

    @property
    def network(self) -> ActorCriticNetwork:
        return ActorCriticNetwork(self.config.network, self.action_spec,
                                  len(self.observation_shape),
                                  int(math.prod(self.observation_shape)))

    def _base_optimizer(self) -> optax.GradientTransformation:
        # eps=1e-5 as in the PPO and A2C reference implementations (Huang et al. 2022, detail 3).
        if self.config.optimizer == "adam":
            return optax.scale_by_adam(eps=1e-5)
        if self.config.optimizer == "sgd":
            return optax.identity()  # θ ← θ − α ∇L: the plain steps of the original CACLA
        return optax.scale_by_rms(decay=0.99, eps=1e-5)

    def updates_per_iteration(self) -> int:
        return self.config.epochs * self.config.minibatches

    @property
    def recurrent(self) -> bool:
        return self.config.recurrent

    def initial_carry(self, batch: int):
        """The agent state s_0 of `batch` fresh episodes: () for a feed-forward agent."""
        if not self.recurrent:
            return ()
        return initial_carry(self.config.network, batch)

    def init(self, key, total_iterations: int, hyper: dict | None = None) -> AgentState:
        observation = jnp.zeros((1, *self.observation_shape), jnp.float32)
        if self.recurrent:
            params = self.network.init(key, self.initial_carry(1), observation,
                                       jnp.ones(1, bool), method=ActorCriticNetwork.step)
        elif self.config.auxiliary:
            params = self.network.init(key, observation, self._dummy_actions(1),
                                       method=ActorCriticNetwork.with_auxiliary)
        else:
            params = self.network.init(key, observation)
        values = dict(self.config.hyper, **(hyper or {}))
        total = total_iterations * self.updates_per_iteration()
        return AgentState(
            params=params,
            opt_state=self._base_optimizer().init(ravel_pytree(params)[0]),
            observation_stats=running_mean_std(self.observation_shape),
            return_stats=running_mean_std(),
            updates=jnp.zeros((), jnp.int32),
            hyper=Hyper(**{k: jnp.asarray(values[k], jnp.float32) for k in SWEEPABLE},
                        total_updates=jnp.asarray(total, jnp.float32)),
            kl_coef=jnp.asarray(self.config.kl_coef, jnp.float32),
            td_variance=jnp.ones((), jnp.float32),
            reference_params=params if self.config.kl_reference == "fixed" else (),
        )

    def policy_outputs(self, params, observations):
        return self.network.apply(params, observations)

    def _dummy_actions(self, batch: int):
        if self.action_spec.kind == "multi_discrete":
            return jnp.zeros((batch, self.action_spec.parts), jnp.int32)
        if self.action_spec.discrete:
            return jnp.zeros(batch, jnp.int32)
        return jnp.zeros((batch, self.action_spec.action_dim), jnp.float32)

    def step_outputs(self, params, carry, observations, starts):
        """(carry', (policy head output, v)) of one time step; feed-forward agents carry ()."""
        if not self.recurrent:
            return carry, self.policy_outputs(params, observations)
        return self.network.apply(params, carry, observations, starts,
                                  method=ActorCriticNetwork.step)

    def sequence_outputs(self, params, initial_carry, observations, starts):
        """Head outputs and values [T, B, ...] of whole sequences [T, B, *obs], with the carry
        reset wherever starts[t, b]. The torsos, input projections and heads run once over
        all T·B observations; only the cores' W_h h recursion is a lax.scan over time."""
        network = self.network
        # Torsos and heads on [T·B, ...]: XLA's CPU dot over two leading dims, and its
        # kernel gradient, run far slower than one GEMM (PPO-LSTM16 23k → 26k steps/s).
        leading = observations.shape[:2]
        flat = observations.reshape((-1, *observations.shape[2:]))
        projected = network.apply(params, flat, method=ActorCriticNetwork.project)
        projected = projected.reshape((*leading, *projected.shape[1:]))

        def step(carry, xs):
            return network.apply(params, carry, *xs, method=ActorCriticNetwork.recur)

        _, hidden = jax.lax.scan(step, initial_carry, (projected, starts))
        outputs, values = network.apply(params, hidden.reshape((-1, *hidden.shape[2:])),
                                        method=ActorCriticNetwork.heads)
        return (outputs.reshape((*leading, *outputs.shape[1:])),
                values.reshape(leading))

    def act_step(self, state: AgentState, carry, observations, starts, noise):
        """(carry', (A, ln π(A|S), v(S), head output)) for one step of a batch of episodes."""
        carry, (outputs, values) = self.step_outputs(state.params, carry, observations, starts)
        return carry, self.sample_actions(outputs, values, noise)

    def act(self, state: AgentState, observations, noise):
        """Sample A ~ π(·|S) from pre-drawn noise (Gumbel for softmax, N(0, 1) for Gaussian);
        feed-forward agents only (recurrent ones use `act_step`)."""
        return self.sample_actions(*self.policy_outputs(state.params, observations), noise)

    def sample_actions(self, outputs, values, noise):
        """(A, ln π(A|S), v, head output) with A drawn from the head output by `noise`."""
        if self.action_spec.discrete:
            actions = sample_categorical(self.action_spec, outputs, noise)
        else:
            mean, log_std = jnp.split(outputs, 2, axis=-1)
            actions = mean + jnp.exp(log_std) * noise
        return actions, log_prob(self.action_spec, outputs, actions), values, outputs

    def action_noise(self, key, shape: tuple[int, ...]):
        """The randomness for a rollout's actions, [*shape, A], drawn in one call."""
        if self.action_spec.discrete:
            return jax.random.gumbel(key, (*shape, self.action_spec.num_actions))
        return jax.random.normal(key, (*shape, self.action_spec.action_dim))

    # ---- the update -------------------------------------------------------------------------

    def advantages(self, state: AgentState, batch: Batch):
        """(A_t, G_t, weights): advantages, value targets and per-step sample weights."""
        if self.recurrent:
            # v(S_{t+1}) from the carry after S_t, all T·B of them in one batched call: the
            # same numbers the critic would give stepping on, and the true final observation
            # of an episode cut by a time limit gets its own value.
            # Flattened to [T·B, ...] first: XLA's CPU dot contracting over two leading dims
            # (the kernel's gradient of a [T, B, F] input) is far slower than one GEMM.
            leading = batch.rewards.shape
            carries = jax.tree.map(lambda c: c.reshape((-1, *c.shape[2:])), batch.carries)
            next_values = jax.lax.stop_gradient(self.network.apply(
                state.params, carries,
                batch.next_observations.reshape((-1, *self.observation_shape)),
                method=ActorCriticNetwork.step_value)).reshape(leading)
        else:
            network = self.network
            flat = batch.next_observations.reshape((-1, *self.observation_shape))
            next_values = network.apply(state.params, flat, method=network.value)
            next_values = jax.lax.stop_gradient(next_values.reshape(batch.rewards.shape))
        hyper = state.hyper
        discounts = hyper.gamma * (1.0 - batch.terminated.astype(jnp.float32))
        lam = 1.0 if self.config.returns == "monte_carlo" else hyper.gae_lambda
        advantages = gae(batch.rewards, discounts, batch.values, next_values, lam,
                         truncated=batch.truncated.astype(jnp.float32))
        targets = advantages + batch.values
        if self.config.returns == "monte_carlo":
            mask = complete_episode_mask(batch.terminated, batch.truncated)
        else:
            mask = jnp.ones_like(advantages)
        if batch.valid is not None:
            mask = mask * batch.valid.astype(jnp.float32)
        return advantages, targets, mask

    def minibatch_outputs(self, params, minibatch):
        """Head outputs and values of a minibatch's observations under `params`, flat [N, ...].

        Feed-forward: one batched call. Recurrent: the minibatch holds whole sequences
        [T, b, ...] with their starts and initial carry, replayed by `sequence_outputs`."""
        if not self.recurrent:
            return self.policy_outputs(params, minibatch.observations)
        outputs, values = self.sequence_outputs(params, minibatch.initial_carry,
                                                minibatch.observations, minibatch.starts)
        return outputs.reshape((-1, *outputs.shape[2:])), values.reshape(-1)

    def reference_outputs(self, reference_params, minibatch):
        """The head output the KL penalty compares with: π_old's, or the fixed reference's."""
        if self.config.kl_reference == "fixed":
            return jax.lax.stop_gradient(
                self.minibatch_outputs(reference_params, minibatch)[0])
        return _flat(minibatch.policy_outputs, self.recurrent)

    def loss(self, params, hyper: Hyper, minibatch: Minibatch, kl_coef=0.0,
             reference_params=()):
        """L = L_π + c_v L_v − c_H H[π] (+ β KL) on one minibatch; returns (L, metrics)."""
        reference = self.reference_outputs(reference_params, minibatch)
        if not self.config.auxiliary:
            outputs, values = self.minibatch_outputs(params, minibatch)
            return self.loss_terms(outputs, values, hyper, minibatch, kl_coef, reference)
        outputs, values, predictions = self.network.apply(
            params, minibatch.observations, minibatch.actions,
            method=ActorCriticNetwork.with_auxiliary)
        total, metrics = self.loss_terms(outputs, values, hyper, minibatch, kl_coef, reference)
        auxiliary = self.auxiliary_losses(predictions, minibatch)
        total = total + self.config.auxiliary_coef * sum(auxiliary.values())
        return total, dict(metrics, **{f"auxiliary_{k}_loss": v for k, v in auxiliary.items()})

    def auxiliary_losses(self, predictions, minibatch: Minibatch):
        """Mean squared errors of the auxiliary predictions: ½(R̂ − R_{t+1})² and
        ½ mean_i(Ŝ_{t+1,i} − S_{t+1,i})² over the observation's elements (normalised the
        way the agent sees them)."""
        losses = {}
        if "reward" in predictions:
            losses["reward"] = 0.5 * jnp.mean((predictions["reward"] - minibatch.rewards) ** 2)
        if "next_observation" in predictions:
            target = minibatch.next_observations.reshape(
                (minibatch.next_observations.shape[0], -1))
            losses["next_observation"] = 0.5 * jnp.mean(
                (predictions["next_observation"] - target) ** 2)
        return losses

    def loss_terms(self, outputs, values, hyper: Hyper, minibatch: Minibatch, kl_coef,
                   reference_outputs):
        """The loss from the current head outputs and values [N, ...] of the minibatch's
        samples, however they were computed (one call, or replayed sequences)."""
        recurrent = self.recurrent
        actions, old_log_probs, old_values, advantages, targets, weights = (
            _flat(x, recurrent) for x in (minibatch.actions, minibatch.log_probs,
                                          minibatch.values, minibatch.advantages,
                                          minibatch.targets, minibatch.weights))
        old_outputs = reference_outputs
        log_probs = log_prob(self.action_spec, outputs, actions)
        # weights sum to the minibatch size, so every weighted mean is a mean over used samples.
        weights = weights * weights.size / jnp.maximum(jnp.sum(weights), 1.0)
        if self.config.normalize_advantages:
            mean = jnp.mean(advantages * weights)
            std = jnp.sqrt(jnp.mean(weights * (advantages - mean) ** 2))
            advantages = (advantages - mean) / (std + 1e-8)
        log_ratio = log_probs - old_log_probs
        ratio = jnp.exp(log_ratio)
        if self.config.surrogate == "trpo":
            policy_loss = jnp.zeros(())  # the actor moved by its trust-region step already
        elif self.config.surrogate == "cacla":
            # advantages hold CACLA's gate: 0 where δ ≤ 0, else 1 (or ⌈δ/√var⌉ with Var).
            mean = jnp.split(outputs, 2, axis=-1)[0]
            squared = jnp.sum((jax.lax.stop_gradient(actions) - mean) ** 2, axis=-1)
            policy_loss = 0.5 * jnp.mean(weights * jax.lax.stop_gradient(advantages) * squared)
        elif self.config.surrogate == "log_prob":
            policy_loss = policy_gradient_loss(log_probs, advantages, weights)
        elif self.config.clip_eps is None:
            policy_loss = -jnp.mean(weights * ratio * jax.lax.stop_gradient(advantages))
        else:
            policy_loss = ppo_clip_loss(ratio, advantages, self.config.clip_eps, weights)
        if self.config.value_clip_eps is None:
            value_loss = td_value_loss(values, targets, weights)
        else:
            eps = self.config.value_clip_eps
            clipped = old_values + jnp.clip(values - old_values, -eps, eps)
            value_loss = 0.5 * jnp.mean(weights * jnp.maximum(
                (values - targets) ** 2, (clipped - jax.lax.stop_gradient(targets)) ** 2))
        entropies = entropy(self.action_spec, outputs)
        kl = jnp.mean(weights * kl_divergence(self.action_spec,
                                              jax.lax.stop_gradient(old_outputs), outputs))
        total = (policy_loss + hyper.value_coef * value_loss
                 + hyper.entropy_coef * entropy_loss(entropies, weights))
        if self.config.kl_coef > 0:
            total = total + kl_coef * kl
        metrics = {
            "policy_loss": policy_loss,
            "value_loss": value_loss,
            "entropy": jnp.mean(weights * entropies),
            # KL(π_old‖π) ≈ E[(r − 1) − ln r] (Schulman's unbiased, non-negative estimator).
            "approx_kl": jnp.mean(weights * ((ratio - 1.0) - log_ratio)),
            "kl": kl,
            "clip_fraction": (jnp.mean(weights * (jnp.abs(ratio - 1.0) > self.config.clip_eps))
                              if self.config.clip_eps is not None else jnp.zeros(())),
        }
        return total, metrics

    def cacla_gate(self, state: AgentState, deltas):
        """CACLA's actor weights from the TD errors δ_t (van Hasselt & Wiering 2007).

        CACLA: 1 where δ_t > 0, else 0 — the actor moves towards the action taken only when
        it turned out better than expected. CACLA+Var: var ← (1 − β) var + β δ², here once per
        batch with the batch's mean δ², and the update is repeated ⌈δ_t/√var⌉ times, which a
        batch gradient step does by weighting the sample by that count.
        """
        better = deltas > 0
        if not self.config.cacla_variance:
            return better.astype(jnp.float32), state
        rate = self.config.cacla_variance_rate
        variance = (1.0 - rate) * state.td_variance + rate * jnp.mean(deltas**2)
        repeats = jnp.ceil(deltas / jnp.sqrt(variance + 1e-8))
        return jnp.where(better, repeats, 0.0), state._replace(td_variance=variance)

    def learning_rate(self, state: AgentState):
        if not self.config.anneal_lr:
            return state.hyper.learning_rate
        fraction = 1.0 - state.updates.astype(jnp.float32) / state.hyper.total_updates
        return state.hyper.learning_rate * jnp.maximum(fraction, 0.0)

    def gradient_step(self, state: AgentState, minibatch):
        grads, metrics = jax.grad(self.loss, has_aux=True)(state.params, state.hyper, minibatch,
                                                           state.kl_coef, state.reference_params)
        # The optimiser works on one flat vector: a handful of XLA ops instead of a handful per
        # parameter array, which on a CPU is most of the cost of a small network's step.
        flat_grads, _ = ravel_pytree(grads)
        flat_params, unravel = ravel_pytree(state.params)
        grad_norm = jnp.sqrt(jnp.sum(flat_grads**2))
        if self.config.max_grad_norm is not None:
            flat_grads = flat_grads * jnp.minimum(
                1.0, self.config.max_grad_norm / (grad_norm + 1e-6))
        directions, opt_state = self._base_optimizer().update(flat_grads, state.opt_state,
                                                              flat_params)
        params = unravel(flat_params - self.learning_rate(state) * directions)
        metrics = dict(metrics, grad_norm=grad_norm)
        state = state._replace(params=params, opt_state=opt_state, updates=state.updates + 1)
        return state, metrics

    def _sequence_epochs(self, whole: Minibatch, carries, key, unroll: bool = False):
        """(epoch function, orders) for a recurrent agent: the rollout is cut into sequences
        of `sequence_length` steps (default: the whole rollout), each starting from the
        carry the agent had there when acting, and each minibatch is a random set of them,
        [L, b, ...] with their starts, so the cores replay exactly what the rollout saw."""
        config = self.config
        steps, envs = whole.values.shape[:2]
        length = config.sequence_length or steps
        chunks = steps // length
        # The carry entering step t: the rollout's initial one at t = 0, else the one after t−1.
        entering = jax.tree.map(lambda c0, c: jnp.concatenate([c0[None], c[:-1]]),
                                whole.initial_carry, carries)

        def cut(x):  # [T, B, ...] → [L, chunks·B, ...]
            x = x.reshape((chunks, length, envs, *x.shape[2:]))
            return jnp.swapaxes(x, 0, 1).reshape((length, chunks * envs, *x.shape[3:]))

        sequences = jax.tree.map(cut, whole._replace(initial_carry=()))
        starting = jax.tree.map(
            lambda c: c.reshape((chunks, length, envs, *c.shape[2:]))[:, 0].reshape(
                (chunks * envs, *c.shape[2:])), entering)
        count, minibatches = chunks * envs, config.minibatches

        def epoch(state, order):
            def split(x):  # [L, count, ...] → [minibatches, L, count/minibatches, ...]
                x = x[:, order].reshape((x.shape[0], minibatches, -1, *x.shape[2:]))
                return jnp.moveaxis(x, 1, 0)

            shuffled = jax.tree.map(split, sequences)
            shuffled = shuffled._replace(initial_carry=jax.tree.map(
                lambda c: c[order].reshape((minibatches, -1, *c.shape[1:])), starting))
            return jax.lax.scan(self.gradient_step, state, shuffled, unroll=unroll)

        if minibatches > 1:
            orders = jax.vmap(lambda k: jax.random.permutation(k, count))(
                jax.random.split(key, config.epochs))
        else:
            orders = jnp.broadcast_to(jnp.arange(count), (config.epochs, count))
        return epoch, orders

    def update(self, state: AgentState, batch: Batch, key, unroll: bool = False):
        """`epochs` × `minibatches` gradient steps on one rollout; returns (state, metrics).

        `unroll=True` writes the epochs and minibatches out as straight-line code instead of
        two nested loops. A caller that does not itself loop around the update (the host
        runner) should do so for convolutional torsos: XLA's CPU backend computes a
        convolution's gradient inside a while loop about 15× slower than outside one (a
        Nature CNN's gradient on 256 frames: 8.9 s in a scan, 0.6 s alone, 0.34 s unrolled).
        """
        advantages, targets, weights = self.advantages(state, batch)
        if self.config.surrogate == "cacla":
            advantages, state = self.cacla_gate(state, advantages)
        whole = Minibatch(batch.observations, batch.actions, batch.log_probs, batch.values,
                          advantages, targets, weights, batch.policy_outputs)
        if self.config.auxiliary:
            whole = whole._replace(rewards=batch.rewards,
                                   next_observations=batch.next_observations)
        minibatches, epochs = self.config.minibatches, self.config.epochs
        extra = {}
        if self.recurrent:
            whole = whole._replace(starts=batch.starts, initial_carry=batch.initial_carry)
            epoch, orders = self._sequence_epochs(whole, batch.carries, key, unroll)
        else:
            size = batch.rewards.size
            whole = jax.tree.map(lambda x: x.reshape((size, *x.shape[2:])), whole)
            if self.config.surrogate == "trpo":
                from pgax.agents.trpo import policy_step

                adv = whole.advantages
                if self.config.normalize_advantages:
                    adv = (adv - jnp.mean(adv)) / (jnp.std(adv) + 1e-8)
                params, extra = policy_step(self, state.params, whole.observations,
                                            whole.actions, whole.log_probs,
                                            whole.policy_outputs, adv)
                state = state._replace(params=params)

            def epoch(state, order):
                shuffled = jax.tree.map(
                    lambda x: x[order].reshape((minibatches, -1, *x.shape[1:])), whole)
                return jax.lax.scan(self.gradient_step, state, shuffled, unroll=unroll)

            if minibatches > 1:
                orders = epoch_orders(key, epochs, size)
            else:
                orders = jnp.broadcast_to(jnp.arange(size), (epochs, size))
        state, metrics = jax.lax.scan(epoch, state, orders, unroll=unroll)
        metrics = dict(jax.tree.map(jnp.mean, metrics), **extra)
        if self.config.kl_target is not None:
            # d = KL(π_old‖π_new) over the whole batch, after all epochs (PPO §4).
            outputs, _ = self.minibatch_outputs(state.params, whole)
            reference = self.reference_outputs(state.reference_params, whole)
            d = jnp.mean(kl_divergence(self.action_spec, reference, outputs))
            state = state._replace(kl_coef=adaptive_kl_coefficient(
                state.kl_coef, d, self.config.kl_target))
            metrics["kl_after_update"] = d
        metrics["kl_coef"] = state.kl_coef
        metrics["explained_variance"] = explained_variance(batch.values, targets)
        metrics["learning_rate"] = self.learning_rate(state)
        return state, metrics
