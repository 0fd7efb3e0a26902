"""How much the authors' actor-critic evaluation overstates a policy's return.

Their runner starts ``n_env`` evaluation episodes side by side and averages the first 10 to finish;
ours (and the spec, algorithms.md §9) averages 10 episodes run to their ends. Short episodes are the
ones where a box reached the goal early, so the first-finished average favours them. This prints
both averages for a uniformly random macro-action policy (what an untrained actor is close to);
episodes their runner restarts after finishing are not modelled, hence ``--episodes <= --n-env``:

    python benchmarks/eval_protocol_bias.py --env box-pushing-6x6 --n-env 32
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np

from macmarl.envs.registry import make
from macmarl.envs.rollout import discounted_return, random_episode


def first_finished_mean(returns: np.ndarray, lengths: np.ndarray, k: int) -> float:
    """Their average over one evaluation: every episode finished by the step the k-th one ends,
    in end-step then env order, of which the last k."""
    order = np.lexsort((np.arange(len(lengths)), lengths))
    finished = order[lengths[order] <= lengths[order[k - 1]]]
    return float(returns[finished][-k:].mean())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="box-pushing-6x6")
    p.add_argument("--n-env", type=int, default=32, help="evaluation episodes started side by side (their n_env)")
    p.add_argument("--episodes", type=int, default=10, help="episodes averaged per evaluation")
    p.add_argument("--evaluations", type=int, default=500)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    if not 1 <= args.episodes <= args.n_env:
        raise SystemExit("--episodes must be between 1 and --n-env")
    env = make(args.env)

    def one(key: jax.Array) -> tuple[jax.Array, jax.Array]:
        ts = random_episode(env, key)
        length = jnp.where(ts.done.any(), jnp.argmax(ts.done) + 1, env.horizon)
        return discounted_return(ts.reward, env.discount), length

    keys = jax.random.split(jax.random.PRNGKey(args.seed), args.evaluations * args.n_env)
    returns, lengths = (np.asarray(x).reshape(args.evaluations, args.n_env) for x in jax.jit(jax.vmap(one))(keys))
    theirs = np.mean([first_finished_mean(r, n, args.episodes) for r, n in zip(returns, lengths)])
    print(f"{args.env}, random policy, {args.evaluations} evaluations: episodes run to their ends "
          f"{returns.mean():.2f}; first {args.episodes} of {args.n_env} to finish {theirs:.2f}")


if __name__ == "__main__":
    main()
