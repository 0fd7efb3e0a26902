"""Eager policies for rollouts, rendering and hand-worked test scenarios."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from macmarl.envs.core import TimeStep


class ScheduledPolicy:
    """Gives each agent the next macro-action of its own list whenever it is free;
    the last entry repeats. This is the notation of the specs' worked scenarios."""

    def __init__(self, schedules: Sequence[Sequence[int]]):
        if not schedules or any(len(s) == 0 for s in schedules):
            raise ValueError("every agent needs a non-empty schedule")
        self.schedules = [list(s) for s in schedules]
        self.reset()

    def reset(self) -> None:
        self._next = [0] * len(self.schedules)

    def act(self, timestep: TimeStep) -> np.ndarray:
        free = np.asarray(timestep.mac_done)
        actions = np.zeros(len(self.schedules), np.int32)
        for i, sched in enumerate(self.schedules):
            k = min(self._next[i], len(sched) - 1)
            actions[i] = sched[k]
            if free[i]:
                self._next[i] += 1
        return actions


class RandomPolicy:
    """Uniformly random available actions (NumPy generator, seeded)."""

    def __init__(self, seed: int = 0):
        self._rng = np.random.default_rng(seed)

    def reset(self) -> None:
        pass

    def act(self, timestep: TimeStep) -> np.ndarray:
        avail = np.asarray(timestep.avail)
        return np.array([self._rng.choice(np.flatnonzero(row)) for row in avail], np.int32)
