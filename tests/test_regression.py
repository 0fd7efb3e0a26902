"""Fixed-seed training regressions: short runs whose results are pinned to the values today's code
produced (main at bea60ed), so that speed work cannot change learning unnoticed.

Each case trains 2 seeds vmapped (the driver's layout: ``jit(vmap(update))``) for a few
iterations on a tiny budget, then evaluates. Pinned per case: the final evaluation returns, the
mean of every training metric of the last chunk, and the final online parameters of every net
(a SHA-256 of their float32 bytes plus their sum and sum of squares).

Tolerance: XLA compiles for the host CPU's vector units, so the same code rounds float32 sums
differently on different CPUs (between two of this project's machines: returns and episode
lengths identical, metrics and parameter sums within 4e-7 relative, digests different). Every
case is therefore compared to ``RTOL`` (25x that), far below what a change of learning moves:
a learning rate 0.1 % higher moves bp4-mac-cen-q's loss by 1.8e-3 and its parameter sum by 1.9e-2
relative. The episode count is exact everywhere. A case whose reductions a speed change
legitimately reordered gets a looser tolerance in ``TOLERANT``, with the reason next to it. The
digest is kept in the table: on the machine that pinned it, equal digests mean bit for bit.
Nothing else may change a pinned value.

Regenerate (only after a change that is *meant* to change learning): ``python tests/test_regression.py``.
"""

from __future__ import annotations

import hashlib
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from macmarl.experiment import algo_entry, make_env, resolve_config

# name: (env, algo, config overrides, iterations per chunk, chunks)
CASES: dict[str, tuple[str, str, dict, int, int]] = {
    "bp4-mac-dec-q": ("box-pushing-4x4", "mac-dec-q",
                      dict(start_train=4, batch_size=8, buffer_size=64, train_freq=5, trace_len=5,
                           target_update_freq=50, eval_episodes=2), 12, 2),
    "bp4-mac-cen-q": ("box-pushing-4x4", "mac-cen-q",
                      dict(start_train=4, batch_size=8, buffer_size=64, train_freq=5, trace_len=5,
                           target_update_freq=50, eval_episodes=2), 12, 2),
    "wha-mac-dec-ddrqn": ("warehouse-a", "mac-dec-ddrqn",
                          dict(start_train=2, batch_size=4, buffer_size=16, sample_episodes=True, train_freq=32,
                               target_update_freq=200, eval_episodes=1, horizon=60), 6, 2),
    "bp6-mac-iac": ("box-pushing-6x6", "mac-iac", dict(train_freq=8, n_envs=8, eval_episodes=4), 4, 2),
    "bp6-mac-cac": ("box-pushing-6x6", "mac-cac",
                    dict(train_freq=4, n_envs=4, n_step_td=3, eval_episodes=4, cac_conditional_logprob=True), 4, 2),
    "bp6-naive-mac-iacc": ("box-pushing-6x6", "naive-mac-iacc",
                           dict(train_freq=8, n_envs=4, ref_collection=True, c_target_update_freq=16,
                                eval_episodes=4), 4, 2),
    "bp6-mac-iaicc": ("box-pushing-6x6", "mac-iaicc", dict(train_freq=8, n_envs=8, c_target_update_freq=16,
                                                           eval_episodes=4), 4, 2),
    "wha-mac-iaicc": ("warehouse-a", "mac-iaicc", dict(horizon=80, c_target_update_freq=8, eval_episodes=2), 4, 2),
}

# Relative (and absolute) tolerance of every comparison: float32 rounding across CPUs (module docstring).
RTOL = 1e-5

# Cases whose float reductions were reordered by a speed change: name -> (rtol, why).
TOLERANT: dict[str, tuple[float, str]] = {}

SEEDS = (3, 11)


def _params(state):
    """The online parameters of every learner of a train state (value-based or actor-critic)."""
    names = ("dec", "cen") if hasattr(state, "dec") else ("actor", "critic")
    return {n: getattr(state, n).params for n in names if getattr(state, n) is not None}


def run_case(name: str) -> dict:
    """Train one case and return what is pinned."""
    env_name, algo_name, overrides, chunk, chunks = CASES[name]
    cfg = resolve_config(env_name, algo_name, overrides=overrides)
    algo = algo_entry(algo_name).load()[1](cfg, make_env(cfg))
    keys = jax.vmap(jax.random.PRNGKey)(jnp.asarray(SEEDS))
    state = jax.jit(jax.vmap(algo.init))(keys)
    update = jax.jit(jax.vmap(lambda s: algo.update(s, chunk)))
    for _ in range(chunks):
        state, metrics = update(state)
    returns = jax.jit(jax.vmap(algo.evaluate))(state, jax.vmap(lambda k: jax.random.fold_in(k, 7))(keys))
    leaves = [np.asarray(x, np.float32) for x in jax.tree.leaves(_params(state))]
    digest = hashlib.sha256(b"".join(x.tobytes() for x in leaves)).hexdigest()[:16]
    return {
        "returns": [float(r) for r in np.asarray(returns)],
        "metrics": {k: float(np.mean(np.asarray(v, np.float64))) for k, v in sorted(metrics.items())},
        "param_sum": float(sum(np.sum(x, dtype=np.float64) for x in leaves)),
        "param_sq": float(sum(np.sum(np.square(x, dtype=np.float64)) for x in leaves)),
        "digest": digest,
        "env_steps": int(np.sum(np.asarray(state.env_steps))),
    }


PINNED: dict[str, dict] = {
    'bp4-mac-cen-q': {'returns': [-389.98779296875, -4.336905002593994], 'metrics': {'epsilon': 0.996793751915296, 'loss_cen': 38.566606332858406, 'loss_dec': 0.0, 'train_return': -1.2356339891751607}, 'param_sum': 36.62877151983594, 'param_sq': 780.1743894503602, 'digest': '03ad2cfd70359141', 'env_steps': 1369},
    'bp4-mac-dec-q': {'returns': [-408.6234130859375, -812.9099731445312], 'metrics': {'epsilon': 0.996793751915296, 'loss_cen': 0.0, 'loss_dec': 37.06065260370573, 'train_return': -1.0571945508321126}, 'param_sum': 62.40557657208137, 'param_sq': 1086.8171672782303, 'digest': '88081b39db0dbe21', 'env_steps': 1336},
    'bp6-mac-cac': {'returns': [1.2334587574005127, 2.997467279434204], 'metrics': {'actor_loss': 3.296278700232506, 'advantage': 7.681492507457733, 'critic_loss': 114.43532657623291, 'entropy': 2.6367945671081543, 'epsilon': 0.9945549964904785, 'train_return': 4.4669580310583115}, 'param_sum': 23.578215435506195, 'param_sq': 1004.7789090961467, 'digest': 'b1c4a565824f3741', 'env_steps': 2504},
    'bp6-mac-iac': {'returns': [-4.732835292816162, -4.369927406311035], 'metrics': {'actor_loss': 1.5894607016816735, 'advantage': 3.5036384761333466, 'critic_loss': 52.66463661193848, 'entropy': 2.079440265893936, 'epsilon': 0.9891100078821182, 'train_return': 9.353984296321869}, 'param_sum': 18.932366568289467, 'param_sq': 1779.3391395573874, 'digest': '17f4659f06fb7c2e', 'env_steps': 4328},
    'bp6-mac-iaicc': {'returns': [-3.714020252227783, -5.7120361328125], 'metrics': {'actor_loss': 1.5877586817368865, 'advantage': 3.483606666326523, 'critic_loss': 51.06643056869507, 'entropy': 2.079440176486969, 'epsilon': 0.9891100078821182, 'train_return': 9.353984296321869}, 'param_sum': -20.397486352575015, 'param_sq': 1884.7275704877982, 'digest': 'e3e47f86ca495899', 'env_steps': 4328},
    'bp6-naive-mac-iacc': {'returns': [-3.714020252227783, -0.8270602226257324], 'metrics': {'actor_loss': 1.4531666859984398, 'advantage': 3.470201313495636, 'critic_loss': 166.77476453781128, 'entropy': 2.07943993806839, 'epsilon': 0.9891100078821182, 'train_return': 7.326159715652466}, 'param_sum': -36.322912100143185, 'param_sq': 1397.5036309044997, 'digest': 'b5d67f69eceb4df6', 'env_steps': 4520},
    'wha-mac-dec-ddrqn': {'returns': [-70.0, -210.0], 'metrics': {'epsilon': 0.999382495880127, 'loss_cen': 73.65019114812215, 'loss_dec': 82.92158190409343, 'train_return': -77.5}, 'param_sum': 82.45362686733574, 'param_sq': 2258.77604748809, 'digest': '12131e15f7b8883f', 'env_steps': 1440},
    'wha-mac-iaicc': {'returns': [-60.0, -115.0], 'metrics': {'actor_loss': -31.484461188316345, 'advantage': 36.61325240135193, 'critic_loss': 1823.918441772461, 'entropy': 1.5214495211839676, 'epsilon': 0.9979100078344345, 'train_return': -81.875}, 'param_sum': 75.25211952233508, 'param_sq': 3493.1680320044043, 'digest': '3c295cafc4205df4', 'env_steps': 5120},
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_fixed_seed_run_matches_pinned(name: str) -> None:
    got, want = run_case(name), PINNED[name]
    assert got["env_steps"] == want["env_steps"], "a different number of env steps: the episodes changed"
    assert got["metrics"].keys() == want["metrics"].keys()
    rtol = TOLERANT.get(name, (RTOL, ""))[0]
    np.testing.assert_allclose(got["returns"], want["returns"], rtol=rtol, atol=rtol)
    for k, v in want["metrics"].items():
        np.testing.assert_allclose(got["metrics"][k], v, rtol=rtol, atol=rtol, err_msg=k)
    np.testing.assert_allclose([got["param_sum"], got["param_sq"]], [want["param_sum"], want["param_sq"]],
                               rtol=rtol, err_msg="final parameters differ from the pinned run")


if __name__ == "__main__":  # print the PINNED table for today's code
    names = sys.argv[1:] or sorted(CASES)
    print("PINNED: dict[str, dict] = {")
    for n in names:
        print(f"    {n!r}: {run_case(n)!r},")
    print("}")
