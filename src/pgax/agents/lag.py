"""A ring of the last k parameter sets: how a compiled run reproduces asynchronous actors' lag.

    ring = lag_ring(params, k)             # k copies of θ_0
    behaviour = oldest(ring)               # θ_{n−k} once n ≥ k updates have been pushed
    ring = push(ring, params_before_update)

IMPALA's actors act with parameters some updates older than the learner's, and A3C's workers
compute gradients at parameters some updates older than the ones the gradients are applied
to (Mnih et al. 2016; Espeholt et al. 2018). Keeping the last k parameter sets in the agent's
own state and acting (or differentiating) with the oldest makes that lag exact and repeatable
in one compiled program, without a cluster.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


class LaggedParams(NamedTuple):
    """The last k parameter sets, the oldest at `oldest`."""

    history: object  # the parameter pytree with a leading axis of k
    oldest: jax.Array


def lag_ring(params, k: int) -> LaggedParams:
    """k copies of `params` (the lag grows from 0 to k over the first k updates)."""
    history = jax.tree.map(lambda x: jnp.broadcast_to(x, (k, *x.shape)), params)
    return LaggedParams(history, jnp.zeros((), jnp.int32))


def oldest(ring: LaggedParams):
    """The oldest parameter set of the ring: θ_{n−k} after n ≥ k pushes."""
    return jax.tree.map(lambda h: h[ring.oldest], ring.history)


def push(ring: LaggedParams, params) -> LaggedParams:
    """The ring with `params` in place of the oldest set."""
    history = jax.tree.map(lambda h, p: h.at[ring.oldest].set(p), ring.history, params)
    return LaggedParams(history, (ring.oldest + 1) % length(ring))


def length(ring: LaggedParams) -> int:
    """k, the number of parameter sets the ring holds."""
    return jax.tree.leaves(ring.history)[0].shape[0]


class LaggedActing:
    """An agent (mixin, before ActorCriticAgent) that acts with the parameters of k updates
    before, k = its config's field named `LAG_FIELD`, kept in a ring in its own state."""

    LAG_FIELD = ""

    @property
    def lag(self) -> int:
        return getattr(self.config, self.LAG_FIELD)

    def init_own(self, params):
        return lag_ring(params, self.lag) if self.lag else ()

    def acting_params(self, state):
        """The parameters the agent acts with: k updates old, or the current ones."""
        return oldest(state.own) if self.lag else state.params

    def remember(self, state, params):
        """`state` with `params` (those an update started from) in place of the oldest set."""
        return state._replace(own=push(state.own, params)) if self.lag else state
