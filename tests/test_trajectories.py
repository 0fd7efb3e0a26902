"""Derived trajectory quantities (spec §2–§3.5) against a slow pure-Python reference."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from macmarl import trajectories as tr

H = 12  # padded length used by the property tests (one compile per agent count)
GAMMAS = (0.5, 0.9, 0.98, 1.0)


# ------------------------------------------------------------------ pure-Python reference
def ref_accumulate(new: list[int], reward: list[float], gamma: float) -> tuple[list, list]:
    """R and g of spec §2, written straight from the recurrence."""
    ret, disc = [], []
    k = 0
    for t in range(len(new)):
        if new[t]:
            k = 1
            ret.append(reward[t])
        else:
            k += 1
            ret.append(ret[t - 1] + gamma ** (k - 1) * reward[t])
        disc.append(gamma**k)
    return ret, disc


def ref_derive(done: list[list[int]], reward: list[float], valid: list[int], gamma: float) -> dict:
    """Every field of spec §2 for one episode; ``done[t][i]`` is d_i[t]."""
    steps, agents = len(done), len(done[0])
    out: dict = {}
    new = [[1 if t == 0 else done[t - 1][i] for i in range(agents)] for t in range(steps)]
    out["new"] = new
    out["start"] = [
        [max(u for u in range(t + 1) if new[u][i]) for i in range(agents)] for t in range(steps)
    ]
    out["loss"] = [[valid[t] * done[t][i] for i in range(agents)] for t in range(steps)]
    rets, discs = [], []
    for i in range(agents):
        r_i, g_i = ref_accumulate([new[t][i] for t in range(steps)], reward, gamma)
        rets.append(r_i)
        discs.append(g_i)
    out["reward"] = [[rets[i][t] for i in range(agents)] for t in range(steps)]
    out["discount"] = [[discs[i][t] for i in range(agents)] for t in range(steps)]
    joint = [max(done[t]) for t in range(steps)]
    new_j = [1 if t == 0 else joint[t - 1] for t in range(steps)]
    out["done_joint"] = joint
    out["new_joint"] = new_j
    out["start_joint"] = [max(u for u in range(t + 1) if new_j[u]) for t in range(steps)]
    out["loss_joint"] = [valid[t] * joint[t] for t in range(steps)]
    out["reward_joint"], out["discount_joint"] = ref_accumulate(new_j, reward, gamma)
    return out


def ref_n_step(reward, discount, term, boot, mask, n) -> list[float]:
    """§3.5 by walking the list of loss steps; 0 off the loss steps."""
    n = max(n, 1)
    ends = [t for t in range(len(mask)) if mask[t]]
    out = [0.0] * len(mask)
    for k, e in enumerate(ends):
        nk = min(n, len(ends) - k)
        total, prod = 0.0, 1.0
        for j in range(nk):
            total += prod * reward[ends[k + j]]
            prod *= discount[ends[k + j]]
        last = ends[k + nk - 1]
        out[e] = total + prod * (1 - term[last]) * boot[last]
    return out


# ------------------------------------------------------------------------ compiled functions
derive_jit = jax.jit(tr.derive)


@functools.cache
def n_step_jit(n: int):
    return jax.jit(functools.partial(tr.n_step_returns, n=n))


compact_jit = jax.jit(tr.compact)
uncompact_jit = jax.jit(tr.uncompact)
positions_jit = jax.jit(tr.compact_positions)


# ------------------------------------------------------------------------------- strategies
@st.composite
def episodes(draw):
    """A padded episode: (done [H][N], reward [H], valid [H], term [H], gamma)."""
    agents = draw(st.integers(1, 3))
    length = draw(st.integers(1, H))
    done = [[draw(st.integers(0, 1)) for _ in range(agents)] for _ in range(H)]
    reward = [float(draw(st.integers(-3, 3))) / 2 for _ in range(H)]
    valid = [1] * length + [0] * (H - length)
    terminal = draw(st.booleans())
    term = [0] * (length - 1) + [int(terminal)] * (H - length + 1)  # env keeps the flag when frozen
    gamma = draw(st.sampled_from(GAMMAS))
    return done, reward, valid, term, gamma


def as_arrays(done, reward, valid, term):
    return (
        jnp.asarray(done, bool),
        jnp.asarray(reward, jnp.float32),
        jnp.asarray(valid, bool),
        jnp.asarray(term, bool),
    )


# ---------------------------------------------------------------------------------- tests
def test_worked_example_of_spec_section_2():
    gamma = 0.9
    done = np.array([[0, 1], [1, 0], [0, 0], [0, 1], [1, 0], [1, 1]])
    r = np.array([1.0, 2.0, 4.0, 8.0, 16.0, 32.0], np.float32)
    d = derive_jit(jnp.asarray(done, bool), r, jnp.ones(6, bool), jnp.zeros(6, bool), gamma)
    d = jax.tree.map(np.asarray, d)
    g = gamma
    np.testing.assert_array_equal(np.flatnonzero(d.loss[:, 0]), [1, 4, 5])
    np.testing.assert_allclose(
        np.asarray(d.reward[[1, 4, 5], 0]),
        [r[0] + g * r[1], r[2] + g * r[3] + g**2 * r[4], r[5]],
        rtol=1e-6,
    )
    np.testing.assert_allclose(np.asarray(d.discount[[1, 4, 5], 0]), [g**2, g**3, g], rtol=1e-6)
    np.testing.assert_array_equal(np.flatnonzero(d.loss_joint), [0, 1, 3, 4, 5])
    np.testing.assert_allclose(float(d.reward_joint[3]), r[2] + g * r[3], rtol=1e-6)
    np.testing.assert_allclose(float(d.discount_joint[3]), g**2, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(d.discount_joint[[0, 1, 4, 5]]), [g] * 4, rtol=1e-6)
    assert int(d.start[4, 0]) == 2
    np.testing.assert_array_equal(np.asarray(d.new).T, [[1, 0, 1, 0, 0, 1], [1, 1, 0, 0, 1, 0]])
    np.testing.assert_array_equal(np.asarray(d.new_joint), [1, 1, 1, 0, 1, 1])
    np.testing.assert_array_equal(np.asarray(d.done_joint), [1, 1, 0, 1, 1, 1])
    assert not bool(d.done[3, 0]) and bool(d.done[3, 1])  # agent 1 busy at joint step 3


@settings(max_examples=120, deadline=None)
@given(episodes())
def test_derive_matches_reference(ep):
    done, reward, valid, term, gamma = ep
    d = derive_jit(*as_arrays(done, reward, valid, term), gamma)
    ref = ref_derive(done, reward, valid, gamma)
    for name in ("new", "start", "loss", "done_joint", "new_joint", "start_joint", "loss_joint"):
        got = np.asarray(getattr(d, name)).astype(int)
        np.testing.assert_array_equal(got, ref[name], err_msg=name)
    for name in ("reward", "discount", "reward_joint", "discount_joint"):
        got = np.asarray(getattr(d, name))
        np.testing.assert_allclose(got, ref[name], rtol=1e-5, atol=1e-5, err_msg=name)
    assert d.reward.dtype == jnp.float32 and d.start.dtype == jnp.int32
    assert d.loss.dtype == jnp.bool_ and d.new_joint.dtype == jnp.bool_


@pytest.mark.parametrize("seed", range(8))
def test_per_agent_rewards_accumulate_per_agent_and_joint_uses_their_mean(seed):
    rng = np.random.default_rng(seed)
    agents, length = 3, int(rng.integers(1, H + 1))
    done = rng.integers(0, 2, size=(H, agents)).tolist()
    rewards = rng.normal(size=(H, agents)).astype(np.float32)
    valid = [1] * length + [0] * (H - length)
    d = derive_jit(
        jnp.asarray(done, bool), rewards, jnp.asarray(valid, bool), jnp.zeros(H, bool), 0.9
    )
    team = rewards.mean(axis=1).tolist()
    ref = ref_derive(done, team, valid, 0.9)
    got = np.asarray(d.reward_joint)
    np.testing.assert_allclose(got, ref["reward_joint"], rtol=1e-5, atol=1e-5)
    for i in range(agents):
        r_i, _ = ref_accumulate([row[i] for row in ref["new"]], rewards[:, i].tolist(), 0.9)
        np.testing.assert_allclose(np.asarray(d.reward[:, i]), r_i, rtol=1e-5, atol=1e-5)


@settings(max_examples=60, deadline=None)
@given(episodes(), st.sampled_from([0, 1, 2, 3, 5]), st.integers(0, 2**31 - 1))
def test_n_step_returns_match_walk_over_compacted_sequence(ep, n, seed):
    done, reward, valid, term, gamma = ep
    d = derive_jit(*as_arrays(done, reward, valid, term), gamma)
    boot = np.random.default_rng(seed).normal(size=H).astype(np.float32)
    agents = [jax.tree.map(lambda x, i=i: x[:, i], tr.individual(d)) for i in range(len(done[0]))]
    for view in (tr.joint(d), *agents):
        got = n_step_jit(n)(view.reward, view.discount, view.term, boot, view.loss)
        want = ref_n_step(
            np.asarray(view.reward).tolist(),
            np.asarray(view.discount).tolist(),
            np.asarray(view.term, int).tolist(),
            boot.tolist(),
            np.asarray(view.loss, int).tolist(),
            n,
        )
        np.testing.assert_allclose(np.asarray(got), want, rtol=1e-5, atol=1e-5)


def test_n_step_hand_case():
    """Three loss steps, terminal at the last one: closed forms of the 1-, 2- and 3-step targets."""
    reward = jnp.array([0.0, 1.0, 0.0, 2.0, 3.0], jnp.float32)
    disc = jnp.array([0.0, 0.5, 0.0, 0.25, 0.5], jnp.float32)
    term = jnp.array([0, 0, 0, 0, 1], bool)
    boot = jnp.array([9.0, 10.0, 9.0, 20.0, 30.0], jnp.float32)
    mask = jnp.array([0, 1, 0, 1, 1], bool)
    one = [0.0, 1 + 0.5 * 10, 0.0, 2 + 0.25 * 20, 3.0]
    two = [0.0, 1 + 0.5 * 2 + 0.5 * 0.25 * 20, 0.0, 2 + 0.25 * 3, 3.0]
    three = [0.0, 1 + 0.5 * 2 + 0.125 * 3, 0.0, 2 + 0.25 * 3, 3.0]
    for n, want in ((0, one), (1, one), (2, two), (3, three), (5, three)):
        got = n_step_jit(n)(reward, disc, term, boot, mask)
        np.testing.assert_allclose(np.asarray(got), want, rtol=1e-6, err_msg=f"n={n}")


@settings(max_examples=60, deadline=None)
@given(st.lists(st.booleans(), min_size=H, max_size=H), st.integers(0, 2**31 - 1))
def test_compaction_round_trip(mask, seed):
    mask = np.asarray(mask)
    x = np.random.default_rng(seed).normal(size=(H, 2)).astype(np.float32)
    packed = np.asarray(compact_jit(x, mask))
    count = int(mask.sum())
    np.testing.assert_array_equal(packed[:count], x[mask])  # order-preserving left compaction
    np.testing.assert_array_equal(packed[count:], 0.0)
    back = np.asarray(uncompact_jit(packed, mask))
    np.testing.assert_array_equal(back, np.where(mask[:, None], x, 0.0))
    pos, k = positions_jit(mask)
    assert int(k) == count
    np.testing.assert_array_equal(np.asarray(pos)[mask], np.arange(count))


def test_segment_cumsum_and_start_index_by_hand():
    reset = jnp.array([1, 0, 0, 1, 0, 1], bool)
    x = jnp.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    summed = jax.jit(tr.segment_cumsum)(x, reset)
    np.testing.assert_array_equal(np.asarray(summed), [1, 3, 6, 4, 9, 6])
    np.testing.assert_array_equal(np.asarray(jax.jit(tr.start_index)(reset)), [0, 0, 0, 3, 3, 5])


def test_update_mask_for_windows_and_padding():
    new = jnp.array([[1, 1], [0, 1], [1, 0], [0, 0], [0, 1]], bool)
    valid = jnp.array([0, 0, 1, 1, 0], bool)  # a trace window: 2 padding steps, 2 real, 1 after
    mask = jax.jit(tr.update_mask)
    np.testing.assert_array_equal(np.asarray(jax.jit(tr.first_real_step)(valid)), [0, 0, 1, 0, 0])
    want = [[0, 0, 1, 0, 0], [0, 0, 1, 0, 0]]
    np.testing.assert_array_equal(np.asarray(mask(new, valid)).T, want)
    whole = jnp.array([1, 1, 1, 0, 0], bool)
    want = [[1, 0, 1, 0, 0], [1, 1, 0, 0, 0]]
    np.testing.assert_array_equal(np.asarray(mask(new, whole)).T, want)


def test_batched_derive_and_views():
    rng = np.random.default_rng(0)
    done = rng.integers(0, 2, size=(4, H, 3)).astype(bool)
    reward = rng.normal(size=(4, H)).astype(np.float32)
    valid = np.arange(H)[None] < np.array([[12], [5], [1], [9]])
    term = np.zeros((4, H), bool)
    batch = jax.jit(tr.derive_batch)(done, reward, valid, term, 0.9)
    for b in range(4):
        single = derive_jit(done[b], reward[b], valid[b], term[b], 0.9)
        row = jax.tree.map(lambda x, b=b: x[b], batch)
        for a, c in zip(jax.tree.leaves(single), jax.tree.leaves(row)):
            np.testing.assert_allclose(np.asarray(a), np.asarray(c), rtol=1e-5, atol=1e-6)
    ind, jnt = tr.individual(batch), tr.joint(batch)
    assert ind.loss.shape == ind.term.shape == ind.valid.shape == (4, H, 3)
    assert jnt.loss.shape == jnt.term.shape == (4, H)
    np.testing.assert_array_equal(np.asarray(ind.valid[..., 2]), valid)
    np.testing.assert_array_equal(np.asarray(jnt.loss), valid & done.any(-1))


@pytest.mark.parametrize("gamma", [0.98])
def test_unfinished_macro_action_at_the_end_has_no_loss_step(gamma):
    """Agent 0 is still running at the final (terminal) step: no loss step covers steps 2..3."""
    done = jnp.array([[0, 1], [1, 1], [0, 1], [0, 1], [1, 1]], bool)  # step 4 is padding
    valid = jnp.array([1, 1, 1, 1, 0], bool)
    term = jnp.array([0, 0, 0, 1, 1], bool)
    d = derive_jit(done, jnp.ones(5), valid, term, gamma)
    np.testing.assert_array_equal(np.flatnonzero(d.loss[:, 0]), [1])
    assert not bool(d.term[1])  # the last finished transition bootstraps
    np.testing.assert_array_equal(np.flatnonzero(d.loss[:, 1]), [0, 1, 2, 3])
