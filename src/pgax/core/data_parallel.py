"""One run's environments split over several devices: the statistics that must then be
taken over all of them.

    with data_parallel.axis("runs"):        # while the per-device program is traced
        g = data_parallel.mean(local_g)      # pmean over the devices, else local_g itself

Every device holds the same parameters and optimiser state and steps its own block of the
run's environments. The gradient of a loss that is a mean over samples is the mean of the
devices' gradients when they hold equally many samples, so averaging it (and the batch
moments that normalise advantages, observations and rewards) keeps the devices' parameters
equal and the update that of the whole batch: synchronous data parallelism as in
Goyal et al. 2017 (arXiv 1706.02677) or A2C's many simulators (Mnih et al. 2016). What is
not reproduced bit for bit is the minibatch split: each device shuffles its own samples, so a
minibatch is a uniform subset of every device's block rather than of the whole batch.

Outside `axis` every function here is the identity, so single-device programs are unchanged.
"""

from __future__ import annotations

import contextlib
import threading

import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree


class _Tracing(threading.local):
    def __init__(self):
        self.axes: list[str] = []  # the data axis of the program this thread traces, if any


_TRACING = _Tracing()


@contextlib.contextmanager
def axis(name: str):
    """Trace the enclosed code as one device's share of a run split over mapped axis `name`."""
    _TRACING.axes.append(name)
    try:
        yield
    finally:
        _TRACING.axes.pop()


def traced_over(fn, name: str):
    """`fn` traced as one device's share of a run split over mapped axis `name`."""
    def share(*arguments):
        with axis(name):
            return fn(*arguments)

    return share


def active() -> bool:
    return bool(_TRACING.axes)


def _in_one_exchange(collective, x):
    # Every exchange is a rendezvous of the devices' threads: one PPO seed on 2 CPU devices
    # took 2.96 s with a pmean per statistic and 2.2-2.3 s with them packed into one.
    leaves, tree = jax.tree.flatten(x)
    if len(leaves) == 1:
        return jax.tree.unflatten(tree, [collective(leaves[0], _TRACING.axes[-1])])
    flat, unravel = ravel_pytree(leaves)
    return jax.tree.unflatten(tree, unravel(collective(flat, _TRACING.axes[-1])))


def mean(x):
    """x averaged over the devices of the run (every leaf of a pytree, in one exchange)."""
    return _in_one_exchange(jax.lax.pmean, x) if _TRACING.axes else x


def total(x):
    """x summed over the devices of the run (in one exchange)."""
    return _in_one_exchange(jax.lax.psum, x) if _TRACING.axes else x


def moments(*arrays, axis=None):
    """[(mean, variance)] of each array over `axis` and, for a split run, over every device,
    in one exchange: each device's own two-pass moments combined as
    var = mean_d(var_d) + mean_d(m_d²) − m², so only the spread of the devices' means is a
    difference of squares. Outside `axis`: jnp.mean and jnp.var, unchanged."""
    own = [(jnp.mean(a, axis=axis), jnp.var(a, axis=axis)) for a in arrays]
    if not _TRACING.axes:
        return own
    exchanged = mean([(m, v, m**2) for m, v in own])
    return [(m, v + jnp.maximum(square - m**2, 0.0)) for m, v, square in exchanged]


def minimum(x):
    """x's least value over the devices of the run."""
    return jax.tree.map(lambda v: jax.lax.pmin(v, _TRACING.axes[-1]), x) if _TRACING.axes else x


def own_key(key):
    """A key of this device's own: `key` folded with its index (`key` itself outside
    `axis`), so devices that share a key draw different environments and noise from it."""
    return jax.random.fold_in(key, index()) if _TRACING.axes else key


def size() -> int:
    """How many devices share the run (1 outside `axis`)."""
    return jax.lax.axis_size(_TRACING.axes[-1]) if _TRACING.axes else 1


def index():
    """This device's position among them (0 outside `axis`)."""
    return jax.lax.axis_index(_TRACING.axes[-1]) if _TRACING.axes else jnp.zeros((), jnp.int32)
