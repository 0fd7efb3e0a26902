"""Derived per-step quantities of a macro-action episode (spec §2–§3), as pure, jittable JAX.

Every function here takes **one** episode (or one trace window) with time as the leading axis:
``[T]`` or ``[T, N]`` arrays, where ``T`` is the padded length (the horizon H) and padding steps
have ``valid = 0``. Batches and agents are handled by the caller with :func:`jax.vmap` (see
:func:`derive_batch`). No function loops over time in Python: recurrences use cumulative maxima,
associative scans and scatters/gathers, so shapes never depend on data.

Notation (spec §0/§2): ``d_i[t]`` = ``mac_done`` of agent i after step t, ``new_i[t]`` its decision
points, ``D[t]``/``newJ[t]`` the joint versions, ``R``/``g`` the cumulative discounted macro reward
and the bootstrap discount ``γ^k``, ``b`` the start index of the running macro-action, ``ℓ`` the
loss masks.

**How an episode end is handled** (spec §1 runner rule and §2 last bullet). ``term[t]`` is the env's
task-ended flag; the runner stores ``term = 0`` when the episode ends by the time limit, so that
transition bootstraps (except on OSD-F, whose env itself raises the flag). Nothing here forces a
macro-action to end at the last step: a macro-action still running when the episode ends has no
step with ``d_i = 1`` inside the valid range, hence no loss step, and its rewards are dropped for
that agent; the agent's last *finished* macro-action ended before the final step, where
``term = 0``, so it bootstraps (ref behaviour). Targets use ``R + g·(1 − term)·B`` at loss steps
only; the values of ``R``, ``g``, ``b`` on non-loss and padding steps are whatever the recurrence
gives and must be ignored (every loss mask includes ``valid``).
"""

from __future__ import annotations


import jax
import jax.numpy as jnp
from flax import struct
from jax import lax

Array = jax.Array


# --------------------------------------------------------------------------------- basic masks
def _time_index(x: Array) -> Array:
    """``t`` as int32, shaped to broadcast against ``x`` (time on axis 0)."""
    return jnp.arange(x.shape[0], dtype=jnp.int32).reshape((-1,) + (1,) * (x.ndim - 1))


def _align(x: Array, like: Array) -> Array:
    """Append trailing unit axes to ``x`` so a ``[T]`` array broadcasts against ``[T, N, ...]``."""
    x = jnp.asarray(x)
    return x.reshape(x.shape + (1,) * (like.ndim - x.ndim))


def decision_points(done: Array) -> Array:
    """Decision points ``new[t] = 1 if t = 0 else done[t−1]`` (spec §2); bool, shaped like ``done``.

    With ``done = d_i`` (``[T]`` or ``[T, N]``) this is ``new_i``; with ``done = D`` it is ``newJ``.
    """
    done = jnp.asarray(done, bool)
    return jnp.concatenate([jnp.ones_like(done[:1]), done[:-1]], axis=0)


def joint_done(mac_done: Array) -> Array:
    """Joint termination ``D[t] = max_i d_i[t]`` (some agent's macro-action ended); [T, N]→[T]."""
    return jnp.any(jnp.asarray(mac_done, bool), axis=-1)


def start_index(new: Array) -> Array:
    """Start index ``b[t] = max{u ≤ t : new[u] = 1}`` (spec §2), int32, same shape as ``new``.

    ``new[0]`` is 1 by definition (:func:`decision_points`); if a caller passes ``new[0] = 0`` the
    steps before the first decision point get ``b = 0``.
    """
    new = jnp.asarray(new, bool)
    return lax.cummax(jnp.where(new, _time_index(new), 0), axis=0).astype(jnp.int32)


def loss_mask(done: Array, valid: Array) -> Array:
    """Loss steps ``ℓ[t] = valid[t]·done[t]`` (``ℓ_i`` with ``d_i``, ``ℓJ`` with ``D``), bool.

    ``valid`` is ``[T]`` and broadcasts over any agent axis of ``done``.
    """
    done = jnp.asarray(done, bool)
    return done & _align(jnp.asarray(valid, bool), done)


def first_real_step(valid: Array) -> Array:
    """``[T]`` bool, 1 at the first step of each run of valid steps (``valid[t] ∧ ¬valid[t−1]``).

    For a whole episode this is step 0; for a trace window (spec §3.4) it is the first step of the
    window that lies inside the episode, where the window's recurrent state must be (re)fed.
    """
    valid = jnp.asarray(valid, bool)
    before = jnp.concatenate([jnp.zeros_like(valid[:1]), valid[:-1]], axis=0)
    return valid & ~before


def update_mask(new: Array, valid: Array, first: Array | None = None) -> Array:
    """GRU update mask ``u[t] = (new[t] or first[t]) and valid[t]`` (spec §3.1, §3.4, §3.6).

    ``new`` is ``new_i`` (``[T]``/``[T, N]``) or ``newJ``; padding steps never update hidden states.
    ``first`` defaults to :func:`first_real_step` of ``valid``; for whole episodes it coincides with
    ``new[0] = 1`` and changes nothing, for trace windows it adds the window's first real step.
    """
    new = jnp.asarray(new, bool)
    valid = jnp.asarray(valid, bool)
    if first is None:
        first = first_real_step(valid)
    return (new | _align(jnp.asarray(first, bool), new)) & _align(valid, new)


# ------------------------------------------------------------------ macro reward accumulation
def segment_cumsum(x: Array, reset: Array) -> Array:
    """``y[t] = x[t] if reset[t] else y[t−1] + x[t]`` along axis 0, as an associative scan.

    ``reset`` (bool, broadcastable to ``x``) starts a new segment; this is a per-segment prefix sum
    with ``O(log T)`` depth and exact resets (no subtraction of running totals).
    """
    x = jnp.asarray(x)
    keep = jnp.broadcast_to(~_align(jnp.asarray(reset, bool), x), x.shape)

    def combine(a: tuple[Array, Array], b: tuple[Array, Array]) -> tuple[Array, Array]:
        keep_a, sum_a = a
        keep_b, sum_b = b
        return keep_a & keep_b, jnp.where(keep_b, sum_a + sum_b, sum_b)

    return lax.associative_scan(combine, (keep, x), axis=0)[1]


def accumulate(new: Array, reward: Array, gamma: Array | float) -> tuple[Array, Array]:
    """Cumulative discounted macro reward ``R`` and bootstrap discount ``g`` (spec §2), float32.

    With ``k[t] = 1 if new[t] else k[t−1] + 1`` (= ``t − b[t] + 1``):
    ``R[t] = r[t] if new[t] else R[t−1] + γ^{k[t]−1}·r[t]`` and ``g[t] = γ^{k[t]}``.
    At the end step e of a macro-action started at b, ``R[e] = Σ_{u=b..e} γ^{u−b} r[u]`` (= r^c) and
    ``g[e] = γ^{e−b+1}`` (= γ^τ).

    One function serves both accumulations: pass ``new_i`` (``[T, N]``) and the reward (``[T]``,
    broadcast over agents, or ``[T, N]``) for the individual ``R_i, g_i``; pass ``newJ`` (``[T]``)
    and the mean team reward for ``RJ, gJ``.
    """
    new = jnp.asarray(new, bool)
    reward = jnp.broadcast_to(_align(jnp.asarray(reward, jnp.float32), new), new.shape)
    gamma = jnp.asarray(gamma, jnp.float32)
    age = (_time_index(new) - start_index(new)).astype(jnp.float32)  # k − 1
    ret = segment_cumsum(jnp.power(gamma, age) * reward, new)
    return ret, jnp.power(gamma, age + 1.0)


# --------------------------------------------------------------------------------- compaction
def compact_positions(mask: Array) -> tuple[Array, Array]:
    """Positions ``cumsum(mask) − 1`` (int32 ``[T]``) of the masked steps in the compacted
    sequence, and their number ``K`` (int32 scalar). ``mask`` is one ``[T]`` sequence."""
    mask = jnp.asarray(mask, bool)
    pos = jnp.cumsum(mask.astype(jnp.int32)) - 1
    return pos, jnp.sum(mask, dtype=jnp.int32)


def compact(x: Array, mask: Array) -> Array:
    """Left-compact the masked steps of ``x`` (``[T, ...]``) into a ``T``-long buffer (spec §3.5).

    ``out[k] = x[e_k]`` for the masked steps ``e_0 < … < e_{K−1}``; ``out[k] = 0`` for ``k ≥ K``.
    Implemented as a scatter to ``cumsum(mask) − 1``; unmasked steps are dropped.
    """
    x = jnp.asarray(x)
    pos, _ = compact_positions(mask)
    target = jnp.where(jnp.asarray(mask, bool), pos, x.shape[0])  # out of range -> dropped
    return jnp.zeros_like(x).at[target].set(x, mode="drop")


def uncompact(y: Array, mask: Array) -> Array:
    """Inverse of :func:`compact`: ``out[e_k] = y[k]`` at the masked steps, 0 elsewhere."""
    y = jnp.asarray(y)
    mask = jnp.asarray(mask, bool)
    pos, _ = compact_positions(mask)
    gathered = y[jnp.maximum(pos, 0)]
    return jnp.where(_align(mask, gathered), gathered, jnp.zeros_like(gathered))


# ----------------------------------------------------------------------------- n-step returns
def n_step_returns(
    reward: Array, discount: Array, term: Array, bootstrap: Array, mask: Array, n: int
) -> Array:
    """n-step returns along one squeezed sequence (spec §3.5), placed back at the loss steps.

    Inputs are ``[T]`` per-step arrays of one sequence (one agent's ``R_i, g_i`` with ``ℓ_i``, or
    the joint ``RJ, gJ`` with ``ℓJ``), ``term[T]`` the env's terminal flag and ``bootstrap[T]`` the
    target next-values ``V⁻_next``. With loss steps ``e_0 < … < e_{K−1}``, ``R_k = R[e_k]``,
    ``G_k = g[e_k]``, ``B_k = bootstrap[e_k]`` and ``n_k = min(n, K − k)``:

        Ĝ_k = Σ_{j<n_k} (Π_{l<j} G_{k+l}) R_{k+j}
              + (Π_{l<n_k} G_{k+l}) · (1 − term[e_{k+n_k−1}]) · B_{k+n_k−1}.

    ``n`` is a static Python int; 0 and 1 both mean the one-step target ``R + g·(1 − term)·B``.
    The window is truncated at the end of the sequence. Returns float32 ``[T]`` with ``Ĝ_k`` at
    ``e_k`` and 0 elsewhere. Works on the compacted sequence with ``n`` shifted views (a static
    unrolled loop over the n-step offsets, not over time).
    """
    steps = max(int(n), 1)
    mask = jnp.asarray(mask, bool)
    length = mask.shape[0]
    _, count = compact_positions(mask)

    def compacted(x: Array) -> Array:
        c = compact(jnp.asarray(x, jnp.float32), mask)
        return jnp.concatenate([c, jnp.zeros((steps,), jnp.float32)])

    rew, disc, boot = compacted(reward), compacted(discount), compacted(bootstrap)
    cont = compacted(1.0 - jnp.asarray(term, jnp.float32))
    k = jnp.arange(length, dtype=jnp.int32)
    horizon = jnp.clip(count - k, 0, steps)  # n_k (≤ 0 for k ≥ K: those entries are dropped)
    total = jnp.zeros((length,), jnp.float32)
    prod = jnp.ones((length,), jnp.float32)  # Π_{l<j} G_{k+l}
    for j in range(steps):
        r_j, g_j = rew[j : j + length], disc[j : j + length]
        c_j, b_j = cont[j : j + length], boot[j : j + length]
        total = total + jnp.where(j < horizon, prod * r_j, 0.0)
        total = total + jnp.where(j == horizon - 1, prod * g_j * c_j * b_j, 0.0)
        prod = prod * g_j
    return uncompact(total, mask)


# ------------------------------------------------------------------------ one-call derivation
@struct.dataclass
class Derived:
    """Every derived field a learner needs for one episode (spec §2); time on axis 0.

    Individual (``[T, N]``): ``new`` = new_i, ``done`` = d_i, ``reward`` = R_i, ``discount`` = g_i,
    ``start`` = b_i, ``loss`` = ℓ_i. Joint (``[T]``): ``new_joint`` = newJ, ``done_joint`` = D,
    ``reward_joint`` = RJ, ``discount_joint`` = gJ, ``start_joint`` = bJ, ``loss_joint`` = ℓJ.
    Plus ``valid`` and ``term`` (``[T]``) as given. Masks are bool, starts int32, the rest float32.
    """

    new: Array
    done: Array
    reward: Array
    discount: Array
    start: Array
    loss: Array
    new_joint: Array
    done_joint: Array
    reward_joint: Array
    discount_joint: Array
    start_joint: Array
    loss_joint: Array
    valid: Array
    term: Array


def derive(
    mac_done: Array, reward: Array, valid: Array, term: Array, gamma: Array | float
) -> Derived:
    """All derived quantities of one raw episode record (spec §2).

    ``mac_done [T, N]``; ``reward [T]`` (the team reward, identical for every agent) or
    ``[T, N]`` (per-agent rewards; the joint reward is then their mean, spec §1); ``valid [T]``;
    ``term [T]`` (0 at a runner time-limit end); ``gamma`` the discount. See the module docstring
    for how a terminal or time-limit end is handled.
    """
    done = jnp.asarray(mac_done, bool)
    valid = jnp.asarray(valid, bool)
    reward = jnp.asarray(reward, jnp.float32)
    team = reward if reward.ndim == 1 else jnp.mean(reward, axis=-1)

    new = decision_points(done)
    ret, disc = accumulate(new, reward, gamma)
    done_j = joint_done(done)
    new_j = decision_points(done_j)
    ret_j, disc_j = accumulate(new_j, team, gamma)
    return Derived(
        new=new,
        done=done,
        reward=ret,
        discount=disc,
        start=start_index(new),
        loss=loss_mask(done, valid),
        new_joint=new_j,
        done_joint=done_j,
        reward_joint=ret_j,
        discount_joint=disc_j,
        start_joint=start_index(new_j),
        loss_joint=loss_mask(done_j, valid),
        valid=valid,
        term=jnp.asarray(term, bool),
    )


def derive_batch(
    mac_done: Array, reward: Array, valid: Array, term: Array, gamma: Array | float
) -> Derived:
    """:func:`derive` over a leading batch axis (``[B, T, ...]`` inputs, one shared ``gamma``)."""
    return jax.vmap(derive, in_axes=(0, 0, 0, 0, None))(mac_done, reward, valid, term, gamma)


# ---------------------------------------------------------------- Mac-CERTs / Mac-JERTs views
@struct.dataclass
class SqueezedView:
    """One family of squeezed sequences: the per-agent (Mac-CERTs) or the joint (Mac-JERTs) view.

    Fields as in :class:`Derived` without the ``_joint`` suffix. In the per-agent view every field
    is ``[..., T, N]`` (``valid`` and ``term`` broadcast over agents), so a learner can
    ``jax.vmap(fn, in_axes=-1)`` over agents; in the joint view every field is ``[..., T]``.
    """

    new: Array
    done: Array
    reward: Array
    discount: Array
    start: Array
    loss: Array
    valid: Array
    term: Array


def individual(d: Derived) -> SqueezedView:
    """The per-agent (Mac-CERTs) view: new_i, d_i, R_i, g_i, b_i, ℓ_i, with valid/term broadcast."""
    shape = d.new.shape
    return SqueezedView(
        new=d.new,
        done=d.done,
        reward=d.reward,
        discount=d.discount,
        start=d.start,
        loss=d.loss,
        valid=jnp.broadcast_to(d.valid[..., None], shape),
        term=jnp.broadcast_to(d.term[..., None], shape),
    )


def joint(d: Derived) -> SqueezedView:
    """The joint (Mac-JERTs) view: newJ, D, RJ, gJ, bJ, ℓJ, valid, term."""
    return SqueezedView(
        new=d.new_joint,
        done=d.done_joint,
        reward=d.reward_joint,
        discount=d.discount_joint,
        start=d.start_joint,
        loss=d.loss_joint,
        valid=d.valid,
        term=d.term,
    )


__all__ = [
    "Derived",
    "SqueezedView",
    "accumulate",
    "compact",
    "compact_positions",
    "decision_points",
    "derive",
    "derive_batch",
    "first_real_step",
    "individual",
    "joint",
    "joint_done",
    "loss_mask",
    "n_step_returns",
    "segment_cumsum",
    "start_index",
    "uncompact",
    "update_mask",
]
