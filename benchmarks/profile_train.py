"""Where one training iteration's time goes, for 1 and N vmapped seeds, against the GEMM rate.

    python benchmarks/profile_train.py warehouse-a mac-iaicc --seeds 1 20
    python benchmarks/profile_train.py box-pushing-8x8 mac-dec-q --seeds 1 20 --set batch_size=32
    python benchmarks/profile_train.py warehouse-a mac-iaicc --seeds 20 --devices 1 2

The paper preset of ENV ALGO is built for each seed count; every piece of an iteration is jitted
and vmapped over the seeds like the driver does, and timed on its own (fastest of ``--reps``
calls after a compiling one):

* ``env``: the iteration's collection with uniformly random available actions (no network);
* ``acting``: the real collection minus ``env`` (the actors' forward passes and sampling);
* ``batch``: assembling the learner's inputs (actor-critic: the streams, masks and start indices
  of trajectories.py; value-based: sampling the replay's batches);
* ``learn``: the update minus ``batch`` (actor-critic: target values, n-step targets, critic and
  actor steps; value-based: the gradient iterations one training iteration runs on average);
* ``targets``: the hard target copy; ``eval``: the driver's evaluation of every seed, divided by
  the iterations between two evaluations; ``host``: the driver's per-chunk device-to-host copies
  (metrics, returns, best parameters), divided likewise;
* ``iteration``: a whole chunk of the driver's ``jit(vmap(update))`` divided by its iterations
  (plus ``eval`` and ``host``); ``other`` is what the pieces do not explain (loop and replay-insert
  overhead, fusion differences).

FLOPs are matrix-multiply FLOPs, two ways. *Executed*: one whole driver chunk (every seed of a
device's block vmapped, as it runs) is run once by an interpreter that adds up the products it
passes (``workloads.executed_dot_flops``: loops count their real trips, a ``cond`` only the branch
taken, so the learning GRU's skipped blocks count nothing), per env step, times the timed env
steps/s; the evaluation's acting is not counted, so this is a lower bound of the work. *Counted*:
from the jaxpr (``workloads.dot_flops``; scans times their length, every ``cond`` at its costlier
branch) of one acting step and of the update, times the measured env steps and gradient
iterations; it overstates the work where blocks are skipped. ``GFLOP/s`` = FLOPs / time, printed next
to the GEMM-in-scan rate measured in the same run on the same devices (``workloads.gemm_rate``;
``--devices 1 2`` profiles each seed count cut over 1 and over 2 devices, as ``train --devices``,
and compares each with the GEMM rate of as many devices). XLA's
``cost_analysis()`` of the compiled acting step is printed as a cross-check of the counter (it
counts loop bodies once, so it is only comparable on loop-free code).
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from macmarl import devices as seed_devices
from macmarl.algos.value_based import ValueConfig, hysteresis
from macmarl.collect import collect
from macmarl.config import parse_overrides
from macmarl.envs import random_actions

from workloads import (PROFILE_EPS, Workload, best_time, build, dot_flops, executed_dot_flops, gemm_rate,
                       profile_inputs, xla_flops)


def _random_act(h, ts, key):
    return h, random_actions(key, ts.avail)


def _chunk(w: Workload) -> int:
    """Iterations per driver chunk (between two evaluations), as experiment.train uses."""
    return max(w.cfg.eval_freq // w.algo.iteration_episodes, 1)


def _driver_pieces(w: Workload, state, reps: int) -> tuple[dict, Any]:
    """Whole-chunk, evaluation and host times per iteration; returns them and the state after."""
    chunk = _chunk(w)
    update = w.over_seeds(lambda s: w.algo.update(s, chunk), donate=True)
    state, _ = jax.block_until_ready(update(state))  # compile + first chunk
    best = float("inf")
    for _ in range(reps):
        s0 = (np.asarray(state.env_steps).sum(), np.asarray(getattr(state, "updates", state.episodes)).sum())
        t = time.perf_counter()
        state, metrics = jax.block_until_ready(update(state))
        dt = time.perf_counter() - t
        if dt < best:
            best = dt
            steps = np.asarray(state.env_steps).sum() - s0[0]
            grads = np.asarray(getattr(state, "updates", state.episodes)).sum() - s0[1]
    evaluate = w.over_seeds(w.algo.evaluate)
    ekeys = jax.vmap(lambda k: jax.random.fold_in(k, 1))(w.keys)
    _, eval_s = best_time(evaluate, state, ekeys, reps=reps)

    def host():
        params = jax.tree.map(np.asarray, state.actor.params if hasattr(state, "actor") else state.dec or state.cen)
        return jax.tree.map(np.asarray, metrics), params

    t = time.perf_counter()
    for _ in range(reps):
        host()
    host_s = (time.perf_counter() - t) / reps
    executed, counted_steps = _executed_flops(w, state, chunk)
    return {"iteration": best / chunk, "eval": eval_s / chunk, "host": host_s / chunk,
            "env_steps": steps / chunk, "grad_iters": grads / chunk,
            "executed_flops_per_env_step": executed / counted_steps}, state


def _executed_flops(w: Workload, state, chunk: int) -> tuple[float, int]:
    """Matrix-multiply FLOPs one driver chunk from ``state`` executes (``workloads.executed_dot_flops``,
    each device's block of seeds vmapped as it runs there), and the env steps it takes."""
    per_block = w.seeds // w.devices
    update = jax.vmap(lambda s: w.algo.update(s, chunk))
    flops, steps = 0.0, 0
    for b in range(w.devices):
        block = jax.tree.map(lambda x: jax.device_put(x[b * per_block:(b + 1) * per_block], jax.devices()[0]), state)
        f, (after, _) = executed_dot_flops(update, block)
        flops += f
        steps += int(np.asarray(after.env_steps).sum() - np.asarray(block.env_steps).sum())
    return flops, steps


def profile_actor_critic(w: Workload, reps: int) -> dict:
    a, cfg = w.algo, w.cfg
    eps, keys = profile_inputs(w)
    drv, state = _driver_pieces(w, w.state, reps)
    col = w.over_seeds(a.collect_round)
    (batch, steps), col_s = best_time(col, state.actor.params, eps, keys, reps=reps)
    if cfg.ref_collection:
        from macmarl.algos.actor_critic import collect_first_finished
        rnd = lambda k: collect_first_finished(a.env, _random_act, a.carry0, k, cfg.n_envs, cfg.train_freq)  # noqa: E731
    else:
        rnd = lambda k: (collect(a.env, _random_act, a.carry0, k, cfg.n_envs), 0)  # noqa: E731
    _, env_s = best_time(w.over_seeds(rnd), keys, reps=reps)
    _, streams_s = best_time(w.over_seeds(a.streams), batch, reps=reps)
    learn = w.over_seeds(a.learn)
    _, learn_s = best_time(learn, state.actor, state.critic, batch, eps, reps=reps)
    _, copy_s = best_time(w.over_seeds(lambda c: c.copy_target(jnp.bool_(True))), state.critic, reps=reps)
    one = jax.tree.map(lambda x: x[0], state)
    ts = jax.tree.map(lambda x: x[0], jax.vmap(a.env.reset)(w.keys[:1])[1])
    act_flops = dot_flops(lambda p, ts: a.policy_step(p, a.carry0, ts, PROFILE_EPS), one.actor.params, ts)
    act_xla = xla_flops(lambda p, ts: a.policy_step(p, a.carry0, ts, PROFILE_EPS), one.actor.params, ts)
    one_batch = jax.tree.map(lambda x: x[0], batch)
    learn_flops = dot_flops(lambda ac, cr, b: a.learn(ac, cr, b, PROFILE_EPS), one.actor, one.critic, one_batch)
    return {"env": env_s, "acting": max(col_s - env_s, 0.0), "batch": streams_s,
            "learn": max(learn_s - streams_s, 0.0), "targets": copy_s, **drv,
            "flops_per_iteration": (act_flops * drv["env_steps"] + learn_flops * w.seeds),
            "act_flops_per_step": act_flops, "act_flops_xla": act_xla, "learn_flops": learn_flops}


def profile_value_based(w: Workload, reps: int) -> dict:
    a, cfg = w.algo, w.cfg
    fill = w.over_seeds(lambda s: a.update(s, max(cfg.start_train // cfg.n_envs, 1)), donate=True)
    state, _ = jax.block_until_ready(fill(w.state))  # replay past start_train, no timing
    drv, state = _driver_pieces(w, state, reps)
    eps, keys = profile_inputs(w)
    col = w.over_seeds(lambda s, e, k: collect(a.env, a.behaviour_act(s, e), a.carry0, k, cfg.n_envs))
    _, col_s = best_time(col, state, eps, keys, reps=reps)
    rnd = w.over_seeds(lambda k: collect(a.env, _random_act, a.carry0, k, cfg.n_envs))
    _, env_s = best_time(rnd, keys, reps=reps)
    sample = w.over_seeds(a.sample_batches)
    batches, sample_s = best_time(sample, state, keys, reps=reps)
    h = w.over_seeds(lambda e: hysteresis(cfg, e))(state.episodes)
    learn = w.over_seeds(a.learn)
    _, learn_s = best_time(learn, state.dec, state.cen, *batches, h, reps=reps)
    copy = w.over_seeds(lambda l: l.copy_target(jnp.bool_(True)))
    _, copy_s = best_time(copy, state.dec if state.dec is not None else state.cen, reps=reps)
    per_seed = drv["grad_iters"] / w.seeds  # gradient iterations per training iteration and seed
    one = jax.tree.map(lambda x: x[0], state)
    one_b = jax.tree.map(lambda x: x[0], batches)
    learn_flops = dot_flops(lambda d, c, b, db: a.learn(d, c, b, db, PROFILE_EPS), one.dec, one.cen, *one_b)
    ts = jax.tree.map(lambda x: x[0], jax.vmap(a.env.reset)(w.keys[:1])[1])
    act = lambda s, ts: a.behaviour_act(s, PROFILE_EPS)(a.carry0, ts, jax.random.PRNGKey(0))  # noqa: E731
    act_flops = dot_flops(act, one, ts)
    return {"env": env_s, "acting": max(col_s - env_s, 0.0), "batch": sample_s * per_seed,
            "learn": learn_s * per_seed, "targets": copy_s, **drv,
            "flops_per_iteration": act_flops * drv["env_steps"] + learn_flops * drv["grad_iters"],
            "act_flops_per_step": act_flops, "act_flops_xla": xla_flops(act, one, ts), "learn_flops": learn_flops}


PIECES = ("env", "acting", "batch", "learn", "targets", "eval", "host")


def profile(name: str, seeds: int, overrides: dict, reps: int, devices: int = 1) -> dict:
    w = build(name, seeds, overrides, devices)
    fn = profile_value_based if isinstance(w.cfg, ValueConfig) else profile_actor_critic
    r = fn(w, reps)
    total = r["iteration"] + r["eval"] + r["host"]
    r.update(workload=name, seeds=seeds, devices=devices, total=total, other=total - sum(r[p] for p in PIECES),
             env_steps_per_s=r["env_steps"] / total, gflops=r["flops_per_iteration"] / total / 1e9)
    r["executed_gflops"] = r["executed_flops_per_env_step"] * r["env_steps_per_s"] / 1e9
    return r


def table(rows: list[dict], gemm: dict[int, float]) -> str:
    """The pieces of every row (a seed count on a device count) in ms and % of the iteration, and
    the achieved GFLOP/s against the GEMM-in-scan rate on the same devices (``gemm[devices]``)."""
    def label(r: dict) -> str:
        return f"{r['seeds']} seed{'s' * (r['seeds'] > 1)}" + (f", {r['devices']} devices" if r["devices"] > 1 else "")

    lines = ["| piece | " + " | ".join(f"{label(r)} ms (%)" for r in rows) + " |", "|---|" + "---|" * len(rows)]
    for p in (*PIECES, "other"):
        lines.append(f"| {p} | " + " | ".join(f"{r[p] * 1e3:.2f} ({100 * r[p] / r['total']:.0f}%)" for r in rows) + " |")
    lines.append("| **iteration, total** | " + " | ".join(f"**{r['total'] * 1e3:.2f}**" for r in rows) + " |")
    lines.append("| env steps / iteration | " + " | ".join(f"{r['env_steps']:,.0f}" for r in rows) + " |")
    lines.append("| env steps/s | " + " | ".join(f"{r['env_steps_per_s']:,.0f}" for r in rows) + " |")
    lines.append("| GEMM-in-scan GFLOP/s, same devices | " + " | ".join(f"{gemm[r['devices']]:.1f}" for r in rows) + " |")
    lines.append("| counted GFLOP/s, every block (% of GEMM) | "
                 + " | ".join(f"{r['gflops']:.2f} ({100 * r['gflops'] / gemm[r['devices']]:.0f}%)" for r in rows) + " |")
    lines.append("| executed kFLOP / env step | "
                 + " | ".join(f"{r['executed_flops_per_env_step'] / 1e3:,.0f}" for r in rows) + " |")
    lines.append("| **executed GFLOP/s (% of GEMM)** | " + " | ".join(
        f"**{r['executed_gflops']:.2f} ({100 * r['executed_gflops'] / gemm[r['devices']]:.0f}%)**" for r in rows) + " |")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("env")
    p.add_argument("algo")
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 20])
    p.add_argument("--devices", type=int, nargs="+", default=[1],
                   help="device counts to cut the seeds over (train --devices; on a CPU, host devices)")
    p.add_argument("--reps", type=int, default=3)
    p.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE", help="config overrides")
    args = p.parse_args()
    seed_devices.request_cpu_devices(max(args.devices))
    overrides = parse_overrides(args.set) if args.set else {}
    name = f"{args.env}:{args.algo}"
    before = {d: gemm_rate(devices=d) for d in args.devices}
    print(json.dumps({"jax": jax.__version__, "device": jax.devices()[0].device_kind, "workload": name,
                      "overrides": overrides, "gemm_gflops": before}), flush=True)
    rows = []
    for n in args.seeds:
        for d in (d for d in args.devices if n % d == 0):  # equal blocks only
            r = profile(name, n, overrides, args.reps, d)
            print(json.dumps({k: (float(v) if isinstance(v, (np.floating, np.integer, float)) else v)
                              for k, v in r.items()}), flush=True)
            rows.append(r)
    after = {d: gemm_rate(devices=d) for d in args.devices}
    gemm = {d: max(before[d], after[d]) for d in args.devices}
    print(f"\n{name}, GEMM-in-scan GFLOP/s before / after, per device count: "
          + ", ".join(f"{d}: {before[d]:.1f} / {after[d]:.1f}" for d in args.devices) + "\n")
    print(table(rows, gemm))


if __name__ == "__main__":
    main()
