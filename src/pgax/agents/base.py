"""What every deep agent shares: its config's common fields, its state, the data it learns from,
and the skeleton of its update, whose algorithm-specific steps are hooks.

    agent = pgax.agents.make_agent(pgax.agents.make_config("ppo", learning_rate=3e-4),
                                   action_spec, observation_shape)
    state = agent.init(key, total_iterations)
    carry, (actions, log_probs, values, outputs) = agent.act_step(state, carry, obs, starts, noise)
    state, metrics = agent.update(state, batch, key)

An algorithm is one module under `pgax.agents` (ppo.py, a2c.py, ...): a frozen config holding
only the fields it uses (the network composed as a field), a subclass of `ActorCriticAgent`
that writes its own `loss_terms` from the shared pieces in `pgax.agents.terms`, and, where it
has them, its own update hooks (`shape_advantages`: CACLA's gate; `before_epochs`: TRPO's
natural step; `after_epochs`: the adaptive-KL rule) and its own state (`init_own`). The update,
for a rollout of T steps from B environments (Lecture 6, "advantage actor-critic"; Schulman et
al. 2016 and 2017):

1. v(S_{t+1}) of every *true* next observation, so a time-limit cut bootstraps instead of
   ending the return;
2. advantages A_t and value targets G_t = A_t + v(S_t) (`advantages`: GAE(λ) by default);
3. `epochs` passes over the batch in `minibatches` shuffled minibatches, each one gradient step
   on the algorithm's loss (`pgax.agents.sgd`).

Numeric hyper-parameters that may differ between vmapped runs (a sweep) live in the state
(`AgentState.hyper`), not in the static config; each config lists its own in `SWEEPABLE`.
"""

from __future__ import annotations

import abc
import dataclasses
from typing import ClassVar, Literal, NamedTuple

import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree

from pgax._checks import (
    check_choice,
    check_count,
    check_discount,
    check_flags,
    check_non_negative,
    check_step_size,
    import_named,
    validating,
)
from pgax.agents import sgd
from pgax.agents.model import ActorCriticModel
from pgax.core import data_parallel
from pgax.core.normalization import RunningMeanStd, running_mean_std
from pgax.core.returns import gae
from pgax.errors import ConfigError
from pgax.nets.networks import ActionSpec, NetworkConfig


@dataclasses.dataclass(frozen=True)
class AgentConfig:
    """The fields every deep agent uses. Subclasses add their own and override defaults."""

    network: NetworkConfig = dataclasses.field(default_factory=NetworkConfig)
    """the actor-critic network: torso, widths, activation, σ, recurrent core, heads"""
    num_envs: int = 16
    """parallel environments per run"""
    rollout_length: int = 128
    """steps per environment in each rollout"""
    epochs: int = 4
    """passes over each rollout"""
    minibatches: int = 4
    """minibatches per epoch"""
    learning_rate: float = 2.5e-4
    """optimiser step size"""
    anneal_lr: bool = True
    """decay the step size linearly to 0 over the run"""
    optimizer: Literal["adam", "rmsprop", "rmsprop_tf", "sgd"] = "adam"
    """the optimiser (Adam and RMSProp with ε = 1e-5; rmsprop_tf starts RMSProp's mean
    square at 1, as TensorFlow did; sgd is plain θ ← θ − α∇L)"""
    gamma: float = 0.99
    """discount factor γ"""
    value_coef: float = 0.5
    """weight c_v of the value loss"""
    max_grad_norm: float | None = 0.5
    """clip the global gradient norm to this (None: no clipping)"""
    normalize_observations: bool = False
    """keep running observation statistics in the agent state and normalise with them"""
    normalize_rewards: bool = False
    """scale rewards by the running standard deviation of the discounted return"""
    auxiliary_coef: float = 1.0
    """weight of the auxiliary heads' losses (network.auxiliary)"""
    critic_loss: Literal["semi_gradient", "residual"] = "semi_gradient"
    """the critic's loss: semi-gradient on the algorithm's return targets, or the residual
    gradient (Baird 1995) of ½(R + γ v(S') − v(S))², through v(S') too (feed-forward only)"""
    state_lambda: str | None = None
    """'module:function' of a jittable λ(S) ∈ [0, 1] on a batch of observations [N, ...] → [N]
    (as the agent sees them, normalised or not): each step's λ is the run's λ times λ(S_{t+1}),
    so the return bootstraps fully where λ(S) = 0 and follows the sample where it is 1"""

    SWEEPABLE: ClassVar[tuple[str, ...]] = ("learning_rate", "gamma", "value_coef")
    RECURRENT: ClassVar[bool] = False  # whether the algorithm accepts a recurrent core
    EPISODIC: ClassVar[bool] = False  # whether each rollout must hold whole episodes
    ACTIONS: ClassVar[tuple[str, ...]] = ("discrete", "multi_discrete", "continuous")
    # What its Ray actors send (pgax.runners.distributed): "trajectories" to a learner
    # (IMPALA), "gradients" to a parameter server (A3C); None: it has no distributed form.
    DISTRIBUTED: ClassVar[str | None] = None
    # Whether one run's environments may be split over several devices
    # (pgax.core.data_parallel): every statistic its update takes of the batch is a mean of
    # per-sample terms, and nothing adapts to the batch between gradient steps.
    DATA_PARALLEL: ClassVar[bool] = False

    def __post_init__(self):
        if isinstance(self.network, dict):
            object.__setattr__(self, "network", NetworkConfig(**self.network))
        if validating():
            self.check()

    def check(self) -> None:
        """Every field's check (ConfigError naming the first bad one); subclasses extend it."""
        if not isinstance(self.network, NetworkConfig):
            raise ConfigError(f"network is {self.network!r}; it must be a NetworkConfig.")
        check_flags(self)
        for name in ("num_envs", "rollout_length", "epochs", "minibatches"):
            check_count(name, getattr(self, name))
        check_step_size("learning_rate", self.learning_rate)
        check_discount("gamma", self.gamma)
        check_choice("optimizer", self.optimizer, sgd.OPTIMIZERS)
        check_step_size("max_grad_norm", self.max_grad_norm, allow_none=True)
        check_non_negative("value_coef", self.value_coef)
        check_non_negative("auxiliary_coef", self.auxiliary_coef)
        check_choice("critic_loss", self.critic_loss, ("semi_gradient", "residual"))
        if self.critic_loss == "residual" and self.network.recurrent:
            raise ConfigError(
                "critic_loss is 'residual', which needs v(S') of each sample on its own; with "
                f"core={self.network.core!r} use critic_loss='semi_gradient', or core='none'.")
        if self.critic_loss == "residual" and getattr(self, "value_clip_eps", None) is not None:
            raise ConfigError(
                "critic_loss is 'residual', which has no clipped form; set value_clip_eps=None.")
        if self.state_lambda is not None:
            if self.EPISODIC:
                raise ConfigError(
                    f"state_lambda is {self.state_lambda!r}, but {self.name} learns from whole "
                    "Monte-Carlo returns, which never bootstrap; use an actor-critic such as "
                    "a2c or ppo, or state_lambda=None.")
            load_state_lambda(self.state_lambda)
        if self.network.recurrent and not self.RECURRENT:
            raise ConfigError(
                f"core is {self.network.core!r}, but {self.name} takes no recurrent core; use "
                "core='none', or an algorithm with a policy-gradient surrogate.")
        batch = self.num_envs * self.rollout_length
        if batch % self.minibatches:
            raise ConfigError(
                f"minibatches is {self.minibatches}; it must divide num_envs × rollout_length "
                f"= {batch} so that every minibatch has the same size.")

    @property
    def name(self) -> str:
        """The name the algorithm is registered under (`pgax.agents.registry.register` sets
        it on the class), or the class's name."""
        return type(self).__dict__.get("REGISTERED_NAME") or type(self).__name__

    @property
    def recurrent(self) -> bool:
        return self.network.recurrent

    @property
    def steps_per_iteration(self) -> int:
        return self.num_envs * self.rollout_length

    @property
    def hyper(self) -> dict[str, float]:
        """The sweepable hyper-parameters' values, by name."""
        return {name: float(getattr(self, name)) for name in self.SWEEPABLE}

    @property
    def updates_per_iteration(self) -> int:
        return self.epochs * self.minibatches


@dataclasses.dataclass(frozen=True)
class RecurrentAgentConfig(AgentConfig):
    """The fields of an algorithm that also takes a recurrent core (network.core)."""

    sequence_length: int | None = None
    """recurrent training sequences of this many steps (None: whole rollouts)"""

    RECURRENT: ClassVar[bool] = True

    def check(self) -> None:
        super().check()
        if self.sequence_length is not None:
            check_count("sequence_length", self.sequence_length)
            if not self.network.recurrent:
                raise ConfigError(
                    f"sequence_length is {self.sequence_length}, but there is no recurrent "
                    "core to train on sequences; give core='lstm' (or core='gru'), or leave "
                    "sequence_length unset.")
            if self.rollout_length % self.sequence_length:
                raise ConfigError(
                    f"sequence_length is {self.sequence_length}; it must divide rollout_length "
                    f"= {self.rollout_length} so that the rollout cuts into whole sequences.")
        sequences = self.num_envs * (self.rollout_length // (self.sequence_length
                                                             or self.rollout_length))
        if self.network.recurrent and sequences % self.minibatches:
            raise ConfigError(
                f"minibatches is {self.minibatches} with a recurrent core; a minibatch is a set "
                f"of whole sequences, so it must divide their number, num_envs × "
                f"rollout_length / sequence_length = {sequences}.")


class AgentState(NamedTuple):
    params: object
    opt_state: object
    observation_stats: RunningMeanStd
    return_stats: RunningMeanStd
    updates: jax.Array  # gradient steps taken so far
    hyper: dict  # the config's SWEEPABLE values (and total_updates) as arrays, per run
    own: object = ()  # what only this algorithm keeps (β of the adaptive KL, CACLA's variance)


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
    rewards: jax.Array | None = None  # targets of the auxiliary heads, and the residual's
    next_observations: jax.Array | None = None
    discounts: jax.Array | None = None  # γ_t = γ(1 − terminated_t), for critic_loss='residual'
    # (Σw, Σw·Â, Σw·Â²) over the whole minibatch when its samples are split over devices
    # (pgax.core.data_parallel), summed for all of an update's minibatches at once
    sums: jax.Array | None = None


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
    # v(S_{t+1}) [T, B] under the parameters that acted, where the runner already has it
    # (`ActorCriticModel.rollout_next_values`); None: the update computes it.
    next_values: jax.Array | None = None


def explained_variance(values, targets):
    """1 − Var[G − v]/Var[G]: 1 for a perfect critic, 0 for a constant one (over the whole
    batch when it is split over devices, pgax.core.data_parallel)."""
    (_, var), (_, error_var) = data_parallel.moments(targets, targets - values)
    return jnp.where(var > 0, 1.0 - error_var / var, jnp.nan)


@dataclasses.dataclass(frozen=True)
class ActorCriticAgent(abc.ABC):
    """A deep actor-critic agent: the network it acts with, and the update skeleton.

    Subclasses write `loss_terms` and may override the hooks; nothing here branches on
    which algorithm it is."""

    config: AgentConfig
    action_spec: ActionSpec
    observation_shape: tuple[int, ...]

    # ---- the network ------------------------------------------------------------------------

    @property
    def model(self) -> ActorCriticModel:
        return ActorCriticModel(self.config.network, self.action_spec,
                                tuple(self.observation_shape))

    @property
    def network(self):
        return self.model.network

    @property
    def recurrent(self) -> bool:
        return self.config.recurrent

    def updates_per_iteration(self) -> int:
        return self.config.updates_per_iteration

    def initial_carry(self, batch: int):
        """The agent state s_0 of `batch` fresh episodes: () for a feed-forward agent."""
        return self.model.initial_carry(batch)

    def policy_outputs(self, params, observations):
        return self.model.policy_outputs(params, observations)

    def step_outputs(self, params, carry, observations, starts):
        return self.model.step_outputs(params, carry, observations, starts)

    def sequence_outputs(self, params, initial_carry, observations, starts):
        return self.model.sequence_outputs(params, initial_carry, observations, starts)

    def minibatch_outputs(self, params, minibatch):
        return self.model.minibatch_outputs(params, minibatch)

    def acting_params(self, state: AgentState):
        """The parameters the agent acts with, whose π_old and v_old a rollout records (hook:
        the current ones; LaggedActing's are some updates older)."""
        return state.params

    def act_step(self, state: AgentState, carry, observations, starts, noise, params=None):
        """(carry', (A, ln π(A|S), v(S), head output)) for one step of a batch of episodes,
        with `params` (default: the acting parameters)."""
        params = self.acting_params(state) if params is None else params
        carry, (outputs, values) = self.step_outputs(params, carry, observations, starts)
        return carry, self.sample_actions(outputs, values, noise)

    def act(self, state: AgentState, observations, noise):
        """Sample A ~ π(·|S) from pre-drawn noise; feed-forward agents only."""
        return self.sample_actions(*self.policy_outputs(state.params, observations), noise)

    def sample_actions(self, outputs, values, noise):
        return self.model.sample_actions(outputs, values, noise)

    def action_noise(self, key, shape: tuple[int, ...]):
        return self.model.action_noise(key, shape)

    # ---- state --------------------------------------------------------------------------------

    def init(self, key, total_iterations: int, hyper: dict | None = None) -> AgentState:
        params = self.model.init_params(key)
        values = dict(self.config.hyper, **(hyper or {}))
        total = total_iterations * self.updates_per_iteration()
        hyper = {k: jnp.asarray(values[k], jnp.float32) for k in self.config.SWEEPABLE}
        hyper["total_updates"] = jnp.asarray(total, jnp.float32)
        return AgentState(
            params=params,
            opt_state=sgd.optimizer(self.config.optimizer).init(ravel_pytree(params)[0]),
            observation_stats=running_mean_std(self.observation_shape),
            return_stats=running_mean_std(),
            updates=jnp.zeros((), jnp.int32),
            hyper=hyper,
            own=self.init_own(params),
        )

    def init_own(self, params):
        """This algorithm's own state (hook); none by default."""
        return ()

    def with_reference(self, state: AgentState, reference_params) -> AgentState:
        """`state` penalised toward `reference_params` (hook: only kl_pg has a reference)."""
        raise ConfigError(
            f"reference_params was given, but {self.config.name} has no reference policy; "
            "use kl_pg, which penalises the KL to a fixed reference.")

    # ---- the update ---------------------------------------------------------------------------

    def next_values(self, state: AgentState, batch: Batch):
        """v(S_{t+1}) [T, B], held constant: the batch's own where the runner gave them."""
        if batch.next_values is not None:
            return jax.lax.stop_gradient(batch.next_values)
        return self.model.next_values(state.params, batch)

    def advantages(self, state: AgentState, batch: Batch):
        """(A_t, G_t, weights) by GAE(λ) with the run's λ, truncation bootstrapped."""
        return gae_advantages(self, state, batch, state.hyper["gae_lambda"])

    def shape_advantages(self, state: AgentState, advantages):
        """What the gradient steps weight samples by (hook: CACLA's gate)."""
        return advantages, state

    def before_epochs(self, state: AgentState, whole: Minibatch):
        """A step on the whole flat batch before the minibatch epochs (hook: TRPO); returns
        (state, the batch the epochs read, metrics)."""
        return state, whole, {}

    def after_epochs(self, state: AgentState, whole: Minibatch):
        """A rule applied after all epochs (hook: the adaptive KL coefficient)."""
        return state, {}

    def loss(self, params, state: AgentState, minibatch: Minibatch):
        """The algorithm's loss on one minibatch; returns (L, metrics)."""
        if self.config.critic_loss == "residual":
            minibatch = self.residual_targets(params, minibatch)
        if not self.config.network.auxiliary:
            outputs, values = self.minibatch_outputs(params, minibatch)
            return self.loss_terms(outputs, values, state, minibatch, params)
        outputs, values, predictions = self.model.with_auxiliary(params, minibatch)
        total, metrics = self.loss_terms(outputs, values, state, minibatch, params)
        auxiliary = auxiliary_losses(predictions, minibatch)
        total = total + self.config.auxiliary_coef * sum(auxiliary.values())
        return total, dict(metrics, **{f"auxiliary_{k}_loss": v for k, v in auxiliary.items()})

    def residual_targets(self, params, minibatch: Minibatch) -> Minibatch:
        """`minibatch` with the one-step targets R_{t+1} + γ_t v_w(S_{t+1}) under the current
        parameters, left differentiable: the residual gradient of ½δ² then flows through
        v_w(S_{t+1}) as well as v_w(S_t) (Baird 1995; S&B §11.5)."""
        _, next_values = self.policy_outputs(params, minibatch.next_observations)
        return minibatch._replace(targets=minibatch.rewards + minibatch.discounts * next_values)

    @abc.abstractmethod
    def loss_terms(self, outputs, values, state: AgentState, minibatch: Minibatch, params):
        """The loss from the current head outputs and values [N, ...] (each algorithm's own)."""

    def learning_rate(self, state: AgentState):
        return sgd.learning_rate(state, self.config.anneal_lr)

    def gradient_step(self, state: AgentState, minibatch):
        return sgd.gradient_step(self.loss, state, minibatch, self.config)

    def learning_batch(self, state: AgentState, batch: Batch):
        """(state, what the gradient steps read, value targets G_t) of one rollout: steps 1–2
        of the update. The samples are flat [T·B, ...], or for a recurrent agent the rollout
        [T, B, ...] with its starts and initial carry."""
        advantages, targets, weights = self.advantages(state, batch)
        advantages, state = self.shape_advantages(state, advantages)
        whole = Minibatch(batch.observations, batch.actions, batch.log_probs, batch.values,
                          advantages, targets, weights, batch.policy_outputs)
        if self.config.network.auxiliary or self.config.critic_loss == "residual":
            whole = whole._replace(rewards=batch.rewards,
                                   next_observations=batch.next_observations)
        if self.config.critic_loss == "residual":
            whole = whole._replace(discounts=state.hyper["gamma"] * (
                1.0 - batch.terminated.astype(jnp.float32)))
        if self.recurrent:
            return state, whole._replace(starts=batch.starts,
                                         initial_carry=batch.initial_carry), targets
        size = batch.rewards.size
        return state, jax.tree.map(lambda x: x.reshape((size, *x.shape[2:])), whole), targets

    def update(self, state: AgentState, batch: Batch, key, unroll: bool = False):
        """`epochs` × `minibatches` gradient steps on one rollout; returns (state, metrics).

        `unroll=True` writes the epochs and minibatches out as straight-line code instead of
        two nested loops. A caller that does not itself loop around the update (the host
        runner) should do so for convolutional torsos: XLA's CPU backend computes a
        convolution's gradient inside a while loop about 15× slower than outside one (a
        Nature CNN's gradient on 256 frames: 8.9 s in a scan, 0.6 s alone, 0.34 s unrolled).
        """
        state, whole, targets = self.learning_batch(state, batch)
        extra = {}
        if self.recurrent:
            state, metrics = sgd.sequence_epochs(self.gradient_step, state, whole,
                                                 batch.carries, key, self.config, unroll)
        else:
            state, whole, extra = self.before_epochs(state, whole)
            state, metrics = sgd.flat_epochs(self.gradient_step, state, whole, key,
                                             self.config, unroll)
        metrics = dict(jax.tree.map(jnp.mean, metrics), **extra)
        state, after = self.after_epochs(state, whole)
        metrics.update(after)
        metrics["explained_variance"] = explained_variance(batch.values, targets)
        metrics["learning_rate"] = self.learning_rate(state)
        return state, metrics


def complete_episode_mask(terminated, truncated):
    """1 where the step's episode ends (terminates or is cut) at or after it, inside the rollout.

    m_t = max(d_t, m_{t+1}) with m_T = 0: a reverse cumulative "or" of the episode ends, so a
    Monte-Carlo return G_t is used only when all of it was observed.
    """
    ends = jnp.logical_or(terminated, truncated).astype(jnp.float32)
    return jax.lax.cummax(ends, axis=0, reverse=True)


def load_state_lambda(spec):
    """The function that a `state_lambda` field names as 'module:function', or a ConfigError
    saying what is wrong with the name."""
    if not isinstance(spec, str) or spec.count(":") != 1 or not all(spec.split(":")):
        raise ConfigError(f"state_lambda is {spec!r}; it must name a function as "
                          "'module:function', e.g. 'pgax.envs.gridworld:follow_aliased_cells'.")
    return import_named(
        spec, "state_lambda is {spec}, which cannot be loaded ({error}); it must name an "
        "importable function as 'module:function'.",
        "state_lambda is {spec}, which is a {kind}, not a function of the observations.")


def step_lambdas(config: AgentConfig, lam, next_observations, observation_shape):
    """λ_t of each step [T, B]: the run's λ times λ(S_{t+1}) where `config.state_lambda`
    names a function, else λ. The λ-return G_t = R_{t+1} + γ((1 − λ_{t+1}) v(S_{t+1}) +
    λ_{t+1} G_{t+1}) then bootstraps fully at a state with λ(S) = 0 (Sutton & Barto 2018,
    §12.8, state-dependent λ; Lecture 6, "λ as a bootstrap switch")."""
    if config.state_lambda is None:
        return lam
    leading = next_observations.shape[:next_observations.ndim - len(observation_shape)]
    flat = next_observations.reshape((-1, *observation_shape))
    per_state = jnp.asarray(load_state_lambda(config.state_lambda)(flat), jnp.float32)
    if per_state.shape != flat.shape[:1]:
        raise ConfigError(f"state_lambda {config.state_lambda!r} returned shape "
                          f"{per_state.shape} for {flat.shape[0]} observations; it must return "
                          "one λ per observation.")
    return lam * jnp.clip(jax.lax.stop_gradient(per_state), 0.0, 1.0).reshape(leading)


def gae_advantages(agent: ActorCriticAgent, state: AgentState, batch: Batch, lam,
                   complete_episodes: bool = False):
    """(A_t, G_t, weights): GAE(λ) advantages (Schulman et al. 2016, eq. 16) with time-limit
    cuts bootstrapped from v of the true final observation, targets G_t = A_t + v(S_t), and
    per-step weights (0 for invalid slots; with `complete_episodes`, 0 where the episode does
    not end inside the rollout, so that a λ = 1 return is a whole Monte-Carlo return). With
    `state_lambda`, λ_t = λ · λ(S_{t+1}) (`step_lambdas`)."""
    lam = step_lambdas(agent.config, lam, batch.next_observations, agent.observation_shape)
    next_values = agent.next_values(state, batch)
    discounts = state.hyper["gamma"] * (1.0 - batch.terminated.astype(jnp.float32))
    advantages = gae(batch.rewards, discounts, batch.values, next_values, lam,
                     truncated=batch.truncated.astype(jnp.float32))
    targets = advantages + batch.values
    if complete_episodes:
        mask = complete_episode_mask(batch.terminated, batch.truncated)
    else:
        mask = jnp.ones_like(advantages)
    if batch.valid is not None:
        mask = mask * batch.valid.astype(jnp.float32)
    return advantages, targets, mask


def auxiliary_losses(predictions, minibatch: Minibatch):
    """Mean squared errors of the auxiliary predictions: ½(R̂ − R_{t+1})² and
    ½ mean_i(Ŝ_{t+1,i} − S_{t+1,i})² over the observation's elements (normalised the way the
    agent sees them)."""
    losses = {}
    if "reward" in predictions:
        losses["reward"] = 0.5 * jnp.mean((predictions["reward"] - minibatch.rewards) ** 2)
    if "next_observation" in predictions:
        target = minibatch.next_observations.reshape((minibatch.next_observations.shape[0], -1))
        losses["next_observation"] = 0.5 * jnp.mean(
            (predictions["next_observation"] - target) ** 2)
    return losses


# What a sweep may vary in an algorithm with GAE advantages and an entropy bonus.
GAE_SWEEPABLE = ("learning_rate", "gamma", "gae_lambda", "entropy_coef", "value_coef")


def check_advantage_fields(config) -> None:
    """The checks of the fields that GAE-based configs share."""
    check_discount("gae_lambda", config.gae_lambda)


def check_one_step_per_batch(config, reason: str) -> None:
    """epochs = minibatches = 1, or a ConfigError giving `reason`."""
    if config.epochs != 1 or config.minibatches != 1:
        raise ConfigError(f"epochs × minibatches is {config.epochs} × {config.minibatches}; "
                          f"{reason}, so both must be 1.")


def check_entropy(config) -> None:
    check_non_negative("entropy_coef", config.entropy_coef)


def check_gae_and_entropy(config) -> None:
    """`check_advantage_fields` and `check_entropy`: the fields of GAE_SWEEPABLE's configs."""
    check_advantage_fields(config)
    check_entropy(config)


