"""Time and disk of one training checkpoint (write and read back), per preset and seed count.

    python benchmarks/checkpoint_overhead.py --cases box-pushing-8x8:mac-dec-q box-pushing-6x6:mac-iaicc --seeds 1 20

For every case it builds the preset's vmapped training state (``init``; no training), then
writes and reads the checkpoint the driver would write. Value-based states are measured twice:
with an empty replay ring (a checkpoint early in training stores only filled slots) and with
the ring marked full (every slot stored, the size of every checkpoint once ``buffer_size``
episodes have been collected; the stored bytes are zeros, which a stored zip writes at the same
speed). Prints one Markdown row per measurement; "overhead" is the write time over the default
checkpoint period (``--checkpoint-every 300``).
"""

from __future__ import annotations

import argparse
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from macmarl import checkpoints  # noqa: E402
from macmarl.buffers import ReplayBuffer  # noqa: E402
from macmarl.experiment import DEFAULT_CHECKPOINT_EVERY, _params_of, build_algo, resolve_config  # noqa: E402


def mark_full(state):
    """The same state with every replay ring marked full (its data are stored whole)."""
    def full(node):
        if isinstance(node, ReplayBuffer):
            return node.replace(num_added=jnp.full_like(node.num_added, node.slots))
        return node

    return jax.tree.map(full, state, is_leaf=lambda x: isinstance(x, ReplayBuffer))


def has_buffer(state) -> bool:
    return any(isinstance(x, ReplayBuffer) for x in jax.tree.leaves(state, is_leaf=lambda x: isinstance(x, ReplayBuffer)))


def measure(make_state, seeds: int, directory: Path) -> dict:
    """Write the checkpoint of ``make_state()``, drop the state, read the checkpoint back (a
    resuming process holds only the state it reads)."""
    state = make_state()
    best = jax.tree.map(np.array, _params_of(state))
    sections = {"state": state, "best_params": best, "best_return": np.zeros(seeds)}
    templates = {"state": jax.eval_shape(lambda s: s, state), "best_params": best,
                 "best_return": jax.ShapeDtypeStruct((seeds,), np.float64)}
    state_mb = sum(x.nbytes for x in jax.tree.leaves(state)) / 1e6
    path = checkpoints.path_for(directory, 1)
    t = time.perf_counter()
    checkpoints.save(path, sections, {"rows": []})
    write_s = time.perf_counter() - t
    del state, sections
    size = path.stat().st_size
    t = time.perf_counter()
    _, trees = checkpoints.load(path, templates, convert={"state": jax.device_put})
    jax.block_until_ready(trees["state"])
    read_s = time.perf_counter() - t
    del trees
    path.unlink()
    return {"write_s": write_s, "read_s": read_s, "mb": size / 1e6, "state_mb": state_mb}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", nargs="+", default=["box-pushing-8x8:mac-dec-q", "box-pushing-6x6:mac-iaicc"],
                        help="ENV:ALGO pairs (their presets)")
    parser.add_argument("--seeds", nargs="+", type=int, default=[1, 20])
    parser.add_argument("--dir", default=None, help="where to write (default: a temporary folder)")
    args = parser.parse_args()
    directory = Path(args.dir) if args.dir else Path(tempfile.mkdtemp(prefix="macmarl-ckpt-"))
    directory.mkdir(parents=True, exist_ok=True)
    print("| preset | seeds | replay ring | state in memory MB | checkpoint MB | write s | read s | "
          f"overhead at {DEFAULT_CHECKPOINT_EVERY:.0f} s |")
    print("|---|---|---|---|---|---|---|---|")
    try:
        for case in args.cases:
            env_name, algo_name = case.split(":")
            cfg = resolve_config(env_name, algo_name)
            algo = build_algo(cfg)
            init = jax.jit(jax.vmap(algo.init))
            for n in args.seeds:
                keys = jax.vmap(jax.random.PRNGKey)(jnp.arange(n))
                shape = jax.eval_shape(init, keys)
                levels = [("empty", lambda: init(keys)), ("full", lambda: mark_full(init(keys)))] \
                    if has_buffer(shape) else [("none", lambda: init(keys))]
                for level, make_state in levels:
                    m = measure(make_state, n, directory)
                    print(f"| {env_name} {algo_name} | {n} | {level} | {m['state_mb']:,.1f} | {m['mb']:,.1f} | "
                          f"{m['write_s']:.2f} | {m['read_s']:.2f} | {100 * m['write_s'] / DEFAULT_CHECKPOINT_EVERY:.2f}% |",
                          flush=True)
    finally:
        if not args.dir:
            shutil.rmtree(directory, ignore_errors=True)
    print(f"\npeak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3:,.0f} MB")


if __name__ == "__main__":
    main()
