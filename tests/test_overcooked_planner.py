"""The table planner (:mod:`macmarl.envs.overcooked.planner`) against the heap-exact A*.

* every (own cell, target, teammate cells) entry of both maps equals the exact planner's move on
  that map, and the lookup finds nothing that needs the search (slow);
* on a sample of those, and on random belief maps with stale items and stray agent codes, the
  planner equals the exact one (fast);
* long random trajectories of the env are bit-identical to the search-per-step env (digests
  pinned from commit bea60ed, see ``tests/overcooked_digest.py``).
"""

from __future__ import annotations

import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from macmarl.envs.overcooked.env import AGENT, FLOOR, static_layout
from macmarl.envs.overcooked.navigation import CELLS, SIZE, navigate
from macmarl.envs.overcooked.planner import _lookup, build_table, exact_where, floor_cells, load_table, plan

sys.path.insert(0, str(Path(__file__).parent))
from overcooked_digest import VARIANTS, digest  # noqa: E402

MAPS = ("A", "B")


def _rc(flat: np.ndarray) -> np.ndarray:
    return np.stack([flat // SIZE, flat % SIZE], axis=-1).astype(np.int32)


def _table_maps(layout: np.ndarray, s: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    maps = np.broadcast_to(layout.reshape(-1), (len(s), CELLS)).copy()
    for cells in (s, a, b):
        maps[np.arange(len(s)), cells] = AGENT
    return maps.reshape(-1, SIZE, SIZE)


@jax.jit
def _check(table, layout, maps, starts, targets, mates):
    """Table move, need flag and exact move, per lane."""
    look = jax.vmap(lambda m, s, t, q: _lookup(table, layout, m, s, t, q))
    move, need = look(maps, starts, targets, mates)
    return move, need, jax.vmap(navigate)(maps, starts, targets)


@jax.jit
def _plan_vs_exact(table, layout, maps, starts, targets, mates, active):
    got = jax.vmap(lambda m, s, t, q, a: plan(table, layout, m, s, t, q, a))(
        maps, starts, targets, mates, active
    )
    want = jax.vmap(navigate)(maps, starts, targets, active)
    return got, want


def _entries(map_name: str, s_index: np.ndarray, t: np.ndarray, a: np.ndarray, b: np.ndarray):
    layout = static_layout(map_name)
    floor = floor_cells(layout)
    s, a, b = floor[s_index], floor[a], floor[b]
    maps = _table_maps(layout, s, a, b)
    return layout, maps, _rc(s), _rc(t), np.stack([_rc(a), _rc(b)], axis=1)


def _assert_table_exact(map_name: str, s_index, t, a, b) -> None:
    layout, maps, starts, targets, mates = _entries(map_name, s_index, t, a, b)
    table = jnp.asarray(load_table(map_name))
    move, need, exact = map(np.asarray, _check(table, jnp.asarray(layout), maps, starts, targets, mates))
    assert not need.any(), "the lookup asked for the search on a map the table covers"
    bad = np.flatnonzero(move != exact)
    assert bad.size == 0, f"map {map_name}: {bad.size} table moves differ, first at lane {bad[:5]}"


@pytest.mark.parametrize("map_name", MAPS)
def test_table_equals_exact_planner_on_a_sample(map_name: str) -> None:
    n = len(floor_cells(static_layout(map_name)))
    rng = np.random.default_rng(0)
    k = 4000
    _assert_table_exact(
        map_name, rng.integers(0, n, k), rng.integers(0, CELLS, k), rng.integers(0, n, k),
        rng.integers(0, n, k),
    )


@pytest.mark.slow
@pytest.mark.parametrize("map_name", MAPS)
def test_table_equals_exact_planner_on_every_entry(map_name: str) -> None:
    n = len(floor_cells(static_layout(map_name)))
    t, a, b = (x.reshape(-1) for x in np.meshgrid(np.arange(CELLS), np.arange(n), np.arange(n), indexing="ij"))
    for s in range(n):
        _assert_table_exact(map_name, np.full_like(t, s), t, a, b)


@pytest.mark.slow
@pytest.mark.parametrize("map_name", MAPS)
def test_generator_reproduces_the_shipped_table(map_name: str) -> None:
    np.testing.assert_array_equal(build_table(map_name), load_table(map_name))


@pytest.mark.parametrize("map_name", MAPS)
def test_plan_equals_exact_planner_on_random_belief_maps(map_name: str) -> None:
    """Stale items and agent codes on floor cells, agents anywhere, odd teammate cells: the
    lookup must notice every map it does not cover and fall back to the exact search."""
    layout = static_layout(map_name)
    floor = floor_cells(layout)
    rng = np.random.default_rng(1)
    k = 6000
    maps = np.broadcast_to(layout.reshape(-1), (k, CELLS)).copy()
    s = rng.choice(floor, k)
    mates = rng.choice(floor, (k, 2))
    for lane in range(k):
        maps[lane, mates[lane]] = AGENT
        maps[lane, s[lane]] = AGENT
        n_items = rng.integers(0, 4)
        maps[lane, rng.choice(floor, n_items)] = rng.choice([3, 4, 5, 8], n_items)
        if rng.random() < 0.2:  # a stray agent code, or a teammate cell the map does not show
            maps[lane, rng.choice(floor)] = rng.choice([AGENT, FLOOR, 1])
        if rng.random() < 0.05:  # off the table: a teammate on a counter, or the start
            mates[lane, 0] = rng.integers(0, CELLS)
        if rng.random() < 0.05:
            s[lane] = rng.integers(0, CELLS)
    maps = maps.reshape(k, SIZE, SIZE)
    targets = rng.integers(0, CELLS, k)
    active = rng.random(k) < 0.9
    got, want = _plan_vs_exact(
        jnp.asarray(load_table(map_name)), jnp.asarray(layout), maps, _rc(s), _rc(targets),
        _rc(mates), active,
    )
    np.testing.assert_array_equal(np.asarray(got), np.asarray(want))
    assert (np.asarray(want) != 4).mean() > 0.3  # the sample is not all stays


def test_compacted_search_under_nested_vmap_equals_the_search() -> None:
    """Two vmap levels, an unbatched argument and more flagged lanes than one chunk (64)."""
    rng = np.random.default_rng(2)
    layout = static_layout("A")
    floor = floor_cells(layout)
    maps = np.broadcast_to(layout, (3, 50, SIZE, SIZE)).copy().reshape(3, 50, CELLS)
    for cells in (rng.choice(floor, (3, 50)), rng.choice(floor, (3, 50))):
        np.put_along_axis(maps, cells[..., None], AGENT, axis=-1)
    maps = maps.reshape(3, 50, SIZE, SIZE)
    starts = _rc(rng.choice(floor, (3, 50)))
    target = jnp.array([3, 0], jnp.int32)  # unbatched
    need = rng.random((3, 50)) < 0.8
    inner = jax.vmap(exact_where, in_axes=(0, 0, None, 0))
    got = jax.jit(jax.vmap(inner, in_axes=(0, 0, None, 0)))(maps, starts, target, need)
    want = jax.vmap(jax.vmap(navigate, in_axes=(0, 0, None, 0)), in_axes=(0, 0, None, 0))(
        maps, starts, target, need
    )
    np.testing.assert_array_equal(np.asarray(got), np.asarray(want))
    assert need.sum() > 64 and (np.asarray(want)[need] != 4).all()


# Computed with the search-per-step env (PYTHONPATH=/work/wt/base/src, commit bea60ed).
PINNED = {
    ("overcooked-a", False): "c973d3b920de8810ae4faba8b3b25794f3bbbe7008fc7b965645efb17a787277",
    ("overcooked-a", True): "0a7364474d1fad7d611b737bb19d2b819cb30825ac01e77a8f350165e5ca0f15",
    ("overcooked-b", False): "fc301e21feaf9761e905abed1b6fdf36c5481adfbb8c42343d4b376370223f45",
    ("overcooked-b", True): "17e152923f0de5f6984faf83959d334dd0ae15041cda792dba9611eb7e7ad576",
}


@pytest.mark.parametrize("name,primitive", VARIANTS)
def test_trajectories_are_bit_identical_to_the_search_env(name: str, primitive: bool) -> None:
    assert digest(name, primitive) == PINNED[(name, primitive)]
