"""The navigation move of spec overcooked.md §9.4 as a table lookup, exact in every case.

The heap-exact A* of :mod:`.navigation` reads the agent's belief map only through the
passability (floor or agent) and the agent flag of the cells it examines. On the kitchens those
differ from the static layout only where a teammate is believed (an agent code) or where an item
is believed on a floor cell (a stale memory; it blocks). The tables hold, for every
(own cell, target cell, teammate cell, teammate cell) of a map, the search's move on the layout
with agent codes on those three cells, and the mask of the floor cells it pushed. At a step the
move is looked up; only when the real map differs from the table's map on a pushed cell (or
anywhere off the floor, or the inputs are off the table) is the exact search run, for those
lanes alone (:func:`plan`). The result is the exact planner's move in every case.

Regenerate the shipped tables (``navigation_tables.npz``, next to this file) with::

    python -m macmarl.envs.overcooked.planner
"""

from __future__ import annotations

import functools
import time
from importlib import resources
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jax.custom_batching import custom_vmap

from macmarl.envs.overcooked.navigation import AGENT, CELLS, FLOOR, SIZE, STAY, materialize, navigate, search

Array = jax.Array

TABLE_FILE = "navigation_tables.npz"
MOVE_BITS = 3  # an entry is move | floor-mask << MOVE_BITS (uint32)
LANES = 32  # lanes searched together when the table does not apply


def static_layout(map_name: str) -> np.ndarray:
    """The map's static layout (imported here lazily: the env module imports this one)."""
    from macmarl.envs.overcooked.env import static_layout as layout

    return layout(map_name)


def floor_cells(layout: np.ndarray) -> np.ndarray:
    """Flat indices of the floor cells, row-major."""
    return np.flatnonzero(layout.reshape(-1) == FLOOR).astype(np.int32)


def _table_map(layout: Array, cells: Array) -> Array:
    """The layout with agent codes on the flat ``cells``."""
    return layout.reshape(-1).at[cells].set(AGENT).reshape(SIZE, SIZE)


@functools.partial(jax.jit, static_argnums=0)
def _entries_from(map_name: str, s: Array) -> Array:
    """``[49, F, F]`` packed entries for own floor cell number ``s`` (every target, teammates)."""
    layout = jnp.asarray(static_layout(map_name))
    floor = jnp.asarray(floor_cells(static_layout(map_name)))
    n = floor.shape[0]
    bit = jnp.zeros((CELLS,), jnp.uint32).at[floor].set(jnp.uint32(1) << jnp.arange(n, dtype=jnp.uint32))
    start = floor[s]

    def one(t: Array, a: Array, b: Array) -> Array:
        bmap = _table_map(layout, jnp.stack([start, floor[a], floor[b]]))
        move, visited = search(bmap, jnp.stack([start // SIZE, start % SIZE]), jnp.stack([t // SIZE, t % SIZE]))
        cells = jnp.arange(CELLS)
        pushed = visited & (cells != start) & (cells != t)
        mask = jnp.sum(jnp.where(pushed, bit, jnp.uint32(0)))
        return move.astype(jnp.uint32) | (mask << MOVE_BITS)

    t, a, b = jnp.meshgrid(jnp.arange(CELLS), jnp.arange(n), jnp.arange(n), indexing="ij")
    return jax.vmap(one)(t.reshape(-1), a.reshape(-1), b.reshape(-1)).reshape(CELLS, n, n)


def build_table(map_name: str) -> np.ndarray:
    """``[F, 49, F, F]`` uint32 entries of one map from the exact planner."""
    n = len(floor_cells(static_layout(map_name)))
    return np.stack([np.asarray(_entries_from(map_name, jnp.int32(s))) for s in range(n)])


@functools.cache
def load_table(map_name: str) -> np.ndarray:
    """The shipped table of ``map_name`` ('A' or 'B')."""
    try:
        with resources.files(__package__).joinpath(TABLE_FILE).open("rb") as f:
            return np.load(f)[map_name]
    except FileNotFoundError as e:
        raise FileNotFoundError(
            f"{TABLE_FILE} is missing from {__package__}; regenerate it with "
            "`python -m macmarl.envs.overcooked.planner`"
        ) from e


def _lookup(
    table: Array, layout: Array, bmap: Array, start: Array, target: Array, mates: Array
) -> tuple[Array, Array]:
    """Table move and whether the exact search is needed (the table may not apply)."""
    flat_layout = layout.reshape(-1)
    floor = flat_layout == FLOOR
    index = jnp.cumsum(floor) - 1  # floor number of each cell (meaningful on floor cells)
    s = start[0] * SIZE + start[1]
    t = target[0] * SIZE + target[1]
    m = mates[:, 0] * SIZE + mates[:, 1]
    in_grid = jnp.all((target >= 0) & (target < SIZE)) & jnp.all((start >= 0) & (start < SIZE))
    in_grid &= jnp.all((mates >= 0) & (mates < SIZE))
    s, t, m = jnp.clip(s, 0, CELLS - 1), jnp.clip(t, 0, CELLS - 1), jnp.clip(m, 0, CELLS - 1)
    on_table = in_grid & floor[s] & jnp.all(floor[m])
    entry, s, m = materialize((table[index[s], t, index[m[0]], index[m[1]]], s, m))
    move = (entry & 7).astype(jnp.int32)
    pushed = ((entry >> MOVE_BITS) >> jnp.where(floor, index, 0).astype(jnp.uint32)) & 1
    pushed = floor & (pushed == 1)
    # The table's map vs the real one, on the search's inputs: passability and agent flag.
    codes = bmap.reshape(-1)
    real_pass = (codes == FLOOR) | (codes == AGENT)
    real_flag = codes == AGENT
    cells = jnp.arange(CELLS)
    tab_flag = floor & ((cells == s) | (cells == m[0]) | (cells == m[1]))
    differs = (real_pass != floor) | (real_pass & (real_flag != tab_flag))
    need = ~on_table | jnp.any(differs & (pushed | ~floor))
    return move, need


def _search_lanes(bmap: Array, start: Array, target: Array, need: Array) -> Array:
    """``[B]`` exact moves of the lanes flagged in ``need [B]`` (the others get a stay). The
    flagged lanes are gathered into chunks of :data:`LANES` and searched chunk by chunk, so the
    cost follows their number, not ``B``."""
    b = need.shape[0]
    k = min(b, LANES)
    count = jnp.sum(need.astype(jnp.int32))
    order = jnp.nonzero(need, size=b, fill_value=0)[0].astype(jnp.int32)
    order = jnp.concatenate([order, jnp.zeros((-b % k,), jnp.int32)])

    def body(carry: tuple[Array, Array]) -> tuple[Array, Array]:
        j, out = carry
        lanes = jax.lax.dynamic_slice(order, (j * k,), (k,))
        valid = j * k + jnp.arange(k) < count
        moves = jax.vmap(navigate)(bmap[lanes], start[lanes], target[lanes], valid)
        return j + 1, out.at[jnp.where(valid, lanes, b)].set(moves, mode="drop")

    init = (jnp.int32(0), jnp.full((b,), STAY, jnp.int32))
    return jax.lax.while_loop(lambda c: c[0] * k < count, body, init)[1]


def _batched(axis_size: int, in_batched: list[bool], *args: Array) -> list[Array]:
    return [x if b else jnp.broadcast_to(x, (axis_size, *x.shape)) for x, b in zip(args, in_batched)]


@custom_vmap
def _search_flat(bmap: Array, start: Array, target: Array, need: Array) -> Array:
    return _search_lanes(bmap, start, target, need)


@_search_flat.def_vmap
def _search_flat_vmap(axis_size: int, in_batched: list[bool], *args: Array) -> tuple[Array, bool]:
    """A further ``vmap`` level merges into the lane axis: one compaction over all lanes."""
    args = _batched(axis_size, in_batched, *args)
    lead = args[-1].shape[:2]
    flat = [x.reshape(-1, *x.shape[2:]) for x in args]
    return _search_flat(*flat).reshape(lead), True


@custom_vmap
def exact_where(bmap: Array, start: Array, target: Array, need: Array) -> Array:
    """:func:`.navigation.navigate` where ``need``, else a stay; under ``vmap`` (any number of
    levels) the search runs on the flagged lanes only (:func:`_search_lanes`)."""
    return navigate(bmap, start, target, need)


@exact_where.def_vmap
def _exact_where_vmap(axis_size: int, in_batched: list[bool], *args: Array) -> tuple[Array, bool]:
    return _search_flat(*_batched(axis_size, in_batched, *args)), True


def plan(
    table: Array, layout: Array, bmap: Array, start: Array, target: Array, mates: Array,
    active: Array = True,
) -> Array:
    """The exact planner's move (:func:`.navigation.navigate`) from ``start`` to ``target`` on
    ``bmap``, looked up in ``table`` (:func:`load_table`) given the ``[2, 2]`` cells ``mates``
    of the agent codes on ``bmap`` other than the start; the search runs only where needed."""
    move, need = _lookup(table, layout, bmap, start, target, mates)
    need = need & active
    exact = exact_where(bmap, jnp.asarray(start, jnp.int32), jnp.asarray(target, jnp.int32), need)
    return jnp.where(active, jnp.where(need, exact, move), STAY)


def main() -> None:
    out = Path(__file__).with_name(TABLE_FILE)
    tables = {}
    for name in ("A", "B"):
        t0 = time.perf_counter()
        tables[name] = build_table(name)
        print(f"map {name}: {tables[name].shape} entries in {time.perf_counter() - t0:.1f} s")
    np.savez_compressed(out, **tables)
    print(f"wrote {out} ({out.stat().st_size / 1e6:.2f} MB)")


if __name__ == "__main__":
    main()
