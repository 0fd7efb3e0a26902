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
