"""Episode replay store (spec §7, §3.4 trace windows) against brute-force references."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from macmarl import buffers as rb
from macmarl import trajectories as tr

H = 6


def make_episodes(ids: list[int], lengths: list[int], agents: int = 2) -> tuple[dict, np.ndarray]:
    """Episodes whose every step is recognisable: x = 100·id + t + 1 (never 0 on a real step)."""
    ids_a = np.asarray(ids)[:, None]
    t = np.arange(H)[None, :]
    valid = t < np.asarray(lengths)[:, None]
    x = (100 * ids_a + t + 1).astype(np.float32)
    episodes = {
        "id": np.broadcast_to(ids_a, (len(ids), H)).astype(np.int32),
        "x": np.stack([x, -x], axis=-1),  # [B, H, 2]
        "flag": (t % 2 == 0) & valid,
        "mac_done": (np.add.outer(x, np.arange(agents)) % 3 == 0),  # [B, H, N]
    }
    return episodes, valid


EXAMPLE = jax.tree.map(lambda a: a[0], make_episodes([0], [H])[0])
add = jax.jit(rb.add)


@functools.cache
def sampler(kind: str, batch: int, vmapped: bool = False):
    fn = rb.sample_episodes if kind == "episodes" else rb.sample_windows
    f = functools.partial(fn, batch_size=batch)
    if vmapped:
        return jax.jit(jax.vmap(lambda buf, key: f(buf, key), in_axes=(None, 0)))
    return jax.jit(lambda buf, key: f(buf, key))


def fill(buf: rb.ReplayBuffer, ids: list[int], lengths: list[int]) -> rb.ReplayBuffer:
    episodes, valid = make_episodes(ids, lengths)
    return add(buf, episodes, valid)


def keys(n: int, seed: int = 0) -> jax.Array:
    return jax.random.split(jax.random.key(seed), n)


def chi_square(counts: np.ndarray) -> float:
    expected = counts.sum() / counts.size
    return float(((counts - expected) ** 2 / expected).sum())


# --------------------------------------------------------------------------------- episodes
def test_fifo_overwrites_the_oldest_episodes():
    buf = rb.init(EXAMPLE, 5)
    buf = fill(buf, [0, 1, 2], [6, 3, 1])
    assert int(rb.num_episodes(buf)) == 3
    buf = fill(buf, [3, 4, 5, 6], [2, 2, 2, 6])
    np.testing.assert_array_equal(np.asarray(buf.data["id"][:, 0]), [5, 6, 2, 3, 4])
    np.testing.assert_array_equal(np.asarray(buf.length), [2, 6, 1, 2, 2])
    assert int(rb.num_episodes(buf)) == 5
    buf = fill(buf, list(range(7, 14)), [4] * 7)  # a batch larger than the ring keeps its last 5
    np.testing.assert_array_equal(np.asarray(buf.data["id"][:, 0]), [10, 11, 12, 13, 9])
    assert int(buf.num_added) == 14


def test_episode_sampling_is_without_replacement_and_uniform():
    buf = fill(rb.init(EXAMPLE, 10), list(range(7)), [1, 2, 3, 4, 5, 6, 6])
    full = sampler("episodes", 7)(buf, jax.random.key(1))
    assert sorted(np.asarray(full.data["id"][:, 0]).tolist()) == list(range(7))  # each stored once
    draws = sampler("episodes", 4, True)(buf, keys(4000))
    ids = np.asarray(draws.data["id"][:, :, 0])
    assert all(len(set(row)) == 4 for row in ids.tolist())
    assert np.asarray(draws.sampled).all()
    counts = np.bincount(ids.ravel(), minlength=10)
    assert counts[7:].sum() == 0 and (counts[:7] > 0).all()
    assert chi_square(counts[:7]) < 30.0  # df = 6; p ≈ 4e-5
    # pairs are uniform too (without replacement: every unordered pair equally likely)
    pairs = np.zeros((7, 7))
    for row in ids[:1000]:
        for a in row:
            for b in row:
                if a < b:
                    pairs[a, b] += 1
    assert chi_square(pairs[np.triu_indices(7, 1)]) < 55.0  # df = 20
    # the returned rows are the stored ones, with valid from the stored lengths
    first = jax.tree.map(lambda a: np.asarray(a)[0], draws)
    for b, slot in enumerate(first.slot):
        np.testing.assert_array_equal(first.data["x"][b], np.asarray(buf.data["x"][slot]))
        np.testing.assert_array_equal(first.valid[b], np.arange(H) < int(buf.length[slot]))
        np.testing.assert_array_equal(first.first[b], np.arange(H) == 0)


def test_sampling_more_than_stored_returns_each_once_then_empty_entries():
    buf = fill(rb.init(EXAMPLE, 10), [0, 1, 2], [6, 6, 6])
    out = jax.tree.map(np.asarray, sampler("episodes", 7)(buf, jax.random.key(3)))
    assert out.sampled.sum() == 3
    assert sorted(out.data["id"][out.sampled, 0].tolist()) == [0, 1, 2]
    assert not out.valid[~out.sampled].any() and (out.data["x"][~out.sampled] == 0).all()
    with pytest.raises(ValueError, match="batch_size"):
        rb.sample_episodes(buf, jax.random.key(0), 11)


# ------------------------------------------------------------------------------ trace windows
def brute_force_windows(episodes: dict, lengths: list[int], width: int) -> dict:
    """(id, j) -> (x window, valid window): zero-pad W−1 steps on both sides and slice."""
    out = {}
    for e, length in enumerate(lengths):
        ep_id = int(episodes["id"][e, 0])
        pad = np.zeros((width - 1, 2), np.float32)
        x = np.concatenate([pad, episodes["x"][e, :length], pad])
        v = np.concatenate([np.zeros(width - 1), np.ones(length), np.zeros(width - 1)]).astype(bool)
        for j in range(length + width - 1):
            out[(ep_id, j)] = (x[j : j + width], v[j : j + width])
    return out


def windows_seen(batch: rb.Batch, width: int) -> dict:
    """(id, j) -> (x window, valid window, first, step) for every sampled entry."""
    b = jax.tree.map(np.asarray, batch)
    seen = {}
    for k in np.flatnonzero(b.sampled):
        real = np.flatnonzero(b.valid[k])
        ep_id = int(b.data["id"][k, real[0]])
        j = int(b.step[k, 0]) + width - 1
        assert (ep_id, j) not in seen, "a window was drawn twice"
        seen[(ep_id, j)] = (b.data["x"][k], b.valid[k], b.first[k], b.step[k])
    return seen


def test_windows_per_episode_and_contents_match_brute_force_slices():
    width, lengths = 3, [4, 1, 6, 2]
    episodes, valid = make_episodes([0, 1, 2, 3], lengths)
    buf = add(rb.init(EXAMPLE, 100, trace_len=width), episodes, valid)
    want = brute_force_windows(episodes, lengths, width)
    assert int(rb.num_windows(buf)) == sum(n + width - 1 for n in lengths) == len(want) == 21
    batch = sampler("windows", 21)(buf, jax.random.key(0))
    seen = windows_seen(batch, width)
    assert set(seen) == set(want)
    for key, (x, v, first, step) in seen.items():
        np.testing.assert_array_equal(x, want[key][0], err_msg=str(key))
        np.testing.assert_array_equal(v, want[key][1], err_msg=str(key))
        # u = 1 at the first real step of the window
        np.testing.assert_array_equal(first, np.arange(width) == np.argmax(v))
        np.testing.assert_array_equal(step, key[1] - width + 1 + np.arange(width))
    b = jax.tree.map(np.asarray, batch)
    assert not b.data["flag"][~b.valid].any() and not b.data["mac_done"][~b.valid].any()
    assert b.data["x"].dtype == np.float32 and b.data["flag"].dtype == np.bool_
    assert b.step.dtype == np.int32 and b.slot.dtype == np.int32


def test_window_capacity_evicts_the_oldest_windows_first():
    width, cap = 3, 10  # episodes of length 4 own 6 windows each
    buf = rb.init(EXAMPLE, cap, trace_len=width)
    assert buf.slots == cap // width + 1
    draw = sampler("windows", cap)

    def live(b: rb.ReplayBuffer) -> set:
        return set(windows_seen(draw(b, jax.random.key(5)), width))

    buf = fill(buf, [0, 1], [4, 4])
    assert int(rb.num_windows(buf)) == 10
    assert live(buf) == {(0, j) for j in range(2, 6)} | {(1, j) for j in range(6)}
    buf = fill(buf, [2], [4])
    assert live(buf) == {(1, j) for j in range(2, 6)} | {(2, j) for j in range(6)}
    for ep in range(3, 9):  # the ring wraps several times; still the newest 10 windows
        buf = fill(buf, [ep], [1 + ep % 4])
    expected, total = set(), 0
    for ep in range(8, -1, -1):
        n = (1 + ep % 4 if ep >= 3 else 4) + width - 1
        for j in range(n - 1, -1, -1):
            if total < cap:
                expected.add((ep, j))
                total += 1
    assert live(buf) == expected


def test_small_episode_ring_evicts_whole_episodes():
    buf = rb.init(EXAMPLE, 100, trace_len=2, max_episodes=2)
    buf = fill(buf, [0, 1, 2], [3, 5, 3])
    assert int(rb.num_windows(buf)) == 6 + 4
    seen = windows_seen(sampler("windows", 12)(buf, jax.random.key(0)), 2)
    assert set(seen) == {(1, j) for j in range(6)} | {(2, j) for j in range(4)}


def test_window_sampling_is_uniform_over_live_windows():
    width = 3
    buf = fill(rb.init(EXAMPLE, 12, trace_len=width), [0, 1, 2], [4, 2, 5])  # 6+4+7 = 17 windows
    assert int(rb.num_windows(buf)) == 12
    draws = jax.tree.map(np.asarray, sampler("windows", 5, True)(buf, keys(3000, seed=7)))
    assert draws.sampled.all()
    number = {}
    counts = np.zeros(12)
    for k in range(draws.slot.shape[0]):
        row = [(int(draws.slot[k, i]), int(draws.step[k, i, 0])) for i in range(5)]
        assert len(set(row)) == 5
        for item in row:
            counts[number.setdefault(item, len(number))] += 1
    assert len(number) == 12  # every live window reachable, and nothing else
    assert chi_square(counts) < 35.0  # df = 11; p ≈ 2.5e-4


def test_jit_and_vmap_over_seeds_and_over_buffers():
    buf = fill(rb.init(EXAMPLE, 8), list(range(6)), [6, 5, 4, 3, 2, 1])
    ks = keys(6, seed=11)
    batched = sampler("episodes", 3, True)(buf, ks)
    for i in range(6):
        single = sampler("episodes", 3)(buf, ks[i])
        np.testing.assert_array_equal(np.asarray(batched.slot[i]), np.asarray(single.slot))
    # one buffer per seed: stacked buffers built and sampled under vmap
    episodes, valid = make_episodes(list(range(6)), [6, 5, 4, 3, 2, 1])
    stacked_eps = jax.tree.map(lambda a: np.stack([a, a[::-1]]), episodes)
    stacked_valid = np.stack([valid, valid[::-1]])

    def build_and_sample(eps, val, key):
        b = rb.add(rb.init(EXAMPLE, 20, trace_len=2), eps, val)
        return rb.sample_windows(b, key, 4), rb.num_windows(b)

    out, count = jax.jit(jax.vmap(build_and_sample))(stacked_eps, stacked_valid, keys(2))
    np.testing.assert_array_equal(np.asarray(count), [20, 20])  # 27 windows added, capacity 20
    single = jax.jit(build_and_sample)
    for s in range(2):
        eps_s = jax.tree.map(lambda a, s=s: a[s], stacked_eps)
        one, _ = single(eps_s, stacked_valid[s], keys(2)[s])
        np.testing.assert_array_equal(np.asarray(out.data["x"][s]), np.asarray(one.data["x"]))
        np.testing.assert_array_equal(np.asarray(out.valid[s]), np.asarray(one.valid))


def test_individual_and_joint_views_of_the_same_sampled_windows():
    width, lengths = 4, [6, 3]
    episodes, valid = make_episodes([0, 1], lengths, agents=3)
    derived = jax.jit(tr.derive_batch)(
        episodes["mac_done"], episodes["x"][..., 0], valid, np.zeros_like(valid), 0.9
    )
    stored = {"id": episodes["id"], "derived": derived}
    example = jax.tree.map(lambda a: a[0], stored)
    buf = add(rb.init(example, 50, trace_len=width), stored, valid)
    batch = sampler("windows", 15)(buf, jax.random.key(2))
    ind, jnt = tr.individual(batch.data["derived"]), tr.joint(batch.data["derived"])
    assert ind.loss.shape == (15, width, 3) and jnt.loss.shape == (15, width)
    # ℓJ = max_i ℓ_i on the same items
    np.testing.assert_array_equal(np.asarray(jnt.loss), np.asarray(ind.loss).any(-1))
    assert not np.asarray(ind.loss)[~np.asarray(batch.valid)].any()
    # stored R/g are the full-episode values, not recomputed inside the window
    b = jax.tree.map(np.asarray, batch)
    for k in range(15):
        for p in np.flatnonzero(b.valid[k]):
            e, t = int(b.data["id"][k, p]), int(b.step[k, p])
            want = np.asarray(derived.reward[e, t])
            np.testing.assert_array_equal(b.data["derived"].reward[k, p], want)


def test_bad_arguments_get_clear_errors():
    with pytest.raises(ValueError, match="capacity"):
        rb.init(EXAMPLE, 0)
    with pytest.raises(ValueError, match="trace_len"):
        rb.init(EXAMPLE, 10, trace_len=0)
    with pytest.raises(ValueError, match="leading time length"):
        rb.init({"a": np.zeros(3), "b": np.zeros(4)}, 10)
    with pytest.raises(ValueError, match="sample_windows|trace_len"):
        rb.sample_windows(rb.init(EXAMPLE, 4), jax.random.key(0), 2)
