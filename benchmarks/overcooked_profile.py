"""Cost of each part of the Overcooked macro step at N parallel envs.

Each part is compiled alone as ``jit(vmap(part))`` on a batch of states reached by 40 random
steps and timed (best of several 1-second rounds); prints a Markdown table, nanoseconds per env.
The parts overlap (``env.step`` contains ``step_env``, which contains the others), and a part
compiled alone fuses differently than inside the step, so read the rows as shares.

    python benchmarks/overcooked_profile.py overcooked-a --batch 4096
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

from macmarl.envs import make, random_actions
from macmarl.envs.overcooked import env as oc


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("env", nargs="?", default="overcooked-a")
    p.add_argument("--batch", type=int, default=4096)
    p.add_argument("--rounds", type=int, default=3)
    args = p.parse_args()
    env, n = make(args.env), args.batch

    @jax.jit
    def warm(key):
        state, ts = jax.vmap(env.reset)(jax.random.split(key, n))

        def body(carry, k):
            state, ts = carry
            return jax.vmap(env.step)(jax.random.split(k, n), state, random_actions(k, ts.avail)), None

        (state, ts), _ = jax.lax.scan(body, (state, ts), jax.random.split(key, 40))
        return state, ts, random_actions(key, ts.avail)

    state, ts, actions = warm(jax.random.PRNGKey(0))
    inner, keys = state.inner, jax.random.split(jax.random.PRNGKey(1), n)
    layout = jnp.asarray(env._layout)

    def decide(s):
        mates = s.belief_pos[np.arange(oc.NUM_AGENTS)[:, None], oc.MATES]
        kit = s.kitchen
        return jax.vmap(env._decide, in_axes=(None, 0, 0, 0, 0, 0, 0))(
            kit, s.macro, kit.agent_pos, kit.held, s.chop_count, s.belief_pos, mates)

    prim = jax.jit(jax.vmap(decide))(inner)[0]
    parts = {
        "env.step (whole step, base class included)": (env.step, (keys, state, actions)),
        "step_env (the domain's step)": (lambda k, s, a, f: env.step_env(k, s, a, f), (keys, inner, actions, ts.mac_done)),
        "compute phase: 3 agents' decisions": (decide, (inner,)),
        "  of which: 3 belief maps": (lambda s: jax.vmap(lambda b: oc.belief_map(layout, b))(s.belief_pos), (inner,)),
        "transition (interactions + walking)": (oc.transition, (inner.kitchen, prim)),
        "update_beliefs": (lambda s: oc.update_beliefs(s.kitchen, s.belief_pos, s.belief_status), (inner,)),
        "macro_observations": (lambda s: oc.macro_observations(s.kitchen), (inner,)),
        "post-step checks (3 agents)": (lambda s: jax.vmap(env._ends_after_step, in_axes=(None, 0, 0, 0, 0))(
            s.kitchen, s.macro, s.kitchen.agent_pos, s.kitchen.held, s.belief_pos), (inner,)),
        "global_state": (env.global_state, (inner,)),
        "reset": (env.reset, (keys,)),
    }
    print(f"| {args.env}, {n} envs: part | ns per env | compile s |\n|---|---|---|")
    for name, (fn, fargs) in parts.items():
        f = jax.jit(jax.vmap(fn))
        t = time.perf_counter()
        jax.block_until_ready(f(*fargs))
        compile_s = time.perf_counter() - t
        best = float("inf")
        for _ in range(args.rounds):
            reps, t = 0, time.perf_counter()
            while time.perf_counter() - t < 1.0:
                jax.block_until_ready(f(*fargs))
                reps += 1
            best = min(best, (time.perf_counter() - t) / reps)
        print(f"| {name} | {best / n * 1e9:,.0f} | {compile_s:.1f} |", flush=True)


if __name__ == "__main__":
    main()
