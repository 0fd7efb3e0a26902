"""Seeds spread over several devices: on a CPU, host devices that XLA runs side by side.

One XLA CPU computation keeps about one core busy on this project's training; with the seeds
cut into equal blocks, one per device (``shard_map``: the blocks never communicate), a 2-core
machine runs two blocks at once. Per seed the numbers equal a one-device run's wherever they do
not depend on how many seeds are vmapped beside it (as with ``train --procs``).
"""

from __future__ import annotations

from typing import Callable

import jax
import numpy as np
from jax.sharding import Mesh, PartitionSpec

from macmarl.config import ConfigError

SEEDS = "seeds"


def request_cpu_devices(n: int) -> None:
    """Give the CPU backend at least ``n`` devices. Effective only before JAX's first computation;
    afterwards it does nothing (:func:`prepare` then says whether the devices are there)."""
    _at_least_one(n)
    if n == 1:
        return  # every backend has one; leave a count set elsewhere (XLA_FLAGS, jax.config) alone
    try:
        jax.config.update("jax_num_cpu_devices", n)
    except RuntimeError:  # the backend has started with its count
        pass


def over_seeds(fn: Callable, n_seeds: int, devices: int = 1, donate: bool = False) -> Callable:
    """``jit(vmap(fn))`` over the leading seed axis of every argument and result; with
    ``devices > 1`` the seeds are cut into ``devices`` equal blocks, one per device."""
    donate_argnums = (0,) if donate else ()
    if devices == 1:
        return jax.jit(jax.vmap(fn), donate_argnums=donate_argnums)
    prepare(n_seeds, devices)
    mesh = Mesh(np.array(jax.devices()[:devices]), (SEEDS,))
    spec = PartitionSpec(SEEDS)
    blocks = jax.shard_map(jax.vmap(fn), mesh=mesh, in_specs=spec, out_specs=spec, check_vma=False)
    return jax.jit(blocks, donate_argnums=donate_argnums)


def check_split(n_seeds: int, devices: int) -> None:
    """A :class:`ConfigError` unless ``devices`` ≥ 1 and ``n_seeds`` seeds split evenly over them."""
    _at_least_one(devices)
    if n_seeds % devices:
        raise ConfigError(f"{n_seeds} seeds do not split evenly over {devices} devices: give a multiple "
                          f"of {devices} seeds or fewer devices")


def prepare(n_seeds: int, devices: int) -> None:
    """Check that ``n_seeds`` seeds split evenly over ``devices`` devices and that JAX has them
    (on a CPU asking for them first, :func:`request_cpu_devices`); a :class:`ConfigError` if not."""
    check_split(n_seeds, devices)
    request_cpu_devices(devices)
    have, platform = len(jax.devices()), jax.devices()[0].platform
    if have < devices:
        fix = (f"JAX fixes its CPU device count at its first computation: ask for them before it, with "
               f"macmarl.devices.request_cpu_devices({devices}) right after the imports (`train(..., devices={devices})` "
               f"and `macmarl train --devices {devices}` do it when they are the first to compute)"
               if platform == "cpu" else f"give at most {have}")
        raise ConfigError(f"{devices} devices asked for, JAX has {have} {platform} device(s): {fix}")


def _at_least_one(devices: int) -> None:
    if devices < 1:
        raise ConfigError(f"devices must be at least 1, got {devices}")
