"""Training throughput of both algorithm families: env steps/s, compile time, peak memory, and
the overhead of rollout + replay + masks over the pure network update.

For each method and seed count, the paper preset is built and whole training chunks
(``update(state, k)``, vmapped over seeds, state donated) are timed after a compiling call.
Value-based: the replay is first filled past ``start_train`` (untimed); the pure update is one
gradient iteration (``learn``) on one sampled batch. Actor-critic: the pure update is ``learn``
on one freshly collected on-policy batch of ``train_freq`` episodes (PPO: the whole update, its
``epochs`` × ``minibatches`` steps). ``overhead`` = (time per
gradient iteration inside training) / (time of one pure gradient iteration), same process;
``budget_h`` = hours to train all seeds to the preset's ``total_episodes`` at the measured rate.

    python benchmarks/train_throughput.py --env box-pushing-8x8 --algos mac-dec-q mac-cen-q --seeds 1 20
    python benchmarks/train_throughput.py --env box-pushing-6x6 --algos mac-iaicc --seeds 1 20 --chunk 20
    python benchmarks/train_throughput.py --env box-pushing-6x6 --algos mac-iaicc mac-mappo mac-ippo --seeds 20 --chunk 20
    python benchmarks/train_throughput.py --workloads warehouse-a:mac-iaicc box-pushing-8x8:mac-dec-q --jsonl rows.jsonl

``--workloads ENV:ALGO ...`` replaces ``--env``/``--algos`` (benchmarks/workloads.py lists the
issue-15 set); ``--jsonl FILE`` appends every row as one JSON line. ``--devices 1 2`` measures
each workload with its seeds cut over 1 and over 2 devices (``train --devices``; on a CPU, host
devices), in this one process.
"""

from __future__ import annotations

import argparse
import json
import resource
import time

import jax
import jax.numpy as jnp
import numpy as np

from macmarl.algos.ppo import PPOConfig
from macmarl.algos.value_based import ValueConfig, hysteresis
from macmarl import devices as seed_devices
from macmarl.collect import collect

from workloads import Workload, best_time, build


def pure_update_s(w: Workload, state) -> float:
    """Seconds of one pure gradient iteration of every seed of ``w`` from ``state`` (vmapped, on its
    devices), on a fixed batch."""
    algo, cfg, keys, over = w.algo, w.cfg, w.keys, w.over_seeds
    if isinstance(cfg, ValueConfig):
        batches = over(algo.sample_batches)(state, jax.vmap(lambda k: jax.random.fold_in(k, 9))(keys))
        h = over(lambda e: hysteresis(cfg, e))(state.episodes)
        return best_time(over(algo.learn), state.dec, state.cen, *batches, h, reps=30)[1]
    eps = jnp.full(w.seeds, 0.5)
    batch = over(lambda s, k: collect(algo.env, algo.make_act(s.actor.params, 0.5), algo.carry0, k,
                                      cfg.train_freq))(state, keys)
    if isinstance(cfg, PPOConfig):  # the whole PPO update: epochs x minibatches steps of every net
        learn = over(lambda s, b, e, k: algo.learn(s, b, e, jnp.float32(cfg.entropy_coef), k))
        return best_time(learn, state, batch, eps, keys, reps=30)[1]
    return best_time(over(algo.learn), state.actor, state.critic, batch, eps, reps=30)[1]


def measure(env_name: str, algo_name: str, n_seeds: int, chunk: int, chunks: int, devices: int = 1) -> dict:
    w = build(f"{env_name}:{algo_name}", n_seeds, devices=devices)
    cfg, algo, state = w.cfg, w.algo, w.state
    update = w.over_seeds(lambda s: algo.update(s, chunk), donate=True)
    fill_s = 0.0
    if isinstance(cfg, ValueConfig):  # fill the replay; no training yet
        warm = w.over_seeds(lambda s: algo.update(s, cfg.start_train // cfg.n_envs), donate=True)
        t = time.perf_counter()
        state, _ = jax.block_until_ready(warm(state))
        fill_s = time.perf_counter() - t
    t = time.perf_counter()
    state, _ = jax.block_until_ready(update(state))  # compiles, then the first trained chunk
    compile_s = time.perf_counter() - t
    # the fastest chunk: its env steps and gradient iterations (a chunk's work varies a little)
    train_s, steps, updates = float("inf"), 0, 0
    for _ in range(chunks):
        steps0 = np.asarray(state.env_steps).sum()
        upd0 = np.asarray(getattr(state, "updates", state.episodes)).sum()
        t = time.perf_counter()
        state, _ = jax.block_until_ready(update(state))
        dt = time.perf_counter() - t
        if dt < train_s:
            train_s = dt
            steps = np.asarray(state.env_steps).sum() - steps0
            updates = np.asarray(getattr(state, "updates", state.episodes)).sum() - upd0
    if not isinstance(cfg, ValueConfig):
        updates //= cfg.train_freq  # one update per train_freq episodes
    learn_s = pure_update_s(w, state)
    episodes_per_s = chunk * algo.iteration_episodes * n_seeds / train_s
    return {
        "env": env_name, "algo": algo_name, "seeds": n_seeds, "devices": devices,
        "env_steps_per_s": steps / train_s,
        "env_steps_per_s_per_seed": steps / train_s / n_seeds,
        "episodes_per_s": episodes_per_s,
        "gradient_iterations": int(updates),
        "overhead_vs_pure_update": train_s / max(updates / n_seeds, 1) / learn_s,
        "pure_update_ms": learn_s * 1e3,
        "budget_h": cfg.total_episodes * n_seeds / episodes_per_s / 3600,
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
    p.add_argument("--workloads", nargs="+", metavar="ENV:ALGO", help="pairs to measure instead of --env/--algos")
    p.add_argument("--jsonl", help="append every row to this file as a JSON line")
    p.add_argument("--devices", type=int, nargs="+", default=[1], help="device counts to cut the seeds over")
    args = p.parse_args()
    seed_devices.request_cpu_devices(max(args.devices))
    header = {"jax": jax.__version__, "device": jax.devices()[0].device_kind}
    print(json.dumps(header))
    pairs = [w.split(":") for w in args.workloads] if args.workloads else [(args.env, a) for a in args.algos]
    rows = []
    for env_name, algo in pairs:
        for n in args.seeds:
            for d in (d for d in args.devices if n % d == 0):  # equal blocks only
                row = measure(env_name, algo, n, args.chunk, args.chunks, d)
                print(json.dumps(row), flush=True)
                rows.append(row)
                if args.jsonl:
                    with open(args.jsonl, "a") as f:
                        f.write(json.dumps({**header, **row}) + "\n")
    print("\n| env | algo | seeds | devices | env steps/s (all seeds) | per seed | episodes/s | overhead vs pure update | "
          "hours to budget | compile s | peak RSS MB |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['env']} | {r['algo']} | {r['seeds']} | {r['devices']} | {r['env_steps_per_s']:,.0f} | "
              f"{r['env_steps_per_s_per_seed']:,.0f} | "
              f"{r['episodes_per_s']:,.1f} | {r['overhead_vs_pure_update']:.2f} | {r['budget_h']:.2f} | "
              f"{r['compile_plus_first_chunk_s']:.1f} | {r['peak_rss_mb']:,.0f} |")


if __name__ == "__main__":
    main()
