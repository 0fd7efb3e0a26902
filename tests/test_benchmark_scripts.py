"""The benchmark scripts run (their numbers are never asserted: the machines are shared)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import jax
import numpy as np
import pytest

from macmarl.algos import actor_critic, ppo
from macmarl.envs import make

ROOT = Path(__file__).resolve().parents[1]


def load_script(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
@pytest.mark.parametrize("family,cfg", [
    (actor_critic, actor_critic.ActorCriticConfig(algo="mac-iaicc", train_freq=2, n_envs=2)),
    (ppo, ppo.PPOConfig(algo="mac-mappo", train_freq=2, n_envs=2, epochs=1)),
])
def test_train_throughput_times_the_pure_update_of_both_actor_critic_families(family, cfg):
    bench = load_script("train_throughput")
    algo = family.make_train(cfg, make("box-pushing-6x6", horizon=5))  # short: compile time dominates
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    seconds = bench.pure_update_s(algo, cfg, jax.vmap(algo.init)(keys), keys)
    assert np.isfinite(seconds) and seconds > 0


@pytest.mark.slow
@pytest.mark.parametrize("workload", ["box-pushing-6x6:mac-iaicc", "warehouse-a:mac-dec-q"])
def test_learn_cut_times_the_learn_step_of_both_families_on_ended_batches(workload, monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    bench = load_script("learn_cut")
    w = bench.build(workload, 2, {"horizon": 24})  # cuts at 16 and 24
    learn, params, ended, extra = bench.learn_pieces(w)
    for live in (24, 10):
        batch = ended(live)
        valid = batch.valid if hasattr(batch, "valid") else batch["valid"]
        assert not np.any(np.asarray(valid)[..., live:])
        out = jax.block_until_ready(learn(*params, batch, *extra))
        assert all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree.leaves(out))


@pytest.mark.slow
def test_trained_cut_times_both_sides_from_a_runs_checkpoint_and_they_play_the_same_steps(tmp_path, monkeypatch):
    from macmarl.experiment import resolve_config, train

    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    bench = load_script("trained_cut")
    cfg = resolve_config("box-pushing-4x4", "mac-iaicc",
                         overrides={"train_freq": 4, "n_envs": 4, "eval_freq": 8, "total_episodes": 16, "horizon": 24})
    train(cfg, seeds=[0, 1], out=tmp_path / "run", progress=False, checkpoint_every=0)
    cfg2, seeds, state, meta = bench.trained_state(tmp_path / "run")
    assert seeds == [0, 1] and meta["episodes"] == 16 and cfg2 == cfg
    whole, cut = bench.chunk_fn(cfg2, 2, prefix_cuts=1), bench.chunk_fn(cfg2, 2)
    a, b = (jax.block_until_ready(f(state))[0] for f in (whole, cut))
    assert np.array_equal(np.asarray(a.env_steps), np.asarray(b.env_steps))
    assert np.all(np.asarray(a.env_steps) > np.asarray(state.env_steps))
