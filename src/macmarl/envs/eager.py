"""Step an environment from plain Python with NumPy inputs (the slow, checked path)."""

from __future__ import annotations

from typing import Any

import jax
import numpy as np

from macmarl.envs.core import EnvState, MacroEnv, TimeStep
from macmarl.errors import MacmarlError


class ActionError(MacmarlError, ValueError):
    """An action the environment cannot take."""


class EagerEnv:
    """A stateful wrapper: ``reset()`` and ``step(actions)`` return NumPy timesteps.

    Actions are validated: one integer per agent; every agent that is free to choose must
    pick one of its available actions. Entries of busy agents are ignored (use -1).
    """

    def __init__(self, env: MacroEnv, seed: int = 0):
        self.env = env
        self._key = jax.random.PRNGKey(seed)
        self._reset = jax.jit(env.reset)
        self._step = jax.jit(env.step)
        self.state: EnvState | None = None
        self.timestep: TimeStep | None = None

    def _next_key(self) -> jax.Array:
        self._key, sub = jax.random.split(self._key)
        return sub

    def reset(self) -> TimeStep:
        self.state, ts = self._reset(self._next_key())
        self.timestep = jax.tree.map(np.asarray, ts)
        return self.timestep

    def step(self, actions: Any) -> TimeStep:
        if self.timestep is None:
            raise RuntimeError("call reset() before step()")
        acts = self.validate(actions)
        self.state, ts = self._step(self._next_key(), self.state, acts)
        self.timestep = jax.tree.map(np.asarray, ts)
        return self.timestep

    def validate(self, actions: Any) -> np.ndarray:
        """Check ``actions`` against the current timestep; return them as int32 ``[N]``."""
        n = self.env.num_agents
        arr = np.asarray(actions)
        if arr.shape != (n,):
            raise ActionError(
                f"{self.env.name}: expected {n} actions (one per agent), got shape {arr.shape}"
            )
        if not np.issubdtype(arr.dtype, np.integer):
            if not np.all(np.equal(np.mod(arr, 1), 0)):
                raise ActionError(f"{self.env.name}: actions must be integers, got {arr.tolist()}")
        arr = arr.astype(np.int32)
        ts = self.timestep
        for i in np.flatnonzero(ts.mac_done):
            a = int(arr[i])
            count = self.env.num_actions[i]
            if not 0 <= a < count:
                raise ActionError(
                    f"{self.env.name}: action {a} of agent {i} is out of range; "
                    f"agent {i} has actions 0..{count - 1} ({', '.join(self.env.action_names[i])})"
                )
            if not ts.avail[i, a]:
                allowed = np.flatnonzero(ts.avail[i]).tolist()
                raise ActionError(
                    f"{self.env.name}: action {a} of agent {i} is not available now; "
                    f"available: {allowed}"
                )
        return arr
