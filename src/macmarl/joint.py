"""Joint macro-action spaces: indexing, masks for agents that are still running, and the
conditional argmax of Mac-Cen-Q / MacDec-DDRQN (spec §0, §5.1) and Mac-CAC's joint policy.

A joint action is the row-major index of ``(m_1, …, m_N)`` with agent 1 most significant,
over the real action counts ``num_actions`` (padding of heterogeneous agents excluded).
"""

from __future__ import annotations

from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np

Array = jax.Array


def joint_size(num_actions: Sequence[int]) -> int:
    """``|M⃗| = Π_i |M_i|``."""
    return int(np.prod(num_actions))


def joint_components(num_actions: Sequence[int]) -> np.ndarray:
    """``[|M⃗|, N]`` int32 table: row ``j`` holds each agent's action in joint action ``j``."""
    grids = np.unravel_index(np.arange(joint_size(num_actions)), tuple(num_actions))
    return np.stack(grids, axis=-1).astype(np.int32)


def joint_index(actions: Array, num_actions: Sequence[int]) -> Array:
    """Joint index of per-agent actions ``[..., N]`` -> ``[...]`` int32."""
    strides = np.cumprod((list(num_actions[1:]) + [1])[::-1])[::-1].astype(np.int32)
    return jnp.sum(jnp.asarray(actions, jnp.int32) * strides, axis=-1)


def joint_mask(fixed: Array, fixed_action: Array, avail: Array, num_actions: Sequence[int]) -> Array:
    """``[|M⃗|]`` bool: joint actions whose fixed agents take ``fixed_action`` and whose free
    agents take an available action. ``fixed, fixed_action: [N]``, ``avail: [N, max_actions]``."""
    comp = jnp.asarray(joint_components(num_actions))  # [J, N]
    agents = jnp.arange(len(num_actions))
    per_agent = jnp.where(
        fixed[None, :], comp == fixed_action[None, :], avail[agents[None, :], comp]
    )
    return jnp.all(per_agent, axis=-1)


def conditional_argmax(
    q: Array, fixed: Array, fixed_action: Array, avail: Array, num_actions: Sequence[int]
) -> Array:
    """Best joint action given that ``fixed`` agents keep ``fixed_action`` (paper eq. 21).
    ``q: [|M⃗|]`` -> joint index (int32)."""
    mask = joint_mask(fixed, fixed_action, avail, num_actions)
    return jnp.argmax(jnp.where(mask, q, -jnp.inf)).astype(jnp.int32)


def split_joint(index: Array, num_actions: Sequence[int]) -> Array:
    """Per-agent components ``[..., N]`` of joint indices ``[...]``."""
    return jnp.asarray(joint_components(num_actions))[index]
