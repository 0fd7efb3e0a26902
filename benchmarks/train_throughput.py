"""Training throughput of the value-based methods: env steps/s, compile time, peak memory, and
the overhead of rollout + replay + masks over the pure network update.

For each method and seed count, the paper preset is built, the replay is filled past
``start_train`` (untimed), then whole training chunks (``update(state, k)``, vmapped over seeds)
are timed. The pure update is the method's gradient iteration (``learn``) on one fixed sampled
batch, timed alone; ``overhead`` = (time per gradient iteration inside training) /
(time of one pure gradient iteration), measured in the same process.

    python benchmarks/train_throughput.py --env box-pushing-8x8 --algos mac-dec-q mac-cen-q --seeds 1 20
"""

from __future__ import annotations

import argparse
import json
import resource
import time

import jax
import jax.numpy as jnp
import numpy as np

from macmarl.algos.value_based import hysteresis, make_train
from macmarl.experiment import make_env, resolve_config


def timed(f, *args, reps: int = 1):
    """Fastest of ``reps`` calls after a warm-up (the minimum is the least disturbed by load)."""
    out = jax.block_until_ready(f(*args))
    best = float("inf")
    for _ in range(reps):
        t = time.perf_counter()
        out = jax.block_until_ready(f(*args))
        best = min(best, time.perf_counter() - t)
    return out, best


def measure(env_name: str, algo: str, n_seeds: int, chunk: int, chunks: int) -> dict:
    cfg = resolve_config(env_name, algo)
    vb = make_train(cfg, make_env(cfg))
    keys = jax.random.split(jax.random.PRNGKey(0), n_seeds)
    state = jax.jit(jax.vmap(vb.init))(keys)
    warm = jax.jit(jax.vmap(lambda s: vb.update(s, cfg.start_train // cfg.n_envs)), donate_argnums=0)
    update = jax.jit(jax.vmap(lambda s: vb.update(s, chunk)), donate_argnums=0)
    t = time.perf_counter()
    state, _ = jax.block_until_ready(warm(state))  # fills the replay; no training yet
    fill_s = time.perf_counter() - t
    t = time.perf_counter()
    state, _ = jax.block_until_ready(update(state))  # compiles, then the first trained chunk
    compile_s = time.perf_counter() - t
    # the fastest chunk: its env steps and gradient iterations (a chunk's work varies a little)
    train_s, steps, updates = float("inf"), 0, 0
    for _ in range(chunks):
        steps0, upd0 = np.asarray(state.env_steps).sum(), np.asarray(state.updates).sum()
        t = time.perf_counter()
        state, _ = jax.block_until_ready(update(state))
        dt = time.perf_counter() - t
        if dt < train_s:
            train_s = dt
            steps = np.asarray(state.env_steps).sum() - steps0
            updates = np.asarray(state.updates).sum() - upd0

    batches = jax.jit(jax.vmap(vb.sample_batches))(state, jax.vmap(lambda k: jax.random.fold_in(k, 9))(keys))
    h = jax.vmap(lambda e: hysteresis(cfg, e))(state.episodes)
    learn = jax.jit(jax.vmap(vb.learn))
    _, learn_s = timed(learn, state.dec, state.cen, *batches, h, reps=30)
    per_update_in_training = train_s / max(updates / n_seeds, 1)
    return {
        "env": env_name, "algo": algo, "seeds": n_seeds,
        "env_steps_per_s": steps / train_s,
        "env_steps_per_s_per_seed": steps / train_s / n_seeds,
        "episodes_per_s": chunk * cfg.n_envs * n_seeds / train_s,
        "gradient_iterations": int(updates),
        "overhead_vs_pure_update": per_update_in_training / learn_s,
        "pure_update_ms": learn_s * 1e3,
        "compile_plus_first_chunk_s": compile_s, "replay_fill_s": fill_s,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="box-pushing-8x8")
    p.add_argument("--algos", nargs="+", default=["mac-dec-q", "mac-cen-q"])
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 20])
    p.add_argument("--chunk", type=int, default=100, help="training iterations (episodes) per timed call")
    p.add_argument("--chunks", type=int, default=3)
    args = p.parse_args()
    print(json.dumps({"jax": jax.__version__, "device": jax.devices()[0].device_kind}))
    rows = []
    for algo in args.algos:
        for n in args.seeds:
            row = measure(args.env, algo, n, args.chunk, args.chunks)
            print(json.dumps(row), flush=True)
            rows.append(row)
    print("\n| algo | seeds | env steps/s (all seeds) | per seed | episodes/s | overhead vs pure update | compile s | peak RSS MB |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['algo']} | {r['seeds']} | {r['env_steps_per_s']:,.0f} | {r['env_steps_per_s_per_seed']:,.0f} | "
              f"{r['episodes_per_s']:,.1f} | {r['overhead_vs_pure_update']:.2f} | "
              f"{r['compile_plus_first_chunk_s']:.1f} | {r['peak_rss_mb']:,.0f} |")


if __name__ == "__main__":
    main()
