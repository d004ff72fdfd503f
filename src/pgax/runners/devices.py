"""Runs spread over the host's devices: padding to whole rows of devices, and `shard_map`.

With one CPU device per core (`pgax.process.configure`), each device executes its block of
the vmapped runs on its own thread, and a device holding one run runs it unbatched.
"""

from __future__ import annotations

import math
import os

import jax
import jax.numpy as jnp
import numpy as np


def lanes(runs: int, devices: int | None = None) -> int:
    """How many runs to compute so that they divide evenly over the devices they fill: the
    runs themselves when there are no more of them than devices (one each), else the fewest
    whole rows of `ceil(runs / devices)` per device (17 runs on 16 devices: 18)."""
    devices = len(jax.local_devices()) if devices is None else devices
    if runs <= devices:
        return runs
    per_device = math.ceil(runs / devices)
    return per_device * math.ceil(runs / per_device)


def data_parallel_split(config, runs: int, devices: int | None = None) -> int:
    """Over how many devices to split a single run's environments (1: not split).

    A run of an algorithm whose update allows it (`DATA_PARALLEL` declared by its own config
    class, not inherited, since a subclass may adapt to the batch: PPO, TRPO), with an MLP torso and
    no recurrent core, is split over the most devices that divide its environments into
    blocks whose samples divide into its minibatches of at least MIN_SPLIT_MINIBATCH each.
    One CartPole PPO seed (16 envs × 128 steps, 4 × 4 minibatches), 500k steps: a second call
    of 2.13 s split over 2 CPU devices, 2.78 s unsplit (BENCHMARKS.md).
    PGAX_DATA_PARALLEL=0 keeps every run on one device."""
    if (runs != 1 or os.environ.get("PGAX_DATA_PARALLEL", "").strip() == "0"
            or not vars(type(config)).get("DATA_PARALLEL", False) or config.network.recurrent
            or config.network.torso != "mlp"):
        return 1
    devices = len(jax.local_devices()) if devices is None else devices
    for count in range(devices, 1, -1):
        envs, rest = divmod(config.num_envs, count)
        samples, uneven = divmod(envs * config.rollout_length, config.minibatches)
        if rest == 0 and not uneven and samples >= MIN_SPLIT_MINIBATCH:
            return count
    return 1


# The fewest samples of a minibatch each device must hold for a split to pay for its
# exchanges, about 80 µs each on this 2-core VM (one per gradient step). One CartPole PPO
# seed, 256 per device (16 envs × 128 steps, 4 minibatches): split faster than one core; 128
# per device (pgax's default 8 envs): slower (benchmarks/results/data_parallel_speed.json).
MIN_SPLIT_MINIBATCH = 256


def pad_runs(x, count: int):
    """x [runs, ...] with its last run repeated up to `count` runs (NumPy stays NumPy)."""
    extra = count - x.shape[0]
    xp = np if isinstance(x, np.ndarray) else jnp
    return x if extra == 0 else xp.concatenate([x, xp.repeat(x[-1:], extra, axis=0)])


def run_sharding(runs: int):
    """A sharding of a leading axis of `runs` over as many devices as divide it; None when
    fewer than two would be used."""
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    devices = jax.local_devices()
    count = max(d for d in range(1, len(devices) + 1) if runs % d == 0)
    if count < 2:
        return None
    return NamedSharding(Mesh(np.array(devices[:count]), ("runs",)), PartitionSpec("runs"))


def over_runs(fn, runs: int, shared: int = 0):
    """`fn` over a leading axis of runs: vmapped, or for a single run applied to it unbatched.

    A vmapped network whose parameters differ per run multiplies by batched dot products,
    which XLA's CPU backend runs far slower than plain ones when the matrices are small: a
    recurrent PPO's loop over time trained at 3.8k steps/s vmapped over one run, 9.6k unbatched.

    The last `shared` arguments hold one value per run that is the same in every run (such as
    a chunk's length); `fn` gets the first run's, unbatched, so that a loop bounded by it stays
    one loop instead of a vmapped one with a predicate per run. They are arrays over the runs
    like the rest so that a program's every argument is split over the devices alike.
    """
    def split(arguments):
        cut = len(arguments) - shared
        return arguments[:cut], tuple(x[0] for x in arguments[cut:])

    if runs > 1:
        def batched(*arguments):
            mapped, common = split(arguments)
            return jax.vmap(lambda *each: fn(*each, *common))(*mapped)

        return batched if shared else jax.vmap(fn)

    def single(*arguments):
        mapped, common = split(arguments)
        outputs = fn(*jax.tree.map(lambda x: x[0], mapped), *common)
        return jax.tree.map(lambda x: jnp.expand_dims(x, 0), outputs)

    return single


def over_device_runs(fn, runs: int, sharding, inputs: int, shared: int = 0):
    """`fn` over a leading axis of runs split over `sharding`'s devices: each device applies
    `over_runs` to its own block, so with one run per device it runs that run unbatched.

    Left to jit, a vmapped program over 2 runs on 2 devices is partitioned as one batched
    program, with the batched dots and convolutions `over_runs` avoids: 2 seeds of CartPole
    PPO trained at 1.5× one seed's steps/s, and of MinAtar PPO at 1.0×. `shared`: as for
    `over_runs`."""
    if sharding is None:
        return over_runs(fn, runs, shared)
    from jax.sharding import PartitionSpec

    mesh = sharding.mesh
    specs = dict(mesh=mesh, in_specs=(PartitionSpec("runs"),) * inputs,
                 out_specs=PartitionSpec("runs"))
    if hasattr(jax, "shard_map"):  # JAX ≥ 0.7
        return jax.shard_map(over_runs(fn, runs // mesh.size, shared), check_vma=False,
                             **specs)
    from jax.experimental.shard_map import shard_map

    return shard_map(over_runs(fn, runs // mesh.size, shared), check_rep=False, **specs)


def jit_kwargs(sharding, inputs: int) -> dict:
    """jit's in/out shardings for a function whose every argument and result is split over
    the runs (nothing when there is no sharding)."""
    if sharding is None:
        return {}
    return dict(in_shardings=(sharding,) * inputs, out_shardings=sharding)
