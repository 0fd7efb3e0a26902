"""Environment throughput: env steps per second with random macro-actions.

For each env and each number of parallel envs, one jitted ``lax.scan`` over ``vmap(step)``
(finished episodes restart at once) is compiled, then timed after compilation; the eager path
(``EagerEnv``: one jitted step per Python call, NumPy in and out, validated actions) and the
plain-Python ``env.step`` of the README (the env's cached compiled step, no validation) are
timed on the same env. ``--devices 1 2`` also times each batch cut into equal blocks, one
scan per device (on a CPU, host devices side by side). Prints one JSON line per measurement and
a Markdown table at the end.

    python benchmarks/env_throughput.py box-pushing-6x6 box-pushing-14x14 --batch 1 256 4096
    python benchmarks/env_throughput.py overcooked-a --batch 4096 --devices 1 2
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import time

import jax
import jax.numpy as jnp
import numpy as np

import macmarl
from macmarl import devices as seed_devices
from macmarl.envs import make, random_actions
from macmarl.envs.eager import EagerEnv


def batched_runner(env, n_envs: int, steps: int):
    """A jitted function running ``steps`` steps of ``n_envs`` envs with random actions."""

    def one_step(carry, key, actions):
        state, ts = carry
        k_step, k_reset = jax.random.split(key)
        state, ts = env.step(k_step, state, actions)
        fresh = env.reset(k_reset)
        state, ts = jax.tree.map(lambda a, b: jnp.where(ts.done, a, b), fresh, (state, ts))
        return (state, ts), ts.reward

    def batch_step(carry, key):
        k_act, k_env = jax.random.split(key)
        actions = random_actions(k_act, carry[1].avail)  # one draw for the whole batch
        return jax.vmap(one_step)(carry, jax.random.split(k_env, n_envs), actions)

    def run(key):
        k0, k1 = jax.random.split(key)
        carry = jax.vmap(env.reset)(jax.random.split(k0, n_envs))
        _, rewards = jax.lax.scan(batch_step, carry, jax.random.split(k1, steps))
        return rewards.sum()

    return jax.jit(run)


def measure_batched(env, n_envs: int, min_seconds: float, devices: int = 1) -> dict:
    """``n_envs`` envs in ``devices`` equal blocks, each block one scan on its own device."""
    steps = max(64, min(4096, 2_000_000 // max(n_envs, 1)))
    run = batched_runner(env, n_envs // devices, steps)
    keys = jax.random.PRNGKey
    if devices > 1:
        run = seed_devices.over_seeds(run, devices, devices)
        keys = lambda i: jax.random.split(jax.random.PRNGKey(i), devices)  # noqa: E731
    t = time.perf_counter()
    run(keys(0)).block_until_ready()
    compile_s = time.perf_counter() - t
    reps, elapsed = 0, 0.0
    while elapsed < min_seconds:
        t = time.perf_counter()
        run(keys(reps + 1)).block_until_ready()
        elapsed += time.perf_counter() - t
        reps += 1
    return {"mode": "jit+vmap" if devices == 1 else f"jit+vmap, {devices} devices", "n_envs": n_envs,
            "steps_per_s": reps * steps * n_envs / elapsed, "compile_s": compile_s}


def measure_eager(env, min_seconds: float) -> dict:
    eager = EagerEnv(env, seed=0)
    rng = np.random.default_rng(0)
    ts = eager.reset()
    eager.step(np.zeros(env.num_agents, np.int32))  # compile
    ts = eager.reset()
    count, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < min_seconds:
        actions = np.array([rng.choice(np.flatnonzero(row)) for row in ts.avail], np.int32)
        ts = eager.step(actions)
        count += 1
        if ts.done:
            ts = eager.reset()
    return {"mode": "eager", "n_envs": 1, "steps_per_s": count / (time.perf_counter() - t0), "compile_s": None}


def measure_plain_step(env, min_seconds: float) -> dict:
    """``env.reset`` / ``env.step`` called from plain Python, as in the README (no ``jax.jit``
    by the caller): the env's own cached compiled step, JAX arrays in and out, no validation."""
    rng = np.random.default_rng(0)
    state, ts = env.reset(jax.random.PRNGKey(0))
    env.step(jax.random.PRNGKey(0), state, np.zeros(env.num_agents, np.int32))  # compile
    keys = jax.random.split(jax.random.PRNGKey(1), 4096)
    count, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < min_seconds:
        avail = np.asarray(ts.avail)
        actions = np.array([rng.choice(np.flatnonzero(row)) for row in avail], np.int32)
        state, ts = env.step(keys[count % 4096], state, actions)
        count += 1
        if bool(ts.done):
            state, ts = env.reset(keys[count % 4096])
    return {"mode": "env.step", "n_envs": 1, "steps_per_s": count / (time.perf_counter() - t0), "compile_s": None}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("envs", nargs="+")
    p.add_argument("--batch", type=int, nargs="+", default=[1, 256, 4096])
    p.add_argument("--seconds", type=float, default=3.0, help="minimum timed seconds per measurement")
    p.add_argument("--primitive", action="store_true")
    p.add_argument("--devices", type=int, nargs="+", default=[1], help="device counts to cut each batch over")
    args = p.parse_args()
    seed_devices.request_cpu_devices(max(args.devices))
    print(json.dumps({"machine": platform.processor() or platform.machine(), "jax": jax.__version__,
                      "macmarl": macmarl.__version__, "device": jax.devices()[0].device_kind}))
    rows = []
    for name in args.envs:
        env = make(name, primitive=True) if args.primitive else make(name)
        results = [measure_eager(env, args.seconds), measure_plain_step(env, args.seconds)]
        results += [measure_batched(env, n, args.seconds, d) for n in args.batch for d in args.devices
                    if n % d == 0]
        eager_rate = results[0]["steps_per_s"]
        for r in results:
            r.update(env=name, vs_eager=r["steps_per_s"] / eager_rate,
                     peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
            print(json.dumps(r), flush=True)
            rows.append(r)
    print("\n| env | mode | parallel envs | env steps/s | × eager | compile s |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        comp = "" if r["compile_s"] is None else f"{r['compile_s']:.1f}"
        print(f"| {r['env']} | {r['mode']} | {r['n_envs']} | {r['steps_per_s']:,.0f} | {r['vs_eager']:,.0f} | {comp} |")


if __name__ == "__main__":
    main()
