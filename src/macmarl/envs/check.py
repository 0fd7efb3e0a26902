"""``check_env``: test any environment (yours too) against the macro-action contract."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from macmarl.envs.core import MacroEnv, TimeStep, random_actions


class EnvCheckError(AssertionError):
    """The environment breaks the contract; the message lists every problem found."""


_FIELDS: dict[str, tuple[str, Any]] = {
    # field: (shape spec, dtype kind)
    "obs": ("N,max_obs", np.floating),
    "state": ("state_size", np.floating),
    "reward": ("", np.floating),
    "done": ("", np.bool_),
    "terminal": ("", np.bool_),
    "mac_done": ("N", np.bool_),
    "cur_mac": ("N", np.integer),
    "avail": ("N,max_actions", np.bool_),
}


def _static_problems(env: MacroEnv) -> list[str]:
    problems = []
    for attr in ("name", "num_agents", "obs_sizes", "num_actions", "state_size", "horizon",
                 "action_names", "primitive"):
        if not hasattr(env, attr):
            problems.append(f"static attribute `{attr}` is missing; set it in __init__")
    if problems:
        return problems
    n = env.num_agents
    if not isinstance(n, int) or n < 1:
        problems.append(f"num_agents must be a positive int, got {n!r}")
        return problems
    for attr in ("obs_sizes", "num_actions"):
        val = getattr(env, attr)
        if not (isinstance(val, tuple) and len(val) == n and all(isinstance(v, int) and v > 0 for v in val)):
            problems.append(f"`{attr}` must be a tuple of {n} positive ints (one per agent), got {val!r}")
    if not (isinstance(env.horizon, int) and env.horizon > 0):
        problems.append(f"horizon must be a positive int, got {env.horizon!r}")
    names = env.action_names
    if not (isinstance(names, tuple) and len(names) == n):
        problems.append(f"action_names must be a tuple of {n} tuples of names, got {names!r}")
    elif not problems:
        for i, (row, count) in enumerate(zip(names, env.num_actions)):
            if len(row) != count:
                problems.append(f"agent {i} has {count} actions but {len(row)} action_names")
    return problems


def _field_problems(env: MacroEnv, ts: TimeStep, where: str) -> list[str]:
    dims = {"N": env.num_agents, "max_obs": env.max_obs, "state_size": env.state_size,
            "max_actions": env.max_actions}
    problems = []
    for field, (spec, kind) in _FIELDS.items():
        value = np.asarray(getattr(ts, field))
        want = tuple(dims[d] for d in spec.split(",")) if spec else ()
        if value.shape != want:
            problems.append(f"{where}: timestep.{field} has shape {value.shape}, expected {want} ({spec or 'scalar'})")
        if not np.issubdtype(value.dtype, kind):
            problems.append(f"{where}: timestep.{field} has dtype {value.dtype}, expected {kind.__name__}")
    if problems:
        return problems
    obs_pad = ~np.asarray(env.obs_padding_mask)
    if np.any(np.asarray(ts.obs)[obs_pad] != 0):
        problems.append(f"{where}: obs padding beyond obs_sizes must be zero")
    avail = np.asarray(ts.avail)
    if np.any(avail & ~np.asarray(env.action_padding_mask)):
        problems.append(f"{where}: avail marks padded actions (index >= num_actions[i]) as available")
    if not np.all(avail.any(axis=1)):
        problems.append(f"{where}: some agent has no available action: {np.flatnonzero(~avail.any(axis=1)).tolist()}")
    if not np.all(np.isfinite(np.asarray(ts.obs))) or not np.isfinite(float(ts.reward)):
        problems.append(f"{where}: obs or reward is not finite")
    return problems


def _rollout(env: MacroEnv, key: jax.Array, steps: int):
    """Random-action rollout; returns stacked timesteps [steps+1] and actions [steps]."""

    def body(carry, k):
        state, ts = carry
        k_act, k_step = jax.random.split(k)
        acts = random_actions(k_act, ts.avail)
        state, nts = env.step(k_step, state, acts)
        return (state, nts), (nts, acts)

    k0, k1 = jax.random.split(key)
    state, ts = env.reset(k0)
    _, (tss, acts) = jax.lax.scan(body, (state, ts), jax.random.split(k1, steps))
    return jax.tree.map(lambda a, b: jnp.concatenate([a[None], b]), ts, tss), acts


def check_env(env: MacroEnv, seed: int = 0, episodes: int = 3) -> None:
    """Raise :class:`EnvCheckError` naming every way ``env`` breaks the contract.

    Checks static attributes, shapes and dtypes of every timestep field, padding, jit and vmap,
    `mac_done` semantics (all free after reset; a busy agent's observation and `cur_mac` do not
    change; its requested action is ignored; primitive envs finish every action at once), the
    horizon and `terminal`, freezing after the end, and determinism for a fixed key.
    """
    problems = _static_problems(env)
    if problems:
        raise EnvCheckError(_format(env, problems))
    key = jax.random.PRNGKey(seed)
    try:
        state, ts = jax.jit(env.reset)(key)
        problems += _field_problems(env, jax.tree.map(np.asarray, ts), "after reset")
        if not np.all(np.asarray(ts.mac_done)):
            problems.append("after reset: mac_done must be all true (every agent chooses its first action)")
        if problems:
            raise EnvCheckError(_format(env, problems))
        steps = env.horizon + 2
        roll = jax.jit(lambda k: _rollout(env, k, steps))
        keys = jax.random.split(key, episodes)
        for e in range(episodes):
            tss, acts = jax.tree.map(np.asarray, roll(keys[e]))
            problems += _trajectory_problems(env, tss, acts, f"episode {e}")
        again = jax.tree.map(np.asarray, roll(keys[0]))
        first = jax.tree.map(np.asarray, roll(keys[0]))
        if not _tree_equal(again, first):
            problems.append("determinism: two rollouts with the same key differ; draw randomness only from `key`")
        batched = jax.tree.map(np.asarray, jax.jit(jax.vmap(lambda k: _rollout(env, k, steps)))(keys))
        single = [jax.tree.map(np.asarray, roll(k)) for k in keys]
        if not all(_tree_equal(jax.tree.map(lambda x, i=i: x[i], batched), s) for i, s in enumerate(single)):
            problems.append("vmap: vmapped rollouts differ from single ones; avoid Python state and host callbacks")
        problems += _ignores_busy_actions(env, key)
    except EnvCheckError:
        raise
    except Exception as err:  # a trace or shape error inside the env
        problems.append(f"the env fails under jax.jit / lax.scan: {type(err).__name__}: {str(err).splitlines()[0]}")
    if problems:
        raise EnvCheckError(_format(env, problems))


def _trajectory_problems(env: MacroEnv, tss: TimeStep, acts: np.ndarray, where: str) -> list[str]:
    problems: list[str] = []
    T = acts.shape[0]
    for t in range(1, T + 1):
        ts_t = jax.tree.map(lambda x: x[t], tss)
        problems += _field_problems(env, ts_t, f"{where} step {t}")
        if problems:
            return problems
    done, term = tss.done[1:], tss.terminal[1:]
    if np.any(term & ~done):
        problems.append(f"{where}: terminal is true while done is false; terminal implies done")
    if not done[env.horizon - 1]:
        problems.append(f"{where}: the episode is not done after horizon={env.horizon} steps")
    end = int(np.argmax(done))
    if np.any(~done[end:]):
        problems.append(f"{where}: done became false again after the episode ended")
    if end + 1 < T:
        if np.any(tss.reward[end + 2:] != 0):
            problems.append(f"{where}: reward is non-zero after the episode ended")
        for field in ("obs", "state", "mac_done", "cur_mac"):
            arr = getattr(tss, field)
            if np.any(arr[end + 2:] != arr[end + 1]):
                problems.append(f"{where}: timestep.{field} changes after the episode ended")
    for t in range(1, end + 2):
        prev_free, free = tss.mac_done[t - 1], tss.mac_done[t]
        if env.primitive and not np.all(free):
            problems.append(f"{where} step {t}: a primitive env must report mac_done true for every agent")
            break
        chosen = np.where(prev_free, acts[t - 1], tss.cur_mac[t - 1])
        bad = np.flatnonzero(tss.cur_mac[t] != chosen)
        if bad.size:
            problems.append(
                f"{where} step {t}: cur_mac of agent(s) {bad.tolist()} is {tss.cur_mac[t][bad].tolist()}, "
                f"expected {chosen[bad].tolist()} (the new action for free agents, the running one for busy agents)"
            )
            break
        still = ~free
        running = np.flatnonzero(still & np.any(tss.obs[t] != tss.obs[t - 1], axis=-1))
        if running.size:
            problems.append(
                f"{where} step {t}: obs of busy agent(s) {running.tolist()} changed; a macro-observation "
                "must stay unchanged until the agent's macro-action ends"
            )
            break
    return problems


def _ignores_busy_actions(env: MacroEnv, key: jax.Array) -> list[str]:
    """Stepping with different requests for busy agents must give identical results."""
    reset, step = jax.jit(env.reset), jax.jit(env.step)
    state, ts = reset(key)
    for t in range(env.horizon):
        key, k_act, k_alt, k_step = jax.random.split(key, 4)
        acts = random_actions(k_act, ts.avail)
        alt = jnp.where(ts.mac_done, acts, random_actions(k_alt, ts.avail))
        s1, ts1 = step(k_step, state, acts)
        s2, ts2 = step(k_step, state, alt)
        if not _tree_equal(jax.tree.map(np.asarray, ts1), jax.tree.map(np.asarray, ts2)):
            return [f"step {t + 1}: the action given to a busy agent changed the result; ignore actions of "
                    "agents whose macro-action is still running"]
        state, ts = s1, ts1
        if bool(ts.done):
            break
    return []


def _tree_equal(a: Any, b: Any) -> bool:
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    return len(la) == len(lb) and all(np.array_equal(x, y) for x, y in zip(la, lb))


def _format(env: MacroEnv, problems: list[str]) -> str:
    name = getattr(env, "name", type(env).__name__)
    lines = "\n".join(f"  - {p}" for p in dict.fromkeys(problems))
    return f"{name} breaks the macmarl env contract:\n{lines}"
