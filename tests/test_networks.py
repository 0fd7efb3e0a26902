"""``networks.recurrent_scan`` and ``recurrent_scan_batch`` (the GRU run over the update steps
alone, in skippable blocks) against the plain reference: every primitive step through ``recurrent_step``'s rule."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from macmarl.networks import SCAN_CHUNK, NetSizes, RecurrentNet, init_recurrent, recurrent_scan, recurrent_scan_batch

NET = RecurrentNet(NetSizes(mlp=6, gru=5, head=4), 3)
IN = 7


def dense_scan(params, xs, us, xs_next, h0=None):
    """The reference: the cell at every step, kept only where ``us`` holds."""
    h0 = jnp.zeros(NET.sizes.gru) if h0 is None else h0

    def body(h, inp):
        x, u = inp
        h2 = NET.apply(params, h, NET.apply(params, x, method=RecurrentNet.encode), method=RecurrentNet.cell)
        h = jnp.where(u, h2, h)
        return h, h

    _, hs = jax.lax.scan(body, h0, (xs, us))
    enc_next = NET.apply(params, xs_next, method=RecurrentNet.encode)
    ys_next = NET.apply(params, NET.apply(params, hs, enc_next, method=RecurrentNet.cell), method=RecurrentNet.head)
    return NET.apply(params, hs, method=RecurrentNet.head), ys_next, hs


def _data(shape, seed, density):
    k1, k2, k3, k4 = jax.random.split(jax.random.PRNGKey(seed), 4)
    params = init_recurrent(NET, k1, IN)
    xs, xn = jax.random.normal(k2, (*shape, IN)), jax.random.normal(k3, (*shape, IN))
    us = jax.random.uniform(k4, shape) < density
    return params, xs, us, xn


def _loss(scan):
    def loss(params, xs, us, xn):
        ys, yn, hs = scan(params, xs, us, xn)
        return jnp.sum(jnp.sin(ys)) + jnp.sum(yn**2) + jnp.sum(hs)
    return loss


@pytest.mark.parametrize("T", [1, SCAN_CHUNK, 3 * SCAN_CHUNK + 5])
@pytest.mark.parametrize("density", [0.0, 0.15, 1.0])
def test_one_sequence_equals_the_dense_reference(T, density):
    params, xs, us, xn = _data((T,), T, density)
    h0 = jnp.linspace(-0.5, 0.5, NET.sizes.gru)
    new = recurrent_scan(NET, params, xs, us, xn, h0)
    ref = dense_scan(params, xs, us, xn, h0)
    jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6), new, ref)
    g_new = jax.grad(_loss(lambda *a: recurrent_scan(NET, *a)), argnums=(0, 1))(params, xs, us, xn)
    g_ref = jax.grad(_loss(dense_scan), argnums=(0, 1))(params, xs, us, xn)
    jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6), g_new, g_ref)


def test_nested_vmap_with_different_update_counts_equals_the_reference():
    """Sequences whose last update falls in different blocks, vmapped twice (as over seeds and
    episodes): the blocks some need and others do not must leave the others unchanged."""
    T = 6 * SCAN_CHUNK
    params, xs, us, xn = _data((2, 3, T), 1, 0.5)
    last = jnp.asarray([[0, 1, SCAN_CHUNK + 2], [T, 3 * SCAN_CHUNK, 2]])  # updates only before these
    us = us & (jnp.arange(T) < last[..., None])
    run = lambda scan: jax.jit(jax.vmap(jax.vmap(scan, in_axes=(None, 0, 0, 0)), in_axes=(None, 0, 0, 0)))  # noqa: E731
    new = run(lambda *a: recurrent_scan(NET, *a))(params, xs, us, xn)
    ref = run(dense_scan)(params, xs, us, xn)
    jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6), new, ref)
    over = (None, 0, 0, 0)
    grad = lambda scan: jax.jit(jax.vmap(jax.vmap(jax.grad(_loss(scan)), in_axes=over), in_axes=over))  # noqa: E731
    g_new = grad(lambda *a: recurrent_scan(NET, *a))(params, xs, us, xn)
    g_ref = grad(dense_scan)(params, xs, us, xn)
    jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6), g_new, g_ref)


def test_a_batch_with_one_parameter_set_equals_the_reference_per_sequence():
    """One parameter set over a batch whose sequences stop updating in different blocks, each with
    its own h0, and the batch vmapped over two parameter sets (as over seeds): values and the
    gradients of parameters (summed over the batch), inputs and h0 match the dense reference."""
    T = 5 * SCAN_CHUNK
    params, xs, us, xn = _data((4, T), 3, 0.4)
    last = jnp.asarray([0, 2, 2 * SCAN_CHUNK + 1, T])  # updates only before these
    us = us & (jnp.arange(T) < last[:, None])
    h0 = jax.random.normal(jax.random.PRNGKey(9), (4, NET.sizes.gru))
    ref_scan = jax.vmap(dense_scan, in_axes=(None, 0, 0, 0, 0))
    new = jax.jit(lambda *a: recurrent_scan_batch(NET, *a))(params, xs, us, xn, h0)
    jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6), new, ref_scan(params, xs, us, xn, h0))

    def loss(scan):
        def f(params, xs, h0):
            ys, yn, hs = scan(params, xs, us, xn, h0)
            return jnp.sum(jnp.sin(ys)) + jnp.sum(yn**2) + jnp.sum(hs)
        return f

    two = jax.tree.map(lambda p: jnp.stack([p, 0.5 * p]), params)
    grad = lambda scan: jax.jit(jax.vmap(jax.grad(loss(scan), argnums=(0, 1, 2)), in_axes=(0, None, None)))  # noqa: E731
    g_new = grad(lambda *a: recurrent_scan_batch(NET, *a))(two, xs, h0)
    g_ref = grad(ref_scan)(two, xs, h0)
    jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5), g_new, g_ref)


def test_next_values_from_the_following_update_equal_the_reference_where_a_macro_action_can_end():
    """With ``last``, on whole episodes (``xs[t + 1] = xs_next[t]``, of different lengths, the
    first step updating), ``ys_next`` equals the dense reference at every step followed by an
    update and at ``last``, values and gradients; the other outputs are unchanged."""
    T = 3 * SCAN_CHUNK + 3
    params, obs, us, _ = _data((4, T + 1), 5, 0.3)
    lengths = jnp.asarray([1, 5, 2 * SCAN_CHUNK, T])
    real = jnp.arange(T) < lengths[:, None]
    xs, xn = obs[:, :T], obs[:, 1:]
    us = (us[:, :T] | (jnp.arange(T) == 0)) & real
    last = lengths - 1
    followed = jnp.concatenate([us[:, 1:], jnp.zeros((4, 1), bool)], axis=1)
    used = (followed | (jnp.arange(T) == last[:, None])) & real
    assert bool(jnp.any(used & ~followed)) and bool(jnp.any(real & ~used))  # both kinds of step occur
    ref_scan = jax.vmap(dense_scan, in_axes=(None, 0, 0, 0))
    new = jax.jit(lambda *a: recurrent_scan_batch(NET, *a, last=last))(params, xs, us, xn)
    ref = ref_scan(params, xs, us, xn)
    np.testing.assert_allclose(new[0], ref[0], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(new[2], ref[2], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(jnp.where(used[..., None], new[1], 0.0), jnp.where(used[..., None], ref[1], 0.0),
                               rtol=1e-5, atol=1e-6)

    def loss(scan):
        def f(params, xs, xn):
            ys, yn, _ = scan(params, xs, us, xn)
            return jnp.sum(jnp.sin(ys)) + jnp.sum(jnp.where(used[..., None], yn, 0.0) ** 2)
        return f

    g_new = jax.jit(jax.grad(loss(lambda *a: recurrent_scan_batch(NET, *a, last=last)), argnums=(0, 1, 2)))(params, xs, xn)
    g_ref = jax.jit(jax.grad(loss(ref_scan), argnums=(0, 1, 2)))(params, xs, xn)
    # The input gradients differ in where they land (the next value of step t reads xs[t + 1], not
    # xs_next[t]); on whole episodes both are the same observation, so compare their sum.
    jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5), g_new[0], g_ref[0])
    same_obs = lambda g: jnp.concatenate([g[1], jnp.zeros((4, 1, IN))], axis=1) + jnp.concatenate(  # noqa: E731
        [jnp.zeros((4, 1, IN)), g[2]], axis=1)
    np.testing.assert_allclose(same_obs(g_new), same_obs(g_ref), rtol=1e-4, atol=1e-5)
