"""What learning on the horizon the batch needs (``prefix_cuts``) saves, batch by batch.

    python benchmarks/learn_cut.py warehouse-a:mac-iaicc overcooked-a:mac-dec-q --seeds 1 --live 200 100 50

Builds each preset twice in one process (benchmarks/workloads.py), with ``prefix_cuts: 1`` (the
update on the whole padded horizon) and with the preset's own value, collects one batch per seed
at the profiling ε, and times the compiled ``jit(vmap(learn))`` on that batch with every episode
ended by step L, for each L of ``--live`` (only ``valid`` changes: the timing depends on the cut
the batch selects, not on what the episodes hold). Fresh nets play episodes to the horizon, while
trained ones end early (Warehouse-A's optimal schedule ends at step 67 of 200), so L stands for
the longest episode of a trained batch. The two sides alternate ``--rounds`` times; the ratio of
each pair is the result (the machine is shared and noisy).
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp

from workloads import PROFILE_EPS, best_time, build, profile_inputs
from macmarl.collect import collect


def learn_pieces(w):
    """(the compiled ``jit(vmap(learn))`` of ``w``, its arguments before the batch, one batch per seed,
    a function giving that batch with every episode ended by step L)."""
    algo = w.algo
    eps, keys = profile_inputs(w)
    if hasattr(algo, "collect_round"):  # actor-critic
        batch, _ = jax.jit(jax.vmap(algo.collect_round))(w.state.actor.params, eps, keys)
        ended = lambda L: batch.replace(valid=batch.valid & (jnp.arange(batch.valid.shape[-1]) < L))  # noqa: E731
        return jax.jit(jax.vmap(algo.learn)), (w.state.actor, w.state.critic), ended, (eps,)
    size = w.cfg.batch_size  # value-based: a replay-sized batch of whole episodes

    def one(s, k):
        return algo.episode_batch(collect(w.env, algo.behaviour_act(s, jnp.float32(PROFILE_EPS)), algo.carry0, k, size))

    batch = jax.jit(jax.vmap(one))(w.state, keys)
    ended = lambda L: {**batch, "valid": batch["valid"] & (jnp.arange(batch["valid"].shape[-1]) < L)}  # noqa: E731
    h = jnp.ones((w.seeds,))
    learn = jax.jit(jax.vmap(lambda d, c, b, h: algo.learn(d, c, b, b, h)))
    return learn, (w.state.dec, w.state.cen), ended, (h,)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("workloads", nargs="+", help="ENV:ALGO presets (actor-critic or value-based)")
    p.add_argument("--seeds", type=int, default=1)
    p.add_argument("--live", type=int, nargs="+", default=[200, 100, 50],
                   help="the step by which every episode of the timed batch has ended")
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--reps", type=int, default=5)
    args = p.parse_args()
    print("| workload | seeds | longest episode | cuts | learn ms, whole horizon | learn ms, cut | whole / cut |")
    print("|---|---|---|---|---|---|---|")
    for name in args.workloads:
        cut = build(name, args.seeds)
        cuts = cut.cfg.prefix_cuts
        sides = [learn_pieces(build(name, args.seeds, {"prefix_cuts": 1})), learn_pieces(cut)]
        for L in args.live:
            for _ in range(args.rounds):
                ms = []
                for learn, params, ended, extra in sides:
                    _, t = best_time(learn, *params, ended(L), *extra, reps=args.reps)
                    ms.append(1e3 * t)
                print(f"| {name} | {args.seeds} | {L} | {cuts} | {ms[0]:.1f} | {ms[1]:.1f} | {ms[0] / ms[1]:.2f} |",
                      flush=True)


if __name__ == "__main__":
    main()
