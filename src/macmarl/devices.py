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
    """Give the CPU backend ``n`` devices; must run before JAX's first computation."""
    if n < 1:
        raise ConfigError(f"devices must be at least 1, got {n}")
    try:
        jax.config.update("jax_num_cpu_devices", n)
    except RuntimeError as err:
        if len(jax.devices()) < n:
            raise ConfigError(f"JAX already runs with {len(jax.devices())} device(s), {n} asked for: set "
                              f"jax.config.update('jax_num_cpu_devices', {n}) right after `import jax`, "
                              f"before any computation (or use `macmarl train --devices {n}`)") from err


def over_seeds(fn: Callable, n_seeds: int, devices: int = 1, donate: bool = False) -> Callable:
    """``jit(vmap(fn))`` over the leading seed axis of every argument and result; with
    ``devices > 1`` the seeds are cut into ``devices`` equal blocks, one per device."""
    donate_argnums = (0,) if donate else ()
    if devices == 1:
        return jax.jit(jax.vmap(fn), donate_argnums=donate_argnums)
    check(n_seeds, devices)
    mesh = Mesh(np.array(jax.devices()[:devices]), (SEEDS,))
    spec = PartitionSpec(SEEDS)
    blocks = jax.shard_map(jax.vmap(fn), mesh=mesh, in_specs=spec, out_specs=spec, check_vma=False)
    return jax.jit(blocks, donate_argnums=donate_argnums)


def check(n_seeds: int, devices: int) -> None:
    """Raise a :class:`ConfigError` unless ``n_seeds`` seeds can be cut over ``devices`` devices."""
    if devices < 1:
        raise ConfigError(f"devices must be at least 1, got {devices}")
    if n_seeds % devices:
        raise ConfigError(f"{n_seeds} seeds do not split evenly over {devices} devices: give a multiple "
                          f"of {devices} seeds or fewer devices")
    have = len(jax.devices())
    if have < devices:
        raise ConfigError(f"{devices} devices asked for, JAX has {have}: on a CPU call "
                          f"macmarl.devices.request_cpu_devices({devices}) before JAX's first computation "
                          f"(`macmarl train --devices {devices}` does)")
