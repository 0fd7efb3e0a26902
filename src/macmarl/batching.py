"""Loops and branches that stay cheap under ``vmap``.

A vmapped ``while_loop`` runs as long as its longest element and selects every carry leaf at
every step, and a vmapped ``cond`` computes both branches. The helpers here use
``jax.custom_batching.custom_vmap`` to do better where the caller can make the skipped work a
no-op: :func:`masked_while` lets finished elements drop their writes, :func:`any_in_batch` lets a
``cond`` skip a branch that no element needs, and :func:`on_live_prefix` runs a function on
horizon-padded sequences cut to the length the whole batch needs.
"""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp
from jax.custom_batching import custom_vmap

Array = jax.Array


@custom_vmap
def any_in_batch(flag: Array) -> Array:
    """``flag`` itself; under ``vmap`` (any depth) whether it holds for any element, unbatched.

    ``lax.cond(any_in_batch(need), work, skip, x)`` stays a real branch under ``vmap`` (a batched
    predicate would turn it into computing both sides); ``work`` must then leave the elements that
    did not need it unchanged. The flag carries no gradient, so the ``cond`` stays differentiable.
    """
    return jnp.asarray(flag, bool)


@any_in_batch.def_vmap
def _any_in_batch_vmap(axis_size: int, in_batched: list[bool], flag: Array) -> tuple[Array, bool]:
    return (any_in_batch(jnp.any(flag)) if in_batched[0] else flag), False


@custom_vmap
def max_in_batch(x: Array) -> Array:
    """``x`` itself; under ``vmap`` (any depth) its maximum over the elements, unbatched."""
    return jnp.asarray(x)


@max_in_batch.def_vmap
def _max_in_batch_vmap(axis_size: int, in_batched: list[bool], x: Array) -> tuple[Array, bool]:
    return (max_in_batch(jnp.max(x, axis=0)) if in_batched[0] else x), False


def prefix_lengths(horizon: int, count: int, shortest: int = 16, multiple: int = 8) -> tuple[int, ...]:
    """Up to ``count`` lengths to cut horizon-padded sequences to: the horizon and its successive
    halves (rounded up to ``multiple``) down to ``shortest``, ascending."""
    sizes, n = {horizon}, horizon
    for _ in range(count - 1):
        n = -(-(n // 2) // multiple) * multiple
        if n < shortest or n >= horizon:
            break
        sizes.add(n)
    return tuple(sorted(sizes))


def on_live_prefix(fn: Callable[[Any], Any], tree: Any, valid: Array, lengths: tuple[int, ...]) -> Any:
    """``fn(tree)`` with every leaf of ``tree`` (``[B, T, ...]``) cut on its time axis to the
    shortest of ``lengths`` that holds each sequence's last valid step (``valid [B, T]``).

    The length is chosen once for the whole batch, including every enclosing ``vmap`` (so the
    ``switch`` between the cuts stays a real branch), and ``fn`` must give the same result on
    any cut that keeps every valid step: the work that scales with the padded horizon then
    scales with the longest sequence of the batch. The largest length must be ``T``.
    """
    T = valid.shape[1]
    if lengths[-1] != T:
        raise ValueError(f"the longest cut must be the padded length {T}, got {lengths}")
    if len(lengths) == 1:
        return fn(tree)
    live = jnp.max(jnp.where(valid, jnp.arange(1, T + 1), 0))
    index = jnp.sum(max_in_batch(live) > jnp.asarray(lengths[:-1]))
    cut = lambda n: lambda t: fn(jax.tree.map(lambda x: x[:, :n], t))  # noqa: E731
    return jax.lax.switch(index, [cut(n) for n in lengths], tree)


def masked_while(cond: Callable[[Any], Array], body: Callable[[Any, Array], Any], init: Any) -> Any:
    """``lax.while_loop(cond, lambda c: body(c, True), init)`` that stays cheap under ``vmap``.

    ``body(carry, active)`` must return ``carry`` unchanged where ``active`` is false (write big
    buffers with out-of-range indices and ``mode="drop"``, select small leaves). Under ``vmap``
    (at any depth) the loop runs while any element's ``cond`` holds and passes each element its
    own ``active``; a plain vmapped ``while_loop`` would instead select every carry leaf, record
    buffers included, at every step, which makes a step cost O(horizon). The results are the same.
    """
    flat, tree = jax.tree.flatten(init)
    cond_j = jax.make_jaxpr(lambda *f: cond(jax.tree.unflatten(tree, f)))(*flat)
    body_j = jax.make_jaxpr(lambda a, *f: jax.tree.leaves(body(jax.tree.unflatten(tree, f), a)))(True, *flat)
    # the closed-over values (possibly batched tracers) become explicit operands of the loop
    cond_fn = lambda k, c: jax.core.eval_jaxpr(cond_j.jaxpr, k, *c)[0]  # noqa: E731
    body_fn = lambda k, c, a: jax.core.eval_jaxpr(body_j.jaxpr, k, a, *c)  # noqa: E731
    out = _consts_while(cond_fn, body_fn, (list(cond_j.consts), list(body_j.consts)), flat)
    return jax.tree.unflatten(tree, out)


def _consts_while(cond: Callable, body: Callable, consts: tuple, carry: list) -> list:
    """:func:`masked_while` on flat carries with explicit ``consts = (cond's, body's)``."""

    @custom_vmap
    def loop(consts: tuple, carry: list) -> list:
        return jax.lax.while_loop(lambda c: cond(consts[0], c), lambda c: body(consts[1], c, True), carry)

    @loop.def_vmap
    def batched(axis_size: int, in_batched: list, consts: tuple, carry: list) -> tuple[list, list]:
        (cond_b, body_b), carry_b = in_batched
        # every element gets its own carry; constants stay shared where they are (a custom-vmapped
        # function in the body, such as the Overcooked planner, refuses batched constants of its own)
        carry = [x if b else jnp.broadcast_to(x, (axis_size, *jnp.shape(x))) for x, b in zip(carry, carry_b)]
        axes = lambda bs: jax.tree.map(lambda b: 0 if b else None, bs)  # noqa: E731
        each = jax.vmap(cond, in_axes=(axes(cond_b), 0))
        step = jax.vmap(body, in_axes=(axes(body_b), 0, 0))
        out = _consts_while(lambda k, c: jnp.any(each(k[0], c)),
                            lambda k, c, a: step(k[1], c, a & each(k[0], c)), (consts, consts), carry)
        return out, [True] * len(out)

    return loop(consts, carry)


def select_tree(active: Array, new: Any, old: Any) -> Any:
    """``new`` where ``active`` else ``old``, leaf by leaf (``active`` a scalar)."""
    return jax.tree.map(lambda n, o: jnp.where(active, n, o), new, old)
