"""A tiny user-defined macro-action environment, written only against the public contract.

Two workers each pick a job: 0 "rest" (1 step), 1 "short job" (2 steps), 2 "long job" (3 steps).
A finished job pays +1 (short) or +3 (long); the task ends when the team has earned 6.
Each worker observes [fraction of the target earned, one-hot of its last finished action].
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from macmarl.collect import Episode
from macmarl.envs.core import MacroEnv, StepResult

DURATION = jnp.array([1, 2, 3])
PAYOFF = jnp.array([0.0, 1.0, 3.0])


@struct.dataclass
class ToyState:
    job: jax.Array  # [2] running job
    left: jax.Array  # [2] steps left of it
    earned: jax.Array  # [] team earnings
    obs: jax.Array  # [2, 4] last macro-observations


class Workers(MacroEnv):
    def __init__(self, horizon: int = 12, primitive: bool = False):
        self.name = "toy-workers"
        self.num_agents = 2
        self.obs_sizes = (4, 4)
        self.num_actions = (3, 3)
        self.state_size = 5
        self.horizon = horizon
        self.action_names = (("rest", "short", "long"),) * 2
        self.primitive = primitive
        self.discount = 0.9

    def _observe(self, earned, last):
        return jnp.concatenate([jnp.full((2, 1), earned / 6.0), jax.nn.one_hot(last, 3)], axis=1)

    def reset_env(self, key):
        s = ToyState(job=jnp.zeros(2, jnp.int32), left=jnp.zeros(2, jnp.int32),
                     earned=jnp.zeros(()), obs=jnp.zeros((2, 4)))
        return s, s.obs

    def step_env(self, key, s, actions, free):
        job = jnp.where(free, actions, s.job)
        left = jnp.where(free, DURATION[job], s.left) - 1
        if self.primitive:
            left = jnp.zeros_like(left)
        finished = left == 0
        earned = s.earned + jnp.sum(jnp.where(finished, PAYOFF[job], 0.0))
        fresh = self._observe(earned, job)
        obs = jnp.where(finished[:, None], fresh, s.obs)
        reward = earned - s.earned
        new = ToyState(job=job, left=left, earned=earned, obs=obs)
        return new, StepResult(obs=obs, reward=reward, terminal=earned >= 6,
                               mac_done=finished, cur_mac=job)

    def global_state(self, s):
        return jnp.concatenate([s.left.astype(jnp.float32), s.job.astype(jnp.float32), s.earned[None]])


def random_episodes(seed: int, lengths: list[int], horizon: int) -> Episode:
    """Random records of :class:`Workers`-shaped episodes (two agents) with ``lengths`` valid steps each, padded to ``horizon`` with
    random (invalid) junk; the last one ends terminally, the others by the time limit."""
    rng = np.random.default_rng(seed)
    B = len(lengths)
    valid = np.arange(horizon)[None, :] < np.asarray(lengths)[:, None]
    done = rng.random((B, horizon, 2)) < 0.4
    term = np.zeros((B, horizon), bool)
    term[-1, lengths[-1] - 1] = True
    f = lambda *s: jnp.asarray(rng.normal(size=s), jnp.float32)  # noqa: E731
    return Episode(obs=f(B, horizon, 2, 4), next_obs=f(B, horizon, 2, 4), state=f(B, horizon, 5),
                   next_state=f(B, horizon, 5), action=jnp.asarray(rng.integers(0, 3, size=(B, horizon, 2)), jnp.int32),
                   mac_done=jnp.asarray(done), reward=jnp.asarray(rng.integers(-3, 4, size=(B, horizon)), jnp.float32),
                   terminal=jnp.asarray(term), valid=jnp.asarray(valid), avail_next=jnp.ones((B, horizon, 2, 3), bool))
