"""``batching``: ``masked_while`` gives the same results as ``lax.while_loop`` (alone and under
nested vmap), and ``any_in_batch`` keeps a ``cond`` a branch under vmap."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from macmarl.batching import any_in_batch, masked_while, max_in_batch, on_live_prefix, prefix_lengths

SLOTS = 8


def _loops(limit: jax.Array, scale: jax.Array):
    """Both loops on one element: count up to ``limit``, writing ``scale * i`` to slot i."""

    def cond(c):
        return c[0] < limit

    def body(c, active):
        i, total, buf = c
        at = jnp.where(active, i, SLOTS)  # an inactive element writes nothing
        buf = buf.at[at].set(scale * i, mode="drop")
        i2, total2 = jnp.where(active, i + 1, i), jnp.where(active, total + scale * i, total)
        return i2, total2, buf

    init = (jnp.int32(0), jnp.float32(0.0), jnp.zeros(SLOTS))
    masked = masked_while(cond, body, init)
    plain = jax.lax.while_loop(cond, lambda c: body(c, True), init)
    return masked, plain


def test_masked_while_equals_while_loop_alone_and_under_nested_vmap():
    rng = np.random.default_rng(0)
    limits = jnp.asarray(rng.integers(0, SLOTS + 1, size=(3, 4)), jnp.int32)  # trip counts differ
    scales = jnp.asarray(rng.normal(size=(3, 4)), jnp.float32)
    cases = [
        (_loops, limits[0, 0], scales[0, 0]),
        (jax.vmap(_loops), limits[0], scales[0]),
        (jax.vmap(jax.vmap(_loops)), limits, scales),
    ]
    for fn, limit, scale in cases:
        masked, plain = jax.jit(fn)(limit, scale)
        jax.tree.map(np.testing.assert_array_equal, masked, plain)
        np.testing.assert_array_equal(masked[0], limit)  # every element ran its own trip count


def test_masked_while_with_a_batched_value_closed_over():
    """A limit captured from an outer vmap (a batched tracer in the closure) works the same."""
    limits = jnp.asarray([0, 3, 8, 5], jnp.int32)

    def outer(limit):
        return _loops(limit, jnp.float32(2.0))

    masked, plain = jax.jit(jax.vmap(outer))(limits)
    jax.tree.map(np.testing.assert_array_equal, masked, plain)
    np.testing.assert_array_equal(masked[0], limits)


TABLE = jnp.arange(SLOTS, dtype=jnp.float32)  # a constant the custom-vmapped helper closes over


@jax.custom_batching.custom_vmap
def _lookup(i):
    return TABLE[i]


@_lookup.def_vmap
def _lookup_vmap(axis_size, in_batched, i):
    return TABLE[i], in_batched[0]


def test_masked_while_around_a_custom_vmap_that_closes_over_a_constant():
    """A body calling a custom-vmapped function with its own constants (like the Overcooked
    planner's exact search) works under vmap: its constants are not batched."""

    def run(limit):
        def body(c, active):
            i, total = c
            return jnp.where(active, i + 1, i), jnp.where(active, total + _lookup(i), total)

        init = (jnp.int32(0), jnp.float32(0.0))
        return masked_while(lambda c: c[0] < limit, body, init), jax.lax.while_loop(
            lambda c: c[0] < limit, lambda c: body(c, True), init)

    limits = jnp.asarray([[0, 3], [8, 5]], jnp.int32)
    masked, plain = jax.jit(jax.vmap(jax.vmap(run)))(limits)
    jax.tree.map(np.testing.assert_array_equal, masked, plain)
    np.testing.assert_array_equal(masked[1], limits * (limits - 1) / 2)


def test_any_in_batch_keeps_a_cond_a_branch_under_nested_vmap():
    """Alone it is the flag; vmapped (twice) it is the flag of any element, and a ``cond`` on it
    stays a ``cond`` (a batched predicate would make it compute both sides with a select)."""

    def f(flag, x):
        return jax.lax.cond(any_in_batch(flag), lambda x: x + 1.0, lambda x: x, x)

    assert float(f(jnp.bool_(False), jnp.float32(2.0))) == 2.0
    flags = jnp.asarray([[False, False], [False, True]])
    xs = jnp.zeros((2, 2))
    np.testing.assert_array_equal(jax.vmap(jax.vmap(f))(flags, xs), 1.0)  # one element asks: all run
    np.testing.assert_array_equal(jax.vmap(jax.vmap(f))(jnp.zeros((2, 2), bool), xs), 0.0)
    jaxpr = str(jax.make_jaxpr(jax.vmap(jax.vmap(f)))(flags, xs))
    assert "cond[" in jaxpr and "select_n" not in jaxpr


def test_max_in_batch_is_the_maximum_over_every_enclosing_vmap():
    assert int(max_in_batch(jnp.int32(3))) == 3
    xs = jnp.asarray([[1, 7], [4, 2]], jnp.int32)
    np.testing.assert_array_equal(jax.vmap(jax.vmap(max_in_batch))(xs), 7)
    np.testing.assert_array_equal(jax.vmap(max_in_batch)(xs[0]), 7)


def test_prefix_lengths_halve_the_horizon_down_to_the_shortest():
    assert prefix_lengths(100, 3) == (32, 56, 100)
    assert prefix_lengths(200, 3) == (56, 104, 200)
    assert prefix_lengths(100, 1) == (100,)
    assert prefix_lengths(40, 3) == (16, 24, 40)
    assert prefix_lengths(24, 3) == (16, 24)  # 8 is below the shortest cut
    assert prefix_lengths(10, 3) == (10,)


def test_on_live_prefix_cuts_to_the_longest_sequence_of_the_whole_vmapped_batch():
    """The function sees the shortest cut holding every valid step of every vmapped element, and
    the choice stays a real branch (``cond``/``switch``) under ``vmap``."""
    T, lengths = 40, (8, 24, 40)
    valid_of = lambda n: jnp.arange(T)[None, :] < jnp.asarray([[n], [2]])  # noqa: E731  [B=2, T]
    seen = lambda tree, valid: on_live_prefix(lambda t: jnp.int32(t.shape[1]), tree, valid, lengths)  # noqa: E731
    x = jnp.zeros((2, T, 3))
    assert int(seen(x, valid_of(5))) == 8
    assert int(seen(x, valid_of(8))) == 8
    assert int(seen(x, valid_of(9))) == 24
    assert int(seen(x, valid_of(40))) == 40
    valids = jnp.stack([valid_of(3), valid_of(17)])  # two vmapped batches: the longer one decides
    np.testing.assert_array_equal(jax.vmap(seen)(jnp.stack([x, x]), valids), [24, 24])
    jaxpr = str(jax.make_jaxpr(jax.vmap(seen))(jnp.stack([x, x]), valids))
    alone = str(jax.make_jaxpr(seen)(x, valids[0]))
    assert "cond[" in jaxpr and jaxpr.count("select_n") == alone.count("select_n")  # no select of the branches
