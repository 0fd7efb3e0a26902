"""The benchmark scripts run (their numbers are never asserted: the machines are shared)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import yaml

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
def test_train_throughput_times_the_pure_update_of_both_actor_critic_families(family, cfg, monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    bench = load_script("train_throughput")
    env = make("box-pushing-6x6", horizon=5)  # short: compile time dominates
    algo = family.make_train(cfg, env)
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    w = bench.Workload("box-pushing-6x6:" + cfg.algo, cfg, env, algo, keys, jax.vmap(algo.init)(keys))
    seconds = bench.pure_update_s(w, w.state)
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


def test_executed_flops_count_the_trips_loops_make_and_the_branches_taken(monkeypatch):
    import importlib

    from macmarl.batching import any_in_batch

    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    workloads = importlib.import_module("workloads")

    def blocks(x, w, n):  # 10 steps, of which the first n multiply [4, 8] by [8, 8]
        def body(c, i):
            return jax.lax.cond(any_in_batch(i < n), lambda c: jnp.tanh(c @ w), lambda c: c, c), None
        return jax.lax.scan(body, x, jnp.arange(10))[0].sum()

    x, w, one = jnp.ones((4, 8)), jnp.full((8, 8), 0.01), 2 * 4 * 8 * 8
    flops, out = workloads.executed_dot_flops(blocks, x, w, 3)
    assert flops == 3 * one and out == blocks(x, w, 3)
    assert workloads.dot_flops(blocks, x, w, 3) == 10 * one  # the static counter: every step
    assert workloads.executed_dot_flops(jax.grad(blocks, argnums=1), x, w, 3)[0] == 3 * one * 3  # forward + 2 products back
    # under vmap the branch runs for all 5 sequences while any needs it: up to the largest n
    batched = jax.vmap(blocks, in_axes=(0, None, 0))
    assert workloads.executed_dot_flops(batched, jnp.ones((5, 4, 8)), w, jnp.array([1, 2, 3, 4, 6]))[0] == 5 * 6 * one
    trips = lambda x, w: jax.lax.fori_loop(0, 7 * (x.sum() > 0).astype(jnp.int32), lambda i, c: c @ w, x)  # noqa: E731
    assert workloads.executed_dot_flops(trips, x, w)[0] == 7 * one
    # a vmapped loop with a batched predicate: trips until the last element stops, each for all
    n_trips = lambda x, w, n: jax.lax.while_loop(lambda c: c[0] < n, lambda c: (c[0] + 1, c[1] @ w), (0, x))[1]  # noqa: E731
    flops, out = workloads.executed_dot_flops(jax.vmap(n_trips, in_axes=(0, None, 0)), jnp.ones((3, 4, 8)), w,
                                              jnp.array([2, 5, 1]))
    assert flops == 3 * 5 * one
    assert np.allclose(out, jax.vmap(n_trips, in_axes=(0, None, 0))(jnp.ones((3, 4, 8)), w, jnp.array([2, 5, 1])))


def test_reference_learning_reads_back_finished_seeds_and_refuses_other_settings(tmp_path, monkeypatch, capsys):
    bench = load_script("reference_learning")
    calls = tmp_path / "calls"
    fake = tmp_path / "python"  # stands in for the reference venv's python running their script
    fake.write_text(f"#!/bin/sh\necho run $OMP_NUM_THREADS $MKL_NUM_THREADS >> {calls}\n"
                    "echo '[1] Finished: 0/20 Evaluate learned policies with averaged returns 3.5 ...'\n"
                    "echo '[1] Finished: 10/20 Evaluate learned policies with averaged returns 260.0 ...'\n")
    fake.chmod(0o755)
    (tmp_path / "ref" / "scripts").mkdir(parents=True)
    (tmp_path / "ref" / "scripts" / "pg_based_main.py").write_text("")

    def run(*extra):
        monkeypatch.setattr("sys.argv", ["reference_learning", "--cell", "6x6:mac-cac", "--seeds", "2", "--procs", "1",
                                         "--python", str(fake), "--macromarl", str(tmp_path / "ref"),
                                         "--out", str(tmp_path / "out"), *extra])
        bench.main()
        return json.loads(capsys.readouterr().out.strip().splitlines()[-1])

    first = run("--set", "total_episodes=20")
    assert first["final_eval_return"] == [260.0, 260.0] and first["seeds_meeting_bar"] == 2
    assert calls.read_text().splitlines() == ["run 1 1"] * 2  # one CPU thread per reference process
    again = run("--set", "total_episodes=20")
    assert {k: v for k, v in again.items() if k != "wall_s"} == {k: v for k, v in first.items() if k != "wall_s"}
    assert calls.read_text().count("run") == 2  # both seeds read back, none run again
    report = run("--set", "total_episodes=20", "--report")
    assert report["wall_s"] is None and report["seeds"] == [1, 2]
    assert {k: v for k, v in report.items() if k != "wall_s"} == {k: v for k, v in first.items() if k != "wall_s"}
    monkeypatch.setattr("sys.argv", ["reference_learning", "--cell", "6x6:mac-cac", "--seeds", "2", "--set",
                                     "total_episodes=20", "--out", str(tmp_path / "out"), "--report"])
    bench.main()  # a report needs neither their clone nor their venv
    assert json.loads(capsys.readouterr().out)["final_eval_return"] == [260.0, 260.0]
    with pytest.raises(SystemExit, match="no seed of .* has finished yet"):
        run("--set", "total_episodes=30", "--report")
    assert calls.read_text().count("run") == 2  # a report runs nothing
    saved = tmp_path / "out" / "6x6-mac-cac+total_episodes=20+seeds1-2" / "config.yaml"
    older = yaml.safe_load(saved.read_text())
    del older["config"]["ref_evaluation"]  # written before the field existed: its default is assumed
    saved.write_text(yaml.safe_dump(older))
    assert run("--set", "total_episodes=20", "--report")["seeds"] == [1, 2]
    older["config"]["ref_evaluation"] = True
    saved.write_text(yaml.safe_dump(older))
    with pytest.raises(SystemExit, match="holds a reference run of other settings"):
        run("--set", "total_episodes=20", "--report")
    saved.write_text("other: 1\n")
    with pytest.raises(SystemExit, match="holds a reference run of other settings"):
        run("--set", "total_episodes=20")


def test_eval_protocol_bias_finds_the_first_finished_average_above_the_full_one():
    """The random policy on Box Pushing 4x4: episodes that end early (a box reached the goal) are
    the rewarded ones, so the first 4 of 8 restarting envs to finish score far above 4 episodes
    run to their ends (0.11 against 15.21 with these settings)."""
    bench = load_script("eval_protocol_bias")
    full, first = bench.protocol_means(make("box-pushing-4x4"), seed=0, n_env=8, episodes=4, evaluations=20)
    assert np.isfinite(full) and first > full + 5.0
