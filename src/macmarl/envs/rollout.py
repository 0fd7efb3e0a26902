"""Fast jitted rollouts of whole episodes (random policy), and eager ones for any Policy."""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from macmarl.envs.core import MacroEnv, Policy, TimeStep, random_actions
from macmarl.envs.eager import EagerEnv


def random_episode(env: MacroEnv, key: jax.Array) -> TimeStep:
    """One full-horizon episode of uniformly random available actions: timesteps ``[H, ...]``
    after each step (steps after ``done`` are frozen padding with zero reward)."""

    def body(carry, k):
        state, ts = carry
        k_act, k_step = jax.random.split(k)
        state, ts = env.step(k_step, state, random_actions(k_act, ts.avail))
        return (state, ts), ts

    k_reset, k_run = jax.random.split(key)
    carry = env.reset(k_reset)
    _, tss = jax.lax.scan(body, carry, jax.random.split(k_run, env.horizon))
    return tss


def discounted_return(rewards: jax.Array, gamma: float) -> jax.Array:
    """``sum_t gamma^t r_t`` over the last axis."""
    t = jnp.arange(rewards.shape[-1])
    return jnp.sum(rewards * gamma**t, axis=-1)


def random_returns(env: MacroEnv, seed: int, episodes: int) -> np.ndarray:
    """Discounted returns of ``episodes`` random-policy episodes, run vmapped in one call."""
    keys = jax.random.split(jax.random.PRNGKey(seed), episodes)
    run = jax.jit(jax.vmap(lambda k: discounted_return(random_episode(env, k).reward, env.discount)))
    return np.asarray(run(keys))


def play_episode(
    eager: EagerEnv, policy: Policy, on_step: Callable[[EagerEnv], None] | None = None
) -> float:
    """Run one eager episode with ``policy``; return its discounted return.
    ``on_step(eager)`` is called after the reset and after every step (e.g. to draw frames)."""
    env = eager.env
    policy.reset()
    ts = eager.reset()
    if on_step:
        on_step(eager)
    ret, t = 0.0, 0
    while not ts.done:
        ts = eager.step(policy.act(ts))
        ret += env.discount**t * float(ts.reward)
        t += 1
        if on_step:
            on_step(eager)
    return ret


def policy_returns(env: MacroEnv, policy: Policy, seed: int, episodes: int) -> np.ndarray:
    """Discounted returns of an eager policy, one episode after another."""
    eager = EagerEnv(env, seed)
    return np.asarray([play_episode(eager, policy) for _ in range(episodes)])
