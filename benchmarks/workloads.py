"""The spec §11 training workloads the speed benchmarks measure, and two helpers they share:
building a workload's vmapped training pieces, and the machine's GEMM-in-scan rate.

A workload is a paper preset (``configs/<env>/<algo>.yaml``) named ``ENV:ALGO``; the four of
issue 15 are :data:`WORKLOADS`. ``gemm_rate()`` times a 200-step ``lax.scan`` of batched
``[20, 4, 32] x [20, 32, 96]`` einsums (the shape of 20 seeds x 4 envs of a 32-wide GRU layer)
and returns its GFLOP/s, the reference the achieved training GFLOP/s is compared with.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp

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

    @property
    def seeds(self) -> int:
        return int(self.keys.shape[0])


def build(name: str, seeds: int, overrides: dict | None = None) -> Workload:
    """The preset ``ENV:ALGO`` with ``overrides``, initialised for ``seeds`` seeds (keys 0..seeds-1)."""
    env_name, algo_name = name.split(":")
    cfg = resolve_config(env_name, algo_name, overrides=overrides)
    env = make_env(cfg)
    algo = build_algo(cfg, env)
    keys = jax.vmap(jax.random.PRNGKey)(jnp.arange(seeds))
    state = jax.jit(jax.vmap(algo.init))(keys)
    return Workload(name, cfg, env, algo, keys, state)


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


def gemm_rate(reps: int = 20) -> float:
    """GFLOP/s of a ``GEMM_STEPS``-step ``lax.scan`` of batched ``[S, M, K] x [S, K, N]`` einsums
    (fastest of ``reps``), counting 2·S·M·K·N FLOPs per step."""
    s, m, k, n = GEMM_SHAPE

    def run(x: jax.Array, w: jax.Array) -> jax.Array:
        def body(c: jax.Array, _: Any) -> tuple[jax.Array, None]:
            y = jnp.einsum("smk,skn->smn", c, w)
            return jnp.tanh(y[..., :k] + y[..., k:2 * k] + y[..., 2 * k:]), None  # keeps the chain alive
        return jax.lax.scan(body, x, None, length=GEMM_STEPS)[0]

    x = jax.random.normal(jax.random.PRNGKey(0), (s, m, k))
    w = jax.random.normal(jax.random.PRNGKey(1), (s, k, n)) / jnp.sqrt(k)
    _, t = best_time(jax.jit(run), x, w, reps=reps)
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


def _jaxpr_dot_flops(jaxpr: Any) -> float:
    total = 0.0
    for eqn in jaxpr.eqns:
        name = eqn.primitive.name
        if name == "dot_general":
            (lc, rc), (lb, rb) = eqn.params["dimension_numbers"]
            lhs, rhs = (v.aval.shape for v in eqn.invars)
            free_rhs = [d for i, d in enumerate(rhs) if i not in rc and i not in rb]
            total += 2.0 * math.prod(lhs) * math.prod(free_rhs)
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
