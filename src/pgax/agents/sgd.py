"""Minibatch stochastic gradient descent over epochs, shared by every deep agent.

    state, metrics = flat_epochs(gradient_step, state, whole, key, config)

Each epoch visits the batch in `minibatches` shuffled minibatches, one gradient step each
(Schulman et al. 2017, Algorithm 1); a recurrent agent's minibatches are sets of whole
sequences, replayed from the carries the agent had when it acted. The optimiser runs on one
flat parameter vector, with global gradient-norm clipping and an optionally annealed step
size (the implementation details of Huang et al. 2022, arXiv 2205.09123).
"""

from __future__ import annotations

import itertools
import math

import jax
import jax.numpy as jnp
import optax
from jax.flatten_util import ravel_pytree

from pgax.core import data_parallel

OPTIMIZERS = ("adam", "rmsprop", "rmsprop_tf", "sgd")


def optimizer(name: str) -> optax.GradientTransformation:
    """The direction of the step, before the step size: Adam, RMSProp or plain SGD.

    eps = 1e-5 as in the PPO and A2C reference implementations (Huang et al. 2022, detail 3).
    RMSProp divides by sqrt(ν + ε), ν ← 0.99 ν + 0.01 g². "rmsprop" starts ν at 0, as
    PyTorch does, so its first steps are about g/sqrt(0.01 g² + ε): up to 10 α per parameter
    whatever the gradient's size. "rmsprop_tf" starts ν at 1, as TensorFlow 1's RMSProp did
    in OpenAI Baselines' A2C, and as Stable-Baselines3's RMSpropTFLike does for the RL
    Baselines3 Zoo's Atari A2C: its first steps are about α·g, growing to the same steps as
    "rmsprop" as ν forgets its start (0.99ⁿ: 1 % left after 460 updates).
    """
    if name == "adam":
        return optax.scale_by_adam(eps=1e-5)
    if name == "sgd":
        return optax.identity()  # θ ← θ − α ∇L: the plain steps of the original CACLA
    return optax.scale_by_rms(decay=0.99, eps=1e-5,
                              initial_scale=1.0 if name == "rmsprop_tf" else 0.0)


def learning_rate(state, anneal: bool):
    """α, or α·max(0, 1 − updates/total_updates) when annealed linearly to 0."""
    if not anneal:
        return state.hyper["learning_rate"]
    fraction = 1.0 - state.updates.astype(jnp.float32) / state.hyper["total_updates"]
    return state.hyper["learning_rate"] * jnp.maximum(fraction, 0.0)


def gradient_step(loss, state, minibatch, config):
    """One step θ ← θ − α·d(clip(∇L)) of the optimiser on `loss(params, state, minibatch)`."""
    grads, metrics = jax.grad(loss, has_aux=True)(state.params, state, minibatch)
    # The optimiser works on one flat vector: a handful of XLA ops instead of a handful per
    # parameter array, which on a CPU is most of the cost of a small network's step.
    # With a run split over devices each holds its share of the minibatch, and the mean of
    # their gradients is the whole minibatch's (pgax.core.data_parallel).
    flat_grads = data_parallel.mean(ravel_pytree(grads)[0])
    state, grad_norm = apply_gradient(state, flat_grads, config)
    return state, dict(metrics, grad_norm=grad_norm)


def apply_gradient(state, flat_grads, config):
    """(state after θ ← θ − α·d(clip(g)), ‖g‖) for a flat gradient g of the loss: global norm
    clipping to `max_grad_norm`, then the optimiser's direction d and the step size α.

    The gradient need not have been taken at `state.params`: A3C's parameter server applies
    gradients that workers took at older copies (Mnih et al. 2016, Algorithm S3)."""
    flat_params, unravel = ravel_pytree(state.params)
    grad_norm = jnp.sqrt(jnp.sum(flat_grads**2))
    if config.max_grad_norm is not None:
        flat_grads = flat_grads * jnp.minimum(1.0, config.max_grad_norm / (grad_norm + 1e-6))
    directions, opt_state = optimizer(config.optimizer).update(flat_grads, state.opt_state,
                                                               flat_params)
    params = unravel(flat_params - learning_rate(state, config.anneal_lr) * directions)
    state = state._replace(params=params, opt_state=opt_state, updates=state.updates + 1)
    return state, grad_norm


def uniform_permutation(words):
    """A uniformly random permutation of range(size) from [rounds, size] random uint32 words,
    each round one sort of a single uint32 operand.

    Round r sorts the keys k_i = (w_ri with its low b bits cleared) | i, b = ⌈log₂ size⌉, and
    reads the indices back from the low bits: the order of the words' 32 − b high bits, ties
    kept in index order. Composing the rounds (σ = σ₁ ∘ σ₂ ∘ …) leaves a pair in index order
    only if it tied in every round, probability 2^−(rounds·(32 − b)); `permutation_rounds`
    makes that at most 2⁻³², as for one argsort of 32-bit words. A single-operand sort is
    what XLA's CPU backend sorts fast: 2,048 samples in 38 µs a round on one AVX-512 core,
    against 198 µs for `jnp.argsort` (a two-operand sort with a comparator call per compare).
    """
    size = words.shape[1]
    low = jnp.uint32((1 << index_bits(size)) - 1)
    index = jnp.arange(size, dtype=jnp.uint32)
    permutation = None
    for round_words in words:
        drawn = jax.lax.sort((round_words & ~low) | index) & low
        permutation = drawn if permutation is None else permutation[drawn]
    return permutation.astype(jnp.int32)


def index_bits(size: int) -> int:
    """b = ⌈log₂ size⌉ (at least 1): the low bits of a key that hold its index."""
    return max(1, (size - 1).bit_length())


def permutation_rounds(size: int) -> int:
    """Rounds of `uniform_permutation` for at least 32 random bits per pair of samples."""
    free = 32 - index_bits(size)
    if free < 4:
        raise ValueError(f"a batch of {size:,} samples is too large to permute with 32-bit "
                         f"keys; the most is {2**28:,}")
    return -(-32 // free)


def epoch_orders(key, epochs: int, size: int):
    """[epochs, size] sample orders: each row a permutation, each minibatch a uniform subset.

    One uniformly random permutation π (`uniform_permutation`) is read with a random stride
    per epoch: row e is π[(s_e·i + o_e) mod size] with s_e coprime to size. Any fixed set of
    distinct positions of a uniform permutation is a uniform random subset, so every minibatch
    of every epoch is one, whatever the law of the strides and offsets (here the draw's words
    modulo their ranges), and each row still partitions the batch. One permutation per update
    instead of one per epoch: XLA's CPU sort is the dearest op of a small PPO update. All of it
    comes from one draw of rounds·size + 2·epochs words, because every random call is a
    threefry expansion of its own in the compiled program, whose size is what a warm start
    spends loading it.
    """
    rounds = permutation_rounds(size)
    words = jax.random.bits(key, (rounds * size + 2 * epochs,), jnp.uint32)
    permutation = uniform_permutation(words[:rounds * size].reshape(rounds, size))
    words = words[rounds * size:]
    # Strides below 2³²/size keep s·i exact in uint32 for any batch that fits in memory.
    coprime = list(itertools.islice((s for s in range(1, min(size, 2**32 // size) + 1)
                                     if math.gcd(s, size) == 1), 4096))
    strides = jnp.asarray(coprime, jnp.uint32)[words[:epochs] % len(coprime)]
    offsets = words[epochs:] % size
    positions = (strides[:, None] * jnp.arange(size, dtype=jnp.uint32)[None, :]
                 + offsets[:, None]) % size
    return permutation[positions]


def tied_to(xs, carry):
    """`xs` with their values unchanged but, as far as XLA can tell, computed from `carry`:
    x + 0·c, with c the first element of the carry's first array (made finite, so that 0·c
    is 0; for an AgentState a parameter, which every gradient step writes).

    In straight-line code this keeps XLA's CPU scheduler from preparing every step's inputs
    before the steps that come first. `jax.lax.optimization_barrier` did not: in TRPO's Atari
    update it was gone from the optimised program, and the scratch memory stayed 5.8 GB.
    (A sum over every array of the carry tied as well, but doubled PPO's Atari compile.)"""
    leaves = [leaf for leaf in jax.tree.leaves(carry)
              if leaf.size and jnp.issubdtype(leaf.dtype, jnp.number)]
    if not leaves:
        return xs
    scalar = leaves[0].ravel()[0].astype(jnp.float32)
    zero = 0.0 * jnp.where(jnp.isfinite(scalar), scalar, 0.0)

    def tie(x):
        if not hasattr(x, "dtype"):
            return x
        if x.dtype == jnp.bool_:
            return x | zero.astype(bool)
        if jnp.issubdtype(x.dtype, jnp.number):
            return x + zero.astype(x.dtype)
        return x  # PRNG keys

    return jax.tree.map(tie, xs)


def loop(step, carry, xs, unroll: bool = False):
    """`jax.lax.scan(step, carry, xs)`, or with `unroll` a Python loop over xs' leading axis,
    whose outputs are stacked as scan's are: straight-line code with no while loop at all.
    Why not scan's own `unroll=True`: a scan of length 1 stays a while loop (A2C's one epoch
    of one minibatch), and inside one XLA's CPU backend gave the Nature CNN's kernel-gradient
    convolutions a generic layout: A2C's update on 80 Atari frames took 763 ms, against 67 ms
    before its convolutions were lax.conv (see `ActorCriticAgent.update`)."""
    if not unroll:
        return jax.lax.scan(step, carry, xs)
    outputs = []
    for index in range(jax.tree.leaves(xs)[0].shape[0]):
        x = jax.tree.map(lambda x, i=index: x[i], xs)
        # Tied to the carry, a step's inputs cannot be worked on before the step before it
        # has finished. Untied, XLA prepared every minibatch's frames for the Nature CNN at
        # once: TRPO's Atari update held 24 of them, 5.5 of its 5.8 GB of scratch memory.
        x = tied_to(x, carry)
        carry, out = step(carry, x)
        outputs.append(out)
    return carry, jax.tree.map(lambda *each: jnp.stack(each), *outputs)


def flat_epochs(step, state, whole, key, config, unroll: bool = False):
    """`config.epochs` passes of `step(state, minibatch)` over a flat batch [N, ...] in
    `config.minibatches` shuffled minibatches; returns (state, metrics[epochs, minibatches])."""
    minibatches, epochs = config.minibatches, config.epochs
    size = whole.advantages.shape[0]

    def epoch(state, xs):
        order, sums = xs
        shuffled = jax.tree.map(
            lambda x: x[order].reshape((minibatches, -1, *x.shape[1:])), whole)
        if sums is not None:
            shuffled = shuffled._replace(sums=sums)
        return loop(step, state, shuffled, unroll)

    if minibatches > 1:
        orders = epoch_orders(key, epochs, size)
    else:
        orders = jnp.broadcast_to(jnp.arange(size), (epochs, size))
    return loop(epoch, state, (orders, minibatch_sums(whole, orders, minibatches)), unroll)


def minibatch_sums(whole, orders, minibatches: int):
    """[epochs, minibatches, 3]: (Σw, Σw·Â, Σw·Â²) of every minibatch over all the devices
    a run is split over, or None when it is not (pgax.core.data_parallel). Advantages and
    weights are fixed through an update, so one exchange serves all its gradient steps."""
    if not data_parallel.active():
        return None
    shape = (*orders.shape[:1], minibatches, -1)
    w, a = whole.weights[orders].reshape(shape), whole.advantages[orders].reshape(shape)
    return data_parallel.total(jnp.stack([jnp.sum(w, -1), jnp.sum(w * a, -1),
                                          jnp.sum(w * a**2, -1)], axis=-1))


def sequence_epochs(step, state, whole, carries, key, config, unroll: bool = False):
    """The recurrent form of `flat_epochs`: the rollout [T, B, ...] is cut into sequences of
    `sequence_length` steps (default: the whole rollout), each starting from the carry the
    agent had there when acting, and each minibatch is a random set of them, [L, b, ...] with
    their starts, so the cores replay exactly what the rollout saw."""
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
        return loop(step, state, shuffled, unroll)

    if minibatches > 1:
        orders = jax.vmap(lambda k: jax.random.permutation(k, count))(
            jax.random.split(key, config.epochs))
    else:
        orders = jnp.broadcast_to(jnp.arange(count), (config.epochs, count))
    return loop(epoch, state, orders, unroll)
