"""The README's Python API called from plain Python: ``env.reset`` / ``env.step`` without
``jax.jit`` compile once per env, agree with the jitted path, and leave ``jit``/``vmap`` intact."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import macmarl
from macmarl.envs import check_env, make, random_actions, to_pettingzoo  # noqa: F401  (README names)
from toy_env import Workers


def _eager_loop(env, steps: int, seed: int = 0) -> list[float]:
    rng = np.random.default_rng(seed)
    state, ts = env.reset(jax.random.PRNGKey(seed))
    rewards = []
    for t in range(steps):
        avail = np.asarray(ts.avail)
        actions = np.array([rng.choice(np.flatnonzero(row)) for row in avail], np.int32)
        state, ts = env.step(jax.random.PRNGKey(t), state, actions)
        rewards.append(float(ts.reward))
        if bool(ts.done):
            state, ts = env.reset(jax.random.PRNGKey(seed + t + 1))
    return rewards


@pytest.mark.parametrize("name", ["box-pushing-6x6", "warehouse-a", "overcooked-a"])
def test_eager_calls_compile_once_per_env(name):
    env = make(name)
    _eager_loop(env, 60)
    step, reset = env._compiled("_step"), env._compiled("_reset")
    assert step._cache_size() == 1 and reset._cache_size() == 1
    _eager_loop(env, 30, seed=3)  # other keys, numpy and jax inputs: still one executable
    state, ts = env.reset(jax.random.PRNGKey(0))
    env.step(jax.random.PRNGKey(1), state, jnp.zeros(env.num_agents, jnp.int32))
    env.step(jax.random.PRNGKey(1), state, [0] * env.num_agents)
    assert step._cache_size() == 1 and reset._cache_size() == 1


def test_eager_equals_jitted_and_vmapped():
    env = make("box-pushing-6x6")
    key = jax.random.PRNGKey(4)
    state_e, ts_e = env.reset(key)
    state_j, ts_j = jax.jit(env.reset)(key)
    vstep = jax.jit(jax.vmap(env.step))
    for t in range(25):
        acts = random_actions(jax.random.PRNGKey(100 + t), ts_e.avail)
        k = jax.random.PRNGKey(t)
        batched = jax.tree.map(lambda x: x[None], (state_j, acts))
        state_e, ts_e = env.step(k, state_e, acts)
        state_j, ts_j = jax.jit(env.step)(k, state_j, acts)
        _, ts_v = vstep(k[None], *batched)
        for a, b, c in zip(jax.tree.leaves(ts_e), jax.tree.leaves(ts_j), jax.tree.leaves(ts_v)):
            np.testing.assert_array_equal(a, b)
            np.testing.assert_array_equal(a, c[0])


def test_make_shares_one_instance_per_arguments():
    assert make("overcooked-a") is make("overcooked-a")
    assert make("overcooked-a", primitive=True) is make("overcooked-a", primitive=True)
    assert make("overcooked-a") is not make("overcooked-a", primitive=True)
    # options equal to the defaults name the same env as leaving them out
    assert make("overcooked-a", primitive=False) is make("overcooked-a")
    assert make("warehouse-a", scenario="a", primitive=False) is make("warehouse-a")
    assert make("box-pushing-8x8", n=8) is make("box-pushing-8x8")
    assert macmarl.make("box-pushing-8x8", horizon=50).horizon == 50


def test_user_env_gets_the_same_dispatch():
    env = Workers()
    _eager_loop(env, 40)
    assert env._compiled("_step")._cache_size() == 1


@pytest.mark.slow
def test_twenty_thousand_eager_steps():
    """A long plain-Python loop (the README snippet) finishes: no per-call compilation piling
    up executables until the process runs out of memory maps."""
    env = make("box-pushing-6x6")
    rewards = _eager_loop(env, 20_000)
    assert len(rewards) == 20_000 and np.all(np.isfinite(rewards))
    assert env._compiled("_step")._cache_size() == 1
