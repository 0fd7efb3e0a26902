"""Collect whole episodes with a policy, as fixed-shape ``[episodes, horizon, ...]`` records.

Every learner stores one record per primitive step (spec §2). Steps after the episode's end
are padding (``valid`` false). Collection stops as soon as every episode of the batch is over,
so short episodes cost little, and every array still has the full horizon length.
"""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp
from flax import struct

from macmarl.batching import masked_while, select_tree
from macmarl.envs.core import MacroEnv, TimeStep

Array = jax.Array
ActFn = Callable[[Any, TimeStep, Array], tuple[Any, Array]]


@struct.dataclass
class Episode:
    """Per-step records of one episode; leading axis = primitive time step ``t``."""

    obs: Array  # [H, N, O] macro-observations held before step t
    next_obs: Array  # [H, N, O] after step t
    state: Array  # [H, S] global state before step t
    next_state: Array  # [H, S] after step t
    action: Array  # [H, N] executed macro-action (cur_mac)
    mac_done: Array  # [H, N] the agent's macro-action ended with step t
    reward: Array  # [H] team reward of step t
    terminal: Array  # [H] the task ended with step t (not the time limit)
    valid: Array  # [H] real step (false = padding after the end)
    avail_next: Array  # [H, N, A] availability after step t

    @property
    def length(self) -> Array:
        return jnp.sum(self.valid, axis=-1)


def empty_episode(env: MacroEnv, ts: TimeStep) -> Episode:
    """All-padding records ``[H, ...]`` shaped after one env's timestep ``ts``."""
    H = env.horizon
    z = lambda x, dtype=None: jnp.zeros((H, *jnp.shape(x)), dtype or jnp.asarray(x).dtype)  # noqa: E731
    return Episode(
        obs=z(ts.obs), next_obs=z(ts.obs), state=z(ts.state), next_state=z(ts.state),
        action=z(ts.cur_mac), mac_done=z(ts.mac_done), reward=z(ts.reward),
        terminal=z(ts.terminal), valid=z(ts.done), avail_next=z(ts.avail),
    )


def step_record(ts: TimeStep, nts: TimeStep) -> dict[str, Array]:
    """The :class:`Episode` fields of one step, from the timesteps before (``ts``) and after
    (``nts``) it (any leading batch axes)."""
    return dict(obs=ts.obs, next_obs=nts.obs, state=ts.state, next_state=nts.state, action=nts.cur_mac,
                mac_done=nts.mac_done, reward=nts.reward, terminal=nts.terminal,
                valid=jnp.ones_like(nts.done), avail_next=nts.avail)


def run_episode(env: MacroEnv, act: ActFn, carry: Any, key: Array) -> tuple[Episode, Any]:
    """One episode with ``act(carry, timestep, key) -> (carry, actions)``; returns its records
    and the policy's final carry."""
    k_reset, key = jax.random.split(key)
    state, ts = env.reset(k_reset)
    ep = empty_episode(env, ts)

    def cond(c: tuple) -> Array:
        t, _, ts, _, _, _ = c
        return (t < env.horizon) & ~ts.done

    def body(c: tuple, active: Array) -> tuple:
        t, state, ts, carry, ep, key = c
        key2, k_act, k_step = jax.random.split(key, 3)
        carry2, actions = act(carry, ts, k_act)
        state2, nts = env.step(k_step, state, actions)
        at = jnp.where(active, t, env.horizon)  # an inactive element writes nothing
        ep = ep.replace(**{k: getattr(ep, k).at[at].set(v, mode="drop") for k, v in step_record(ts, nts).items()})
        t, state, ts, carry, key = select_tree(active, (t + 1, state2, nts, carry2, key2), (t, state, ts, carry, key))
        return t, state, ts, carry, ep, key

    init = (jnp.zeros((), jnp.int32), state, ts, carry, ep, key)
    _, _, _, carry, ep, _ = masked_while(cond, body, init)
    return ep, carry


def collect(env: MacroEnv, act: ActFn, carry0: Any, key: Array, n_envs: int) -> Episode:
    """``n_envs`` episodes run side by side (vmapped): records ``[n_envs, H, ...]``.
    Every episode starts from ``carry0``."""
    run = lambda k: run_episode(env, act, carry0, k)[0]  # noqa: E731
    return jax.vmap(run)(jax.random.split(key, n_envs))


def mean_return(env: MacroEnv, act: ActFn, carry0: Any, key: Array, episodes: int, gamma: float) -> Array:
    """Mean discounted return of ``episodes`` episodes of ``act`` (the evaluation of spec §9)."""
    return jnp.mean(discounted_returns(collect(env, act, carry0, key, episodes), gamma))


def discounted_returns(ep: Episode, gamma: float) -> Array:
    """Evaluation metric: ``sum_t gamma^t r_t`` of each episode (padding has reward 0)."""
    t = jnp.arange(ep.reward.shape[-1])
    return jnp.sum(ep.reward * gamma**t, axis=-1)
