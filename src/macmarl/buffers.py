"""Episode replay store (spec §7, Mac-CERTs / Mac-JERTs), pure JAX with fixed shapes.

A :class:`ReplayBuffer` is a pytree state holding whole episodes as ``[slots, H, ...]`` arrays of
any pytree of per-step fields chosen by the caller (obs, next obs, cur_mac, mac_done, reward, term,
valid, avail, state, and the derived ``R``/``g`` fields of :func:`macmarl.trajectories.derive`
computed at store time over the *full* episode). Every function jits and vmaps (over seeds, or over
a stack of buffers); nothing depends on data through shapes.

Two sampling units (spec §7):

* **Episodes** (``sample_epi``): :func:`init` with ``capacity`` episodes; :func:`sample_episodes`.
* **Trace windows** (spec §3.4): :func:`init` with ``trace_len=W`` and ``capacity`` counted in
  *windows*. An episode of real length L owns ``L + W − 1`` windows; window j covers episode steps
  ``j − W + 1 … j`` (the first starts W − 1 steps before the episode, the last at its final step),
  with steps outside the episode zero-filled and ``valid = 0``. Windows are numbered globally in
  insertion order (episode by episode, by start); the store keeps the newest ``capacity`` of them,
  so the oldest windows are evicted one by one (FIFO), like ref's window deque. Episodes are kept in
  a ring of ``slots`` (default ``capacity // W + 1``, always enough since every episode owns at
  least W windows; pass ``max_episodes`` to use less memory, then whole old episodes are evicted
  earlier when the ring is full; an episode with no valid step owns no window but takes a slot).
  :func:`sample_windows` returns ``[batch, W, ...]``.

**Sampling without replacement.** Items (present episodes, or live windows) are ranked by age, so
the live items are always ``count`` consecutive ranks, and a batch is a set of ``batch_size``
distinct ranks in ``[0, count)``. We draw it with Floyd's algorithm (for j = count − k … count − 1:
draw t uniform in ``[0, j]``; take t unless already taken, else take j), which yields every k-subset
with equal probability, then shuffle the batch with a random permutation, so every ordered sample of
distinct items is equally likely (exact, no ties). All k draws are made at once; only the "already
taken?" resolution is a ``fori_loop`` over the batch (``O(batch²)`` comparisons), so the cost does
not grow with the capacity. (A Gumbel/uniform top-k over all ``capacity`` ranks is the obvious
alternative and is also exact, but ``top_k`` over 100k windows cost ~28 ms per sample on a 2-core
CPU against ~0.4 ms here.) Ranks map back to (slot, window offset) by a ``searchsorted`` over the
slots' first window numbers. ``batch_size`` must be ≤ ``capacity`` (in the sampling unit); when
fewer than ``batch_size`` items are stored, every stored item is returned once and the surplus
entries have ``sampled = False`` and ``valid = 0`` everywhere.

**Mac-CERTs and Mac-JERTs are two views of one sample.** Store the
:class:`~macmarl.trajectories.Derived` record of each episode among the fields, e.g. ``{"obs": …,
"derived": derive(…)}``. After one ``sample_*`` call every agent and the centralized learner read
the *same* items: ``trajectories.individual(batch.data["derived"])`` gives the per-agent fields
(new_i, R_i, g_i, ℓ_i: Mac-CERTs) and ``trajectories.joint(batch.data["derived"])`` the joint ones
(newJ, RJ, gJ, ℓJ: Mac-JERTs). Parallel-MacDec-DDRQN simply keeps two buffers. In windows, the
stored R/g are the full-macro values even when the macro-action began before the window (spec §3.4),
the stored ``start`` indices are episode time steps (see :attr:`Batch.step`), and the GRU update
mask is ``trajectories.update_mask(new, batch.valid, batch.first)``.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

Array = jax.Array
_NO_WINDOW = jnp.iinfo(jnp.int32).max  # first-window key of an empty slot (sorts last)


@struct.dataclass
class ReplayBuffer:
    """FIFO episode store. ``data`` leaves are ``[slots, H, ...]``; counters are int32.

    length: ``[slots]`` real steps of each stored episode (0 for an empty slot).
    first_window: ``[slots]`` global number of the episode's first window (window mode).
    num_added: episodes ever added; the next one goes to slot ``num_added % slots``.
    windows_added: windows ever added (window mode; 0 otherwise).
    """

    data: Any
    length: Array
    first_window: Array
    num_added: Array
    windows_added: Array
    slots: int = struct.field(pytree_node=False)
    horizon: int = struct.field(pytree_node=False)
    capacity: int = struct.field(pytree_node=False)  # episodes, or windows if trace_len > 0
    trace_len: int = struct.field(pytree_node=False)  # 0 = episode mode


@struct.dataclass
class Batch:
    """A sampled batch; time axis ``T`` is H for episodes and W for windows.

    data: the stored fields, ``[batch, T, ...]`` (window steps outside the episode are zeros).
    valid: ``[batch, T]`` bool, real episode steps of a sampled item.
    first: ``[batch, T]`` bool, the item's first real step (u = 1 there, spec §3.4).
    step: ``[batch, T]`` int32, the episode time index of each position (negative before the start).
    slot: ``[batch]`` int32, the ring slot the item came from.
    sampled: ``[batch]`` bool, false for surplus entries when fewer items than ``batch`` are stored.
    """

    data: Any
    valid: Array
    first: Array
    step: Array
    slot: Array
    sampled: Array


# ------------------------------------------------------------------------------ construction
def _horizon_of(episode: Any) -> int:
    """The common leading (time) length of an episode pytree's leaves."""
    shapes = [jnp.shape(leaf) for leaf in jax.tree.leaves(episode)]
    if not shapes or any(len(shape) == 0 for shape in shapes):
        raise ValueError("an episode must be a non-empty pytree of [H, ...] arrays (time first)")
    lengths = {shape[0] for shape in shapes}
    if len(lengths) != 1:
        raise ValueError(f"all fields of an episode need one leading time length, got {lengths}")
    return lengths.pop()


def init(
    example_episode: Any,
    capacity: int,
    *,
    trace_len: int | None = None,
    max_episodes: int | None = None,
) -> ReplayBuffer:
    """An empty store shaped after one episode (a pytree of ``[H, ...]`` arrays, not batched).

    Without ``trace_len``, ``capacity`` counts episodes. With ``trace_len = W``, ``capacity``
    counts trace windows and the ring has ``max_episodes`` slots (default ``capacity // W + 1``).
    """
    if capacity < 1:
        raise ValueError(f"capacity must be a positive int, got {capacity}")
    if trace_len is None:
        slots, window = capacity, 0
    else:
        if trace_len < 1:
            raise ValueError(f"trace_len must be a positive int, got {trace_len}")
        if max_episodes is not None and max_episodes < 1:
            raise ValueError(f"max_episodes must be a positive int, got {max_episodes}")
        slots, window = max_episodes or capacity // trace_len + 1, trace_len
    horizon = _horizon_of(example_episode)
    data = jax.tree.map(
        lambda x: jnp.zeros((slots,) + jnp.shape(x), jnp.asarray(x).dtype), example_episode
    )
    return ReplayBuffer(
        data=data,
        length=jnp.zeros((slots,), jnp.int32),
        first_window=jnp.full((slots,), _NO_WINDOW, jnp.int32),
        num_added=jnp.zeros((), jnp.int32),
        windows_added=jnp.zeros((), jnp.int32),
        slots=slots,
        horizon=horizon,
        capacity=capacity,
        trace_len=window,
    )


def episode_length(valid: Array) -> Array:
    """Real length of each episode ``[B, H] -> [B]`` int32: the number of *leading* valid steps."""
    return jnp.sum(jnp.cumprod(jnp.asarray(valid, jnp.int32), axis=-1), axis=-1, dtype=jnp.int32)


def add(buf: ReplayBuffer, episodes: Any, valid: Array) -> ReplayBuffer:
    """Store a batch of whole episodes (leaves ``[B, H, ...]``, ``valid [B, H]``), oldest first.

    Slots are overwritten in FIFO order; if ``B`` exceeds the ring, only the last ``slots``
    episodes of the batch are kept (the earlier ones count as added and immediately evicted).
    """
    length = episode_length(valid)
    count = length.shape[0]
    if buf.trace_len:
        windows = jnp.where(length > 0, length + buf.trace_len - 1, 0).astype(jnp.int32)
    else:
        windows = jnp.zeros_like(length)
    first = buf.windows_added + jnp.cumsum(windows) - windows
    order = jnp.arange(count, dtype=jnp.int32)
    target = jnp.where(order >= count - buf.slots, (buf.num_added + order) % buf.slots, buf.slots)

    def put(store: Array, new: Array) -> Array:
        return store.at[target].set(jnp.asarray(new, store.dtype), mode="drop")

    return buf.replace(
        data=jax.tree.map(put, buf.data, episodes),
        length=put(buf.length, length),
        first_window=put(buf.first_window, first),
        num_added=buf.num_added + count,
        windows_added=buf.windows_added + jnp.sum(windows, dtype=jnp.int32),
    )


# ------------------------------------------------------------------------------------ counts
def num_episodes(buf: ReplayBuffer) -> Array:
    """Episodes currently stored (int32 scalar); they occupy slots ``0 … num_episodes − 1``."""
    return jnp.minimum(buf.num_added, buf.slots)


def _slots_by_age(buf: ReplayBuffer) -> tuple[Array, Array]:
    """Slot ids from oldest to newest, and their first-window numbers (empty slots last)."""
    full = buf.num_added >= buf.slots
    oldest = jnp.where(full, buf.num_added % buf.slots, 0)
    order = (oldest + jnp.arange(buf.slots, dtype=jnp.int32)) % buf.slots
    present = jnp.arange(buf.slots) < num_episodes(buf)
    return order, jnp.where(present, buf.first_window[order], _NO_WINDOW)


def _live_windows(buf: ReplayBuffer) -> tuple[Array, Array]:
    """Number of the oldest live window and how many windows are live (int32 scalars)."""
    _, firsts = _slots_by_age(buf)
    lowest = jnp.maximum(buf.windows_added - buf.capacity, firsts[0])
    return lowest, jnp.maximum(buf.windows_added - lowest, 0)


def num_windows(buf: ReplayBuffer) -> Array:
    """Trace windows currently stored (int32 scalar; window mode)."""
    _require_windows(buf)
    return _live_windows(buf)[1]


def _require_windows(buf: ReplayBuffer) -> None:
    if not buf.trace_len:
        raise ValueError("this buffer stores episodes; create it with init(..., trace_len=W)")


# ---------------------------------------------------------------------------------- sampling
def _distinct_ranks(
    key: Array, count: Array, universe: int, batch_size: int
) -> tuple[Array, Array]:
    """``batch_size`` distinct ranks uniform in ``[0, count)`` (Floyd's algorithm, then shuffled).

    Returns the ranks (int32, in uniformly random order) and whether each is a real item; if
    ``count < batch_size`` all ``count`` ranks appear once and the surplus entries are -1/False.
    ``universe`` is the largest possible ``count`` (the capacity), used to validate ``batch_size``.
    """
    if not 1 <= batch_size <= universe:
        raise ValueError(f"batch_size must be in 1..{universe} (the capacity), got {batch_size}")
    key_draw, key_perm = jax.random.split(key)
    top = jnp.asarray(count, jnp.int32) - batch_size + jnp.arange(batch_size, dtype=jnp.int32)
    draws = jax.random.randint(key_draw, (batch_size,), 0, jnp.maximum(top + 1, 1), jnp.int32)

    def choose(i: Array, chosen: Array) -> Array:
        pick = jnp.where(jnp.any(chosen == draws[i]), top[i], draws[i])
        return chosen.at[i].set(jnp.where(top[i] >= 0, pick, -1))

    empty = jnp.full((batch_size,), -1, jnp.int32)
    chosen = jax.lax.fori_loop(0, batch_size, choose, empty, unroll=8)
    ranks = jax.random.permutation(key_perm, chosen)
    return ranks, ranks >= 0


def sample_episodes(buf: ReplayBuffer, key: Array, batch_size: int) -> Batch:
    """``batch_size`` stored episodes, uniformly without replacement, as ``[batch, H, ...]``.

    The episode data is returned as stored (its padding steps included); ``valid`` marks the
    real steps of sampled episodes. Surplus entries (``sampled = False``) are all zeros.
    """
    rank, sampled = _distinct_ranks(key, num_episodes(buf), buf.slots, batch_size)
    slot = jnp.maximum(rank, 0)  # the present episodes occupy slots 0 … num_episodes − 1
    step = jnp.broadcast_to(jnp.arange(buf.horizon, dtype=jnp.int32), (batch_size, buf.horizon))
    valid = (step < buf.length[slot][:, None]) & sampled[:, None]

    def gather(x: Array) -> Array:
        rows = x[slot]
        keep = sampled.reshape((-1,) + (1,) * (rows.ndim - 1))
        return jnp.where(keep, rows, jnp.zeros_like(rows))

    return Batch(
        data=jax.tree.map(gather, buf.data),
        valid=valid,
        first=valid & (step == 0),
        step=step,
        slot=slot,
        sampled=sampled,
    )


def sample_windows(buf: ReplayBuffer, key: Array, batch_size: int) -> Batch:
    """``batch_size`` live trace windows, uniformly without replacement, as ``[batch, W, ...]``.

    Window j of an episode covers steps ``j − W + 1 … j``; positions outside ``0 … L − 1`` are
    zero-filled with ``valid = 0``. ``first`` marks the window's first real step (u = 1, spec §3.4).
    """
    _require_windows(buf)
    width = buf.trace_len
    lowest, live = _live_windows(buf)
    rank, sampled = _distinct_ranks(key, live, buf.capacity, batch_size)
    number = lowest + jnp.maximum(rank, 0)
    order, firsts = _slots_by_age(buf)
    position = jnp.clip(jnp.searchsorted(firsts, number, side="right") - 1, 0, buf.slots - 1)
    slot = order[position]
    offset = number - buf.first_window[slot]  # window index j within its episode
    begin = offset - (width - 1)
    step = (begin[:, None] + jnp.arange(width, dtype=jnp.int32)).astype(jnp.int32)
    valid = (step >= 0) & (step < buf.length[slot][:, None]) & sampled[:, None]
    index = jnp.clip(step, 0, buf.horizon - 1)

    def gather(x: Array) -> Array:
        rows = x[slot[:, None], index]
        keep = valid.reshape(valid.shape + (1,) * (rows.ndim - 2))
        return jnp.where(keep, rows, jnp.zeros_like(rows))

    return Batch(
        data=jax.tree.map(gather, buf.data),
        valid=valid,
        first=valid & (step == jnp.maximum(begin, 0)[:, None]),
        step=step,
        slot=slot,
        sampled=sampled,
    )


__all__ = [
    "Batch",
    "ReplayBuffer",
    "add",
    "episode_length",
    "init",
    "num_episodes",
    "num_windows",
    "sample_episodes",
    "sample_windows",
]
