"""Training speed of our Mac-IAICC against the authors' PyTorch code, same machine, same process.

Box Pushing 6x6 with the paper preset (spec §11: 32 episodes per update, state critics), at the
start of training (ε = 1, the longest episodes). Ours: whole training iterations (collecting the
batch of 32 episodes in our env, plus the update), jitted, one seed. Theirs: the two costs of
one iteration that involve no environment, measured on one of our batches converted to their
memory format: ``learner.train`` (the MacIAISC update) and one ``controller.select_action`` call
per env step (the actors' forward passes the runner makes while collecting). Their env stepping
and the pipes to their env processes are left out, so their figure is an upper bound on their
speed. Needs PyTorch and a clone of their code (neither is a dependency of macmarl):

    pip install torch
    git clone https://github.com/yuchen-x/MacroMARL /tmp/MacroMARL
    python benchmarks/reference_speed.py --macromarl /tmp/MacroMARL
"""

from __future__ import annotations

import argparse
import sys
import time
import types
from pathlib import Path
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from macmarl import trajectories
from macmarl.algos.actor_critic import make_train
from macmarl.collect import Episode, collect
from macmarl.experiment import make_env, resolve_config


def fastest(fn: Callable[[], Any], repeats: int) -> float:
    """Seconds of the fastest of ``repeats`` calls."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def ours(cfg: Any, iterations: int) -> tuple[float, Episode]:
    """Env steps/s of our training iterations at ε = 1, and one fresh batch for theirs."""
    env = make_env(cfg)
    ac = make_train(cfg, env)
    state = ac.init(jax.random.PRNGKey(0))
    act = ac.make_act(state.actor.params, jnp.float32(1.0))  # the untrained actors at ε = 1
    update = jax.jit(lambda s: ac.update(s, 1)[0])
    state = jax.block_until_ready(update(state))  # compile
    steps0, start = int(state.env_steps), time.perf_counter()
    for _ in range(iterations):
        state = update(state)
    jax.block_until_ready(state)
    rate = (int(state.env_steps) - steps0) / (time.perf_counter() - start)
    batch = jax.jit(lambda k: collect(env, act, ac.carry0, k, cfg.train_freq))(jax.random.PRNGKey(2))
    return rate, jax.tree.map(np.asarray, batch)


def theirs(cfg: Any, ep: Episode, src: Path, repeats: int) -> tuple[float, float, int]:
    """Seconds of their update and of their acting over the batch ``ep``, and its env steps."""
    import torch

    sys.path.insert(0, str(src))
    from macro_marl.cores.pg_based.mac_iaisc import Learner
    from macro_marl.cores.pg_based.mac_iaisc.controller import MAC
    from macro_marl.cores.pg_based.mac_niasc.memory import Memory_epi

    der = jax.vmap(lambda e: trajectories.derive(e.mac_done, e.reward, e.valid, e.terminal, cfg.gamma))(ep)
    new, reward, reward_joint = (np.asarray(x) for x in (der.new, der.reward, der.reward_joint))
    B, _, N, O = ep.obs.shape
    A, S = ep.avail_next.shape[-1], ep.state.shape[-1]
    spec = types.SimpleNamespace(n_agent=N, obs_size=[O] * N, n_action=[A] * N, state_size=S)
    controller = MAC(spec, False, a_mlp_layer_size=[32, 32], a_rnn_layer_size=32,
                     c_mlp_layer_size=[32, 32], c_mid_layer_size=32)
    memory = Memory_epi(S, [O] * N, [A] * N, False, size=B)
    vec = lambda x: torch.tensor(np.asarray(x, np.float32)).view(1, -1)  # noqa: E731
    flag = lambda x: torch.tensor(bool(x)).view(1, -1)  # noqa: E731
    ones = [torch.ones(1, A)] * N
    acting = []
    for b in range(B):
        steps = range(int(ep.valid[b].sum()))
        for t in steps:  # the tuple their runner stores per step (its _exp_to_tensor)
            memory.scenario_cache.append((
                vec(ep.state[b, t]), [vec(ep.obs[b, t, i]) for i in range(N)], [flag(new[b, t, i]) for i in range(N)],
                ones, [torch.tensor(int(ep.action[b, t, i])).view(1, -1) for i in range(N)],
                [vec(reward[b, t, i]) for i in range(N)], vec(reward_joint[b, t]), vec(ep.next_state[b, t]),
                [vec(ep.next_obs[b, t, i]) for i in range(N)], [vec(ep.avail_next[b, t, i]) for i in range(N)],
                vec(ep.terminal[b, t]), [flag(ep.mac_done[b, t, i]) for i in range(N)], flag(ep.mac_done[b, t].any()),
                [torch.ones(1, 1)] * N))
        memory.flush_buf_cache()
        acting.append([([vec(ep.obs[b, t, i]) for i in range(N)], [bool(new[b, t, i]) for i in range(N)])
                       for t in steps])
    learner = Learner(spec, controller, memory, cfg.gamma, False, a_lr=cfg.actor_lr, c_lr=cfg.critic_lr,
                      c_train_iteration=1, c_target_update_freq=cfg.c_target_update_freq, tau=0.01,
                      grad_clip_value=0.0, grad_clip_norm=0.0, n_step_TD=cfg.n_step_td, TD_lambda=0.0, device="cpu")

    def act_batch() -> None:
        for episode in acting:
            h = [None] * N
            for obs, free in episode:
                _, h = controller.select_action(obs, h, free, ones, eps=0.999)

    update_s = fastest(lambda: learner.train(0.999, 0.0, 0.0, 0.0), repeats)
    return update_s, fastest(act_batch, max(1, repeats // 3)), int(ep.valid.sum())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--macromarl", type=Path, required=True, help="a clone of yuchen-x/MacroMARL")
    parser.add_argument("--iterations", type=int, default=10, help="our timed training iterations")
    parser.add_argument("--repeats", type=int, default=10, help="their timed updates (fastest counts)")
    args = parser.parse_args()
    src = args.macromarl / "src"
    if not (src / "macro_marl").is_dir():
        parser.error(f"{args.macromarl} is not a clone of MacroMARL (no src/macro_marl in it)")
    try:
        import torch  # noqa: F401
    except ImportError:
        parser.error("the reference side needs PyTorch, which macmarl does not install: pip install torch")
    cfg = resolve_config("box-pushing-6x6", "mac-iaicc")
    our_rate, batch = ours(cfg, args.iterations)
    update_s, act_s, steps = theirs(cfg, batch, src, args.repeats)
    their_rate = steps / (update_s + act_s)
    print(f"Mac-IAICC, Box Pushing 6x6, epsilon = 1, {cfg.train_freq} episodes per update, one seed")
    print(f"  ours:   {our_rate:10,.0f} env steps/s (whole iterations: our env, collection and update)")
    print(f"  theirs: {their_rate:10,.0f} env steps/s at most (update {update_s * 1e3:.1f} ms + acting "
          f"{act_s * 1e3:.1f} ms for a batch of {steps} env steps; their env and pipes not counted)")
    print(f"  ratio:  ours / theirs >= {our_rate / their_rate:.1f}")


if __name__ == "__main__":
    main()
