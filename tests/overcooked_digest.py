"""SHA-256 digest of long random-action Overcooked trajectories (obs, reward, done, mac_done).

Uses only the public env API, so the same code runs against any version of the package; the
digests pinned in ``tests/test_overcooked_planner.py`` were computed with the search-per-step
env of commit bea60ed::

    PYTHONPATH=/work/wt/base/src python tests/overcooked_digest.py
"""

from __future__ import annotations

import hashlib

import jax
import jax.numpy as jnp
import numpy as np

from macmarl.envs import make, random_actions

N_ENVS, CHUNK, CHUNKS = 64, 250, 8  # 128,000 env steps per variant


def digest(name: str, primitive: bool) -> str:
    """Digest of ``N_ENVS`` envs run for ``CHUNK * CHUNKS`` steps, restarting finished ones."""
    env = make(name, primitive=primitive)

    def one_step(carry, key):
        state, ts = carry
        k_act, k_step, k_reset = jax.random.split(key, 3)
        state, ts = env.step(k_step, state, random_actions(k_act, ts.avail))
        out = (ts.obs, ts.reward, ts.done, ts.mac_done)
        fresh = env.reset(k_reset)
        state, ts = jax.tree.map(lambda a, b: jnp.where(ts.done, a, b), fresh, (state, ts))
        return (state, ts), out

    @jax.jit
    def chunk(carry, key):
        keys = jax.random.split(key, CHUNK * N_ENVS).reshape(CHUNK, N_ENVS, -1)
        return jax.lax.scan(jax.vmap(one_step), carry, keys)

    carry = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(1), N_ENVS))
    h = hashlib.sha256()
    for c in range(CHUNKS):
        carry, outs = chunk(carry, jax.random.PRNGKey(100 + c))
        for a in outs:
            h.update(np.ascontiguousarray(np.asarray(a)).tobytes())
    return h.hexdigest()


VARIANTS = [(n, p) for n in ("overcooked-a", "overcooked-b") for p in (False, True)]

if __name__ == "__main__":
    for name, primitive in VARIANTS:
        print(f'("{name}", {primitive}): "{digest(name, primitive)}",')
