"""Box Pushing against spec/box_pushing.md: the worked scenarios of §12 step by step, the §11
optimum for every listed size, the reference quirks and their flags, the horizon, jit/vmap
equivalence, an independent plain-Python model of the spec, and random-policy statistics."""

from __future__ import annotations

import functools
from typing import NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from macmarl.envs import UnknownEnvError, make, names
from macmarl.envs.box_pushing import SIZES, BoxPushing, layout
from macmarl.envs.eager import EagerEnv
from macmarl.envs.policies import ScheduledPolicy

GAMMA = 0.98
H = 100
# Macro-actions and primitive actions by name (spec §7.1, §6).
SB0, SB1, BB0, BB1, PUSH, LEFT, RIGHT, STAY = range(8)
FWD, P_LEFT, P_RIGHT, P_STAY = range(4)
HEADING = {"N": 0, "E": 1, "S": 2, "W": 3}
OBS_BIT = {"S": 0, "B": 1, "E": 2, "W": 3, "T": 4}


# ----------------------------------------------------------------------------- helpers
@functools.cache
def env_of(name: str, **kw) -> BoxPushing:
    return make(name, **kw)


@functools.cache
def eager_of(name: str, **kw) -> EagerEnv:
    """One EagerEnv (hence one compiled step) per configuration, shared by all tests."""
    return EagerEnv(env_of(name, **kw))


class Trace(NamedTuple):
    """Per-step outputs of an eager episode; index t-1 holds step t (spec numbering)."""

    reward: np.ndarray
    done: np.ndarray
    terminal: np.ndarray
    mac_done: np.ndarray
    cur_mac: np.ndarray
    obs: np.ndarray
    state: np.ndarray
    pos: np.ndarray
    ori: np.ndarray
    boxes: np.ndarray
    initial_state: np.ndarray
    initial_obs: np.ndarray

    def ret(self) -> float:
        return float(np.sum(self.reward.astype(np.float64) * GAMMA ** np.arange(len(self.reward))))


def play(eager: EagerEnv, schedules: Sequence[Sequence[int]], steps: int | None = None) -> Trace:
    """Run a ScheduledPolicy until the episode is done (or for ``steps`` steps)."""
    policy = ScheduledPolicy(schedules)
    ts = eager.reset()
    first_state, first_obs = ts.state, ts.obs
    rows = []
    while not ts.done and (steps is None or len(rows) < steps):
        ts = eager.step(policy.act(ts))
        inner = jax.tree.map(np.asarray, eager.state.inner)
        rows.append((ts, inner))
    cols = {
        f: np.stack([getattr(ts, f) for ts, _ in rows])
        for f in ("reward", "done", "terminal", "mac_done", "cur_mac", "obs", "state")
    }
    for f in ("pos", "ori", "boxes"):
        cols[f] = np.stack([getattr(inner, f) for _, inner in rows])
    return Trace(**cols, initial_state=first_state, initial_obs=first_obs)


def obs_of(text: str) -> np.ndarray:
    """'B/E' -> the two 5-bit observations (letters: S small, B big, E empty, W wall, T mate)."""
    out = np.zeros((2, 5), np.float32)
    for i, part in enumerate(text.split("/")):
        for letter in part:
            out[i, OBS_BIT[letter]] = 1.0
    return out


def poses_of(text: str) -> tuple[np.ndarray, np.ndarray]:
    """'2,1E 3,1W' -> cells [[2,1],[3,1]] and headings [1,3]."""
    cells, heads = [], []
    for part in text.split():
        x, rest = part.split(",")
        cells.append((int(x), int(rest[:-1])))
        heads.append(HEADING[rest[-1]])
    return np.array(cells), np.array(heads)


def check_step(
    tr: Trace,
    t: int,
    r: float | None = None,
    done: str | None = None,
    cur: str | None = None,
    poses: str | None = None,
    obs: str | None = None,
    terminal: bool | None = None,
) -> None:
    """Assert what the spec states about step ``t`` (1-based); None means 'not stated'."""
    k = t - 1
    where = f"step {t}"
    if r is not None:
        assert tr.reward[k] == pytest.approx(r, abs=1e-4), where
    if done is not None:
        assert tr.mac_done[k].astype(int).tolist() == [int(c) for c in done], where
    if cur is not None:
        assert tr.cur_mac[k].tolist() == [int(c) for c in cur], where
    if poses is not None:
        cells, heads = poses_of(poses)
        assert tr.pos[k].tolist() == cells.tolist(), where
        assert tr.ori[k].tolist() == heads.tolist(), where
    if obs is not None:
        np.testing.assert_array_equal(tr.obs[k], obs_of(obs), err_msg=where)
    if terminal is not None:
        assert bool(tr.terminal[k]) == terminal, where


def check_table(tr: Trace, rows: Sequence[tuple]) -> None:
    """rows: (t, r, done, cur, poses, obs) with None for what the spec does not state."""
    for t, r, done, cur, poses, obs in rows:
        check_step(tr, t, r=r, done=done, cur=cur, poses=poses, obs=obs)


def discounted(rewards: np.ndarray) -> np.ndarray:
    """Σ_t γ^t r_t over the last axis."""
    return np.sum(rewards.astype(np.float64) * GAMMA ** np.arange(rewards.shape[-1]), axis=-1)


E6 = "box-pushing-6x6"
W1_MOVES = [  # optimal t1-t4 of W1, shared by W1, W6, W9 and the lock scenario
    (1, -0.1, "00", "23", "1,1E 4,1W", "E/E"),
    (2, -0.1, "00", "23", "2,1E 3,1W", "E/E"),
    (3, -0.1, "00", "23", "2,1N 3,1N", "E/E"),
    (4, -0.1, "11", "23", "2,2N 3,2N", "B/B"),
]


# ----------------------------------------------------------------- construction, registry
def test_registry_names_and_kwargs():
    expected = {f"box-pushing-{n}x{n}" for n in (4, 6, *range(8, 31, 2))}
    assert expected <= set(names())
    env = make("box-pushing-14x14", primitive=True)
    assert env.primitive and env.n == 14 and env.num_actions == (4, 4)
    assert env.action_names[0] == ("Forward", "Turn-left", "Turn-right", "Stay")
    macro = make(E6)
    assert not macro.primitive and macro.num_actions == (8, 8) and macro.obs_sizes == (5, 5)
    assert macro.state_size == 18 and macro.horizon == 100 and macro.discount == GAMMA
    custom = make(E6, horizon=7, strict_joint_push=True, fix_primitive_lock=True)
    assert (custom.horizon, custom.strict_joint_push, custom.fix_primitive_lock) == (7, True, True)
    assert not make(E6).strict_joint_push and not make(E6).fix_primitive_lock


@pytest.mark.parametrize("n", [0, 2, 5, 7, 9, 31, 32, 40, 6.0])
def test_unsupported_sizes_are_rejected(n):
    with pytest.raises(ValueError, match="4, 6 or an even number from 8 to 30"):
        BoxPushing(n)


def test_unknown_size_name():
    with pytest.raises(UnknownEnvError):
        make("box-pushing-7x7")


def test_layouts_follow_spec_table():
    lay = layout(14)
    assert lay.robots.tolist() == [[1, 1], [12, 1]] and lay.headings.tolist() == [1, 3]
    assert lay.boxes.tolist() == [[1, 7], [12, 7], [6, 7]]
    assert lay.waypoints.tolist() == [[1, 6], [12, 6], [6, 6], [7, 6]]
    lay4 = layout(4)
    assert lay4.robots.tolist() == [[0, 0], [3, 0]]
    assert lay4.boxes.tolist() == [[0, 2], [3, 2], [1, 2]]
    assert lay4.waypoints.tolist() == [[0, 1], [3, 1], [1, 1], [2, 1]]


def test_initial_observation_state_and_avail():
    for primitive in (False, True):
        ts = eager_of(E6, primitive=primitive).reset()
        np.testing.assert_array_equal(ts.obs, obs_of("E/E"))
        expected = [1 / 12, 1 / 4, 0, 1, 0, 0, 11 / 12, 1 / 4, 0, 0, 0, 1,
                    1 / 12, 7 / 12, 11 / 12, 7 / 12, 1 / 2, 7 / 12]  # fmt: skip
        np.testing.assert_allclose(ts.state, expected, atol=1e-6)
        assert ts.avail.all() and ts.mac_done.all() and (ts.cur_mac == -1).all()


# --------------------------------------------------------------------- worked scenarios
def test_w1_optimal_6x6():
    tr = play(eager_of(E6), [[BB0, PUSH], [BB1, PUSH]])
    assert len(tr.reward) == 6
    check_table(tr, W1_MOVES + [
        (5, -0.1, "00", "44", "2,3N 3,3N", "B/B"),
        (6, 299.9, "11", "44", "2,4N 3,4N", "B/B"),
    ])  # fmt: skip
    assert tr.boxes[4, 2].tolist() == [2, 4] and tr.boxes[5, 2].tolist() == [2, 5]
    assert not tr.terminal[:5].any() and tr.terminal[5] and tr.done[5]
    final = [5 / 12, 3 / 4, 1, 0, 0, 0, 7 / 12, 3 / 4, 1, 0, 0, 0,
             1 / 12, 7 / 12, 11 / 12, 7 / 12, 1 / 2, 11 / 12]  # fmt: skip
    np.testing.assert_allclose(tr.state[5], final, atol=1e-6)
    assert tr.ret() == pytest.approx(270.6055, abs=1e-4)


def test_w2_big_box_pushed_alone():
    tr = play(eager_of(E6), [[BB0, PUSH], [STAY]], steps=5)
    for t in (1, 2, 3):
        check_step(tr, t, r=-0.1, done="01")
        assert tr.obs[t - 1, 1].tolist() == obs_of("E/E")[1].tolist()
    check_step(tr, 4, r=-0.1, done="11", poses="2,2N 5,1W", obs="B/E")
    check_step(tr, 5, r=-10.1, done="11", cur="47", poses="2,2N 5,1W", obs="B/E", terminal=False)
    assert tr.boxes[4, 2].tolist() == [2, 3]
    assert tr.ret() == pytest.approx(-9.7041, abs=1e-4)


def test_w3_small_boxes_both_and_one():
    tr = play(eager_of(E6), [[SB0, PUSH], [SB1, PUSH]])
    check_table(tr, [
        (1, -0.1, "00", "01", "0,1N 5,1N", "E/E"),
        (2, -0.1, "11", "01", "0,2N 5,2N", "S/S"),
        (3, -0.1, "00", "44", "0,3N 5,3N", "S/S"),
        (4, 39.9, "11", "44", "0,4N 5,4N", "S/S"),
    ])  # fmt: skip
    assert tr.boxes[2, :2].tolist() == [[0, 4], [5, 4]]
    assert tr.boxes[3, :2].tolist() == [[0, 5], [5, 5]] and tr.terminal[3]
    assert tr.ret() == pytest.approx(37.2595, abs=1e-4)

    one = play(eager_of(E6), [[SB0, PUSH], [STAY]])
    assert len(one.reward) == 4 and one.terminal[3]
    check_step(one, 4, r=19.9, done="11", poses="0,4N 5,1W", obs="S/E")
    assert one.boxes[3, :2].tolist() == [[0, 5], [5, 3]]
    assert one.ret() == pytest.approx(18.4357, abs=1e-4)


def test_w4_push_to_walls_and_pass_through():
    tr = play(eager_of(E6), [[PUSH, PUSH], [PUSH, PUSH]], steps=6)
    check_table(tr, [
        (1, -0.1, "00", "44", "1,1E 4,1W", "E/E"),
        (2, -0.1, "00", "44", "2,1E 3,1W", "E/E"),
        (3, -0.1, "00", "44", "3,1E 2,1W", "E/E"),
        (4, -0.1, "00", "44", "4,1E 1,1W", "E/E"),
        (5, -0.1, "11", "44", "5,1E 0,1W", "W/W"),
        (6, -20.1, "11", "44", "5,1E 0,1W", "W/W"),
    ])  # fmt: skip
    assert not tr.done.any()
    assert tr.ret() == pytest.approx(-18.6492, abs=1e-4)


def test_w5_teammate_and_overlap():
    tr = play(eager_of(E6), [[PUSH], [STAY]], steps=5)
    for t, r1_obs, x in ((1, "E", 1), (2, "E", 2), (3, "E", 3), (4, "T", 4)):
        check_step(tr, t, r=-0.1, done="01", cur="47", poses=f"{x},1E 5,1W", obs=f"E/{r1_obs}")
    check_step(tr, 5, r=-0.1, done="11", poses="5,1E 5,1W", obs="W/E")
    assert tr.ret() == pytest.approx(-0.4804, abs=1e-4)


def test_w6_asynchronous_joint_push():
    tr = play(eager_of(E6), [[BB0, PUSH, PUSH], [BB1, STAY, PUSH]])
    assert len(tr.reward) == 7
    check_table(tr, W1_MOVES + [
        (5, -10.1, "11", "47", "2,2N 3,2N", "B/B"),
        (6, -0.1, "00", "44", "2,3N 3,3N", "B/B"),
        (7, 299.9, "11", "44", "2,4N 3,4N", "B/B"),
    ])  # fmt: skip
    assert tr.boxes[5, 2].tolist() == [2, 4] and tr.terminal[6]
    assert tr.ret() == pytest.approx(255.8697, abs=1e-4)


def test_w7_turning_rules():
    tr = play(eager_of(E6), [[RIGHT, SB0, RIGHT, SB0], [STAY]], steps=6)
    check_table(tr, [
        (1, -0.1, "11", "67", "0,1S 5,1W", "E/E"),
        (2, -0.1, "01", "07", "0,1W 5,1W", "E/E"),
        (3, -0.1, "01", "07", "0,1N 5,1W", "E/E"),
        (4, -0.1, "11", "07", "0,2N 5,1W", "S/E"),
        (5, -0.1, "11", "67", "0,2E 5,1W", "E/E"),
        (6, -0.1, "11", "07", "0,2N 5,1W", "S/E"),
    ])  # fmt: skip

    side = play(eager_of(E6), [[SB0, RIGHT, BB0], [STAY]], steps=6)
    check_table(side, [
        (1, -0.1, "01", "07", "0,1N 5,1W", "E/E"),
        (2, -0.1, "11", "07", "0,2N 5,1W", "S/E"),
        (3, -0.1, "11", "67", "0,2E 5,1W", "E/E"),
        (4, -0.1, "01", "27", "1,2E 5,1W", "E/E"),
        (5, -0.1, "01", "27", "2,2E 5,1W", "E/E"),
        (6, -0.1, "11", "27", "2,2N 5,1W", "B/E"),
    ])  # fmt: skip


def test_w8a_shared_spot_no_joint_push():
    tr = play(eager_of(E6), [[BB0, STAY, PUSH], [BB0, PUSH]], steps=6)
    check_table(tr, [
        (1, -0.1, "00", "22", "1,1E 4,1W", "E/E"),
        (2, -0.1, "00", "22", "2,1E 3,1W", "E/E"),
        (3, -0.1, "00", "22", "2,1N 2,1W", "E/E"),
        (4, -0.1, "10", "22", "2,2N 2,1N", "B/E"),
        (5, -0.1, "11", "72", "2,2N 2,2N", "B/B"),
        (6, -20.1, "11", "44", "2,2N 2,2N", "B/B"),
    ])  # fmt: skip
    assert tr.boxes[5, 2].tolist() == [2, 3] and not tr.done.any()


def test_w8b_sequential_push_through_vacated_cell():
    tr = play(eager_of(E6), [[SB0] + [STAY] * 5 + [PUSH], [SB0, PUSH]])
    assert len(tr.reward) == 9
    check_step(tr, 7, r=-0.1, done="11", cur="70", poses="0,2N 0,2N", obs="S/S")
    check_step(tr, 8, r=-0.1, done="00", cur="44", poses="0,3N 0,3N", obs="S/S")
    assert tr.boxes[7, 0].tolist() == [0, 4]
    check_step(tr, 9, r=19.9, done="10", cur="44", poses="0,4N 0,4N", obs="S/S", terminal=True)
    assert tr.boxes[8, 0].tolist() == [0, 5] and tr.done[8]
    assert tr.ret() == pytest.approx(16.1840, abs=1e-4)


W9_SCHEDULES = [[BB0, LEFT, PUSH, RIGHT, PUSH], [BB1, STAY, STAY, STAY, STAY, PUSH]]
W9_PREFIX = W1_MOVES + [
    (5, -0.1, "11", "57", "2,2W 3,2N", "E/B"),
    (6, -0.1, "01", "47", "1,2W 3,2N", "E/B"),
    (7, -0.1, "11", "47", "0,2W 3,2N", "W/B"),
    (8, -0.1, "11", "67", "0,2N 3,2N", "S/B"),
]


def test_w9_stale_waypoint_memory():
    tr = play(eager_of(E6), W9_SCHEDULES)
    assert len(tr.reward) == 10
    check_table(tr, W9_PREFIX + [
        (9, -0.1, "00", "44", "0,3N 3,3N", "S/B"),
        (10, 299.9, "11", "44", "0,4N 3,4N", "E/B"),
    ])  # fmt: skip
    assert tr.boxes[8].tolist() == [[0, 3], [5, 3], [2, 4]]
    assert tr.boxes[9].tolist() == [[0, 3], [5, 3], [2, 5]] and tr.terminal[9]
    assert tr.ret() == pytest.approx(249.2097, abs=1e-4)


def test_w9_strict_joint_push_requires_the_spots():
    tr = play(eager_of(E6, strict_joint_push=True), W9_SCHEDULES)
    check_table(tr, W9_PREFIX + [
        # R0 pushes SB0 alone from (0,2); R1 bumps the big box alone.
        (9, -10.1, "01", "44", "0,3N 3,2N", "S/B"),
        # R0 delivers SB0 (+20); R1, free again, repeats Push and bumps again.
        (10, 9.9, "11", "44", "0,4N 3,2N", "S/B"),
    ])  # fmt: skip
    assert tr.boxes[8].tolist() == [[0, 4], [5, 3], [2, 3]]
    assert tr.boxes[9].tolist() == [[0, 5], [5, 3], [2, 3]] and tr.terminal[9]
    # ... while the honest joint push of W1 still works under the strict rule.
    w1 = play(eager_of(E6, strict_joint_push=True), [[BB0, PUSH], [BB1, PUSH]])
    assert w1.ret() == pytest.approx(270.6055, abs=1e-4)


W10_R0 = (
    "1,1S 1,0S 1,0W 0,0W 0,0N 0,1N 0,2N 0,3N 0,4N 0,5N 0,6N 0,7N "
    "0,7E 1,7E 2,7E 3,7E 3,7S 3,6S 3,5S 3,5E 4,5E 4,5S 4,5W 3,5W 2,5W 2,5S 2,4S 2,3S 2,3E 3,3E 3,3N"
).split()


def test_w10_move_detour_8x8():
    tr = play(eager_of("box-pushing-8x8"), [[RIGHT, PUSH, RIGHT, PUSH, RIGHT, PUSH, BB0], [STAY]],
              steps=31)  # fmt: skip
    np.testing.assert_allclose(tr.reward, -0.1, atol=1e-6)
    for t, pose in enumerate(W10_R0, start=1):
        check_step(tr, t, poses=f"{pose} 6,1W")
    r0_done = [1] * 5 + [0] * 6 + [1] + [0] * 18 + [1]
    assert tr.mac_done[:, 0].astype(int).tolist() == r0_done and tr.mac_done[:, 1].all()
    assert tr.cur_mac[:, 0].tolist() == [6, 4, 6, 4, 6] + [4] * 7 + [2] * 19
    check_step(tr, 2, obs="W/E")
    check_step(tr, 12, obs="W/E")
    check_step(tr, 31, obs="B/E")
    assert (tr.boxes == layout(8).boxes).all()


# ------------------------------------------------------------------------ primitive env
def test_primitive_wall_bumps():
    prim = eager_of(E6, primitive=True)
    r0 = play(prim, [[P_RIGHT, P_RIGHT, FWD], [P_STAY]], steps=3)
    assert r0.pos[2, 0].tolist() == [0, 1] and r0.ori[2, 0] == HEADING["W"]
    assert r0.reward.tolist() == pytest.approx([-0.1, -0.1, -10.1], abs=1e-5)
    assert r0.mac_done.all() and r0.cur_mac[2].tolist() == [FWD, P_STAY]
    r1 = play(prim, [[P_STAY], [P_LEFT, FWD]], steps=2)
    check_step(r1, 2, r=-0.1, poses="0,1E 5,0S", obs="E/W")
    # Both together: R1's forward repeats at t3 and bumps the wall too.
    both = play(prim, [[P_RIGHT, P_RIGHT, FWD], [P_LEFT, FWD]], steps=3)
    check_step(both, 3, r=-20.1, poses="0,1W 5,0S", obs="W/W")


PRIM_PLAN = [[FWD, FWD, P_LEFT, FWD, FWD], [FWD, FWD, P_RIGHT, FWD, FWD]]  # optimal t1-t5
PRIM_MOVES = [
    (1, -0.1, "11", "00", "1,1E 4,1W", "E/E"),
    (2, -0.1, "11", "00", "2,1E 3,1W", "T/T"),  # face to face: the primitive obs is fresh
    (3, -0.1, "11", "12", "2,1N 3,1N", "E/E"),
    (4, -0.1, "11", "00", "2,2N 3,2N", "B/B"),
    (5, -0.1, "11", "00", "2,3N 3,3N", "B/B"),
]


def test_primitive_lock_reference_bug():
    rng = np.random.default_rng(3)
    tail = rng.integers(0, 4, size=(2, 120)).tolist()
    # t6: R0 forward, R1 stay (no joint push); from t7 on random actions
    schedules = [PRIM_PLAN[0] + [FWD] + tail[0], PRIM_PLAN[1] + [P_STAY] + tail[1]]
    tr = play(eager_of(E6, primitive=True), schedules)
    check_table(tr, PRIM_MOVES)
    assert tr.boxes[4, 2].tolist() == [2, 4]
    check_step(tr, 6, r=-0.1, poses="2,4N 3,4N", obs="E/E")
    assert tr.boxes[5:, 2].tolist() == [[2, 4]] * (H - 5)
    for t in range(7, H + 1):  # both walk north off the grid whatever they choose
        check_step(tr, t, r=-0.1, poses=f"2,{t - 2}N 3,{t - 2}N", obs="W/W", terminal=False)
    assert len(tr.reward) == H and tr.done[-1] and not tr.terminal.any()


def test_primitive_lock_fixed():
    tr = play(eager_of(E6, primitive=True, fix_primitive_lock=True),
              [PRIM_PLAN[0] + [FWD, FWD], PRIM_PLAN[1] + [P_STAY, FWD]])  # fmt: skip
    check_table(tr, PRIM_MOVES)
    # t6: released, R0 walks into the big box alone and bounces back; t7: joint push home.
    check_step(tr, 6, r=-10.1, poses="2,3N 3,3N", obs="B/B", terminal=False)
    check_step(tr, 7, r=299.9, poses="2,4N 3,4N", obs="B/B", terminal=True)
    assert tr.boxes[5, 2].tolist() == [2, 4] and tr.boxes[6, 2].tolist() == [2, 5]


# ------------------------------------------------------------------------------ optimum
R_STAR = {4: 281.9694, 6: 270.6055, 8: 259.6915, 10: 244.1255, 12: 229.4749, 14: 215.6859,
          20: 178.9964, 30: 130.8941}  # fmt: skip
T_STAR = {4: 4, 6: 6, 8: 8, 10: 11, 12: 14, 14: 17, 20: 26, 30: 41}


@pytest.mark.parametrize("primitive", [False, True], ids=["macro", "primitive"])
@pytest.mark.parametrize("n", sorted(R_STAR))
def test_optimal_policy_reaches_r_star(n, primitive):
    name = f"box-pushing-{n}x{n}"
    env = env_of(name, primitive=primitive)
    assert env.optimal_return == pytest.approx(R_STAR[n], abs=1e-4)
    policy = env.optimal_policy()
    tr = play(eager_of(name, primitive=primitive), policy.schedules)
    assert len(tr.reward) == T_STAR[n] and tr.terminal[-1] and not tr.terminal[:-1].any()
    assert tr.boxes[-1, 2, 1] == n - 1
    assert tr.ret() == pytest.approx(R_STAR[n], abs=1e-4)
    if n == 14 and not primitive:  # spec §11 trace
        check_step(tr, 11, done="11", poses="6,6N 7,6N", obs="B/B")
        assert not tr.mac_done[11:16].any() and (tr.cur_mac[11:] == PUSH).all()
        assert tr.reward[16] == pytest.approx(299.9, abs=1e-4)


# ----------------------------------------------------------------------------- horizon
def test_horizon_truncates_and_done_freezes():
    eager = eager_of(E6)
    tr = play(eager, [[STAY], [STAY]])
    assert len(tr.reward) == H and tr.done[-1] and not tr.done[:-1].any()
    assert not tr.terminal.any()
    last_state, last_ts = eager.state, eager.timestep
    for _ in range(3):
        ts = eager.step(np.array([PUSH, PUSH]))
        assert ts.reward == 0 and ts.done and not ts.terminal
        np.testing.assert_array_equal(ts.obs, last_ts.obs)
        np.testing.assert_array_equal(ts.state, last_ts.state)
    frozen = (eager.state.inner, eager.state.time)
    for a, b in zip(jax.tree.leaves(frozen), jax.tree.leaves((last_state.inner, last_state.time))):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


# ------------------------------------------------------- an independent model of the spec
class SpecModel:
    """Plain-Python, one-robot-at-a-time model of spec §6-§9, used as an oracle."""

    DIRS = ((0, 1), (1, 0), (0, -1), (-1, 0))

    def __init__(self, n: int, primitive: bool, fix_lock: bool = False):
        lay = layout(n)
        self.n, self.primitive, self.fix_lock = n, primitive, fix_lock
        self.wps = [tuple(int(v) for v in w) for w in lay.waypoints]
        self.pos = [[int(v) for v in p] for p in lay.robots]
        self.ori = [int(o) for o in lay.headings]
        self.boxes = [[int(v) for v in b] for b in lay.boxes]
        self.last_wp: list[int | None] = [None, None]
        self.busy = [False, False]
        self.cur = [-1, -1]
        self.flag = False
        self.obs = [self.view(0), self.view(1)] if primitive else [[0, 0, 1, 0, 0]] * 2

    def inside(self, x: int, y: int) -> bool:
        return 0 <= x < self.n and 0 <= y < self.n

    def covered(self, j: int, x: int, y: int) -> bool:
        bx, by = self.boxes[j]
        return by == y and (bx == x or (j == 2 and bx + 1 == x))

    def view(self, i: int) -> list[int]:
        dx, dy = self.DIRS[self.ori[i]]
        fx, fy = self.pos[i][0] + dx, self.pos[i][1] + dy
        small = self.covered(0, fx, fy) or self.covered(1, fx, fy)
        wall, mate = not self.inside(fx, fy), [fx, fy] == self.pos[1 - i]
        bits = [small, self.covered(2, fx, fy), False, wall, mate]
        bits[2] = not any(bits)
        return [int(b) for b in bits]

    def contacts(self, i: int) -> tuple[bool, bool, int]:
        """Boxes SB0, SB1, BB against robot i's cell: (pushed, delivered, bumps)."""
        dx, dy = self.DIRS[self.ori[i]]
        pushed = delivered = False
        bumps = 0
        for j in range(3):
            if self.covered(j, *self.pos[i]):
                if j < 2 and self.ori[i] == 0:
                    self.boxes[j][1] += 1
                    pushed = True
                    delivered = delivered or self.boxes[j][1] == self.n - 1
                else:
                    self.pos[i] = [self.pos[i][0] - dx, self.pos[i][1] - dy]
                    bumps += 1
        return pushed, delivered, bumps

    def push(self, i: int) -> tuple[bool, int]:
        dx, dy = self.DIRS[self.ori[i]]
        x, y = self.pos[i]
        if not self.inside(x + dx, y + dy):
            return True, 1
        self.pos[i] = [x + dx, y + dy]
        pushed, delivered, bumps = self.contacts(i)
        x, y = self.pos[i]
        at_wall = not self.inside(x + dx, y + dy)
        return delivered or bumps > 0 or (not pushed and at_wall), bumps

    def move(self, i: int, k: int) -> bool:
        gx, gy = self.wps[k]
        x, y = self.pos[i]
        o = self.ori[i]
        if (x, y) == (gx, gy):
            self.ori[i], self.last_wp[i] = 0, k
            return True
        sb0, sb1, bb = self.boxes
        scores = []
        for d, (dx, dy) in enumerate(self.DIRS):
            nx, ny = x + dx, y + dy
            h = abs(nx - gx) + abs(ny - gy)
            if ny == sb0[1] and nx in (sb0[0], sb1[0], bb[0], bb[0] + 1):
                h = float("inf")
            scores.append(h + (0.0, 0.1, 0.2, 0.1)[(d - o) % 4])
        best = scores.index(min(scores))
        turn = (best - o) % 4
        if turn == 0:
            self.pos[i] = [x + self.DIRS[best][0], y + self.DIRS[best][1]]
        elif turn == 2:
            self.ori[i] = (o + 1) % 4
        else:
            self.ori[i] = best
        if tuple(self.pos[i]) == (gx, gy) and self.ori[i] == 0:
            self.last_wp[i] = k
            return True
        return False

    def macro_tick(self, i: int, m: int) -> tuple[bool, int]:
        if m < 4:
            return self.move(i, m), 0
        if m == 4:
            return self.push(i)
        self.ori[i] = (self.ori[i] + {5: 3, 6: 1, 7: 0}[m]) % 4
        return True, 0

    def forward(self, i: int) -> int:
        dx, dy = self.DIRS[self.ori[i]]
        x, y = self.pos[i]
        penalty = 0
        if self.inside(x + dx, y + dy):
            self.pos[i] = [x + dx, y + dy]
        else:
            penalty = 1
        return penalty + self.contacts(i)[2]

    def step(self, actions: Sequence[int]) -> dict:
        a = [int(v) for v in actions]
        penalties = 0
        if self.primitive:
            bx, by = self.boxes[2]
            spots = sorted(map(tuple, self.pos)) == [(bx, by - 1), (bx + 1, by - 1)]
            together = a == [0, 0] and self.ori == [0, 0] and spots
            self.flag = together or (self.flag and not self.fix_lock)
            for i in range(2):
                if self.flag:
                    self.pos[i][1] += 1
                elif a[i] == 0:
                    penalties += self.forward(i)
                elif a[i] in (1, 2):
                    self.ori[i] = (self.ori[i] + (3 if a[i] == 1 else 1)) % 4
            if together:
                self.boxes[2][1] += 1
            done, self.cur = [True, True], a
        else:
            free = [not b for b in self.busy]
            spots = sorted(-1 if w is None else w for w in self.last_wp) == [2, 3]
            if all(free) and a == [4, 4] and self.ori == [0, 0] and spots:
                self.flag = True
            done = [False, False]
            for i in range(2):
                if self.flag:
                    self.cur[i] = 4
                    self.pos[i][1] += 1
                    continue
                m = self.cur[i] if self.busy[i] else a[i]
                self.cur[i] = m
                done[i], p = self.macro_tick(i, m)
                penalties += p
            if self.flag:
                self.boxes[2][1] += 1
                if self.boxes[2][1] == self.n - 1:
                    done = [True, True]
            self.busy = [not d for d in done]
        goal = [b[1] == self.n - 1 for b in self.boxes]
        reward = -0.1 - 10 * penalties + 20 * (goal[0] + goal[1]) + 300 * goal[2]
        self.obs = [self.view(i) if done[i] else self.obs[i] for i in range(2)]
        return dict(obs=np.array(self.obs, np.float32), reward=reward, terminal=any(goal),
                    mac_done=np.array(done), cur_mac=np.array(self.cur),
                    state=self.state())  # fmt: skip

    def state(self) -> np.ndarray:
        n, out = self.n, []
        for i in range(2):
            out += [(self.pos[i][0] + 0.5) / n, (self.pos[i][1] + 0.5) / n]
            out += [float(self.ori[i] == k) for k in range(4)]
        for x, y in self.boxes[:2]:
            out += [(x + 0.5) / n, (y + 0.5) / n]
        return np.array(out + [(self.boxes[2][0] + 1) / n, (self.boxes[2][1] + 0.5) / n])


# ------------------------------------------------------------ jit + vmap vs eager vs model
BATCH = 1024
FIELDS = ("obs", "reward", "done", "terminal", "mac_done", "cur_mac", "state")


@functools.cache
def batched(name: str, **kw):
    """One compiled ``jax.jit(jax.vmap(env.step))`` (and reset) per configuration."""
    env = env_of(name, **kw)
    return jax.jit(jax.vmap(env.reset)), jax.jit(jax.vmap(env.step))


def run_batch(name: str, actions: np.ndarray, **kw) -> dict[str, np.ndarray]:
    """Step BATCH envs through ``actions [T, BATCH, 2]`` with the one vmapped step;
    returns the timestep fields stacked as [T, BATCH, ...]."""
    reset, step = batched(name, **kw)
    keys = jax.random.split(jax.random.PRNGKey(0), BATCH)
    state, _ = reset(keys)
    out = []
    for a in actions:
        state, ts = step(keys, state, jnp.asarray(a))
        out.append(ts)
    return {f: np.stack([np.asarray(getattr(ts, f)) for ts in out]) for f in FIELDS}


def random_actions(seed: int, primitive: bool, steps: int = H, batch: int = BATCH) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 4 if primitive else 8, size=(steps, batch, 2))


@functools.cache
def random_batch(name: str, seed: int, **kw) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    actions = random_actions(seed, kw.get("primitive", False)).astype(np.int32)
    return actions, run_batch(name, actions, **kw)


CONFIGS = [
    ("box-pushing-6x6", {}),
    ("box-pushing-6x6", {"primitive": True}),
    ("box-pushing-4x4", {}),
    ("box-pushing-10x10", {}),
]


@pytest.mark.parametrize("name,kw", CONFIGS[:2], ids=["macro6", "prim6"])
def test_vmapped_step_equals_eager_loop(name, kw):
    actions, batch = random_batch(name, 0, **kw)
    eager = eager_of(name, **kw)
    for b in range(12):
        eager.reset()
        for t in range(H):
            ts = eager.step(actions[t, b])
            for f in FIELDS:
                np.testing.assert_array_equal(getattr(ts, f), batch[f][t, b], err_msg=f"{f} t={t}")
            if ts.done:
                break


@pytest.mark.parametrize("name,kw", CONFIGS, ids=["macro6", "prim6", "macro4", "macro10"])
def test_vmapped_step_matches_spec_model(name, kw):
    actions, batch = random_batch(name, 0, **kw)
    n = env_of(name, **kw).n
    for b in range(256):
        model = SpecModel(n, kw.get("primitive", False))
        steps = []
        for t in range(H):
            steps.append(model.step(actions[t, b]))
            if steps[-1]["terminal"]:
                break
        end = len(steps)
        assert batch["done"][end - 1, b] and not batch["done"][: end - 1, b].any()
        for f in ("obs", "reward", "terminal", "mac_done", "cur_mac", "state"):
            want = np.array([s[f] for s in steps])
            np.testing.assert_allclose(batch[f][:end, b], want, atol=1e-4, err_msg=f"env {b} {f}")


# ---------------------------------------------------------------------- property tests
def check_invariants(n: int, primitive: bool, tr: dict[str, np.ndarray]) -> None:
    """Invariants of one episode; ``tr`` holds [H, ...] arrays incl. 'boxes'."""
    done = tr["done"]
    end = int(np.argmax(done)) + 1
    assert done[H - 1], "the episode must end at the horizon at the latest"
    assert not done[: end - 1].any() and done[end - 1:].all()
    boxes = tr["boxes"][:end]
    assert ((boxes >= 0) & (boxes[..., :1] <= n - 1 - (np.arange(3) == 2)[:, None])).all()
    assert (boxes[..., 1] <= n - 1).all()
    start = layout(n).boxes
    assert (boxes[:, :2, 0] == start[:2, 0]).all(), "small boxes stay in their column"
    climb = np.diff(np.concatenate([start[None, :, 1], boxes[..., 1]]), axis=0)
    assert (climb[:, :2] >= 0).all(), "small boxes only move north"
    assert np.isin(climb[:, 2], (0, 1)).all(), "the big box moves north, one row a step"
    for t in range(end):
        goal = {0.0} if not tr["terminal"][t] else {20.0, 40.0, 300.0}
        k = [(tr["reward"][t] + 0.1 - g) / -10.0 for g in goal]
        assert any(abs(v - round(v)) < 1e-3 and round(v) >= 0 for v in k), (t, tr["reward"][t])
        if t > 0 and not primitive:
            for i in range(2):
                if not tr["mac_done"][t, i]:
                    np.testing.assert_array_equal(tr["obs"][t, i], tr["obs"][t - 1, i])
    if primitive:
        assert tr["mac_done"][:end].all()
    assert (tr["reward"][end:] == 0).all()


def play_actions(eager: EagerEnv, seq: list[tuple[int, int]]) -> dict[str, np.ndarray]:
    """Step a drawn action sequence (repeated to H steps) until done; pad like a rollout."""
    eager.reset()
    rows = []
    for t in range(H):
        ts = eager.step(np.array(seq[t % len(seq)]))
        rows.append((ts, np.asarray(eager.state.inner.boxes)))
        if ts.done:
            break
    tr = {f: np.stack([getattr(ts, f) for ts, _ in rows]) for f in FIELDS}
    tr["boxes"] = np.stack([b for _, b in rows])
    pad = H - len(rows)
    tr = {f: np.concatenate([v, np.repeat(v[-1:], pad, axis=0)]) for f, v in tr.items()}
    tr["reward"][len(rows):] = 0.0
    return tr


actions_2 = st.lists(st.tuples(st.integers(0, 7), st.integers(0, 7)), min_size=1, max_size=H)
prim_actions_2 = st.lists(st.tuples(st.integers(0, 3), st.integers(0, 3)), min_size=1, max_size=H)


@settings(max_examples=40, deadline=None)
@given(actions_2)
def test_macro_invariants_hypothesis(seq):
    check_invariants(6, False, play_actions(eager_of(E6), seq))


@settings(max_examples=25, deadline=None)
@given(prim_actions_2)
def test_primitive_invariants_hypothesis(seq):
    check_invariants(6, True, play_actions(eager_of(E6, primitive=True), seq))


def test_invariants_over_random_batch():
    _, batch = random_batch(E6, 0)
    # box rows are not in the batch fields: recover them from the state vector (x̂, ŷ pairs)
    rows = np.round(batch["state"][..., 13::2] * 6 - 0.5).astype(int)
    cols = np.round(batch["state"][..., 12::2] * 6 - np.array([0.5, 0.5, 1.0])).astype(int)
    for b in range(BATCH):
        tr = {f: batch[f][:, b] for f in FIELDS}
        tr["boxes"] = np.stack([cols[:, b], rows[:, b]], axis=-1)
        check_invariants(6, False, tr)


# --------------------------------------------------------------- random-policy statistics
def test_uniform_random_statistics_6x6():
    """Spec §12 table (reference, 20k episodes): mean R 1.95 (s.e. 0.14), length 32.9,
    big .0046, one small .9491, two small .0056, timeout .0406."""
    rets, lengths, outcomes = [], [], []
    for seed in (1, 2):  # 2048 episodes through the one compiled vmapped step
        _, batch = random_batch(E6, seed)
        done = batch["done"]
        end = np.argmax(done, axis=0)
        rets.append(discounted(batch["reward"].T))
        lengths.append(end + 1)
        last = batch["state"][end, np.arange(BATCH)]
        home = np.round(last[:, 13::2] * 6 - 0.5).astype(int) == 5  # SB0, SB1, BB rows at goal
        outcomes.append(np.where(home[:, 2], 3, home[:, 0].astype(int) + home[:, 1]))
    rets, lengths, outcomes = map(np.concatenate, (rets, lengths, outcomes))
    se = np.hypot(rets.std() / np.sqrt(len(rets)), 0.14)
    assert abs(rets.mean() - 1.95) < 4 * se, rets.mean()
    assert abs(lengths.mean() - 32.9) < 2.5, lengths.mean()
    frac = np.bincount(outcomes, minlength=4) / len(outcomes)  # timeout, one, two, big
    assert abs(frac[1] - 0.9491) < 0.02 and abs(frac[0] - 0.0406) < 0.017, frac
    assert frac[2] < 0.015 and frac[3] < 0.015, frac


# ----------------------------------------------------------------------------- rendering
@pytest.mark.parametrize("n,primitive", [(6, False), (30, True)])
def test_render_draws_the_scene(n, primitive):
    name = f"box-pushing-{n}x{n}"
    eager = eager_of(name, primitive=primitive)
    eager.reset()
    img = env_of(name, primitive=primitive).render(eager.state)
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    assert 200 <= img.shape[0] <= 640 and img.shape[0] == img.shape[1]
    cell = (img.shape[0] - 1) // n
    assert cell == min(40, 600 // n)
    lay = layout(n)

    def patch(x: int, y: int) -> np.ndarray:
        top = (n - 1 - y) * cell
        return img[top + 2 : top + cell - 2, x * cell + 2 : (x + 1) * cell - 2].reshape(-1, 3)

    goal = patch(n // 2, n - 1)
    assert (goal[:, 0] > 200).all() and (goal[:, 2] < 160).all()  # yellow goal row
    colours = []
    for i in range(2):
        px = patch(*lay.robots[i])
        uniq, counts = np.unique(px, axis=0, return_counts=True)
        dominant = [tuple(c) for c in uniq[np.argsort(-counts)]]
        colours.append(next(c for c in dominant if c not in {(250, 250, 250), (255, 255, 255)}))
    assert colours[0] != colours[1]
    box = patch(*lay.boxes[2])
    assert (box[:, 0] > box[:, 2]).mean() > 0.8  # brown big box
