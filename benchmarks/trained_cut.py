"""What learning on the horizon the batch needs (``prefix_cuts``) saves over whole training
chunks, from a run's trained state.

    python benchmarks/trained_cut.py runs/bp6-mappo20 --chunk 20 --rounds 3

Loads the newest checkpoint of a run directory (its config, its seeds, the whole training state
of every seed), builds the algorithm twice in one process, with the run's own ``prefix_cuts`` and
with ``prefix_cuts: 1`` (every batch learned on the whole padded horizon), and times the compiled
training chunk ``jit(vmap(update(state, chunk)))`` from that same state on both sides, alternating
``--rounds`` times. Both sides start from the same state and keys and make the same updates, so
they play the same episodes (the script checks that their env-step counts agree): only the time
differs. Unlike ``benchmarks/learn_cut.py``, whose batches end by a chosen step, the episodes here
are the ones the trained policies play, and the chunk holds everything of training but the
evaluation (acting, env steps, batch assembly, the learn steps). ``--seeds N`` keeps the run's
first N seeds; ``--tile K`` repeats the kept seeds K times (more vmapped work of the same kind).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from macmarl import checkpoints
from macmarl.experiment import build_algo, config_of_run, make_env


def trained_state(run: Path) -> tuple[object, list[int], object, dict]:
    """``(cfg, seeds, state stacked over seeds, checkpoint meta)`` of the run's newest checkpoint."""
    cfg, seeds = config_of_run(run)
    found = checkpoints.existing(run / "checkpoints")
    if not found:
        raise SystemExit(f"{run} has no checkpoint: train it first (macmarl train ... --out {run})")
    algo = build_algo(cfg)
    template = jax.eval_shape(jax.vmap(algo.init), jax.vmap(jax.random.PRNGKey)(jnp.asarray(seeds)))
    meta, trees = checkpoints.load(found[0], {"state": template}, convert={"state": jax.device_put})
    return cfg, seeds, trees["state"], meta


def chunk_fn(cfg: object, chunk: int, **overrides: object):
    """The compiled training chunk of ``cfg`` with ``overrides``, vmapped over seeds."""
    cfg = dataclasses.replace(cfg, **overrides)
    algo = build_algo(cfg)
    return jax.jit(jax.vmap(lambda s: algo.update(s, chunk)))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run", type=Path, help="a run directory with checkpoints (macmarl train --out RUN)")
    p.add_argument("--chunk", type=int, default=20, help="training iterations per timed chunk")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--seeds", type=int, default=None, help="keep the run's first N seeds")
    p.add_argument("--tile", type=int, default=1, help="repeat the kept seeds K times")
    args = p.parse_args()
    cfg, seeds, state, meta = trained_state(args.run)
    n = len(seeds) if args.seeds is None else args.seeds
    state = jax.tree.map(lambda x: jnp.concatenate([x[:n]] * args.tile), state)
    cuts = cfg.prefix_cuts
    sides = {"whole horizon": chunk_fn(cfg, args.chunk, prefix_cuts=1), f"prefix_cuts {cuts}": chunk_fn(cfg, args.chunk)}
    print(f"{args.run}: {cfg.env} {cfg.algo}, checkpoint at {meta['episodes']} episodes, "
          f"{n} seeds x {args.tile}, chunk {args.chunk}")
    for f in sides.values():  # compile
        jax.block_until_ready(f(state))
    print(f"| round | side | env steps (all seeds) | steps per episode (horizon {make_env(cfg).horizon}) | s | env steps/s |")
    print("|---|---|---|---|---|---|")
    ratios = []
    for r in range(args.rounds):
        rate, steps = {}, {}
        for name, f in sides.items():
            t = time.perf_counter()
            out, _ = jax.block_until_ready(f(state))
            s = time.perf_counter() - t
            steps[name] = int(np.sum(np.asarray(out.env_steps) - np.asarray(state.env_steps)))
            episodes = int(np.sum(np.asarray(out.episodes) - np.asarray(state.episodes)))
            rate[name] = steps[name] / s
            print(f"| {r} | {name} | {steps[name]:,} | {steps[name] / episodes:.1f} | {s:.2f} | {rate[name]:,.0f} |",
                  flush=True)
        if len(set(steps.values())) != 1:
            print(f"warning: the sides played different numbers of env steps {steps}")
        whole, cut = rate.values()
        ratios.append(cut / whole)
    print("cut / whole env steps/s per round: " + ", ".join(f"{x:.2f}" for x in ratios))


if __name__ == "__main__":
    main()
