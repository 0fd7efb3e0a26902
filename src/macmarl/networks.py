"""The networks of the paper (Table 2): MLP-MLP-GRU-MLP recurrent nets and a state MLP.

A recurrent net is used two ways, by the same three pieces (``encode``, ``cell``, ``head``):

* acting: :func:`recurrent_step` advances the hidden state only where the update mask ``u``
  is true (the agent's decision points) and holds it while the macro-action runs;
* learning: :func:`recurrent_scan` runs the same rule over a stored sequence with
  ``lax.scan`` and also returns the "next-history" outputs ``head(cell(h[t], enc(o'[t])))``.

Per-agent networks keep their own parameters, stacked on a leading agent axis
(:func:`init_stacked`) and applied with ``jax.vmap``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
from flax import linen as nn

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


SCAN_UNROLL = 1  # time steps per iteration of the learning-time GRU loop (see docs/decisions.md)


def recurrent_scan(
    net: RecurrentNet, params: Params, xs: Array, us: Array, xs_next: Array, h0: Array | None = None
) -> tuple[Array, Array, Array]:
    """Learning-time pass over one sequence ``[T, in]`` with update mask ``us [T]``.

    Returns ``(ys [T, out], ys_next [T, out], hs [T, G])`` where ``ys[t] = head(h[t])`` and
    ``ys_next[t] = head(cell(h[t], enc(xs_next[t])))``, the value of the next history.
    """
    h0 = jnp.zeros(net.sizes.gru) if h0 is None else h0
    enc = net.apply(params, xs, method=RecurrentNet.encode)

    def body(h: Array, inp: tuple[Array, Array]) -> tuple[Array, Array]:
        e, u = inp
        h = jnp.where(u, net.apply(params, h, e, method=RecurrentNet.cell), h)
        return h, h

    _, hs = jax.lax.scan(body, h0, (enc, us), unroll=SCAN_UNROLL)
    ys = net.apply(params, hs, method=RecurrentNet.head)
    enc_next = net.apply(params, xs_next, method=RecurrentNet.encode)
    h_next = net.apply(params, hs, enc_next, method=RecurrentNet.cell)
    ys_next = net.apply(params, h_next, method=RecurrentNet.head)
    return ys, ys_next, hs
