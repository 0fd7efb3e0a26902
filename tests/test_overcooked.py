"""Overcooked maps A and B against spec overcooked.md.

Worked scenarios of §13 replayed step by step, the navigation conformance table of §15 (and the
planner against a direct heapq transcription of §9.4), the best-known schedules of §14, invariants
under random play (hypothesis), and batched (jit of vmap) stepping against the one-env loop.
Each environment is compiled once per module (see :func:`sim`).
"""

from __future__ import annotations

import functools
import heapq
from dataclasses import dataclass, field
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from macmarl.collect import collect, run_episode
from macmarl.envs import make, random_actions
from macmarl.envs.overcooked.env import (
    ENTITY_CODE,
    ENTITY_START,
    OPTIMAL_PRIMITIVE,
    initial_grid,
    static_layout,
    transition,
)
from macmarl.envs.overcooked.navigation import navigate
from macmarl.envs.policies import ScheduledPolicy

GAMMA = 0.99
KEY = jax.random.PRNGKey(0)
TOMATO, LETTUCE, ONION, PLATE1, PLATE2 = range(5)
# Observation slices of §7 by entity name.
ENTITY_SLICES = {
    "tomato": slice(0, 3), "lettuce": slice(3, 6), "onion": slice(6, 9),
    "plate 1": slice(9, 11), "plate 2": slice(11, 13), "knife 1": slice(13, 15),
    "knife 2": slice(15, 17), "delivery": slice(17, 19),
    "agent 0": slice(19, 21), "agent 1": slice(21, 23), "agent 2": slice(23, 25),
}  # fmt: skip
TASK = [0, 0, 0, 0, 0, 0, 1]


# ------------------------------------------------------------------------------ harness
class Sim:
    """One environment with reset and step compiled once."""

    def __init__(self, name: str, primitive: bool):
        self.env = make(name, primitive=primitive)
        self.reset = jax.jit(self.env.reset)
        self.step = jax.jit(self.env.step)

    def action(self, name: str) -> int:
        return self.env.action_names[0].index(name)


def sim(name: str, primitive: bool = False) -> Sim:
    return _sim(name, bool(primitive))


@functools.cache
def _sim(name: str, primitive: bool) -> Sim:
    return Sim(name, primitive)


@functools.cache
def batched_step(name: str, primitive: bool) -> Any:
    return jax.jit(jax.vmap(sim(name, primitive).env.step))


def _np(tree: Any) -> Any:
    return jax.tree.map(np.asarray, tree)


@dataclass
class Trace:
    """Timesteps and domain states after each step (index t = step t of the spec)."""

    ts: list = field(default_factory=list)
    st: list = field(default_factory=list)
    reset_ts: Any = None

    def pos(self, t: int, i: int) -> tuple[int, int]:
        return tuple(int(v) for v in self.st[t].kitchen.agent_pos[i])

    def held(self, t: int, i: int) -> int:
        return int(self.st[t].kitchen.held[i])

    def done(self, t: int, i: int) -> bool:
        return bool(self.ts[t].mac_done[i])

    def z(self, t: int, i: int, entity: str) -> tuple[float, ...]:
        """Agent i's observation entries of ``entity`` with x and y scaled back by 7."""
        v = np.array(self.ts[t].obs[i, ENTITY_SLICES[entity]], np.float64)
        v[:2] *= 7
        return tuple(np.round(v, 4))

    def rewards(self) -> np.ndarray:
        return np.array([float(ts.reward) for ts in self.ts])

    def ret(self, last: int) -> float:
        r = self.rewards()[: last + 1]
        return float(np.sum(r * GAMMA ** np.arange(len(r))))


def assert_rewards(tr: Trace, special: dict[int, float]) -> None:
    """Every step costs -0.1 except the listed ones; nothing ends the episode."""
    want = [special.get(t, -0.1) for t in range(len(tr.ts))]
    np.testing.assert_allclose(tr.rewards(), want, atol=1e-5)
    assert not any(bool(t.done) or bool(t.terminal) for t in tr.ts)


def play(s: Sim, policy: Any, steps: int) -> Trace:
    state, ts = s.reset(KEY)
    trace = Trace(reset_ts=_np(ts))
    policy.reset()
    for _ in range(steps):
        state, ts = s.step(KEY, state, policy.act(_np(ts)))
        trace.ts.append(_np(ts))
        trace.st.append(_np(state.inner))
    return trace


def play_queues(name: str, queues: list[list[str]], steps: int) -> Trace:
    """The spec's notation: each agent runs its queue, then issues ``stay`` forever."""
    s = sim(name)
    schedules = [[s.action(m) for m in q] + [s.action("stay")] for q in queues]
    return play(s, ScheduledPolicy(schedules), steps)


# ------------------------------------------------------------------- static attributes
@pytest.mark.parametrize("name,count", [("overcooked-a", 14), ("overcooked-b", 15)])
def test_attributes(name: str, count: int) -> None:
    env = make(name)
    assert env.num_agents == 3 and env.obs_sizes == (32,) * 3 and env.state_size == 32
    assert env.num_actions == (count,) * 3 and env.horizon == 200 and env.discount == 0.99
    names = env.action_names[0]
    assert names[:10] == (
        "stay", "get tomato", "get lettuce", "get onion", "get plate 1", "get plate 2",
        "go to knife 1", "go to knife 2", "deliver", "chop",
    )  # fmt: skip
    assert names[-4:] == ("right", "down", "left", "up")
    assert ("go to counter" in names) == (name == "overcooked-b")
    prim = make(name, primitive=True)
    assert prim.num_actions == (5,) * 3 and prim.action_names[0][4] == "stay"
    assert env.optimal_return == pytest.approx(180.4713 if name[-1] == "a" else 160.5525)


def test_reset_observations_and_state() -> None:
    s = sim("overcooked-a")
    _, ts = s.reset(KEY)
    tr = Trace(ts=[_np(ts)])
    # Agent 0 at (1,2) sees the boards, the delivery, itself and agent 1; not the food or agent 2.
    assert tr.z(0, 0, "knife 1") == (1, 0) and tr.z(0, 0, "delivery") == (3, 0)
    assert tr.z(0, 0, "agent 0") == (1, 2) and tr.z(0, 0, "agent 1") == (1, 4)
    assert tr.z(0, 0, "tomato") == (0, 0, 0) and tr.z(0, 0, "agent 2") == (0, 0)
    assert tr.z(0, 1, "tomato") == (0, 5, 0) and tr.z(0, 2, "plate 1") == (0, 0)
    assert list(ts.obs[0, 25:]) == TASK
    truth = np.concatenate([[0, 5, 0, 1, 6, 0, 2, 6, 0], ENTITY_START[3:].reshape(-1)])
    expected = np.concatenate([truth / 7, TASK])
    np.testing.assert_allclose(ts.state, expected, atol=1e-6)
    assert bool(np.all(ts.mac_done)) and list(ts.cur_mac) == [-1, -1, -1]
    # The primitive env observes the memory, which equals the truth right after reset.
    _, pts = sim("overcooked-a", True).reset(KEY)
    np.testing.assert_allclose(pts.obs, np.broadcast_to(expected, (3, 32)), atol=1e-6)


def test_horizon_truncates_without_terminal() -> None:
    s = sim("overcooked-a", True)
    tr = play(s, ScheduledPolicy([[4]] * 3), 201)
    assert not any(bool(t.done) for t in tr.ts[:199])
    assert bool(tr.ts[199].done) and not bool(tr.ts[199].terminal)
    assert float(tr.ts[199].reward) == pytest.approx(-0.1) and float(tr.ts[200].reward) == 0.0


# ------------------------------------------------------------- §5 primitive transition
@functools.cache
def jit_transition() -> Any:
    return jax.jit(transition)


def kitchen(agents: list, held: tuple = (-1, -1, -1), moves: dict | None = None, **fields: Any):
    """Map A's reset kitchen with agents at ``agents`` holding ``held``, items moved to
    ``moves = {item: cell}`` (G follows, boards keep code 6), and raw field overrides."""
    kit = _np(sim("overcooked-a", True).reset(KEY)[0].inner.kitchen)
    grid = np.where(kit.grid == 2, 0, kit.grid)
    item_pos = np.array(kit.item_pos)

    def relocate(item: int, cell: tuple, code: int) -> None:
        grid[tuple(item_pos[item])] = 1
        item_pos[item] = cell
        if grid[cell] != 6:
            grid[cell] = code

    for item, cell in (moves or {}).items():
        relocate(item, cell, int(ENTITY_CODE[item]))
    for i, cell in enumerate(agents):
        if held[i] >= 0:
            relocate(held[i], cell, 2)
        grid[cell] = 2
    values = dict(grid=grid, agent_pos=agents, held=held, item_pos=item_pos, **fields)
    return kit.replace(**{k: jnp.asarray(np.asarray(v), jnp.int32) for k, v in values.items()})


def apply(kit: Any, actions: str) -> tuple[Any, float, bool]:
    new, reward, served = jit_transition()(kit, jnp.array(["RDLUS".index(a) for a in actions]))
    return _np(new), float(reward), bool(served)


@pytest.mark.parametrize(
    "agents,actions,after",
    [
        ([(3, 2), (3, 4), (5, 5)], "RLS", [(3, 3), (3, 4), (5, 5)]),  # same cell: lower index wins
        ([(3, 4), (3, 2), (5, 5)], "LRS", [(3, 3), (3, 2), (5, 5)]),
        ([(3, 2), (3, 3), (5, 5)], "RRS", [(3, 3), (3, 4), (5, 5)]),  # follows the leader
        ([(3, 3), (3, 2), (5, 5)], "RRS", [(3, 4), (3, 3), (5, 5)]),
        ([(3, 1), (3, 2), (3, 3)], "RRR", [(3, 2), (3, 3), (3, 4)]),  # a chain needs 3 passes
        ([(3, 2), (3, 3), (5, 5)], "RLS", [(3, 3), (3, 2), (5, 5)]),  # head-on swap
        ([(3, 2), (3, 3), (5, 5)], "RSS", [(3, 2), (3, 3), (5, 5)]),  # pushing a stayer
        ([(3, 1), (2, 1), (1, 1)], "UUU", [(3, 1), (2, 1), (1, 1)]),  # head bumps a counter
        ([(1, 1), (2, 1), (3, 1)], "DDD", [(2, 1), (3, 1), (4, 1)]),  # the column follows
    ],
)
def test_transition_move_resolution(agents: list, actions: str, after: list) -> None:
    new, reward, _ = apply(kitchen(agents), actions)
    assert [tuple(p) for p in new.agent_pos] == after and reward == pytest.approx(-0.1)
    assert sorted(map(tuple, np.argwhere(new.grid == 2))) == sorted(after)


def test_transition_interactions() -> None:
    far = [(5, 2), (5, 4)]
    # A held plate takes a chopped food from a counter; the counter becomes plain.
    kit = kitchen([(4, 1), *far], (PLATE1, -1, -1), {TOMATO: (4, 0)}, chop=[3, 0, 0])
    new, r, _ = apply(kit, "LSS")
    assert new.in_plate[TOMATO] == 0 and new.grid[4, 0] == 1 and tuple(new.item_pos[0]) == (4, 1)
    # A chopped food in hand meets a plate on a board: the agent takes the plate, food inside.
    kit = kitchen([(1, 1), *far], (TOMATO, -1, -1), {PLATE2: (1, 0)}, chop=[3, 0, 0],
                  knife=[PLATE2, -1])  # fmt: skip
    new, r, _ = apply(kit, "LSS")
    assert new.held[0] == PLATE2 and new.in_plate[TOMATO] == 1 and new.knife[0] == -1
    # Wrong delivery of a plate with one food: both go home, the food unchopped; -5.
    kit = kitchen([(3, 1), *far], (PLATE1, -1, -1), {TOMATO: (3, 1)}, chop=[3, 0, 0],
                  in_plate=[0, -1, -1])  # fmt: skip
    new, r, served = apply(kit, "LSS")
    assert r == pytest.approx(-5.1) and not served and new.held[0] == -1
    assert tuple(new.item_pos[PLATE1]) == (5, 6) and tuple(new.item_pos[TOMATO]) == (0, 5)
    assert new.grid[5, 6] == 5 and new.grid[0, 5] == 3 and new.chop[0] == 0
    assert new.in_plate[0] == -1
    # An empty plate delivered: -5 and back home.
    new, r, _ = apply(kitchen([(3, 1), *far], (PLATE2, -1, -1)), "LSS")
    assert r == pytest.approx(-5.1) and tuple(new.item_pos[PLATE2]) == (6, 5)
    assert new.grid[6, 5] == 5
    # The salad: +200, the plate stays on the delivery cell.
    kit = kitchen([(3, 1), *far], (PLATE1, -1, -1), {0: (3, 1), 1: (3, 1), 2: (3, 1)},
                  chop=[3, 3, 3], in_plate=[0, 0, 0])  # fmt: skip
    new, r, served = apply(kit, "LSS")
    assert r == pytest.approx(199.9) and served and tuple(new.item_pos[PLATE1]) == (3, 0)
    assert new.grid[3, 0] == 7
    # Two chops completing in one step: 19.9.
    kit = kitchen([(1, 1), (2, 1), (5, 5)], moves={TOMATO: (1, 0), ONION: (2, 0)},
                  chop=[2, 0, 2], knife=[TOMATO, ONION])  # fmt: skip
    new, r, _ = apply(kit, "LLS")
    assert r == pytest.approx(19.9) and list(new.chop) == [3, 0, 3]
    # An unchopped food or a plate against a counter plate: nothing happens.
    kit = kitchen([(4, 5), *far], (LETTUCE, -1, -1), {PLATE1: (4, 6)})
    new, r, _ = apply(kit, "RSS")
    assert new.held[0] == LETTUCE and new.in_plate[LETTUCE] == -1


# ------------------------------------------------------------- §13 worked scenarios
def test_s1_tomato_to_board_and_chop() -> None:
    tr = play_queues("overcooked-a", [["down"], ["get tomato", "go to knife 1", "chop"], []], 10)
    assert tr.pos(0, 0) == (2, 2) and tr.done(0, 0) and tr.pos(0, 1) == (1, 5)
    assert tr.held(1, 1) == TOMATO and tr.done(1, 1) and not tr.done(0, 1)
    assert tr.z(1, 1, "tomato") == (1, 5, 0) and tr.z(1, 1, "agent 0") == (0, 0)
    for t, cell in zip(range(2, 6), [(1, 4), (1, 3), (1, 2), (1, 1)]):
        assert tr.pos(t, 1) == cell and not tr.done(t, 1) and tr.ts[t].cur_mac[1] == 6
        np.testing.assert_array_equal(tr.ts[t].obs[1], tr.ts[1].obs[1])  # Z1 frozen
    assert tr.st[6].kitchen.knife[0] == TOMATO and tr.done(6, 1)
    assert tr.z(6, 1, "tomato") == (1, 0, 0) and tr.z(6, 1, "agent 0") == (2, 2)
    assert [int(tr.st[t].kitchen.chop[TOMATO]) for t in (7, 8, 9)] == [1, 2, 3]
    assert [tr.done(t, 1) for t in (7, 8, 9)] == [False, False, True]
    assert tr.z(9, 1, "tomato")[2] == 1.0 and list(tr.ts[9].cur_mac) == [0, 9, 0]
    assert_rewards(tr, {9: 9.9})
    assert tr.ret(9) == pytest.approx(8.1790, abs=1e-4)
    # The global state is the unmasked truth: tomato chopped on board 1, all three robots.
    np.testing.assert_allclose(tr.ts[9].state[:3], [1 / 7, 0, 1.0], atol=1e-6)
    np.testing.assert_allclose(tr.ts[9].state[19:25] * 7, [2, 2, 1, 1, 5, 2], atol=1e-5)


def test_s1_without_clearing_the_corridor_pushes_forever() -> None:
    tr = play_queues("overcooked-a", [[], ["get tomato", "go to knife 1", "chop"], []], 40)
    for t in range(3, 40):
        assert tr.pos(t, 1) == (1, 3) and tr.pos(t, 0) == (1, 2)
        assert tr.ts[t].cur_mac[1] == 6 and not tr.done(t, 1)
        assert tr.st[t].last_action[1] == 2  # keeps pushing left into agent 0


def test_s2_onion_merged_into_a_carried_plate() -> None:
    queues = [["get onion", "go to knife 2", "chop", "go to knife 1"], [],
              ["get plate 1", "go to knife 2"]]  # fmt: skip
    tr = play_queues("overcooked-a", queues, 15)
    assert [tr.pos(t, 2) for t in range(3)] == [(5, 3), (5, 4), (5, 5)]
    assert tr.held(3, 2) == PLATE1 and tr.done(3, 2)
    assert [tr.pos(t, 0) for t in range(4)] == [(2, 2), (2, 3), (2, 4), (2, 5)]
    assert tr.held(4, 0) == ONION and tr.done(4, 0)
    assert [tr.pos(t, 0) for t in range(5, 9)] == [(2, 4), (2, 3), (2, 2), (2, 1)]
    assert tr.st[9].kitchen.knife[1] == ONION and tr.done(9, 0)
    for t in range(9, 13):
        assert tr.pos(t, 2) == (2, 2) and not tr.done(t, 2)
    assert tr.rewards()[12] == pytest.approx(9.9) and tr.done(12, 0)
    assert tr.pos(13, 0) == (1, 1) and tr.done(13, 0) and tr.pos(13, 2) == (2, 1)
    kit = tr.st[14].kitchen
    assert kit.in_plate[ONION] == 0 and kit.knife[1] == -1 and tr.held(14, 2) == PLATE1
    assert tr.done(14, 2) and tr.z(14, 2, "onion") == (2, 1, 1.0)
    assert tr.z(14, 2, "plate 1") == (2, 1)
    assert_rewards(tr, {12: 9.9})
    assert tr.ret(14) == pytest.approx(7.4644, abs=1e-4)


def test_s3_wrong_delivery_resets_the_food() -> None:
    tr = play_queues("overcooked-a", [[], ["get tomato", "deliver"], []], 9)
    assert tr.held(1, 1) == TOMATO and tr.done(1, 1)
    cells = [(2, 5), (3, 5), (3, 4), (3, 3), (3, 2), (3, 1)]
    assert [tr.pos(t, 1) for t in range(2, 8)] == cells
    assert not any(tr.done(t, 1) for t in range(2, 8))
    kit = tr.st[8].kitchen
    assert tr.rewards()[8] == pytest.approx(-5.1) and tr.done(8, 1) and tr.held(8, 1) == -1
    assert tuple(kit.item_pos[TOMATO]) == (0, 5) and kit.chop[TOMATO] == 0
    assert kit.grid[0, 5] == 3
    assert tr.z(8, 1, "tomato") == (0, 0, 0) and tr.z(8, 1, "delivery") == (3, 0)
    assert_rewards(tr, {8: -5.1})
    assert tr.ret(8) == pytest.approx(-5.4786, abs=1e-4)


def test_s4_chopped_food_onto_a_counter_plate() -> None:
    queues = [["down"], ["get tomato", "go to knife 1", "chop", "get tomato", "get plate 1"], []]
    tr = play_queues("overcooked-a", queues, 21)
    assert tr.held(10, 1) == TOMATO and tr.done(10, 1) and tr.ts[10].cur_mac[1] == 1
    cells = [(2, 1), (3, 1), (4, 1), (4, 2), (4, 3), (5, 3), (5, 4), (5, 5)]
    assert [tr.pos(t, 1) for t in range(11, 19)] == cells
    assert tr.st[19].kitchen.in_plate[TOMATO] == 0 and tr.held(19, 1) == -1
    assert not tr.done(19, 1)
    assert tr.held(20, 1) == PLATE1 and tr.done(20, 1)
    assert tr.z(20, 1, "tomato") == (5, 5, 1.0) and tr.z(20, 1, "plate 1") == (5, 5)
    assert_rewards(tr, {9: 9.9})
    assert tr.ret(20) == pytest.approx(7.2325, abs=1e-4)


def test_s5_swap_and_stale_belief() -> None:
    queues = [["get lettuce"], ["get tomato", "go to knife 1"], ["stay", "get tomato"]]
    tr = play_queues("overcooked-a", queues, 7)
    assert tr.pos(0, 0) == (1, 3) and tr.pos(0, 1) == (1, 5)
    assert tr.pos(1, 0) == (1, 4) and tr.held(1, 1) == TOMATO
    assert tr.pos(1, 2) == (4, 2) and tr.done(1, 2) and tr.ts[1].cur_mac[2] == 1
    assert tr.pos(2, 0) == (1, 5) and tr.pos(2, 1) == (1, 4)  # swapped
    assert tr.held(3, 0) == LETTUCE and tr.done(3, 0)
    assert tr.pos(5, 1) == (1, 1) and not tr.done(5, 1)
    assert tr.st[6].kitchen.knife[0] == TOMATO and tr.done(6, 1)
    assert_rewards(tr, {})
    assert tr.ret(6) == pytest.approx(-0.6793, abs=1e-4)


def test_s6_chop_corner_cases() -> None:
    queues = [["chop", "down"],
              ["get tomato", "go to knife 1", "get tomato", "chop", "chop"], []]  # fmt: skip
    tr = play_queues("overcooked-a", queues, 12)
    assert tr.done(0, 0) and tr.ts[0].cur_mac[0] == 9 and tr.pos(0, 0) == (1, 2)
    assert tr.pos(1, 0) == (2, 2)
    assert tr.st[6].kitchen.knife[0] == TOMATO and tr.done(6, 1)
    assert tr.ts[7].cur_mac[1] == 1 and tr.done(7, 1) and tr.held(7, 1) == -1
    assert tr.st[7].kitchen.knife[0] == TOMATO and tr.st[7].last_action[1] == 4
    assert [int(tr.st[t].kitchen.chop[TOMATO]) for t in (8, 9, 10)] == [1, 2, 3]
    assert tr.rewards()[10] == pytest.approx(9.9) and tr.done(10, 1)
    assert tr.ts[11].cur_mac[1] == 9 and tr.done(11, 1) and tr.st[11].last_action[1] == 4
    assert_rewards(tr, {10: 9.9})
    assert tr.ret(11) == pytest.approx(7.9077, abs=1e-4)


def test_s7_map_b_go_to_counter() -> None:
    queues = [
        ["down", "down", "stay", "stay", "stay", "stay", "get tomato", "go to knife 2", "chop"],
        ["get tomato", "go to counter", "get lettuce", "go to counter", "go to counter"],
        [],
    ]
    tr = play_queues("overcooked-b", queues, 16)
    assert tr.held(1, 1) == TOMATO
    assert [tr.pos(t, 1) for t in (2, 3, 4)] == [(2, 5), (3, 5), (3, 4)]
    kit = tr.st[5].kitchen
    assert tuple(kit.item_pos[TOMATO]) == (3, 3) and kit.grid[3, 3] == 3 and tr.done(5, 1)
    assert tr.pos(5, 0) == (3, 2) and tr.z(5, 0, "tomato") == (3, 3, 0)
    assert tr.held(6, 0) == TOMATO and tr.done(6, 0) and tr.st[6].kitchen.grid[3, 3] == 1
    assert [tr.pos(t, 0) for t in (7, 8)] == [(2, 2), (2, 1)]
    assert tr.st[9].kitchen.knife[1] == TOMATO and tr.done(9, 0)
    assert [int(tr.st[t].kitchen.chop[TOMATO]) for t in (10, 11, 12)] == [1, 2, 3]
    assert tr.rewards()[12] == pytest.approx(9.9)
    assert [tr.pos(t, 1) for t in (6, 7, 8)] == [(2, 4), (1, 4), (1, 5)]
    assert tr.held(9, 1) == LETTUCE and tr.done(9, 1)
    kit = tr.st[13].kitchen
    assert tuple(kit.item_pos[LETTUCE]) == (3, 3) and kit.grid[3, 3] == 4 and tr.done(13, 1)
    assert tr.pos(14, 1) == (2, 4) and not tr.done(14, 1)
    assert tr.pos(15, 1) == (2, 4) and tr.done(15, 1) and tr.held(15, 1) == -1
    assert tr.st[15].last_action[1] == 2 and tr.st[15].kitchen.grid[2, 3] == 1
    assert_rewards(tr, {12: 9.9})
    assert tr.ret(15) == pytest.approx(7.3784, abs=1e-4)


def test_s8_primitive_replay_of_the_map_a_schedule() -> None:
    s = sim("overcooked-a", True)
    plans = [["RDLUS".index(c) for c in p] + [4] for p in OPTIMAL_PRIMITIVE["A"]]
    assert ["".join("RDLUS"[a] for a in p[:-1]) for p in plans] == [
        "DRRRRLLLLLLLLULLLRRSSSSSS", "RULLLLLRRRRRDLLLLLLLLRSSS", "RRRRUULLLULLLLLDRUULLDLDL"
    ]  # the strings of §13 S8
    tr = play(s, ScheduledPolicy(plans), 25)
    assert tr.ret(24) == pytest.approx(180.4713, abs=1e-4)
    assert bool(tr.ts[24].terminal) and not any(bool(t.done) for t in tr.ts[:24])
    assert all(bool(np.all(t.mac_done)) for t in tr.ts)


def test_s8_primitive_facts_pick_chop_and_memory_decay() -> None:
    s = sim("overcooked-a", True)
    a1 = "RULLLLLLLLRRRS"
    a0 = "D" + "S" * (len(a1) - 1)
    plans = [["RDLUS".index(c) for c in a] for a in (a0, a1, "S" * len(a1))]
    tr = play(s, ScheduledPolicy(plans), len(a1))
    assert tr.held(1, 1) == TOMATO  # right then up from (1,4) picks the tomato
    assert tr.pos(5, 1) == (1, 1) and tr.st[6].kitchen.knife[0] == TOMATO
    assert [int(tr.st[t].kitchen.chop[TOMATO]) for t in (7, 8, 9)] == [1, 2, 3]
    np.testing.assert_allclose(tr.rewards()[6:10], [-0.1, -0.1, -0.1, 9.9], atol=1e-5)
    # Agent 1's memory of the tomato status (entry 2): seen, seen, then unseen and decaying.
    statuses = [float(tr.ts[t].obs[1, 2]) for t in range(9, 14)]
    np.testing.assert_allclose(statuses, [1.0, 1.0, 1 / 3, 1 / 9, 1 / 27], atol=1e-6)
    assert tr.z(13, 1, "tomato")[:2] == (1, 0)  # remembered on board 1
    assert all(list(t.cur_mac) == [plans[i][k] for i in range(3)] for k, t in enumerate(tr.ts))


# ----------------------------------------------------- §14 best-known schedules
# (macro, start, end) per agent, transcribed from §14; one-step macros over a range repeat.
SCHEDULE_A = [
    [("get onion", 0, 4), ("go to knife 2", 5, 9), ("chop", 10, 12), ("go to knife 1", 13, 13),
     ("chop", 14, 16), ("right", 17, 17), ("right", 18, 18)],
    [("get tomato", 0, 1), ("go to knife 1", 2, 6), ("get lettuce", 7, 11),
     ("go to knife 2", 12, 17), ("chop", 18, 20), ("right", 21, 21)],
    [("get plate 1", 0, 3), ("go to knife 2", 4, 14), ("down", 15, 15), ("right", 16, 16),
     ("go to knife 1", 17, 20), ("go to knife 2", 21, 22), ("deliver", 23, 24)],
]  # fmt: skip
SCHEDULE_B = [
    [("down", 0, 0), ("down", 1, 1), ("stay", 2, 5), ("get tomato", 6, 6),
     ("go to knife 2", 7, 9), ("chop", 10, 12), ("get tomato", 13, 13), ("down", 14, 14),
     ("right", 15, 15), ("stay", 16, 26), ("get plate 1", 27, 28), ("go to knife 1", 29, 32),
     ("go to knife 2", 33, 34), ("deliver", 35, 36)],
    [("get tomato", 0, 1), ("go to counter", 2, 5), ("get onion", 6, 8),
     ("go to counter", 9, 11), ("get plate 1", 12, 15), ("go to counter", 16, 19),
     ("get lettuce", 20, 23), ("go to counter", 24, 26)],
    [("up", 0, 0), ("stay", 1, 7), ("up", 8, 8), ("stay", 9, 11), ("get onion", 12, 12),
     ("go to knife 1", 13, 16), ("chop", 17, 19), ("right", 20, 20), ("down", 21, 21),
     ("stay", 22, 26), ("get lettuce", 27, 27), ("go to knife 2", 28, 29), ("chop", 30, 32),
     ("right", 33, 33)],
]  # fmt: skip
ONE_STEP = {"stay", "right", "down", "left", "up"}


def expected_macros(s: Sim, intervals: list, last: int) -> tuple[list[int], list[bool]]:
    """Per step: the running macro and whether it ends then (stay after the list)."""
    macs, ends = [], []
    for name, a, b in intervals:
        for t in range(a, b + 1):
            macs.append(s.action(name))
            ends.append(name in ONE_STEP or t == b)
    while len(macs) <= last:
        macs.append(s.action("stay"))
        ends.append(True)
    return macs, ends


@pytest.mark.parametrize(
    "name,intervals,last,chops,best",
    [
        ("overcooked-a", SCHEDULE_A, 24, (12, 16, 20), 180.4713),
        ("overcooked-b", SCHEDULE_B, 36, (12, 19, 32), 160.5525),
    ],
)
def test_best_schedules(name: str, intervals: list, last: int, chops: tuple, best: float) -> None:
    s = sim(name)
    tr = play(s, s.env.optimal_policy(), last + 3)
    for i in range(3):
        macs, ends = expected_macros(s, intervals[i], last)
        assert [int(t.cur_mac[i]) for t in tr.ts[: last + 1]] == macs, f"agent {i}"
        assert [bool(t.mac_done[i]) for t in tr.ts[: last + 1]] == ends, f"agent {i}"
    r = tr.rewards()
    expected = np.full(last + 1, -0.1)
    expected[list(chops)] = 9.9
    expected[last] = 199.9
    np.testing.assert_allclose(r[: last + 1], expected, atol=1e-4)
    assert tr.ret(last) == pytest.approx(best, abs=1e-4)
    assert bool(tr.ts[last].terminal) and not any(bool(t.done) for t in tr.ts[:last])
    assert np.all(r[last + 1 :] == 0.0)  # frozen after the end
    assert s.env.optimal_return == pytest.approx(best)
    # The salad: plate 1 on the delivery cell holding all three foods.
    kit = tr.st[last].kitchen
    assert tuple(kit.item_pos[PLATE1]) == (3, 0) and list(kit.in_plate) == [0, 0, 0]
    # The primitive actions the macro env applied, replayed in the primitive env.
    applied = ["".join("RDLUS"[int(st_.last_action[i])] for st_ in tr.st[: last + 1])
               for i in range(3)]  # fmt: skip
    assert applied == OPTIMAL_PRIMITIVE[name[-1].upper()]
    ps = sim(name, True)
    ptr = play(ps, ps.env.optimal_policy(), last + 1)
    assert ptr.ret(last) == pytest.approx(best, abs=1e-4) and bool(ptr.ts[last].terminal)


# ------------------------------------------------------------ §15 navigation
def reference_astar(bmap: np.ndarray, start: tuple, target: tuple) -> int:
    """§9.4 transcribed with Python's heapq (the reference's frontier)."""

    @dataclass
    class Node:
        cell: tuple
        g: int
        f: int
        first: int | None
        flag: int

        def __lt__(self, other: "Node") -> bool:
            return self.f < other.f or (self.f == other.f and self.flag <= other.flag)

    dist = lambda c: abs(c[0] - target[0]) + abs(c[1] - target[1])  # noqa: E731
    heap = [Node(tuple(start), 0, dist(start), None, 0)]
    visited = {tuple(start)}
    while heap:
        n = heapq.heappop(heap)
        for action, (dr, dc) in ((0, (0, 1)), (2, (0, -1)), (1, (1, 0)), (3, (-1, 0))):
            c = (n.cell[0] + dr, n.cell[1] + dc)
            if c in visited:
                continue
            first = action if n.first is None else n.first
            if bmap[c] in (0, 2):
                heapq.heappush(heap, Node(c, n.g + 1, n.g + 1 + dist(c), first, int(bmap[c] == 2)))
                visited.add(c)
            if c == tuple(target):
                return first
    return 4


def nav_map(map_name: str, own: tuple, agents: list, foods: list) -> np.ndarray:
    """Static layout with the items, boards and delivery at their cells, plus the listed
    believed agents and foods on floor, and the own cell."""
    bmap = static_layout(map_name)
    for (r, c), code in zip(ENTITY_START[:8], ENTITY_CODE[:8]):
        bmap[r, c] = code
    for r, c in foods:
        bmap[r, c] = 3
    for r, c in [*agents, own]:
        bmap[r, c] = 2
    return bmap


NAV_TABLE = [
    ("A", (5, 2), [], [], (1, 0), "up"),
    ("A", (1, 5), [], [], (3, 0), "down"),
    ("A", (1, 1), [], [], (6, 5), "down"),
    ("A", (1, 3), [(4, 2)], [], (4, 1), "left"),
    ("A", (1, 1), [(4, 3)], [], (4, 6), "right"),
    ("A", (5, 1), [(3, 3)], [], (3, 5), "right"),
    ("A", (4, 2), [(3, 2)], [], (0, 5), "right"),
    ("A", (1, 5), [(1, 4)], [], (1, 0), "left"),
    ("A", (5, 5), [(1, 4), (2, 2)], [], (1, 0), "left"),
    ("A", (1, 1), [(1, 2), (2, 1)], [], (6, 5), "down"),
    ("A", (3, 5), [], [(2, 3), (2, 4)], (1, 0), "up"),
    ("B", (1, 5), [], [], (3, 3), "down"),
    ("B", (5, 5), [], [], (3, 3), "up"),
    ("B", (1, 2), [], [], (0, 5), "stay"),
    ("B", (3, 2), [(2, 2)], [], (1, 0), "left"),
]
PRIMITIVE = ("right", "down", "left", "up", "stay")


@functools.cache
def jit_navigate() -> Any:
    return jax.jit(navigate)


@pytest.mark.parametrize("map_name,own,agents,foods,target,expected", NAV_TABLE)
def test_navigation_conformance(
    map_name: str, own: tuple, agents: list, foods: list, target: tuple, expected: str
) -> None:
    bmap = nav_map(map_name, own, agents, foods)
    action = int(jit_navigate()(jnp.asarray(bmap), jnp.array(own), jnp.array(target)))
    assert PRIMITIVE[action] == expected
    assert PRIMITIVE[reference_astar(bmap, own, target)] == expected


def test_navigation_matches_the_heap_a_star_on_random_maps() -> None:
    """Random believed agents, foods and counters on the floor, random starts and targets."""
    rng = np.random.default_rng(7)
    maps, starts, targets = [], [], []
    for _ in range(768):
        bmap = initial_grid("A" if rng.random() < 0.5 else "B")
        bmap[bmap == 2] = 0
        for _ in range(rng.integers(0, 7)):
            r, c = rng.integers(1, 6, 2)
            bmap[r, c] = rng.choice([2, 2, 3, 5, 1])
        floor = np.argwhere(np.isin(bmap, (0, 2)))
        own = floor[rng.integers(len(floor))]
        bmap[own[0], own[1]] = 2
        maps.append(bmap)
        starts.append(own)
        targets.append(rng.integers(0, 7, 2))
    got = jax.jit(jax.vmap(navigate))(jnp.asarray(np.array(maps)), jnp.asarray(np.array(starts)),
                                      jnp.asarray(np.array(targets)))  # fmt: skip
    want = [reference_astar(m, tuple(s), tuple(t)) for m, s, t in zip(maps, starts, targets)]
    np.testing.assert_array_equal(np.asarray(got), want)
    assert len(set(want)) == 5  # every outcome, stay (no path) included, occurs


# ------------------------------------------------------------ invariants under random play
STATIC = {m: static_layout(m) for m in "AB"}
KNIFE_CELLS = [(1, 0), (2, 0)]


def check_invariants(env: Any, inner: Any, ts: Any, prev: Any, actions: np.ndarray) -> None:
    """The spec's invariants on one step's outcome (NumPy)."""
    kit = inner.kitchen
    layout = STATIC[env.map_name]
    agents = [tuple(p) for p in kit.agent_pos]
    assert len(set(agents)) == 3 and all(layout[p] == 0 for p in agents)
    assert sorted(map(tuple, np.argwhere(kit.grid == 2))) == sorted(agents)
    held = [int(h) for h in kit.held]
    assert all(-1 <= h < 5 for h in held)
    assert len([h for h in held if h >= 0]) == len({h for h in held if h >= 0})
    for item in range(5):
        holders = [i for i in range(3) if held[i] == item]
        boards = [k for k in range(2) if kit.knife[k] == item]
        plate = int(kit.in_plate[item]) if item < 3 else -1
        places = len(holders) + len(boards) + (plate >= 0)
        assert places <= 1, f"item {item} in {places} places"
        cell = tuple(kit.item_pos[item])
        if holders:
            assert cell == agents[holders[0]]
        elif boards:
            assert cell == KNIFE_CELLS[boards[0]]
        elif plate >= 0:
            assert cell == tuple(kit.item_pos[3 + plate]) and kit.chop[item] == 3
        else:  # resting: on a counter (not a board; the delivery only once served)
            assert layout[cell] == 1 and cell not in KNIFE_CELLS
            assert cell != (3, 0) or (item >= 3 and bool(ts.terminal))
    assert np.all((kit.chop >= 0) & (kit.chop <= 3))
    # Rewards are -0.1 + 10 a + 200 b - 5 c.
    r = float(ts.reward) + 0.1
    assert min(abs(r - (10 * a + 200 * b - 5 * c)) for a in range(4) for b in (0, 1)
               for c in range(4)) < 1e-4  # fmt: skip
    # Memory: boards and delivery never move; each agent knows where it is.
    fixed = np.broadcast_to(ENTITY_START[5:8], (3, 3, 2))
    np.testing.assert_array_equal(inner.belief_pos[:, 5:8], fixed)
    for i in range(3):
        np.testing.assert_array_equal(inner.belief_pos[i, 8 + i], kit.agent_pos[i])
    if env.primitive:
        assert np.all(ts.mac_done) and list(ts.cur_mac) == list(actions)
    else:
        busy = ~prev.mac_done
        assert np.all(ts.cur_mac[busy] == prev.cur_mac[busy])
        stuck = ~ts.mac_done
        np.testing.assert_array_equal(ts.obs[stuck], prev.obs[stuck])


VARIANTS = [("overcooked-a", False), ("overcooked-b", False), ("overcooked-a", True),
            ("overcooked-b", True)]  # fmt: skip


@pytest.mark.parametrize("name,primitive", VARIANTS)
@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_random_play_keeps_invariants(name: str, primitive: bool, data: st.DataObject) -> None:
    s = sim(name, primitive)
    n = s.env.num_actions[0]
    steps = data.draw(st.integers(1, 80), label="steps")
    seed = data.draw(st.integers(0, 2**31 - 1), label="seed")
    # Bias towards the item-handling macros so that kitchens get busy.
    weights = np.ones(n)
    weights[1:10] = 3.0
    rng = np.random.default_rng(seed)
    actions = rng.choice(n, size=(steps, 3), p=weights / weights.sum()).astype(np.int32)
    state, ts = s.reset(KEY)
    prev = _np(ts)
    for t in range(steps):
        state, ts = s.step(KEY, state, actions[t])
        ts = _np(ts)
        check_invariants(s.env, _np(state.inner), ts, prev, actions[t])
        if ts.done:
            break
        prev = ts


# ------------------------------------------------------------ batched = one-env loop
@pytest.mark.parametrize("name,primitive", [("overcooked-a", False), ("overcooked-b", True)])
def test_jit_vmap_matches_the_one_env_loop(name: str, primitive: bool) -> None:
    s = sim(name, primitive)
    n_envs, steps, stride = 1024, 30, 64
    rng = np.random.default_rng(3)
    actions = rng.integers(0, s.env.num_actions[0], size=(steps, n_envs, 3)).astype(np.int32)
    keys = jax.random.split(KEY, n_envs)
    states, _ = jax.vmap(s.env.reset)(keys)
    vstep = batched_step(name, primitive)
    batched = []
    for t in range(steps):
        states, ts = vstep(keys, states, jnp.asarray(actions[t]))
        batched.append(_np((states.inner, ts)))
    for b in range(0, n_envs, stride):
        state, _ = s.reset(keys[b])
        for t in range(steps):
            state, ts = s.step(keys[b], state, actions[t, b])
            jax.tree.map(lambda one, many: np.testing.assert_array_equal(one, many[b]),
                         _np((state.inner, ts)), batched[t])  # fmt: skip
    # The random batch is diverse, so the comparison means something.
    final = batched[-1][0].kitchen.agent_pos.reshape(n_envs, -1)
    assert len({tuple(p) for p in final}) > 100


@pytest.mark.parametrize("name", ["overcooked-a", "overcooked-b"])
def test_vmapped_episode_collection_equals_one_episode_at_a_time(name: str) -> None:
    """``collect`` (its episode loop vmapped, with the planner's exact search inside) records the
    same episodes as ``run_episode`` on each key alone."""
    env = make(name, horizon=25)
    act = lambda carry, ts, key: (carry, random_actions(key, ts.avail))  # noqa: E731
    n_envs = 4
    many = jax.jit(lambda k: collect(env, act, (), k, n_envs))(KEY)
    one = jax.jit(lambda k: run_episode(env, act, (), k)[0])
    for i, k in enumerate(jax.random.split(KEY, n_envs)):
        jax.tree.map(lambda a, b: np.testing.assert_array_equal(a, b[i]), _np(one(k)), _np(many))
    assert np.asarray(many.valid).sum() == n_envs * 25  # random play lasts to the horizon


# ------------------------------------------------------------------------- rendering
def test_render_draws_robots_items_and_progress() -> None:
    s = sim("overcooked-a")
    policy = s.env.optimal_policy()
    state, ts = s.reset(KEY)
    first = s.env.render(state)
    assert first.dtype == np.uint8 and first.ndim == 3 and first.shape[2] == 3
    policy.reset()
    frames = [first]
    for _ in range(12):
        state, ts = s.step(KEY, state, policy.act(_np(ts)))
        frames.append(s.env.render(state))
    assert all(f.shape == first.shape for f in frames)
    assert not np.array_equal(frames[0], frames[5]) and not np.array_equal(frames[10], frames[11])
    from macmarl.envs.overcooked.render import AGENT_RGB, FOOD_RGB

    colours = {tuple(c) for c in first.reshape(-1, 3)}
    assert all(tuple(c) in colours for c in AGENT_RGB + FOOD_RGB)
