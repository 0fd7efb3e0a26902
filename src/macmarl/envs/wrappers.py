"""Env wrappers that change what agents observe, under the same functional contract.

:class:`LastActionObs` is the actor-critic option ``obs_last_action`` of spec §4: every agent's
observation gets a one-hot of its last *finished* macro-action appended (all zeros before its
first macro-action ends). Because it is an env, acting, replay and learning see the same inputs
with no change to any algorithm.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from macmarl.envs.core import EnvState, MacroEnv, StepResult, pad_obs

Array = jax.Array


@struct.dataclass
class LastActionState:
    inner: Any  # the wrapped domain's state
    last: Array  # [N] int32: each agent's last finished macro-action, -1 before the first


class LastActionObs(MacroEnv):
    """``env`` with agent i's observation extended by ``num_actions[i]`` one-hot entries.

    At step t the appended one-hot is the macro-action whose end was the latest one before t;
    a busy agent's observation therefore keeps showing the action it finished before the running
    one. (The reference appends the *running* action to the next observation of a busy agent;
    only joint-history nets read those entries, and we keep the one rule for every step.)
    """

    def __init__(self, env: MacroEnv):
        self.env = env
        for name in ("name", "num_agents", "num_actions", "state_size", "horizon", "action_names",
                     "primitive", "discount", "optimal_return"):
            setattr(self, name, getattr(env, name))
        self.obs_sizes = tuple(o + a for o, a in zip(env.obs_sizes, env.num_actions))

    def _observe(self, obs: Array, last: Array) -> Array:
        rows = [jnp.concatenate([obs[i, : self.env.obs_sizes[i]],
                                 jax.nn.one_hot(last[i], self.num_actions[i], dtype=jnp.float32)])
                for i in range(self.num_agents)]  # one_hot(-1) is all zeros
        return pad_obs(rows, self.max_obs)

    def reset_env(self, key: Array) -> tuple[LastActionState, Array]:
        inner, obs = self.env.reset_env(key)
        last = jnp.full((self.num_agents,), -1, jnp.int32)
        return LastActionState(inner=inner, last=last), self._observe(obs, last)

    def step_env(self, key: Array, state: LastActionState, actions: Array,
                 free: Array) -> tuple[LastActionState, StepResult]:
        inner, res = self.env.step_env(key, state.inner, actions, free)
        last = jnp.where(jnp.asarray(res.mac_done, bool), jnp.asarray(res.cur_mac, jnp.int32), state.last)
        return LastActionState(inner=inner, last=last), res._replace(obs=self._observe(res.obs, last))

    def global_state(self, state: LastActionState) -> Array:
        return self.env.global_state(state.inner)

    def avail_actions(self, state: LastActionState) -> Array:
        return self.env.avail_actions(state.inner)

    def render(self, state: EnvState) -> Any:
        return self.env.render(state.replace(inner=state.inner.inner))

    def optimal_policy(self) -> Any:
        return self.env.optimal_policy()


__all__ = ["LastActionObs", "LastActionState"]
