"""Evaluate actors trained by the authors' PyTorch code (MacroMARL) in macmarl's environments.

A parity check of the environment: the authors publish trained Box Pushing actors (PyTorch
``state_dict`` files, one per agent, of the same FC-FC-GRU-FC-FC net as
:class:`macmarl.networks.RecurrentNet`). This script reads them without PyTorch, loads them into
our network and runs them in our env. If our env's dynamics, observations and rewards match the
env they were trained in, they reach that env's optimal return here too.

    git clone https://github.com/yuchen-x/MacroMARL /tmp/MacroMARL
    python benchmarks/reference_policy.py --env box-pushing-14x14 \\
        --actors /tmp/MacroMARL/visualization/policy_nns/BP_MA/14x14/agent_state_dict_{0,1}.pt

Each agent acts at its own decision points with its hidden state carried (``greedy``: argmax of
the logits; ``sampled``: a draw from the softmax) or reset at every decision (``memoryless``, how
the authors' own visualisation script happens to run them).
"""

from __future__ import annotations

import argparse
import collections
import pickle
import zipfile
from pathlib import Path
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from macmarl.collect import collect, discounted_returns
from macmarl.envs import make
from macmarl.networks import NetSizes, RecurrentNet, init_recurrent, recurrent_step

_DTYPES = {"FloatStorage": np.float32, "DoubleStorage": np.float64, "LongStorage": np.int64}


def read_state_dict(path: Path) -> dict[str, np.ndarray]:
    """The tensors of a PyTorch ``state_dict`` saved in the zip format, as NumPy arrays."""
    archive = zipfile.ZipFile(path)
    root = archive.namelist()[0].split("/")[0]

    def rebuild(storage: tuple[str, Any], offset: int, size: tuple, stride: tuple, *_: Any) -> np.ndarray:
        key, dtype = storage
        flat = np.frombuffer(archive.read(f"{root}/data/{key}"), dtype)
        strides = [s * flat.itemsize for s in stride]
        return np.lib.stride_tricks.as_strided(flat[offset:], shape=size, strides=strides).copy()

    class Reader(pickle.Unpickler):
        def find_class(self, module: str, name: str) -> Any:
            if name == "_rebuild_tensor_v2":
                return rebuild
            if (module, name) == ("collections", "OrderedDict"):
                return collections.OrderedDict
            if module == "torch":
                return name  # storage type names, resolved in persistent_load
            raise pickle.UnpicklingError(f"{path}: unexpected object {module}.{name} in a state_dict")

        def persistent_load(self, pid: tuple) -> tuple[str, Any]:
            _, storage_type, key, _, _ = pid
            return key, _DTYPES[storage_type]

    return dict(Reader(archive.open(f"{root}/data.pkl")).load())


def to_params(sd: dict[str, np.ndarray]) -> tuple[NetSizes, int, int, Any]:
    """Sizes, input size, output size and Flax parameters of a MacroMARL actor ``state_dict``."""
    dense = lambda name: {"kernel": jnp.asarray(sd[f"{name}.weight"]).T, "bias": jnp.asarray(sd[f"{name}.bias"])}  # noqa: E731
    gru = {"input": {"kernel": jnp.asarray(sd["gru.weight_ih_l0"]).T, "bias": jnp.asarray(sd["gru.bias_ih_l0"])},
           "hidden": {"kernel": jnp.asarray(sd["gru.weight_hh_l0"]).T, "bias": jnp.asarray(sd["gru.bias_hh_l0"])}}
    params = {"params": {"fc1": dense("fc1"), "fc2": dense("fc2"), "gru": gru, "fc3": dense("fc3"), "fc4": dense("fc4")}}
    sizes = NetSizes(mlp=sd["fc1.weight"].shape[0], gru=sd["gru.weight_hh_l0"].shape[1], head=sd["fc3.weight"].shape[0])
    return sizes, sd["fc1.weight"].shape[1], sd["fc4.weight"].shape[0], params


def make_policy(net: RecurrentNet, params: Any, mode: str) -> Callable:
    """``act(h, ts, key)`` for stacked per-agent ``params`` (see the module docstring for modes)."""
    step = jax.vmap(lambda p, h, x, u: recurrent_step(net, p, h, x, u))

    def act(h: jax.Array, ts: Any, key: jax.Array) -> tuple[jax.Array, jax.Array]:
        if mode == "memoryless":
            h = jnp.zeros_like(h)
        h_new, logits = step(params, h, ts.obs, ts.mac_done)
        if mode == "sampled":
            actions = jax.random.categorical(key, logits, axis=-1)
        else:
            actions = jnp.argmax(logits, axis=-1)
        return h_new, actions.astype(jnp.int32)

    return act


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="box-pushing-14x14")
    parser.add_argument("--actors", nargs="+", type=Path, required=True, help="one state_dict file per agent")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    env = make(args.env)
    if len(args.actors) != env.num_agents:
        parser.error(f"{args.env} has {env.num_agents} agents; got {len(args.actors)} --actors files")
    loaded = [to_params(read_state_dict(p)) for p in args.actors]
    sizes, in_size, out_size, _ = loaded[0]
    if any(x[:3] != (sizes, in_size, out_size) for x in loaded):
        parser.error("the actors differ in their layer sizes; this script stacks identical nets")
    if (in_size, out_size) != (env.max_obs, env.max_actions):
        parser.error(f"the actors take {in_size} inputs and give {out_size} actions; "
                     f"{args.env} has {env.max_obs} and {env.max_actions}")
    net = RecurrentNet(sizes, out_size)
    template = init_recurrent(net, jax.random.PRNGKey(0), in_size)
    params = jax.tree.map(lambda *x: jnp.stack(x), *(x[3] for x in loaded))
    if jax.tree.structure(template) != jax.tree.structure(jax.tree.map(lambda x: x[0], params)):
        parser.error("the state_dict does not have the layers of macmarl's RecurrentNet")

    print(f"{args.env}: optimal return {env.optimal_return:.2f}; {args.episodes} episodes per mode")
    for mode in ("greedy", "sampled", "memoryless"):
        run = jax.jit(lambda k, m=mode: collect(env, make_policy(net, params, m), jnp.zeros((env.num_agents, sizes.gru)),
                                                k, args.episodes))
        ep = run(jax.random.PRNGKey(args.seed))
        returns = np.asarray(discounted_returns(ep, env.discount))
        steps = np.asarray(ep.valid).sum(axis=1)
        print(f"  {mode:10s} mean return {returns.mean():8.2f}  (min {returns.min():.2f}, max {returns.max():.2f}; "
              f"{returns.mean() / env.optimal_return:.3f} x optimal; mean length {steps.mean():.1f} steps)")


if __name__ == "__main__":
    main()
