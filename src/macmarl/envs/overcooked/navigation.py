"""The Overcooked navigation planner (spec overcooked.md §9.4) as a fixed-size JAX computation.

The reference planner is an A* search whose frontier is a binary min-heap; the move it returns
depends on the heap's exact tie-breaking, so this module reproduces that heap operation by
operation instead of substituting a BFS (which would pick different moves among equally short
paths). Everything has a fixed size: a heap array of :data:`CAPACITY` packed nodes; each sift
gathers and scatters one root-to-leaf path (at most :data:`_DEPTH` + 1 slots); a
``lax.while_loop`` pops at most one node per passable cell (≤ 25 iterations on the 7x7
kitchens) and expands its four neighbours in a ``fori_loop``. It jits and vmaps; under ``vmap``
the loop runs until the slowest planner of the batch has finished. Tests check it against a
direct ``heapq`` transcription of §9.4 on random maps.

A node is packed into one int32: ``key << 14 | g << 8 | cell << 2 | first_move`` with
``key = 2 * f + flag``. "a precedes b" (a.f < b.f, or equal f and a.flag <= b.flag, ties count
as preceding) is then exactly ``key(a) <= key(b)``.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

Array = jax.Array

SIZE = 7
CELLS = SIZE * SIZE
CAPACITY = 32  # > the 26 nodes a 7x7 kitchen can ever push (25 floor cells + start)
_DEPTH = 5  # levels below the root in a 32-slot heap
STAY = 4
FLOOR, AGENT = 0, 2

# Neighbour expansion order of the reference: right, left, down, up (primitive action ids).
_EXPANSION = ((0, 0, 1), (2, 0, -1), (1, 1, 0), (3, -1, 0))

_KEY_SHIFT, _G_SHIFT, _CELL_SHIFT = 14, 8, 2
_ACTIONS = np.array([a for a, _, _ in _EXPANSION], np.int32)
_STEPS = np.array([dr * SIZE + dc for _, dr, dc in _EXPANSION], np.int32)


def materialize(x: Any) -> Any:
    """``x`` (a pytree) computed once. XLA on CPU fuses a long chain of small computations into
    every element of each large consumer (the 49 cells of a grid, the 96 floats of the
    observations) and so repeats it; it never fuses a reduction into its consumers, so a
    reduction with the identity element (exact) stores the values instead."""

    def one(v: Array) -> Array:
        if v.dtype == bool:
            low = False
        elif jnp.issubdtype(v.dtype, jnp.floating):
            low = -jnp.inf
        else:
            low = jnp.iinfo(v.dtype).min
        return jnp.max(jnp.stack([v, jnp.full_like(v, low)]), axis=0)

    return jax.tree.map(one, x)


def _pack(key: Array, g: Array, cell: Array, first: Array) -> Array:
    return (key << _KEY_SHIFT) | (g << _G_SHIFT) | (cell << _CELL_SHIFT) | first


def _precedes(a: Array, b: Array) -> Array:
    return (a >> _KEY_SHIFT) <= (b >> _KEY_SHIFT)


def _ancestors(pos: Array) -> Array:
    """``[_DEPTH + 1]`` heap slots from ``pos`` up to the root; slots past the root are
    :data:`CAPACITY` (out of range, so scatters there are dropped)."""
    levels = jnp.arange(_DEPTH + 1, dtype=jnp.int32)
    anc = ((pos + 1) >> levels) - 1
    return jnp.where(anc >= 0, anc, CAPACITY)


def _write(heap: Array, path: Array, vals: Array) -> Array:
    """``heap`` with the slots ``path`` (distinct, or :data:`CAPACITY` for none) set to ``vals``;
    masked writes rather than a scatter, so that XLA on CPU fuses them with the search step."""
    slots = jnp.arange(CAPACITY, dtype=jnp.int32)
    for k in range(path.shape[0]):
        heap = jnp.where(slots == path[k], vals[k], heap)
    return heap


def _sift_up(heap: Array, path: Array, node: Array) -> Array:
    """Put ``node`` into the hole at ``path[0]`` and sift it towards the root: along ``path``
    (the hole's ancestors, nearest first), parents move down while ``node`` precedes them."""
    vals = heap[jnp.minimum(path, CAPACITY - 1)]
    moves = (path[1:] < CAPACITY) & _precedes(node, vals[1:])
    lift, rising = jnp.int32(0), jnp.bool_(True)  # levels the node rises (leading moves)
    for k in range(_DEPTH):
        rising = rising & moves[k]
        lift = lift + rising
    levels = jnp.arange(_DEPTH + 1)
    shifted = jnp.concatenate([vals[1:], vals[-1:]])
    new = jnp.where(levels < lift, shifted, jnp.where(levels == lift, node, vals))
    return _write(heap, path, new)


def _pop(heap: Array, size: Array) -> tuple[Array, Array, Array]:
    """Remove and return the root: the hole left at the root sinks to a leaf along the better
    children, the former last element fills it and sifts up (Python ``heapq.heappop``)."""
    size = size - 1
    last = heap[size]
    result = jnp.where(size == 0, last, heap[0])
    pos = jnp.int32(0)
    for _ in range(_DEPTH):  # walk down to find the leaf the hole reaches
        left = 2 * pos + 1
        right = left + 1
        lnode = heap[jnp.minimum(left, CAPACITY - 1)]
        rnode = heap[jnp.minimum(right, CAPACITY - 1)]
        take_right = (right < size) & ~_precedes(lnode, rnode)
        pos = jnp.where(left < size, jnp.where(take_right, right, left), pos)
    # The path root..leaf shifts up by one slot, leaving the hole at the leaf.
    path = _ancestors(pos)
    vals = heap[jnp.minimum(path, CAPACITY - 1)]
    below = jnp.concatenate([vals[:1], vals[:-1]])  # each slot takes its child on the path
    heap = _write(heap, path, below)
    return _sift_up(heap, path, last), size, result


def navigate(belief_map: Array, start: Array, target: Array, active: Array = True) -> Array:
    """First primitive move (0 right, 1 down, 2 left, 3 up) of the reference A* from ``start``
    to ``target`` on ``belief_map`` (``[7, 7]`` cell codes), or 4 (stay) when no path exists.

    Passable cells are floor (0) and believed agents (2). The target test also fires on
    impassable cells, which is how counters and boards are reached. ``active=False`` skips the
    search (returns 4 at once), so batched callers pay only for planners they need.
    """
    return search(belief_map, start, target, active)[0]


def search(
    belief_map: Array, start: Array, target: Array, active: Array = True
) -> tuple[Array, Array]:
    """:func:`navigate`'s move and the ``[49]`` cells the search pushed (the start included):
    besides the start and the target, the only cells whose codes the result depends on,
    together with the impassable cells it examined (see :mod:`.planner`)."""
    codes = belief_map.reshape(CELLS)
    passable = (codes == FLOOR) | (codes == AGENT)
    flag = (codes == AGENT).astype(jnp.int32)
    rows = jnp.arange(CELLS, dtype=jnp.int32) // SIZE
    cols = jnp.arange(CELLS, dtype=jnp.int32) % SIZE
    target = jnp.asarray(target, jnp.int32)
    start = jnp.asarray(start, jnp.int32)
    h = jnp.abs(rows - target[0]) + jnp.abs(cols - target[1])
    tcell = target[0] * SIZE + target[1]
    scell = start[0] * SIZE + start[1]

    heap = jnp.zeros((CAPACITY,), jnp.int32).at[0].set(_pack(2 * h[scell], 0, scell, 0))
    size = jnp.where(active, 1, 0).astype(jnp.int32)
    cells = jnp.arange(CELLS, dtype=jnp.int32)
    visited = cells == scell

    def cond(carry: tuple) -> Array:
        _, size, _, found, _ = carry
        return (size > 0) & ~found

    def body(carry: tuple) -> tuple:
        heap, size, visited, found, result = carry
        heap, size, node = _pop(heap, size)
        cell = (node >> _CELL_SHIFT) & 63
        g = (node >> _G_SHIFT) & 63
        first = node & 3
        is_start = g == 0
        def expand(n: Array, inner: tuple) -> tuple:
            heap, size, visited, found, result = inner
            nb = jnp.clip(cell + jnp.asarray(_STEPS)[n], 0, CELLS - 1)
            move = jnp.where(is_start, jnp.asarray(_ACTIONS)[n], first)
            fresh = ~found & ~visited[nb]
            push = fresh & passable[nb]
            node = _pack(2 * (g + 1 + h[nb]) + flag[nb], g + 1, nb, move)
            # A skipped push writes to the out-of-range slot, that is nowhere.
            heap = _sift_up(heap, jnp.where(push, _ancestors(size), CAPACITY), node)
            size = size + push
            visited = visited | ((cells == nb) & push)
            hit = fresh & (nb == tcell)
            return heap, size, visited, found | hit, jnp.where(hit, move, result)

        inner = jax.lax.fori_loop(0, 4, expand, (heap, size, visited, found, result))
        heap, size, visited, found, result = inner
        return heap, size, visited, found, result

    init = (heap, size, visited, jnp.bool_(False), jnp.int32(STAY))
    _, _, visited, found, result = jax.lax.while_loop(cond, body, init)
    return jnp.where(found, result, STAY).astype(jnp.int32), visited
