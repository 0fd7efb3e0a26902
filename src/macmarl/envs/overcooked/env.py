"""Overcooked salad domain, maps A and B (spec ``overcooked.md``), in pure JAX.

Three robots in a 7x7 kitchen must chop a tomato, a lettuce and an onion, put all three into one
plate and carry it to the delivery cell. Registered names: ``overcooked-a`` and ``overcooked-b``;
``make(..., primitive=True)`` gives the primitive-action variant (``Overcooked-v1``).

Coordinates are (row, col) as in the spec. Entities, in the spec's order (§3), are
tomato, lettuce, onion, plate 1, plate 2, knife 1, knife 2, delivery, agent 0, agent 1, agent 2;
the first five are the movable *items* (indices 0-4).

* **Macro variant** (default): 14 macro-actions on map A, 15 on map B (§8); observation ``Z_i``
  (32 floats, true values of entities within the 5x5 view, zeros otherwise), frozen while a
  macro-action runs. Navigation uses each robot's memory of last-seen positions (§6) and the
  reference A* (:mod:`macmarl.envs.overcooked.navigation`), looked up in tables computed from
  it (:mod:`macmarl.envs.overcooked.planner`).
* **Primitive variant**: 5 actions (right, down, left, up, stay); observation = the memory
  vector ``B_i`` (remembered positions, decaying unseen statuses, §6-7); ``mac_done`` always true.

Rewards per step: -0.1, +10 per completed chop, +200 for the salad, -5 per wrong delivery.
Discount 0.99, horizon 200 (enforced by the base class; the task itself ends only on the salad).

**Global state** (the reference env has none, spec §7): the 32-float vector of §7 with the *true*
values of every entity (positions /7, chop status /3, task one-hot), identical for all agents
(what the reference would observe with ``obs_radius = 0``). Learners wanting the reference
critics' input build the joint observation ``Z_0‖Z_1‖Z_2`` from ``obs`` themselves.

Readings of the spec worth knowing:

* Next to a navigation target (§9.3 rule 5) the four checks are applied in sequence, as the
  reference's independent ``if`` statements are: a get-plate macro carrying a chopped food keeps
  running (done := false) but still stays when the plate's believed cell is stale.
* §9.5 "the food at t is unchopped" is read as "the board at t holds an unchopped food"; the two
  coincide because a knife cell next to the agent is in view, so the belief there is the truth.
* Interactions are applied before the walking (see :func:`transition`); this gives the same
  outcome as the spec's interleaved passes.
* Where the spec is silent (unreachable in the macro env, possible in the primitive one): when
  two plates rest on one counter (a wrong delivery reset a plate onto the cell where the other
  plate lay), an interaction with that cell takes the lower-numbered plate.
* Unseen statuses decay by multiplying with float32(1/3) (the reference divides by 3: equal up
  to one ulp); coordinates and statuses are encoded by table lookup, so jit and vmap agree
  bit for bit.

``OvercookedState.last_action`` records the primitive actions applied in the last step (the
macro env's choice of moves), for rendering and for deriving primitive plans from macro runs.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from macmarl.envs.core import EnvState, MacroEnv, StepResult, Policy
from macmarl.envs.overcooked.navigation import materialize
from macmarl.envs.overcooked.planner import load_table, plan
from macmarl.envs.policies import ScheduledPolicy
from macmarl.envs.registry import register

Array = jax.Array

SIZE = 7
NUM_AGENTS = 3
NUM_ITEMS = 5  # tomato, lettuce, onion, plate 1, plate 2
NUM_FOODS = 3
NUM_ENTITIES = 11
OBS_SIZE = 32
VIEW = 2  # obs_radius: a 5x5 square
CHOPPED = 3
STAY = 4

# Cell codes of the grid G and of the belief maps M_i (spec §4).
FLOOR, COUNTER, AGENT, TOMATO, LETTUCE, PLATE, KNIFE, DELIVERY, ONION = range(9)
ITEM_CODE = np.array([TOMATO, LETTUCE, ONION, PLATE, PLATE], np.int32)
ENTITY_CODE = np.array(
    [TOMATO, LETTUCE, ONION, PLATE, PLATE, KNIFE, KNIFE, DELIVERY, AGENT, AGENT, AGENT], np.int32
)
CODE_TO_FOOD = np.full(9, -1, np.int32)
CODE_TO_FOOD[[TOMATO, LETTUCE, ONION]] = [0, 1, 2]

# Primitive moves: right, down, left, up, stay.
DIRS = np.array([[0, 1], [1, 0], [0, -1], [-1, 0], [0, 0]], np.int32)
PRIMITIVE_NAMES = ("right", "down", "left", "up", "stay")

KNIFE_CELLS = np.array([[1, 0], [2, 0]], np.int32)
DELIVERY_CELL = np.array([3, 0], np.int32)
ITEM_START = np.array([[0, 5], [1, 6], [2, 6], [5, 6], [6, 5]], np.int32)
AGENT_START = np.array([[1, 2], [1, 4], [5, 2]], np.int32)
ENTITY_START = np.concatenate([ITEM_START, KNIFE_CELLS, DELIVERY_CELL[None], AGENT_START])
TASK_ONE_HOT = np.eye(7, dtype=np.float32)[6]  # task 6: lettuce-onion-tomato salad
# Normalised coordinates and chop statuses by table lookup, so that every compilation (jit,
# vmap, fused or not) produces bit-identical observations.
_COORD = (np.arange(SIZE) / SIZE).astype(np.float32)
_STATUS = (np.arange(4) / 3).astype(np.float32)
_DECAY = np.float32(1 / 3)
COUNTER_ROWS = np.array([3, 2, 4, 1, 5], np.int32)  # go-to-counter search order (map B)
# Entity indices of each agent's teammates (the agent codes on its belief map besides its own).
MATES = NUM_ITEMS + 3 + (np.arange(NUM_AGENTS)[:, None] + np.arange(1, NUM_AGENTS)) % NUM_AGENTS

# Macro-action ids shared by both maps; the one-step moves follow (map B first has go-to-counter).
M_STAY, M_GET_TOMATO, M_GET_LETTUCE, M_GET_ONION, M_GET_PLATE1, M_GET_PLATE2 = range(6)
M_KNIFE1, M_KNIFE2, M_DELIVER, M_CHOP, M_COUNTER = range(6, 11)
_COMMON_NAMES = (
    "stay", "get tomato", "get lettuce", "get onion", "get plate 1", "get plate 2",
    "go to knife 1", "go to knife 2", "deliver", "chop",
)  # fmt: skip
_MOVE_NAMES = ("right", "down", "left", "up")


def static_layout(map_name: str) -> np.ndarray:
    """The kitchen without entities: 1 (counter) everywhere except the floor (0)."""
    layout = np.ones((SIZE, SIZE), np.int32)
    layout[1:6, 1:6] = FLOOR
    if map_name == "B":
        layout[1:6, 3] = COUNTER
    return layout


def initial_grid(map_name: str) -> np.ndarray:
    """The grid G at reset (spec §3)."""
    grid = static_layout(map_name)
    for (r, c), code in zip(ENTITY_START, ENTITY_CODE):
        grid[r, c] = code
    return grid


@struct.dataclass
class Kitchen:
    """The true world. Items are 0 tomato, 1 lettuce, 2 onion, 3 plate 1, 4 plate 2."""

    grid: Array  # [7, 7] int32 cell codes G
    agent_pos: Array  # [3, 2] int32
    held: Array  # [3] int32 item held by each agent, -1 for none
    item_pos: Array  # [5, 2] int32 true cells (held items at the holder, foods in a plate at it)
    chop: Array  # [3] int32 chop count c of each food (chopped at 3)
    in_plate: Array  # [3] int32 plate (0 or 1) holding each food, -1 for none
    knife: Array  # [2] int32 item lying on each knife, -1 for none


@struct.dataclass
class OvercookedState:
    """Kitchen plus each robot's memory and macro-action bookkeeping."""

    kitchen: Kitchen
    belief_pos: Array  # [3, 11, 2] int32 believed cell of every entity, per agent
    belief_status: Array  # [3, 3] float32 believed chop status (normalised), per agent
    macro: Array  # [3] int32 current macro-action m_i
    chop_count: Array  # [3] int32 chop macro counter k_i
    obs: Array  # [3, 32] float32 last macro-observation Z_i
    last_action: Array  # [3] int32 primitive actions applied in the last step (4 after reset)


# ----------------------------------------------------------------------------- small helpers
# Cells are read with a gather at their flat index (fused under vmap, one element per read) and
# written through a one-hot mask over the 49 cells (elementwise: scatters do not fuse on CPU).
# Both are exact for cells inside the grid, the only ones the env uses.
_FLAT = np.arange(SIZE * SIZE, dtype=np.int32).reshape(SIZE, SIZE)


def _flat(cell: Array) -> Array:
    """Flat index ``row * 7 + col`` of ``cell [..., 2]``."""
    return cell[..., 0] * SIZE + cell[..., 1]


def _onehot_cell(cell: Array) -> Array:
    """``[..., 7, 7]`` mask of ``cell [..., 2]``."""
    return jnp.asarray(_FLAT) == _flat(cell)[..., None, None]


def _cell(grid: Array, cell: Array) -> Array:
    """Code of ``grid [7, 7]`` at ``cell [..., 2]``."""
    return grid.reshape(-1)[_flat(cell)]


def _set(grid: Array, cell: Array, value: Array) -> Array:
    return jnp.where(_onehot_cell(cell), value, grid)


def _put(arr: Array, index: Array, value: Array) -> Array:
    """``arr`` with row ``index`` (a traced scalar) set to ``value``."""
    mask = (jnp.arange(arr.shape[0]) == index).reshape((-1,) + (1,) * (arr.ndim - 1))
    return jnp.where(mask, value, arr)


def _get(arr: Array, index: Array) -> Array:
    """Row ``index`` (a traced scalar, in range) of ``arr``."""
    mask = (jnp.arange(arr.shape[0]) == index).reshape((-1,) + (1,) * (arr.ndim - 1))
    return jnp.sum(jnp.where(mask, arr, 0), axis=0).astype(arr.dtype)


def _dist(a: Array, b: Array) -> Array:
    return jnp.abs(a[..., 0] - b[..., 0]) + jnp.abs(a[..., 1] - b[..., 1])


def _in_view(cells: Array, viewer: Array) -> Array:
    return jnp.all(jnp.abs(cells - viewer) <= VIEW, axis=-1)


def _same(a: Array, b: Array) -> Array:
    return jnp.all(a == b, axis=-1)


def _knife_index(cell: Array) -> Array:
    """0 or 1 for the knife at ``cell`` (only meaningful when the cell is a knife)."""
    return jnp.clip(cell[0] - 1, 0, 1)


def _is_chopped_food(kit: Kitchen, item: Array) -> Array:
    food = jnp.clip(item, 0, NUM_FOODS - 1)
    return (item >= 0) & (item < NUM_FOODS) & (_get(kit.chop, food) >= CHOPPED)


def _is_unchopped_food(kit: Kitchen, item: Array) -> Array:
    food = jnp.clip(item, 0, NUM_FOODS - 1)
    return (item >= 0) & (item < NUM_FOODS) & (_get(kit.chop, food) < CHOPPED)


def sync_positions(kit: Kitchen) -> Kitchen:
    """Held items take their holder's cell; foods in a plate take the plate's cell."""
    holder = jnp.argmax(kit.held[:, None] == jnp.arange(NUM_ITEMS)[None, :], axis=0)
    is_held = jnp.any(kit.held[:, None] == jnp.arange(NUM_ITEMS)[None, :], axis=0)
    pos = jnp.where(is_held[:, None], kit.agent_pos[holder], kit.item_pos)
    plate_of = jnp.clip(kit.in_plate, 0, 1) + NUM_FOODS
    food_pos = jnp.where((kit.in_plate >= 0)[:, None], pos[plate_of], pos[:NUM_FOODS])
    return kit.replace(item_pos=pos.at[:NUM_FOODS].set(food_pos))


def true_positions(kit: Kitchen) -> Array:
    """``[11, 2]`` true cells of all entities in the spec's order."""
    fixed = jnp.asarray(ENTITY_START[NUM_ITEMS : NUM_ITEMS + 3])
    return jnp.concatenate([kit.item_pos, fixed, kit.agent_pos]).astype(jnp.int32)


def encode(positions: Array, status: Array, mask: Array) -> Array:
    """The 32-float vector of §7 from entity cells ``[11, 2]``, food statuses ``[3]`` (already
    normalised) and a visibility mask ``[11]`` (masked entities get zeros in all entries)."""
    xy = jnp.where(mask[:, None], jnp.asarray(_COORD)[positions], 0.0)
    st = jnp.where(mask[:NUM_FOODS], status, 0.0)
    foods = jnp.concatenate([xy[:NUM_FOODS], st[:, None]], axis=1).reshape(-1)
    return jnp.concatenate([foods, xy[NUM_FOODS:].reshape(-1), jnp.asarray(TASK_ONE_HOT)])


# ------------------------------------------------------------------- primitive interactions
# An interaction (agent i moves against a non-floor, non-agent cell c) is one of these cases
# (spec §5.2); each branch returns (kitchen, reward change, salad delivered).
(
    NOTHING, PICK_COUNTER, PICK_KNIFE, CHOP, PUT_COUNTER, FOOD_TO_PLATE, PUT_KNIFE,
    PLATE_TAKES_KNIFE_FOOD, FOOD_TAKES_KNIFE_PLATE, PLATE_TAKES_COUNTER_FOOD, SERVE, WRONG,
) = range(12)  # fmt: skip


def _plate_at(kit: Kitchen, cell: Array) -> Array:
    """Index (0/1) of the plate resting at ``cell`` (the lower one if both are there)."""
    plates = jnp.arange(NUM_FOODS, NUM_ITEMS)
    held = jnp.any(kit.held[:, None] == plates[None, :], axis=0)
    on_knife = jnp.any(kit.knife[:, None] == plates[None, :], axis=0)
    here = _same(kit.item_pos[NUM_FOODS:], cell) & ~held & ~on_knife
    return jnp.argmax(here).astype(jnp.int32)


def _interaction_case(kit: Kitchen, i: Array, cell: Array) -> tuple[Array, Array]:
    """The §5.2 case for agent i moving against ``cell`` and the item involved there."""
    code = _cell(kit.grid, cell)
    hand = kit.held[i]
    empty = hand < 0
    hand_plate = hand >= NUM_FOODS
    hand_chopped = _is_chopped_food(kit, hand)
    food_here = jnp.asarray(CODE_TO_FOOD)[code]
    on_knife = _get(kit.knife, _knife_index(cell))
    knife_empty = on_knife < 0
    knife_plate = on_knife >= NUM_FOODS
    knife_chopped = _is_chopped_food(kit, on_knife)
    knife_raw = _is_unchopped_food(kit, on_knife)
    plate_here = _plate_at(kit, cell) + NUM_FOODS
    plate_foods = kit.in_plate == hand - NUM_FOODS
    full = hand_plate & jnp.all(plate_foods)

    at_food, at_plate, at_knife = food_here >= 0, code == PLATE, code == KNIFE
    case = jnp.select(
        [
            empty & at_food,
            empty & at_plate,
            empty & at_knife & (knife_plate | knife_chopped),
            empty & at_knife & knife_raw,
            ~empty & (code == COUNTER),
            ~empty & at_plate & hand_chopped,
            ~empty & at_knife & knife_empty,
            hand_plate & at_knife & knife_chopped,
            hand_chopped & at_knife & knife_plate,
            hand_plate & at_food & _is_chopped_food(kit, food_here),
            ~empty & (code == DELIVERY) & full,
            ~empty & (code == DELIVERY),
        ],
        [
            PICK_COUNTER, PICK_COUNTER, PICK_KNIFE, CHOP, PUT_COUNTER, FOOD_TO_PLATE,
            PUT_KNIFE, PLATE_TAKES_KNIFE_FOOD, FOOD_TAKES_KNIFE_PLATE,
            PLATE_TAKES_COUNTER_FOOD, SERVE, WRONG,
        ],  # fmt: skip
        NOTHING,
    )
    item = jnp.select([at_food, at_plate, at_knife], [food_here, plate_here, on_knife], -1)
    return case.astype(jnp.int32), item.astype(jnp.int32)


_START_ITEM = np.full((SIZE, SIZE), -1, np.int32)  # item starting at each cell, -1 for none
_START_ITEM[ITEM_START[:, 0], ITEM_START[:, 1]] = np.arange(NUM_ITEMS)


def _reset_items(kit: Kitchen, reset: Array) -> Kitchen:
    """Send the items flagged in ``reset [5]`` back to their start cells, unchopped and out of
    any plate; G at those cells is overwritten with their codes (spec §5.3)."""
    start = jnp.asarray(ITEM_START)
    reset = materialize(reset)
    at_start = functools.reduce(jnp.logical_or, [(_START_ITEM == e) & reset[e] for e in range(NUM_ITEMS)])
    food_reset = reset[:NUM_FOODS]
    return kit.replace(
        grid=jnp.where(at_start, jnp.asarray(ITEM_CODE)[_START_ITEM], kit.grid),
        item_pos=jnp.where(reset[:, None], start, kit.item_pos),
        chop=jnp.where(food_reset, 0, kit.chop),
        in_plate=jnp.where(food_reset, -1, kit.in_plate),
    )


def _interact(kit: Kitchen, i: Array, cell: Array) -> tuple[Kitchen, Array, Array]:
    """Apply agent i's interaction with ``cell``; return (kitchen, reward change, served)."""
    case, item = _interaction_case(kit, i, cell)
    hand = kit.held[i]
    k = _knife_index(cell)
    is_ = lambda *cases: jnp.any(case == jnp.array(cases))  # noqa: E731
    takes = is_(PICK_COUNTER, PICK_KNIFE, FOOD_TAKES_KNIFE_PLATE)
    gives = is_(PUT_COUNTER, FOOD_TO_PLATE, PUT_KNIFE, SERVE, WRONG)
    held = _put(kit.held, i, jnp.where(takes, item, jnp.where(gives, -1, hand)))
    cell_code = jnp.select(
        [is_(PICK_COUNTER, PLATE_TAKES_COUNTER_FOOD), case == PUT_COUNTER],
        [COUNTER, jnp.asarray(ITEM_CODE)[jnp.clip(hand, 0, NUM_ITEMS - 1)]],
        _cell(kit.grid, cell),
    )
    knife = jnp.select(
        [is_(PICK_KNIFE, PLATE_TAKES_KNIFE_FOOD, FOOD_TAKES_KNIFE_PLATE), case == PUT_KNIFE],
        [-1, hand],
        _get(kit.knife, k),
    )
    # A food joins a plate: the hand's food into the item plate, or the item food into the hand's.
    food_in_hand = is_(FOOD_TO_PLATE, FOOD_TAKES_KNIFE_PLATE)
    merges = food_in_hand | is_(PLATE_TAKES_KNIFE_FOOD, PLATE_TAKES_COUNTER_FOOD)
    food = jnp.clip(jnp.where(food_in_hand, hand, item), 0, NUM_FOODS - 1)
    plate = jnp.where(food_in_hand, item, hand) - NUM_FOODS
    in_plate = _put(kit.in_plate, food, jnp.where(merges, plate, _get(kit.in_plate, food)))
    chop_food = jnp.clip(item, 0, NUM_FOODS - 1)
    chops = case == CHOP
    count = kit.chop[chop_food] + chops
    placed = is_(PUT_COUNTER, PUT_KNIFE, SERVE)
    hand_item = jnp.clip(hand, 0, NUM_ITEMS - 1)
    item_pos = _put(kit.item_pos, hand_item, jnp.where(placed, cell, _get(kit.item_pos, hand_item)))
    kit = kit.replace(
        grid=_set(kit.grid, cell, materialize(cell_code)),
        held=held,
        knife=_put(kit.knife, k, knife),
        in_plate=in_plate,
        chop=_put(kit.chop, chop_food, count),
        item_pos=item_pos,
    )
    # A wrong delivery sends the carried item (and a carried plate's foods) back to the start.
    items = jnp.arange(NUM_ITEMS)
    plate_foods = jnp.concatenate([kit.in_plate == hand - NUM_FOODS, jnp.zeros(2, bool)])
    reset = (case == WRONG) & ((items == hand) | (plate_foods & (hand >= NUM_FOODS)))
    kit = _reset_items(kit, reset)
    reward = jnp.select(
        [chops & (count == CHOPPED), case == SERVE, case == WRONG], [10.0, 200.0, -5.0], 0.0
    )
    return kit, reward.astype(jnp.float32), case == SERVE


def transition(kit: Kitchen, actions: Array) -> tuple[Kitchen, Array, Array]:
    """One primitive step (spec §5); returns the new kitchen, the team reward, and whether the
    salad was served.

    The spec resolves agents in repeated passes in index order. An agent interacts iff it moves
    against a cell that is neither floor nor an agent; moves never change such cells and
    interacting agents never move, so the interactions are exactly those decided at the start
    of the step, applied in agent order, and they commute with the walking. The walking is then
    resolved by the passes alone (stays and interactions settle at once). Three passes always
    suffice: no three grid cells are mutually adjacent, so every pass settles at least one agent
    (the head of each chain of agents walking into each other).
    """
    dirs = jnp.asarray(DIRS)
    targets = kit.agent_pos + dirs[actions]
    codes = _cell(kit.grid, targets)
    moving = actions < STAY
    interacts = moving & (codes != FLOOR) & (codes != AGENT)

    reward, served = jnp.float32(-0.1), jnp.bool_(False)
    for i in range(NUM_AGENTS):  # unrolled: static agent indices, one fused computation
        new, dr, srv = _interact(kit, i, targets[i])
        kit = materialize(jax.tree.map(lambda a, b: jnp.where(interacts[i], a, b), new, kit))
        reward, served = reward + jnp.where(interacts[i], dr, 0.0), served | (interacts[i] & srv)

    # The walking changes the grid only by moving agent codes, which always lie exactly on the
    # agents' cells: it is resolved on the positions and the grid without agents, then the
    # agents are written back.
    ground = jnp.where(kit.grid == AGENT, FLOOR, kit.grid)

    def slot(n: int, carry: tuple) -> tuple:
        pos, moved = carry
        i = n % NUM_AGENTS
        active = ~moved[i]
        here, target = pos[i], pos[i] + dirs[actions[i]]
        others = _same(pos, target) & (jnp.arange(NUM_AGENTS) != i)
        walk = active & (_cell(ground, target) == FLOOR) & ~jnp.any(others)
        j = jnp.argmax(others)
        waits = active & jnp.any(others) & ~_get(moved, j)
        swap = waits & _get(moving, j) & _same(_get(pos, j) + dirs[_get(actions, j)], here)
        pos = jnp.where(walk | swap, pos.at[i].set(target), pos)
        pos = jnp.where(swap, _put(pos, j, here), pos)
        moved = jnp.where(active, moved.at[i].set(~waits | swap), moved)
        moved = jnp.where(swap, _put(moved, j, True), moved)
        return pos, moved

    carry = (kit.agent_pos, ~moving | interacts)
    for n in range(3 * NUM_AGENTS):
        carry = slot(n, carry)
    pos = materialize(carry[0])
    grid = jnp.where(jnp.any(_onehot_cell(pos), axis=0), AGENT, ground)
    return materialize(sync_positions(kit.replace(grid=grid, agent_pos=pos))), reward, served


# ------------------------------------------------------------------------------ beliefs (§6)
def update_beliefs(
    kit: Kitchen, belief_pos: Array, belief_status: Array
) -> tuple[Array, Array, Array]:
    """Each agent's memory after a step; also returns the visibility masks ``[3, 11]``."""
    truth = true_positions(kit)
    status = jnp.asarray(_STATUS)[kit.chop]
    start = jnp.asarray(ENTITY_START)

    def one(own: Array, bpos: Array, bstat: Array) -> tuple[Array, Array, Array]:
        seen = _in_view(truth, own)
        checked = _in_view(bpos, own)
        pos = jnp.where(seen[:, None], truth, jnp.where(checked[:, None], start, bpos))
        stat = jnp.where(seen[:NUM_FOODS], status, bstat * _DECAY)
        return pos, stat, seen

    return jax.vmap(one)(kit.agent_pos, belief_pos, belief_status)


def belief_map(layout: Array, bpos: Array) -> Array:
    """Agent's belief map M_i: entity codes written over the static layout in entity order
    (a later entity hides an earlier one on the same cell)."""
    flat = materialize(_flat(bpos))
    codes = layout
    for e in range(NUM_ENTITIES):  # unrolled writes: elementwise, fused under vmap
        codes = jnp.where(jnp.asarray(_FLAT) == flat[e], ENTITY_CODE[e], codes)
    return codes


def macro_observations(kit: Kitchen) -> Array:
    """``[3, 32]`` masked true vectors Z_i (spec §7)."""
    truth = true_positions(kit)
    status = jnp.asarray(_STATUS)[kit.chop]
    seen = jax.vmap(lambda own: _in_view(truth, own))(kit.agent_pos)
    return jax.vmap(lambda m: encode(truth, status, m))(seen)


# ------------------------------------------------------------------------ the environment
class Overcooked(MacroEnv[OvercookedState]):
    """Overcooked salad task on map A or B; see the module docstring."""

    def __init__(self, map_name: str = "A", primitive: bool = False, horizon: int = 200):
        map_name = map_name.upper()
        if map_name not in ("A", "B"):
            raise ValueError(f"unknown Overcooked map {map_name!r}; use 'A' or 'B'")
        self.map_name = map_name
        self.name = f"overcooked-{map_name.lower()}"
        self.num_agents = NUM_AGENTS
        self.obs_sizes = (OBS_SIZE,) * NUM_AGENTS
        self.state_size = OBS_SIZE
        self.horizon = int(horizon)
        self.primitive = bool(primitive)
        self.discount = 0.99
        self.optimal_return = 180.4713 if map_name == "A" else 160.5525
        self.has_counter = map_name == "B"
        self.move_base = M_COUNTER + 1 if self.has_counter else M_COUNTER
        macro_names = _COMMON_NAMES + (("go to counter",) if self.has_counter else ()) + _MOVE_NAMES
        names = PRIMITIVE_NAMES if self.primitive else macro_names
        self.action_names = (names,) * NUM_AGENTS
        self.num_actions = (len(names),) * NUM_AGENTS
        self._layout = static_layout(map_name)
        self._grid0 = initial_grid(map_name)
        self._table = load_table(map_name)

    # --------------------------------------------------------------------------- reset/step
    def reset_env(self, key: Array) -> tuple[OvercookedState, Array]:
        del key  # the env is deterministic (spec §3)
        kit = Kitchen(
            grid=jnp.asarray(self._grid0),
            agent_pos=jnp.asarray(AGENT_START),
            held=jnp.full((NUM_AGENTS,), -1, jnp.int32),
            item_pos=jnp.asarray(ITEM_START),
            chop=jnp.zeros((NUM_FOODS,), jnp.int32),
            in_plate=jnp.full((NUM_FOODS,), -1, jnp.int32),
            knife=jnp.full((2,), -1, jnp.int32),
        )
        truth = jnp.broadcast_to(true_positions(kit), (NUM_AGENTS, NUM_ENTITIES, 2))
        bpos, bstat, _ = update_beliefs(kit, truth, jnp.zeros((NUM_AGENTS, NUM_FOODS)))
        state = OvercookedState(
            kitchen=kit,
            belief_pos=bpos,
            belief_status=bstat,
            macro=jnp.zeros((NUM_AGENTS,), jnp.int32),
            chop_count=jnp.zeros((NUM_AGENTS,), jnp.int32),
            obs=macro_observations(kit),
            last_action=jnp.full((NUM_AGENTS,), STAY, jnp.int32),
        )
        return state, self._observe(state)

    def step_env(
        self, key: Array, state: OvercookedState, actions: Array, free: Array
    ) -> tuple[OvercookedState, StepResult]:
        del key
        actions = jnp.asarray(actions, jnp.int32)
        if self.primitive:
            return self._primitive_step(state, jnp.clip(actions, 0, STAY))
        return self._macro_step(state, actions, jnp.asarray(free, bool))

    def _primitive_step(
        self, state: OvercookedState, actions: Array
    ) -> tuple[OvercookedState, StepResult]:
        kit, reward, served = transition(state.kitchen, actions)
        bpos, bstat, _ = update_beliefs(kit, state.belief_pos, state.belief_status)
        state = state.replace(
            kitchen=kit, belief_pos=bpos, belief_status=bstat, last_action=actions
        )
        done = jnp.ones((NUM_AGENTS,), bool)
        return state, StepResult(self._observe(state), reward, served, done, actions)

    def _macro_step(
        self, state: OvercookedState, requests: Array, free: Array
    ) -> tuple[OvercookedState, StepResult]:
        macro = jnp.where(free, jnp.clip(requests, 0, self.num_actions[0] - 1), state.macro)
        state = state.replace(macro=macro)
        kit = state.kitchen
        mates = state.belief_pos[np.arange(NUM_AGENTS)[:, None], MATES]  # [3, 2, 2]
        prim, done, chop_count = jax.vmap(self._decide, in_axes=(None, 0, 0, 0, 0, 0, 0))(
            kit, macro, kit.agent_pos, kit.held, state.chop_count, state.belief_pos, mates
        )
        kit, reward, served = transition(state.kitchen, prim)
        bpos, bstat, _ = update_beliefs(kit, state.belief_pos, state.belief_status)
        state = state.replace(
            kitchen=kit, belief_pos=bpos, belief_status=bstat, chop_count=chop_count,
            last_action=prim,
        )  # fmt: skip
        ends = jax.vmap(self._ends_after_step, in_axes=(None, 0, 0, 0, 0))
        done = materialize(done | ends(kit, macro, kit.agent_pos, kit.held, bpos))
        obs = jnp.where(done[:, None], macro_observations(kit), state.obs)
        state = state.replace(obs=obs)
        return state, StepResult(obs, reward, served, done, macro)

    def _observe(self, state: OvercookedState) -> Array:
        """Memory vectors B_i (primitive variant) or the stored Z_i (macro variant)."""
        if not self.primitive:
            return state.obs
        every = jnp.ones((NUM_ENTITIES,), bool)
        return jax.vmap(lambda p, s: encode(p, s, every))(state.belief_pos, state.belief_status)

    def global_state(self, state: OvercookedState) -> Array:
        kit = state.kitchen
        status = jnp.asarray(_STATUS)[kit.chop]
        return encode(true_positions(kit), status, jnp.ones((NUM_ENTITIES,), bool))

    # ------------------------------------------------------------------ macro-actions (§9)
    def _target(self, m: Array, bpos: Array, bmap: Array) -> tuple[Array, Array]:
        """Navigation target of macro ``m`` for an agent with beliefs ``bpos`` and belief map
        ``bmap`` and, for go-to-counter, whether one exists."""
        item = jnp.clip(m - M_GET_TOMATO, 0, NUM_ITEMS - 1)
        free_counter = bmap[jnp.asarray(COUNTER_ROWS), 3] == COUNTER
        row = jnp.asarray(COUNTER_ROWS)[jnp.argmax(free_counter)]
        target = jnp.select(
            [m <= M_GET_PLATE2, m <= M_KNIFE2, m == M_DELIVER],
            [
                _get(bpos, item),
                jnp.stack([m - M_KNIFE1 + 1, jnp.int32(0)]),
                jnp.asarray(DELIVERY_CELL),
            ],
            jnp.stack([row, jnp.int32(3)]),
        )
        return target.astype(jnp.int32), jnp.any(free_counter)

    def _decide(
        self, kit: Kitchen, m: Array, pos: Array, hand: Array, k: Array, bpos: Array, mates: Array
    ) -> tuple[Array, Array, Array]:
        """Compute phase (§9.1-9.3) of one agent (macro ``m``, cell ``pos``, held item ``hand``,
        chop counter ``k``, beliefs ``bpos``, believed teammate cells ``mates``): its primitive
        action, whether its macro ends now, and its new chop counter; uses the state at the end
        of the previous step."""
        bmap = materialize(belief_map(jnp.asarray(self._layout), bpos))
        dirs = jnp.asarray(DIRS)

        is_food = (m >= M_GET_TOMATO) & (m <= M_GET_ONION)
        is_plate = (m == M_GET_PLATE1) | (m == M_GET_PLATE2)
        is_knife = (m == M_KNIFE1) | (m == M_KNIFE2)
        is_deliver = m == M_DELIVER
        is_counter = (m == M_COUNTER) & self.has_counter
        is_nav = is_food | is_plate | is_knife | is_deliver
        is_move = m >= self.move_base

        target, counter_found = self._target(m, bpos, bmap)
        adjacent = _dist(pos, target) == 1
        t_view = _in_view(target, pos)
        item = jnp.clip(m - M_GET_TOMATO, 0, NUM_ITEMS - 1)
        stale = ~_same(target, _get(kit.item_pos, item))
        on_knife = _get(kit.knife, _knife_index(target))
        raw_on_board = (_cell(kit.grid, target) == KNIFE) & _is_unchopped_food(kit, on_knife)
        teammate_at_21 = bmap[2, 1] == AGENT

        # Navigation macros (§9.3): the first matching rule decides. Next to the target, the
        # reference's independent checks (applied in sequence, so any of them) turn the move
        # into a stay; a chopped food carried to a plate keeps the macro running.
        holds_food = (hand >= 0) & (hand < NUM_FOODS)
        adj_stay = (
            (is_plate & holds_food & ~_is_chopped_food(kit, hand))
            | (is_knife & (hand < 0))
            | (is_food & raw_on_board)
            | ((is_food | is_plate) & stale)
        )
        plate_drop = is_plate & adjacent & _is_chopped_food(kit, hand)
        rules = [
            is_deliver & _same(pos, jnp.array([1, 1])) & teammate_at_21,
            is_food & t_view & jnp.any(_same(kit.item_pos[NUM_FOODS:], target)),
            _same(target, jnp.array([1, 0])) & _same(pos, jnp.array([3, 1])) & teammate_at_21,
            (_cell(bmap, target) == AGENT) & t_view,
        ]
        # The planned move is only needed where neither a rule nor a stay next to the target
        # decides (so the planner's exact search, when the table does not apply, runs less).
        path_unused = functools.reduce(jnp.logical_or, rules) | (adjacent & adj_stay)
        wants_path = (is_nav & ~path_unused) | (is_counter & counter_found)
        path = plan(jnp.asarray(self._table), jnp.asarray(self._layout), bmap, pos, target, mates, wants_path)
        nav_done = (path == STAY) | adjacent
        nav_action = jnp.where(adjacent & adj_stay, STAY, path)
        nav_a = jnp.select(rules, [0, STAY, 0, STAY], nav_action)
        nav_end = jnp.select(rules, [False, True, False, True], nav_done & ~plate_drop)

        # Go to counter (§9.3, map B).
        counter_a = jnp.where(counter_found, path, STAY)
        counter_end = ~counter_found | adjacent

        # Chop (§9.2): first neighbour (right, down, left, up) that is a board with a raw food.
        nbs = pos[None, :] + dirs[:4]
        boards = jnp.where(nbs[:, 0] <= 1, kit.knife[0], kit.knife[1])  # knife at row 1 or 2
        choppable = (_cell(kit.grid, nbs) == KNIFE) & jax.vmap(
            lambda x: _is_unchopped_food(kit, x)
        )(boards)
        chop_dir = jnp.argmax(choppable).astype(jnp.int32)
        can_chop = jnp.any(choppable)
        chop_end = ~can_chop | (k + 1 >= CHOPPED)
        new_k = jnp.where(m == M_CHOP, jnp.where(can_chop, (k + 1) % CHOPPED, k), k)

        # One-step moves (§9.1): only into believed floor.
        move_dir = jnp.clip(m - self.move_base, 0, 3)
        move_a = jnp.where(_cell(bmap, pos + dirs[move_dir]) == FLOOR, move_dir, STAY)

        action = jnp.select(
            [is_nav, is_counter, m == M_CHOP, is_move],
            [nav_a, counter_a, jnp.where(can_chop, chop_dir, STAY), move_a],
            STAY,
        )
        done = jnp.select([is_nav, is_counter, m == M_CHOP], [nav_end, counter_end, chop_end], True)
        return action.astype(jnp.int32), done, new_k.astype(jnp.int32)

    def _ends_after_step(self, kit: Kitchen, m: Array, pos: Array, hand: Array, bpos: Array) -> Array:
        """Post-step checks (§9.5) of one agent with the new positions and beliefs (applied to
        busy agents)."""
        empty = hand < 0
        is_food = (m >= M_GET_TOMATO) & (m <= M_GET_ONION)
        is_plate = (m == M_GET_PLATE1) | (m == M_GET_PLATE2)
        item = jnp.clip(m - M_GET_TOMATO, 0, NUM_ITEMS - 1)
        target = _get(bpos, item)
        knife_cell = jnp.stack([m - M_KNIFE1 + 1, jnp.int32(0)])
        raw_on_board = (_cell(kit.grid, target) == KNIFE) & _is_unchopped_food(
            kit, _get(kit.knife, _knife_index(target))
        )
        return (
            (((m == M_KNIFE1) | (m == M_KNIFE2)) & empty & (_dist(pos, knife_cell) == 1))
            | (is_food & (_dist(pos, target) == 1) & raw_on_board)
            | ((m == M_DELIVER) & empty & (_dist(pos, jnp.asarray(DELIVERY_CELL)) == 1))
            | ((is_food | is_plate) & ~_same(target, _get(kit.item_pos, item)))
        )

    # ------------------------------------------------------------------ rendering, policies
    def render(self, state: EnvState) -> np.ndarray:
        from macmarl.envs.overcooked.render import draw_kitchen

        return draw_kitchen(jax.tree.map(np.asarray, state.inner), self._layout, state)

    def optimal_policy(self) -> Policy:
        """The spec's best known schedules (§14); primitive variant: their primitive actions."""
        if self.primitive:
            return ScheduledPolicy([parse_primitive(p) for p in OPTIMAL_PRIMITIVE[self.map_name]])
        return ScheduledPolicy(OPTIMAL_SCHEDULES[self.map_name])


def _expand(spec: list[tuple[int, int]]) -> list[int]:
    """(macro, repeat) pairs to a flat schedule."""
    return [m for m, n in spec for _ in range(n)]


# Map A: 10 right, 11 down, 12 left, 13 up. Map B: 10 go to counter, 11 right, 12 down, 14 up.
OPTIMAL_SCHEDULES: dict[str, list[list[int]]] = {
    "A": [
        [M_GET_ONION, M_KNIFE2, M_CHOP, M_KNIFE1, M_CHOP, 10, 10, M_STAY],
        [M_GET_TOMATO, M_KNIFE1, M_GET_LETTUCE, M_KNIFE2, M_CHOP, 10, M_STAY],
        [M_GET_PLATE1, M_KNIFE2, 11, 10, M_KNIFE1, M_KNIFE2, M_DELIVER, M_STAY],
    ],
    "B": [
        _expand(
            [(12, 2), (M_STAY, 4), (M_GET_TOMATO, 1), (M_KNIFE2, 1), (M_CHOP, 1),
             (M_GET_TOMATO, 1), (12, 1), (11, 1), (M_STAY, 11), (M_GET_PLATE1, 1),
             (M_KNIFE1, 1), (M_KNIFE2, 1), (M_DELIVER, 1), (M_STAY, 1)]
        ),  # fmt: skip
        [M_GET_TOMATO, M_COUNTER, M_GET_ONION, M_COUNTER, M_GET_PLATE1, M_COUNTER,
         M_GET_LETTUCE, M_COUNTER, M_STAY],  # fmt: skip
        _expand(
            [(14, 1), (M_STAY, 7), (14, 1), (M_STAY, 3), (M_GET_ONION, 1), (M_KNIFE1, 1),
             (M_CHOP, 1), (11, 1), (12, 1), (M_STAY, 5), (M_GET_LETTUCE, 1), (M_KNIFE2, 1),
             (M_CHOP, 1), (11, 1), (M_STAY, 1)]
        ),  # fmt: skip
    ],
}


# The primitive actions the macro env applies while running those schedules (R D L U S per
# step, until the delivery); replayed in the primitive env they give the same trajectory and
# return (spec §13 S8 lists map A's; tests check both against the macro runs).
OPTIMAL_PRIMITIVE: dict[str, list[str]] = {
    "A": ["DRRRRLLLLLLLLULLLRRSSSSSS", "RULLLLLRRRRRDLLLLLLLLRSSS", "RRRRUULLLULLLLLDRUULLDLDL"],
    "B": [
        "DDSSSSRULLLLLLDRSSSSSSSSSSSRRUULLDLDL",
        "RUDDLLURRDLLDDRRUULLUURRDLLSSSSSSSSSS",
        "USSSSSSSUSSSRUULLLLLRDSSSSSRLLLLLRSSS",
    ],
}


def parse_primitive(plan: str) -> list[int]:
    """``"RDLUS"`` letters to primitive action ids, with a final stay that repeats."""
    return ["RDLUS".index(ch) for ch in plan] + [STAY]


register("overcooked-a", Overcooked, map_name="A")
register("overcooked-b", Overcooked, map_name="B")
