"""The host runner: the same agents on environments stepped in Python (Gymnasium, envpool, Atari).

    runner = HostRunner(agent, make_host("HalfCheetah-v5", num_envs=1))
    state = runner.init(key, total_iterations)
    data, finished = runner.rollout(state)          # Python loop over env steps
    state.agent, metrics = runner.update(state.agent, data, key)   # one jitted call
    returns = runner.evaluate(state.agent, eval_envs)

Only environment stepping is Python. Per step, a feed-forward MLP policy is evaluated with NumPy
from the parameters of the rollout (`NumpyPolicy`): on XLA's CPU backend every op of a jitted
call costs microseconds whatever its size, so a batch-1 forward pass costs 60–100 µs jitted
against ~10 µs in NumPy, more than a MuJoCo step. Nothing the update learns from comes from
NumPy: ln π_old(A|S), v_old(S) and π_old's head output are recomputed for the whole rollout by
the agent's own network in the jitted update, from the same parameters, so the update is the
compiled runner's update on the same batch. CNN and recurrent agents act through one jitted
call per step instead (the recurrent carries it returns are stored for the update).

Observation statistics are frozen while a rollout is gathered (the agent acts and is trained on
observations normalised by the same numbers) and updated from the rollout's raw observations
after its update; the return statistics for reward scaling are updated from the rollout's
discounted returns before it. Both live in the agent state (`observation_stats`,
`return_stats`), so they travel with the parameters.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from pgax._xla import compiler_options
from pgax.agents.base import ActorCriticAgent, AgentState, Batch
from pgax.core.normalization import normalize, scale_reward, update_running_mean_std
from pgax.envs.host import ActionMap, HostVectorEnv, steps_limit
from pgax.errors import TrainingError
from pgax.nets.action_distributions import distribution_for
from pgax.nets.networks import describe_mlp_actor


class RolloutData(NamedTuple):
    """One host rollout, time-major [T, B, ...], raw observations as the environments gave them."""

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    next_observations: np.ndarray
    discounted_returns: np.ndarray  # G_t = γ G_{t−1} + r_t per environment (reward scaling)
    valid: np.ndarray | None = None
    # Agents that act through JAX (CNN, recurrent) bring their acting outputs:
    log_probs: object = None
    values: object = None
    policy_outputs: object = None
    starts: np.ndarray | None = None
    carries: object = ()
    initial_carry: object = ()


_NUMPY_ACTIVATIONS = {"tanh": np.tanh, "relu": lambda x: np.maximum(x, 0.0)}


class NumpyPolicy:
    """π(·|s) of a feed-forward MLP actor, evaluated with NumPy for acting on the host.

    The network comes from `describe_mlp_actor` (its layers in order, the activation, the head
    and how it gives σ); the sampling and greedy action from the action distribution's NumPy
    twins (`ActionDistribution.sample_np`, `greedy_np`), which take the head as (location,
    scale): the logits and no scale for softmaxes, (μ, σ) for Gaussians.
    """

    def __init__(self, agent: ActorCriticAgent, agent_state: AgentState, params=None):
        """π of `params` (default `agent_state.params`) with `agent_state`'s observation
        statistics."""
        config, self.spec = agent.config, agent.action_spec
        self.distribution = distribution_for(self.spec)
        actor = describe_mlp_actor(config.network, self.spec,
                                   agent_state.params if params is None else params)
        self.layers = actor.layers
        self.activation = _NUMPY_ACTIVATIONS[actor.activation]
        self.head = actor.head
        self.std_mode, self.log_std = actor.std, actor.log_std
        # σ of a fixed or state-independent Gaussian is the same for every state.
        self.std = (np.exp(self.log_std).astype(np.float32)
                    if actor.std in ("fixed", "state_independent") else None)
        self.stats = None
        if config.normalize_observations:
            stats = jax.device_get(agent_state.observation_stats)
            self.stats = (np.asarray(stats.mean).reshape(-1),
                          np.sqrt(np.asarray(stats.var) + 1e-8).reshape(-1))

    @staticmethod
    def supports(agent: ActorCriticAgent) -> bool:
        network = agent.config.network
        return (network.torso == "mlp" and not network.recurrent
                and network.activation in _NUMPY_ACTIVATIONS)

    def _features(self, raw_observations: np.ndarray) -> np.ndarray:
        x = np.asarray(raw_observations.reshape((raw_observations.shape[0], -1)), np.float32)
        if self.stats is not None:
            x = np.clip((x - self.stats[0]) / self.stats[1], -10.0, 10.0)
        for kernel, bias in self.layers:
            x = self.activation(x @ kernel + bias)
        return x

    def outputs(self, raw_observations: np.ndarray) -> np.ndarray:
        """The policy head's output (as ActorCriticNetwork computes it) for [B, *obs]."""
        x = self._features(raw_observations)
        out = x @ self.head[0] + self.head[1]
        if self.std_mode is None:
            return out
        return np.concatenate([out, self._log_std(x, out.shape)], axis=-1)

    def _log_std(self, features, shape):
        if self.std_mode == "state_dependent":
            return features @ self.log_std[0] + self.log_std[1]
        return np.broadcast_to(self.log_std, shape)

    def _location_scale(self, raw_observations):
        """(location, scale) of the head at [B, *obs], as `sample_np` takes them."""
        x = self._features(raw_observations)
        location = x @ self.head[0] + self.head[1]
        if self.std is not None or self.std_mode is None:
            return location, self.std
        return location, np.exp(self._log_std(x, location.shape))

    def sample(self, raw_observations, noise) -> np.ndarray:
        """A ~ π(·|S) from pre-drawn noise: Gumbel-max for softmax, μ + σ·ε for Gaussian."""
        return self.distribution.sample_np(*self._location_scale(raw_observations), noise)

    def greedy(self, raw_observations) -> np.ndarray:
        x = self._features(raw_observations)
        return self.distribution.greedy_np(x @ self.head[0] + self.head[1])


def check_observations_finite(observations: np.ndarray, next_observations: np.ndarray) -> None:
    """TrainingError naming the first rollout step and environment whose observation is NaN
    or infinite: the environment's fault, reported before the learner turns it into a NaN
    loss."""
    # next_observations[t] is what step t + 1 returned: checked first, so the step named is
    # the one at fault (observations[t + 1] repeats it, observations[0] is the reset's).
    for name, array in (("next observation", next_observations), ("observation", observations)):
        if np.issubdtype(array.dtype, np.floating) and not np.all(np.isfinite(array)):
            flat = ~np.isfinite(array.reshape(array.shape[0], array.shape[1], -1)).all(-1)
            t, env = (int(i[0]) for i in np.nonzero(flat))
            raise TrainingError(
                f"the environment returned a non-finite {name} (step {t + 1} of the rollout, "
                f"environment {env} of {array.shape[1]}); the environment is at fault, not "
                "the learner.")


@dataclasses.dataclass
class HostState:
    agent: AgentState
    observations: np.ndarray  # raw observations the agent acts on next
    key: jax.Array
    rng: np.random.Generator  # the action noise of the rollouts
    carry: object = ()
    starts: np.ndarray | None = None
    discounted_returns: np.ndarray | None = None


class HostRunner:
    """Drives `envs` (a HostVectorEnv) with `agent`'s act and update; see the module docstring."""

    def __init__(self, agent: ActorCriticAgent, envs: HostVectorEnv):
        self.agent, self.envs = agent, envs
        self.action_map = ActionMap(agent.action_spec, envs.action_space)
        self.numpy_actor = NumpyPolicy.supports(agent)
        options = compiler_options(agent.config.network)
        self._act = jax.jit(self._act_step, compiler_options=options)
        self._update = jax.jit(self._update_step, compiler_options=options)
        self.compiled_update = None  # the update program; runners of one run's seeds share it

    @property
    def config(self):
        return self.agent.config

    def init(self, key, total_iterations: int) -> HostState:
        agent_key, key = jax.random.split(key)
        agent_state = self.agent.init(agent_key, total_iterations)
        raw = self.envs.reset()
        if self.config.normalize_observations:
            agent_state = agent_state._replace(observation_stats=update_running_mean_std(
                agent_state.observation_stats, raw))
        seed = int(jax.random.randint(jax.random.fold_in(key, 7), (), 0, 2**31 - 1))
        envs = self.envs.num_envs
        return HostState(agent_state, raw, key, np.random.default_rng(seed),
                         self.agent.initial_carry(envs), np.ones(envs, bool), np.zeros(envs))

    # ---- acting -------------------------------------------------------------------------

    def _observe(self, agent_state: AgentState, raw):
        if not self.config.normalize_observations:
            return jnp.asarray(raw)
        return normalize(agent_state.observation_stats, raw)

    def _act_step(self, agent_state, params, carry, raw, starts, noise):
        """The jitted act of agents NumPy does not evaluate, with `params` (a rollout's are the
        agent's acting parameters, an evaluation's the current ones): (carry', A, ln π, v,
        head out)."""
        carry, (actions, log_probs, values, outputs) = self.agent.act_step(
            agent_state, carry, self._observe(agent_state, raw), starts, noise, params)
        return carry, actions, log_probs, values, outputs

    def _noise(self, rng: np.random.Generator, shape):
        return distribution_for(self.agent.action_spec).noise_np(rng, shape)

    def _action_buffer(self, steps: int, envs: int):
        distribution = distribution_for(self.agent.action_spec)
        return np.empty((steps, envs, *distribution.action_shape), distribution.action_dtype)

    def rollout(self, state: HostState):
        """`rollout_length` steps of every environment; returns (RolloutData, finished
        episodes [(env, return, length)]) and advances `state` in place."""
        config, envs = self.config, self.envs
        steps, count = config.rollout_length, envs.num_envs
        shape, dtype = (steps, count, *envs.observation_shape), envs.observation_dtype
        observations, next_observations = np.empty(shape, dtype), np.empty(shape, dtype)
        actions = self._action_buffer(steps, count)
        rewards = np.empty((steps, count), np.float32)
        terminated = np.empty((steps, count), bool)
        truncated = np.empty((steps, count), bool)
        scale_rewards = config.normalize_rewards
        discounted = np.zeros((steps, count), np.float32)
        valid = None
        noise = self._noise(state.rng, (steps, count))
        recurrent = self.agent.recurrent
        starts_buffer = np.empty((steps, count), bool) if recurrent else None
        # An agent that simulates lag (IMPALA's policy_lag, A3C's staleness) acts with older
        # parameters than it updates.
        acting = self.agent.acting_params(state.agent)
        policy = NumpyPolicy(self.agent, state.agent, acting) if self.numpy_actor else None
        acted, initial_carry = [], state.carry
        gamma = float(config.gamma)
        raw, carry, starts, disc = state.observations, state.carry, state.starts, \
            state.discounted_returns
        finished = []
        for t in range(steps):
            observations[t] = raw
            if policy is not None:
                action = policy.sample(raw, noise[t])
            else:
                carry, action, *outputs = self._act(state.agent, acting, carry, raw, starts,
                                                 noise[t])
                acted.append((outputs, carry))
                action = np.asarray(action)
            if recurrent:
                starts_buffer[t] = starts
            actions[t] = action
            step = envs.step(self.action_map(action))
            next_observations[t] = step.next_observations
            rewards[t], terminated[t], truncated[t] = step.rewards, step.terminated, \
                step.truncated
            if step.valid is not None:
                if valid is None:
                    valid = np.ones((steps, count), bool)
                valid[t] = step.valid
            done = step.terminated | step.truncated
            if scale_rewards:
                disc = gamma * disc + step.rewards
                discounted[t] = disc
                disc = np.where(done, 0.0, disc)
            if step.finished:
                finished.extend(step.finished)
            raw, starts = step.observations, done
        state.observations, state.carry, state.starts, state.discounted_returns = \
            raw, carry, starts, disc
        check_observations_finite(observations, next_observations)
        data = RolloutData(observations, actions, rewards, terminated, truncated,
                           next_observations, discounted, valid)
        if acted:
            outputs = [o for o, _ in acted]
            log_probs, values, heads = (jnp.stack([o[i] for o in outputs]) for i in range(3))
            data = data._replace(log_probs=log_probs, values=values, policy_outputs=heads)
            if recurrent:
                carries = jax.tree.map(lambda *c: jnp.stack(c), *[c for _, c in acted])
                data = data._replace(starts=starts_buffer, carries=carries,
                                     initial_carry=initial_carry)
        return data, finished

    # ---- the update ---------------------------------------------------------------------

    def batch(self, agent_state: AgentState, data: RolloutData):
        """(agent state with updated return statistics, the agent's Batch) of a rollout."""
        agent, config = self.agent, self.config
        observations = self._observe(agent_state, data.observations)
        next_observations = self._observe(agent_state, data.next_observations)
        actions = jnp.asarray(data.actions)
        if data.log_probs is None:
            # π_old and v_old of the parameters that acted, for the whole rollout at once.
            lead = data.rewards.shape
            flat = observations.reshape((-1, *agent.observation_shape))
            outputs, values = agent.policy_outputs(agent.acting_params(agent_state), flat)
            outputs = outputs.reshape((*lead, -1))
            values = values.reshape(lead)
            log_probs = distribution_for(agent.action_spec).log_prob(outputs, actions)
        else:
            outputs, values, log_probs = data.policy_outputs, data.values, data.log_probs
        rewards = jnp.asarray(data.rewards)
        if config.normalize_rewards:
            stats = update_running_mean_std(agent_state.return_stats, data.discounted_returns)
            agent_state = agent_state._replace(return_stats=stats)
            rewards = scale_reward(stats, rewards)
        batch = Batch(observations, actions, log_probs, values, rewards,
                      jnp.asarray(data.terminated), jnp.asarray(data.truncated),
                      next_observations, outputs, starts=data.starts, carries=data.carries,
                      initial_carry=data.initial_carry, valid=data.valid)
        # The rollout acted with these parameters and these observation statistics, so its
        # values are their critic's, and most of v(S_{t+1}) is already in them. (A lagged
        # agent's acting parameters are older than agent_state.params: A3C's worker
        # bootstraps from its own v_θ'.)
        batch = batch._replace(next_values=agent.model.rollout_next_values(
            agent.acting_params(agent_state), batch))
        return agent_state, batch

    def _update_step(self, agent_state: AgentState, data: RolloutData, key):
        agent_state, batch = self.batch(agent_state, data)
        # Nothing loops around this update, so a CNN's gradient steps can be straight-line
        # code, which XLA's CPU backend runs ~15× faster than inside a loop (see update).
        agent_state, metrics = self.agent.update(agent_state, batch, key,
                                                 unroll=self.config.network.torso != "mlp")
        if self.config.normalize_observations:
            agent_state = agent_state._replace(observation_stats=update_running_mean_std(
                agent_state.observation_stats, data.observations))
        return agent_state, metrics

    def compile(self, agent_state: AgentState, data: RolloutData, key) -> None:
        """Compile the update for rollouts shaped like `data`, without running it."""
        if self.compiled_update is None:
            self.compiled_update = self._update.lower(agent_state, data, key).compile()

    def update(self, agent_state: AgentState, data: RolloutData, key):
        """The agent's update on one rollout, jitted (compiled once, on the first call)."""
        self.compile(agent_state, data, key)
        return self.compiled_update(agent_state, data, key)

    # ---- evaluation ---------------------------------------------------------------------

    def evaluate(self, agent_state: AgentState, envs: HostVectorEnv, greedy: bool = True,
                 rng: np.random.Generator | None = None, max_steps: int | None = None,
                 lengths: bool = False):
        """The undiscounted return of one episode in each of `envs` (acting greedily by
        default); an episode still running after `max_steps` counts what it has earned.
        With `lengths`, (returns, episode lengths)."""
        rng = rng if rng is not None else np.random.default_rng(0)
        max_steps = max_steps or steps_limit(envs)
        count = envs.num_envs
        raw = envs.reset()
        returns = np.full(count, np.nan)
        running = np.zeros(count)
        steps = np.zeros(count, np.int64)
        policy = NumpyPolicy(self.agent, agent_state) if self.numpy_actor else None
        carry, starts = self.agent.initial_carry(count), np.ones(count, bool)
        spec = self.agent.action_spec
        for _ in range(max_steps):
            if policy is not None:
                action = (policy.greedy(raw) if greedy
                          else policy.sample(raw, self._noise(rng, (count,))))
            else:
                carry, action, _, _, outputs = self._act(
                    agent_state, agent_state.params, carry, raw, starts,
                    self._noise(rng, (count,)))
                action = np.asarray(distribution_for(spec).greedy(outputs) if greedy else action)
            step = envs.step(self.action_map(action))
            running += np.where(np.isnan(returns), step.rewards, 0.0)
            steps += np.isnan(returns) & (True if step.valid is None else step.valid)
            for index, value, _ in step.finished:
                if np.isnan(returns[index]):
                    returns[index] = value
            if not np.isnan(returns).any():
                break
            raw, starts = step.observations, step.terminated | step.truncated
        returns = np.where(np.isnan(returns), running, returns)
        return (returns, steps) if lengths else returns
