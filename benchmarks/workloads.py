"""The spec §11 training workloads the speed benchmarks measure, and two helpers they share:
building a workload's vmapped training pieces, and the machine's GEMM-in-scan rate.

A workload is a paper preset (``configs/<env>/<algo>.yaml``) named ``ENV:ALGO``; the four of
issue 15 are :data:`WORKLOADS`. ``gemm_rate()`` times a 200-step ``lax.scan`` of batched
``[20, 4, 32] x [20, 32, 96]`` einsums (the shape of 20 seeds x 4 envs of a 32-wide GRU layer)
and returns its GFLOP/s, the reference the achieved training GFLOP/s is compared with (on
``devices`` devices: the seeds cut in blocks as ``train --devices`` does).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp

from macmarl import devices as seed_devices
from macmarl.experiment import build_algo, make_env, resolve_config

WORKLOADS = ("warehouse-a:mac-iaicc", "box-pushing-6x6:mac-iaicc", "overcooked-a:mac-iaicc",
             "box-pushing-8x8:mac-dec-q")


@dataclass
class Workload:
    """One preset built for ``seeds`` vmapped seeds: config, env, algorithm and initial state."""

    name: str
    cfg: Any
    env: Any
    algo: Any
    keys: jax.Array
    state: Any
    devices: int = 1

    @property
    def seeds(self) -> int:
        return int(self.keys.shape[0])

    def over_seeds(self, fn, donate: bool = False):
        """``fn`` vmapped over this workload's seeds and jitted on its devices (as ``train --devices``)."""
        return seed_devices.over_seeds(fn, self.seeds, self.devices, donate)


def build(name: str, seeds: int, overrides: dict | None = None, devices: int = 1) -> Workload:
    """The preset ``ENV:ALGO`` with ``overrides``, initialised for ``seeds`` seeds (keys 0..seeds-1)
    cut over ``devices`` devices."""
    env_name, algo_name = name.split(":")
    cfg = resolve_config(env_name, algo_name, overrides=overrides)
    env = make_env(cfg)
    algo = build_algo(cfg, env)
    keys = jax.vmap(jax.random.PRNGKey)(jnp.arange(seeds))
    state = seed_devices.over_seeds(algo.init, seeds, devices)(keys)
    return Workload(name, cfg, env, algo, keys, state, devices)


PROFILE_EPS = 0.5  # the exploration rate the profiled rounds act with


def profile_inputs(w: Workload) -> tuple[jax.Array, jax.Array]:
    """The per-seed ε (:data:`PROFILE_EPS`) and keys one profiled collection round of ``w`` takes."""
    return jnp.full((w.seeds,), PROFILE_EPS), jax.vmap(lambda k: jax.random.fold_in(k, 5))(w.keys)


def best_time(f, *args, reps: int = 5) -> tuple[Any, float]:
    """Output and fastest wall time of ``reps`` calls of ``f`` after one warm-up call."""
    out = jax.block_until_ready(f(*args))
    best = float("inf")
    for _ in range(reps):
        t = time.perf_counter()
        out = jax.block_until_ready(f(*args))
        best = min(best, time.perf_counter() - t)
    return out, best


GEMM_SHAPE = (20, 4, 32, 96)  # seeds, rows, in, out
GEMM_STEPS = 200


def gemm_rate(reps: int = 20, devices: int = 1) -> float:
    """GFLOP/s of a ``GEMM_STEPS``-step ``lax.scan`` of batched ``[S, M, K] x [S, K, N]`` einsums
    (fastest of ``reps``), counting 2·S·M·K·N FLOPs per step; with ``devices > 1`` the S batches
    are cut over that many devices as ``train --devices`` cuts seeds (the rate of them all)."""
    s, m, k, n = GEMM_SHAPE

    def run(x: jax.Array, w: jax.Array) -> jax.Array:  # one of the S batches
        def body(c: jax.Array, _: Any) -> tuple[jax.Array, None]:
            y = c @ w
            return jnp.tanh(y[..., :k] + y[..., k:2 * k] + y[..., 2 * k:]), None  # keeps the chain alive
        return jax.lax.scan(body, x, None, length=GEMM_STEPS)[0]

    x = jax.random.normal(jax.random.PRNGKey(0), (s, m, k))
    w = jax.random.normal(jax.random.PRNGKey(1), (s, k, n)) / jnp.sqrt(k)
    _, t = best_time(seed_devices.over_seeds(run, s, devices), x, w, reps=reps)
    return 2 * s * m * k * n * GEMM_STEPS / t / 1e9


def _jaxprs(value: Any) -> list:
    """The jaxprs held by one equation parameter (a jaxpr, a closed jaxpr or a tuple of them)."""
    if isinstance(value, jax.extend.core.ClosedJaxpr):
        return [value.jaxpr]
    if isinstance(value, jax.extend.core.Jaxpr):
        return [value]
    if isinstance(value, (tuple, list)):
        return [j for v in value for j in _jaxprs(v)]
    return []


def _dot_general_flops(eqn: Any) -> float:
    """2 per multiply-add of one ``dot_general`` equation."""
    (lc, rc), (lb, rb) = eqn.params["dimension_numbers"]
    lhs, rhs = (v.aval.shape for v in eqn.invars)
    free_rhs = [d for i, d in enumerate(rhs) if i not in rc and i not in rb]
    return 2.0 * math.prod(lhs) * math.prod(free_rhs)


def _jaxpr_dot_flops(jaxpr: Any) -> float:
    total = 0.0
    for eqn in jaxpr.eqns:
        name = eqn.primitive.name
        if name == "dot_general":
            total += _dot_general_flops(eqn)
            continue
        subs = [(k, j) for k, v in eqn.params.items() for j in _jaxprs(v)]
        if name == "scan":
            total += eqn.params["length"] * sum(_jaxpr_dot_flops(j) for _, j in subs)
        elif name == "cond":  # under vmap both branches run; count the costlier one
            total += max((_jaxpr_dot_flops(j) for _, j in subs), default=0.0)
        else:  # while: the body once (callers multiply by the trips they measure); calls: once
            total += sum(_jaxpr_dot_flops(j) for k, j in subs if k != "cond_jaxpr")
    return total


def dot_flops(f, *args) -> float:
    """Matrix-multiply FLOPs (2 per multiply-add of every ``dot_general``) of one call of ``f``,
    from its jaxpr: a ``scan`` body counts ``length`` times, a ``while`` body once. XLA's own
    ``cost_analysis()`` counts every loop body once, so it undercounts scanned networks."""
    return _jaxpr_dot_flops(jax.make_jaxpr(f)(*args).jaxpr)


def xla_flops(f, *args) -> float:
    """FLOPs of ``jit(f)`` by XLA's cost analysis of the compiled HLO (loop bodies counted once)."""
    cost = jax.jit(f).lower(*args).compile().cost_analysis()
    cost = cost[0] if isinstance(cost, (list, tuple)) else cost
    return float(cost.get("flops", 0.0))


def executed_dot_flops(f, *args) -> tuple[float, Any]:
    """Matrix-multiply FLOPs one call of ``f`` on ``args`` actually executes, and its outputs.

    ``f``'s jaxpr is run (jitted) by an interpreter that adds up each ``dot_general`` it passes:
    a ``scan`` or ``while`` body counts once per trip it makes, and a ``cond`` that stayed a branch
    under ``vmap`` (such as the learning GRU's skippable blocks) counts only the branch it takes.
    Give it the vmapped function to count what the seeds execute together."""
    closed, shape = jax.make_jaxpr(f, return_shape=True)(*args)
    outs, flops = jax.jit(lambda *xs: _run_counting(closed.jaxpr, closed.consts, xs))(*jax.tree.leaves(args))
    return float(flops), jax.tree.unflatten(jax.tree.structure(shape), outs)


def _run_counting(jaxpr: Any, consts: Any, args: Any) -> tuple[list, jax.Array]:
    """Evaluate ``jaxpr`` (traced, so under ``jit`` it builds one computation); return its outputs
    and the ``dot_general`` FLOPs the evaluation executes."""
    env: dict = {}
    read = lambda v: v.val if isinstance(v, jax.extend.core.Literal) else env[v]  # noqa: E731
    for v, x in zip(jaxpr.constvars, consts):
        env[v] = x
    for v, x in zip(jaxpr.invars, args):
        env[v] = x
    flops = jnp.float32(0.0)
    for eqn in jaxpr.eqns:
        invals = [read(v) for v in eqn.invars]
        rule = _COUNTING_RULES.get(eqn.primitive.name)
        if rule is not None:
            outs, f = rule(eqn.params, invals)
        else:
            with eqn.ctx.manager:
                ans = eqn.primitive.bind(*invals, **eqn.primitive.get_bind_params(eqn.params))
            outs = ans if eqn.primitive.multiple_results else [ans]
            f = _dot_general_flops(eqn) if eqn.primitive.name == "dot_general" else \
                sum(_jaxpr_dot_flops(j) for k, v in eqn.params.items() for j in _jaxprs(v))  # other calls: once
        flops = flops + f
        for v, x in zip(eqn.outvars, outs):
            env[v] = x
    return [read(v) for v in jaxpr.outvars], flops


def _closed(j: Any) -> tuple[Any, Any]:
    return (j.jaxpr, j.consts) if isinstance(j, jax.extend.core.ClosedJaxpr) else (j, ())


def _count_scan(p: dict, invals: list) -> tuple[list, jax.Array]:
    body, body_consts = _closed(p["jaxpr"])
    nc, nk = p["num_consts"], p["num_carry"]
    consts, init, xs = invals[:nc], invals[nc:nc + nk], invals[nc + nk:]

    def step(carry: tuple, x: list) -> tuple:
        c, acc = carry
        outs, f = _run_counting(body, body_consts, [*consts, *c, *x])
        return (outs[:nk], acc + f), outs[nk:]

    (c, acc), ys = jax.lax.scan(step, (list(init), jnp.float32(0.0)), list(xs), length=p["length"],
                                reverse=p["reverse"])
    return [*c, *ys], acc


def _count_while(p: dict, invals: list) -> tuple[list, jax.Array]:
    (cj, cjc), (bj, bjc) = _closed(p["cond_jaxpr"]), _closed(p["body_jaxpr"])
    cn, bn = p["cond_nconsts"], p["body_nconsts"]
    cc, bc, init = invals[:cn], invals[cn:cn + bn], invals[cn + bn:]
    going = lambda c: _run_counting(cj, cjc, [*cc, *c])[0][0]  # noqa: E731  (batched under vmap: one per element)

    def body(carry: tuple) -> tuple:
        outs, f = _run_counting(bj, bjc, [*bc, *carry[0]])
        pred = going(carry[0])
        if pred.ndim:  # a vmapped loop runs while any element goes; the others keep their carry
            outs = [jnp.where(pred.reshape(pred.shape + (1,) * (o.ndim - pred.ndim)), o, x) for o, x in zip(outs, carry[0])]
        return outs, carry[1] + f

    return jax.lax.while_loop(lambda carry: jnp.any(going(carry[0])), body, (list(init), jnp.float32(0.0)))


def _count_cond(p: dict, invals: list) -> tuple[list, jax.Array]:
    branches = [lambda ops, b=b: _run_counting(*_closed(b), ops) for b in p["branches"]]
    return jax.lax.switch(invals[0], branches, invals[1:])


def _count_call(key: str):
    def rule(p: dict, invals: list) -> tuple[list, jax.Array]:
        return _run_counting(*_closed(p[key]), invals)
    return rule


_COUNTING_RULES = {"scan": _count_scan, "while": _count_while, "cond": _count_cond,
                   "pjit": _count_call("jaxpr"), "jit": _count_call("jaxpr"), "closed_call": _count_call("call_jaxpr"),
                   "remat": _count_call("jaxpr"), "checkpoint": _count_call("jaxpr"),
                   "custom_jvp_call": _count_call("call_jaxpr"), "custom_vjp_call": _count_call("call_jaxpr"),
                   "custom_vjp_call_jaxpr": _count_call("fun_jaxpr")}
