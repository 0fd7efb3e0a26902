"""Where an actor-critic learn step spends its time, op by op, from a ``jax.profiler`` trace.

    python benchmarks/trace_learn.py warehouse-a:mac-iaicc --seeds 20
    python benchmarks/trace_learn.py box-pushing-6x6:mac-iaicc --seeds 1 --top 40

Builds the preset (benchmarks/workloads.py), collects one on-policy batch per seed, compiles the
driver's ``jit(vmap(learn))`` and traces ``--reps`` calls of it. Prints the time per call of
each XLA op kind (the op name without its number: ``dot``, ``while``, ``cond``, ``ynn_fusion``,
``wrapped_broadcast``...) and of the ``--top`` single ops. Times are inclusive: a ``while`` or
``cond`` contains the ops it runs, so the rows overlap and do not add up.
"""

from __future__ import annotations

import argparse
import collections
import glob
import gzip
import json
import re
import tempfile

import jax

from workloads import build, profile_inputs


def trace_ops(fn, *args, reps: int) -> tuple[collections.Counter, collections.Counter]:
    """Microseconds per call by op name, and the number of calls of each, over ``reps`` calls."""
    jax.block_until_ready(fn(*args))  # compile outside the trace
    with tempfile.TemporaryDirectory() as d:
        with jax.profiler.trace(d, create_perfetto_trace=True):
            for _ in range(reps):
                jax.block_until_ready(fn(*args))
        events = json.load(gzip.open(glob.glob(f"{d}/**/*.trace.json.gz", recursive=True)[0]))["traceEvents"]
    total, calls = collections.Counter(), collections.Counter()
    for e in events:
        name = e.get("name", "")
        if e.get("ph") == "X" and not name.startswith("$") and "Thunk" not in name:
            total[name] += e.get("dur", 0) / reps
            calls[name] += 1 / reps
    return total, calls


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("workload", help="ENV:ALGO, an actor-critic preset")
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--reps", type=int, default=3)
    p.add_argument("--top", type=int, default=25)
    args = p.parse_args()
    w = build(args.workload, args.seeds)
    if not hasattr(w.algo, "collect_round"):
        raise SystemExit(f"{args.workload}: trace_learn.py traces actor-critic learn steps; "
                         "use benchmarks/profile_train.py for value-based methods")
    eps, keys = profile_inputs(w)
    batch, _ = jax.jit(jax.vmap(w.algo.collect_round))(w.state.actor.params, eps, keys)
    learn = jax.jit(jax.vmap(w.algo.learn))
    total, calls = trace_ops(learn, w.state.actor, w.state.critic, batch, eps, reps=args.reps)
    kinds = collections.Counter()
    for name, us in total.items():
        kinds[re.sub(r"[._]\d+$", "", name)] += us
    print(f"{args.workload}, {w.seeds} seed(s): ms per learn call by op kind (inclusive)")
    for name, us in kinds.most_common(args.top):
        print(f"{us / 1e3:10.2f}  {name}")
    print(f"\nthe {args.top} longest single ops (ms per call, calls per call)")
    for name, us in total.most_common(args.top):
        print(f"{us / 1e3:10.2f}  x{calls[name]:6.0f}  {name}")


if __name__ == "__main__":
    main()
