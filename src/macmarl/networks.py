"""The networks of the paper (Table 2): MLP-MLP-GRU-MLP recurrent nets and a state MLP.

A recurrent net is used two ways, by the same three pieces (``encode``, ``cell``, ``head``):

* acting: :func:`recurrent_step` advances the hidden state only where the update mask ``u``
  is true (the agent's decision points) and holds it while the macro-action runs;
* learning: :func:`recurrent_scan_batch` runs the same rule over a batch of stored sequences,
  looping over their update steps alone, and also returns the "next-history" outputs
  ``head(cell(h[t], enc(o'[t])))``.

Per-agent networks keep their own parameters, stacked on a leading agent axis
(:func:`init_stacked`) and applied with ``jax.vmap``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
from flax import linen as nn

from macmarl.batching import any_in_batch

Array = jax.Array
Params = Any

LEAKY_SLOPE = 0.01
LEAKY_GAIN = float(np.sqrt(2.0 / (1.0 + LEAKY_SLOPE**2)))  # torch.nn.init.calculate_gain("leaky_relu")


def _xavier(gain: float) -> Callable:
    return nn.initializers.variance_scaling(gain**2, "fan_avg", "uniform")


def _uniform(scale: float) -> Callable:
    def init(key: Array, shape: tuple[int, ...], dtype: Any = jnp.float32) -> Array:
        return jax.random.uniform(key, shape, dtype, -scale, scale)

    return init


def _leaky(x: Array) -> Array:
    return nn.leaky_relu(x, LEAKY_SLOPE)


@dataclass(frozen=True)
class NetSizes:
    """Layer widths: ``mlp`` (A, both encoder layers), ``gru`` (G), ``head`` (C)."""

    mlp: int = 32
    gru: int = 32
    head: int = 32


class GRU(nn.Module):
    """GRU cell in the PyTorch form (reset gate applied after the hidden matmul), with every
    weight and bias drawn from U(±1/√hidden) as PyTorch does."""

    hidden: int

    @nn.compact
    def __call__(self, h: Array, x: Array) -> Array:
        init = _uniform(1.0 / np.sqrt(self.hidden))
        gi = nn.Dense(3 * self.hidden, kernel_init=init, bias_init=init, name="input")(x)
        gh = nn.Dense(3 * self.hidden, kernel_init=init, bias_init=init, name="hidden")(h)
        ir, iz, in_ = jnp.split(gi, 3, axis=-1)
        hr, hz, hn = jnp.split(gh, 3, axis=-1)
        r = nn.sigmoid(ir + hr)
        z = nn.sigmoid(iz + hz)
        n = jnp.tanh(in_ + r * hn)
        return (1.0 - z) * n + z * h


class RecurrentNet(nn.Module):
    """FC(in→A)·LReLU·FC(A→A)·LReLU·GRU(A→G)·FC(G→C)·LReLU·FC(C→out)."""

    sizes: NetSizes
    out: int

    def setup(self) -> None:
        hidden = dict(kernel_init=_xavier(LEAKY_GAIN), bias_init=nn.initializers.zeros)
        self.fc1 = nn.Dense(self.sizes.mlp, **hidden)
        self.fc2 = nn.Dense(self.sizes.mlp, **hidden)
        self.gru = GRU(self.sizes.gru)
        self.fc3 = nn.Dense(self.sizes.head, **hidden)
        self.fc4 = nn.Dense(self.out, kernel_init=_xavier(1.0), bias_init=nn.initializers.zeros)

    def encode(self, x: Array) -> Array:
        return _leaky(self.fc2(_leaky(self.fc1(x))))

    def cell(self, h: Array, e: Array) -> Array:
        return self.gru(h, e)

    def head(self, h: Array) -> Array:
        return self.fc4(_leaky(self.fc3(h)))

    def __call__(self, h: Array, x: Array) -> tuple[Array, Array]:
        h = self.cell(h, self.encode(x))
        return h, self.head(h)


class StateMLP(nn.Module):
    """Feed-forward state critic FC(in→A)·FC(A→A)·FC(A→mid)·FC(mid→C)·FC(C→out), LReLU between."""

    sizes: NetSizes
    mid: int = 32
    out: int = 1

    @nn.compact
    def __call__(self, x: Array) -> Array:
        hidden = dict(kernel_init=_xavier(LEAKY_GAIN), bias_init=nn.initializers.zeros)
        for width in (self.sizes.mlp, self.sizes.mlp, self.mid, self.sizes.head):
            x = _leaky(nn.Dense(width, **hidden)(x))
        return nn.Dense(self.out, kernel_init=_xavier(1.0), bias_init=nn.initializers.zeros)(x)


def init_recurrent(net: RecurrentNet, key: Array, in_size: int) -> Params:
    """Parameters of one recurrent net for inputs of size ``in_size``."""
    return net.init(key, jnp.zeros(net.sizes.gru), jnp.zeros(in_size))


def init_stacked(init_one: Callable[[Array], Params], key: Array, count: int) -> Params:
    """``count`` independent parameter sets stacked on a leading axis."""
    return jax.vmap(init_one)(jax.random.split(key, count))


def recurrent_step(net: RecurrentNet, params: Params, h: Array, x: Array, u: Array) -> tuple[Array, Array]:
    """Acting step: advance ``h`` with input ``x`` where ``u`` is true, else hold it.
    Returns the new hidden state and the head output for it."""
    h_adv = net.apply(params, h, net.apply(params, x, method=RecurrentNet.encode), method=RecurrentNet.cell)
    h = jnp.where(u, h_adv, h)
    return h, net.apply(params, h, method=RecurrentNet.head)


SCAN_CHUNK = 8  # updates per skippable block of the learning-time GRU loop


def _block(net: RecurrentNet, params: Params, h: Array, first: Array, e: Array, count: Array) -> tuple[Array, Array]:
    """Packed updates ``first .. first + C − 1`` of a batch from states ``h [B, G]`` (those at or
    past a sequence's ``count [B]`` hold its state): the final states and the states after each."""
    def step(h: Array, ke: tuple[Array, Array]) -> tuple[Array, Array]:
        k, e = ke
        h = jnp.where((k < count)[:, None], net.apply(params, h, e, method=RecurrentNet.cell), h)
        return h, h

    return jax.lax.scan(step, h, (first + jnp.arange(e.shape[0]), e))


def _starts(packed: Array) -> Array:
    return jnp.arange(packed.shape[0], dtype=jnp.int32) * packed.shape[1]


def _needed(first: Array, count: Array) -> Array:
    """Whether any sequence (of the batch, and of every enclosing ``vmap``) updates in the block."""
    return any_in_batch(jnp.any(first < count))


def _gru_blocks(net: RecurrentNet, params: Params, h0: Array, packed: Array, count: Array) -> Array:
    def block(h: Array, inp: tuple[Array, Array]) -> tuple[Array, Array]:
        first, e = inp
        hold = lambda h: (h, jnp.broadcast_to(h, (e.shape[0], *h.shape)))  # noqa: E731
        return jax.lax.cond(_needed(first, count), lambda h: _block(net, params, h, first, e, count), hold, h)

    return jax.lax.scan(block, h0, (_starts(packed), packed))[1]


@functools.partial(jax.custom_vjp, nondiff_argnums=(0,))
def gru_over_updates(net: RecurrentNet, params: Params, h0: Array, packed: Array, count: Array) -> Array:
    """The GRU over the first ``count[b]`` of each sequence's packed encodings, time-major
    ``[blocks, C, B, A]`` from states ``h0 [B, G]``: ``out[j, c, b]`` is sequence ``b``'s state after
    ``min(j·C + c + 1, count[b])`` updates.

    Blocks past every ``count`` (of the batch and of any enclosing ``vmap``) are skipped, forwards
    and backwards; the backward pass recomputes each block's steps from its entry state instead of
    storing them, and sums the weights' gradient over the batch inside each block's products.
    """
    return _gru_blocks(net, params, h0, packed, count)


def _gru_fwd(net: RecurrentNet, params: Params, h0: Array, packed: Array, count: Array) -> tuple[Array, tuple]:
    out = _gru_blocks(net, params, h0, packed, count)
    return out, (params, h0, packed, count, out)


def _gru_bwd(net: RecurrentNet, res: tuple, g_out: Array) -> tuple:
    params, h0, packed, count, out = res
    entry = jnp.concatenate([h0[None], out[:-1, -1]])  # the states entering each block

    def back(carry: tuple, inp: tuple) -> tuple:
        first, h, e, g_blk = inp

        def run(carry: tuple) -> tuple:
            g_h, g_p = carry
            _, pull = jax.vjp(lambda p, h, e: _block(net, p, h, first, e, count), params, h, e)
            gp, gh, ge = pull((g_h, g_blk))
            return (gh, jax.tree.map(jnp.add, g_p, gp)), ge

        def hold(carry: tuple) -> tuple:  # the block kept the states: every output was h
            g_h, g_p = carry
            return (g_h + jnp.sum(g_blk, axis=0), g_p), jnp.zeros_like(e)

        return jax.lax.cond(_needed(first, count), run, hold, carry)

    init = (jnp.zeros_like(h0), jax.tree.map(jnp.zeros_like, params))
    (g_h0, g_params), g_packed = jax.lax.scan(back, init, (_starts(packed), entry, packed, g_out), reverse=True)
    return g_params, g_h0, g_packed, None


gru_over_updates.defvjp(_gru_fwd, _gru_bwd)


def _pack(xs: Array, us: Array, size: int) -> tuple[Array, Array]:
    """One sequence's update-step inputs moved to the front of ``size`` slots (zeros after), and
    ``done[t]``, the number of updates up to and including ``t``."""
    done = jnp.cumsum(us.astype(jnp.int32))
    slot = jnp.where(us, done - 1, size)  # where each update's input goes; the others are dropped
    return jnp.zeros((size, xs.shape[-1]), xs.dtype).at[slot].set(xs, mode="drop"), done


def recurrent_scan_batch(
    net: RecurrentNet, params: Params, xs: Array, us: Array, xs_next: Array, h0: Array | None = None
) -> tuple[Array, Array, Array]:
    """Learning-time pass over a batch of sequences ``[B, T, in]`` with update masks ``us [B, T]``
    and one parameter set.

    Returns ``(ys [B, T, out], ys_next [B, T, out], hs [B, T, G])`` where ``ys[t] = head(h[t])`` and
    ``ys_next[t] = head(cell(h[t], enc(xs_next[t])))``, the value of the next history.

    The GRU only moves at the update steps, so it runs over those alone: each sequence's inputs
    are moved to the front and the batch is stepped through together by :func:`gru_over_updates`
    (one product per step for the whole batch, in the backward pass too); ``h[t]`` is then read
    back as the state after the last update at or before ``t``.
    """
    B, T = us.shape
    C = SCAN_CHUNK
    blocks = -(-T // C)
    h0 = jnp.zeros((B, net.sizes.gru)) if h0 is None else h0
    packed, done = jax.vmap(lambda x, u: _pack(x, jnp.asarray(u, bool), blocks * C))(xs, us)
    enc = net.apply(params, packed, method=RecurrentNet.encode)  # [B, blocks·C, A]
    enc = jnp.moveaxis(enc.reshape(B, blocks, C, -1), 0, 2)  # time-major [blocks, C, B, A]
    after = gru_over_updates(net, params, h0, enc, done[:, -1])
    after = jnp.moveaxis(after, 2, 0).reshape(B, blocks * C, -1)
    read = lambda a, d, h: jnp.where((d > 0)[:, None], a[jnp.maximum(d - 1, 0)], h)  # noqa: E731
    hs = jax.vmap(read)(after, done, h0)
    enc_next = net.apply(params, xs_next, method=RecurrentNet.encode)
    h_next = net.apply(params, hs, enc_next, method=RecurrentNet.cell)
    return (net.apply(params, hs, method=RecurrentNet.head), net.apply(params, h_next, method=RecurrentNet.head),
            hs)


def recurrent_scan(
    net: RecurrentNet, params: Params, xs: Array, us: Array, xs_next: Array, h0: Array | None = None
) -> tuple[Array, Array, Array]:
    """:func:`recurrent_scan_batch` for one sequence ``[T, in]`` (``us [T]``, ``h0 [G]``)."""
    out = recurrent_scan_batch(net, params, xs[None], us[None], xs_next[None], None if h0 is None else h0[None])
    return jax.tree.map(lambda y: y[0], out)
