"""How much the authors' actor-critic evaluation overstates a policy's return.

Their runner starts ``n_env`` evaluation episodes side by side, restarts each env as its episode
ends, and averages the first 10 episodes to finish; ours (and the spec, algorithms.md §9) averages
10 episodes run to their ends. Short episodes are the ones where a box reached the goal early, so
the first-finished average favours them. This prints both averages for a uniformly random
macro-action policy (what an untrained actor is close to), each evaluation run by the library's own
code for it (``collect.mean_return``, ``actor_critic.collect_first_finished``, as
``ref_evaluation`` does):

    python benchmarks/eval_protocol_bias.py --env box-pushing-6x6 --n-env 32
"""

from __future__ import annotations

import argparse
from typing import Any

import jax
import jax.numpy as jnp

from macmarl.algos.actor_critic import collect_first_finished
from macmarl.collect import discounted_returns, mean_return
from macmarl.envs.core import MacroEnv, TimeStep, random_actions
from macmarl.envs.registry import make


def random_act(carry: Any, ts: TimeStep, key: jax.Array) -> tuple[Any, jax.Array]:
    """A uniformly random available macro-action per agent (the policy has no memory)."""
    return carry, random_actions(key, ts.avail)


def protocol_means(env: MacroEnv, seed: int, n_env: int, episodes: int, evaluations: int) -> tuple[float, float]:
    """Mean over ``evaluations`` evaluations of the random policy: ``episodes`` episodes run to
    their ends, and the first ``episodes`` to finish among ``n_env`` restarting envs."""
    carry0 = jnp.zeros(())

    def one(key: jax.Array) -> tuple[jax.Array, jax.Array]:
        k_full, k_first = jax.random.split(key)
        full = mean_return(env, random_act, carry0, k_full, episodes, env.discount)
        first, _ = collect_first_finished(env, random_act, carry0, k_first, n_env, episodes)
        return full, jnp.mean(discounted_returns(first, env.discount))

    full, first = jax.jit(jax.vmap(one))(jax.random.split(jax.random.PRNGKey(seed), evaluations))
    return float(jnp.mean(full)), float(jnp.mean(first))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="box-pushing-6x6")
    p.add_argument("--n-env", type=int, default=32, help="evaluation envs run side by side (their n_env)")
    p.add_argument("--episodes", type=int, default=10, help="episodes averaged per evaluation")
    p.add_argument("--evaluations", type=int, default=500)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    if args.episodes < 1 or args.n_env < 1 or args.evaluations < 1:
        raise SystemExit("--episodes, --n-env and --evaluations must be at least 1")
    full, first = protocol_means(make(args.env), args.seed, args.n_env, args.episodes, args.evaluations)
    print(f"{args.env}, random policy, {args.evaluations} evaluations: episodes run to their ends "
          f"{full:.2f}; first {args.episodes} of {args.n_env} to finish {first:.2f}")


if __name__ == "__main__":
    main()
