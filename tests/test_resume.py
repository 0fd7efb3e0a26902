"""Killed, stopped and damaged runs resume to exactly the result of an uninterrupted run.

Each test drives real ``macmarl train`` processes (through ``launch_train.py``, which can pause
a process after a chosen checkpoint or SIGKILL it in the middle of writing one) and compares the
resumed run's metrics (every column but the wall clock), final and best parameters with those
of an uninterrupted run of the same seeds. The subprocesses share a JAX compilation cache to
save compile time; the reference runs of ``test_same_seeds_give_identical_runs`` compile
without it, so two independent compilations are compared too.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import jax
import pytest

from macmarl import runs, status

HERE = Path(__file__).parent
SRC = HERE.parent / "src"

# Tiny runs of both families on Box Pushing 4x4: 8 chunks of 10 (value-based) or 8 (actor-critic) episodes.
FAMILIES = {
    "value": ["box-pushing-4x4", "mac-dec-q", "--seeds", "2", "--episodes", "80", "--set", "start_train=5",
              "eval_freq=10", "buffer_size=500", "batch_size=8", "eps_decay_episodes=40", "train_freq=5"],
    "actor-critic": ["box-pushing-4x4", "mac-iaicc", "--seeds", "2", "--episodes", "64", "--set", "eval_freq=8",
                     "train_freq=4", "n_envs=4", "eps_stable_at=32"],
}
CHUNK_EPISODES = {"value": 10, "actor-critic": 8}


def _env(cache: Path | None) -> dict:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(SRC), str(HERE)])}
    for key in [k for k in env if k.startswith("JAX_COMPILATION_CACHE") or k.startswith("JAX_PERSISTENT_CACHE")]:
        del env[key]
    if cache is not None:
        env.update(JAX_COMPILATION_CACHE_DIR=str(cache), JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
                   JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES="0")
    return env


def launch(train_args: list[str], cache: Path | None, pause_after_chunk: int | None = None,
           die_writing: int | None = None) -> subprocess.Popen:
    faults = []
    if pause_after_chunk is not None:
        faults += ["--pause-after-chunk", str(pause_after_chunk)]
    if die_writing is not None:
        faults += ["--die-writing", str(die_writing)]
    cmd = [sys.executable, str(HERE / "launch_train.py"), *faults, "--", "train", *train_args, "--quiet", "--json"]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(cache))


def finish(proc: subprocess.Popen, timeout: float = 900) -> tuple[int, str, str]:
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err


def wait_paused(proc: subprocess.Popen) -> None:
    line = proc.stdout.readline()
    if line.strip() != "PAUSED":
        code, out, err = finish(proc)
        pytest.fail(f"the run did not pause (exit {code}): {line}{out}\n{err[-3000:]}")


def train(run: Path, family: str, cache: Path | None, every: str = "0", **faults) -> subprocess.Popen:
    return launch([*FAMILIES[family], "--out", str(run), "--checkpoint-every", every], cache, **faults)


def resume(run: Path, cache: Path | None, every: str = "0", **faults) -> subprocess.Popen:
    return launch(["--resume", str(run), "--checkpoint-every", every], cache, **faults)


def checkpoint_names(run: Path) -> list[str]:
    return sorted(p.name for p in (run / "checkpoints").iterdir())


def outcome(run: Path) -> dict:
    """What must not depend on interruptions: metrics without the wall clock, parameters, summary."""
    rows = [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader((run / "metrics.csv").open())]
    params = {which: runs.load_params(run / f"params_{which}.msgpack") for which in ("final", "best")}
    summary = {k: v for k, v in json.loads((run / "summary.json").read_text()).items() if k != "wall_s"}
    return {"rows": rows, "params": params, "summary": summary}


def assert_identical(a: dict, b: dict) -> None:
    assert a["rows"] == b["rows"]
    assert a["summary"] == b["summary"]
    for which in ("final", "best"):
        la, ta = jax.tree.flatten(a["params"][which])
        lb, tb = jax.tree.flatten(b["params"][which])
        assert ta == tb
        for x, y in zip(la, lb):
            assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("jax-cache")


@pytest.fixture(scope="module")
def reference(tmp_path_factory, cache):
    """The directory of one uninterrupted run per family (the first also fills the compilation cache)."""
    made = {}

    def get(family: str) -> dict:
        if family not in made:
            run = tmp_path_factory.mktemp(f"ref-{family}") / "run"
            code, _, err = finish(train(run, family, cache))
            assert code == 0, err[-3000:]
            assert status.read(run).state == status.COMPLETE
            made[family] = run
        return made[family]

    return get


@pytest.mark.parametrize("family", list(FAMILIES))
def test_sigkill_then_ctrl_c_then_resume_gives_the_uninterrupted_result(tmp_path, family, cache, reference):
    expected = outcome(reference(family))
    run = tmp_path / "run"

    # 1. SIGKILL after chunk 3 was trained and logged but not checkpointed (checkpoints after every chunk)
    proc = train(run, family, cache, pause_after_chunk=3)
    wait_paused(proc)
    assert status.read(run).state == status.RUNNING
    proc.send_signal(signal.SIGKILL)
    code, _, _ = finish(proc)
    assert code == -signal.SIGKILL
    killed = status.read(run)
    assert killed.state == status.KILLED and "died without stopping" in killed.detail
    assert checkpoint_names(run) == ["checkpoint-000001.npz", "checkpoint-000002.npz"]

    # 2. resume with no checkpoint due for an hour; Ctrl-C after chunk 5 makes the checkpoint
    proc = resume(run, cache, every="3600", pause_after_chunk=5)
    wait_paused(proc)
    proc.send_signal(signal.SIGINT)
    code, out, err = finish(proc)
    assert code == 130, err[-3000:]
    assert err.strip().splitlines()[-1] == (f"stopped by SIGINT at episode {5 * CHUNK_EPISODES[family]}; checkpoint "
                                            f"checkpoint-000005.npz written. Resume with: macmarl train --resume {run}")
    assert "Traceback" not in err
    stopped = status.read(run)
    assert stopped.state == status.KILLED and "stopped by SIGINT" in stopped.detail
    assert checkpoint_names(run) == ["checkpoint-000002.npz", "checkpoint-000005.npz"]

    # 3. resume to the end
    code, out, err = finish(resume(run, cache))
    assert code == 0, err[-3000:]
    assert status.read(run).state == status.COMPLETE
    assert_identical(outcome(run), expected)
    assert len(status.read(run).doc["sessions"]) == 3
    assert checkpoint_names(run) == ["checkpoint-000008.npz"]  # a complete run keeps its final checkpoint only


@pytest.mark.slow  # the same faults are checked on the file level in test_checkpoints.py
def test_a_kill_inside_a_checkpoint_write_and_a_truncated_checkpoint_are_survived(tmp_path, cache, reference):
    expected = outcome(reference("value"))
    run = tmp_path / "run"
    code, _, _ = finish(train(run, "value", cache, die_writing=3))  # killed while writing chunk 3's checkpoint
    assert code == -signal.SIGKILL
    names = checkpoint_names(run)
    assert names[1:] == ["checkpoint-000001.npz", "checkpoint-000002.npz"]
    assert names[0].startswith(".checkpoint-000003.npz."), "the half-written file keeps its temporary name"

    proc = resume(run, cache, pause_after_chunk=5)  # writes the checkpoints of chunks 3 and 4, then pauses
    wait_paused(proc)
    assert checkpoint_names(run) == ["checkpoint-000003.npz", "checkpoint-000004.npz"]  # the temporary file is gone
    proc.send_signal(signal.SIGKILL)
    finish(proc)
    newest = run / "checkpoints" / "checkpoint-000004.npz"
    newest.write_bytes(newest.read_bytes()[: newest.stat().st_size // 3])  # a disk that lost the tail

    code, out, err = finish(resume(run, cache))
    assert code == 0, err[-3000:]
    assert f"refused checkpoint: {newest} is truncated or corrupt" in err
    assert "moved it to checkpoint-000004.npz.corrupt, using the previous one" in err
    assert_identical(outcome(run), expected)


@pytest.mark.slow  # every resume test compares two runs of the same seeds too (sharing compiled code)
def test_same_seeds_give_identical_runs(tmp_path, reference):
    """Two uninterrupted runs, compiled independently (no shared cache), agree exactly."""
    run = tmp_path / "again"
    code, _, err = finish(train(run, "actor-critic", cache=None))
    assert code == 0, err[-3000:]
    assert_identical(outcome(run), outcome(reference("actor-critic")))


def test_resuming_a_complete_run_trains_nothing(cache, reference):
    run = reference("value")
    before = {p.name: p.stat().st_mtime_ns for p in run.iterdir()}
    code, out, err = finish(resume(run, cache))
    assert code == 0, err[-3000:]
    assert json.loads(out)["already_complete"] is True
    assert json.loads(out)["final_eval_return_per_seed"] == json.loads((run / "summary.json").read_text())["final_eval_return"]
    assert {p.name: p.stat().st_mtime_ns for p in run.iterdir()} == before


def test_a_run_written_before_a_config_field_existed_resumes_with_the_fields_value(tmp_path, capsys):
    """A run directory whose saved config lacks a field this code added is the same run (resumed
    with the field's value, said on stderr); a field whose value differs is another run."""
    import dataclasses

    import yaml

    from macmarl import experiment

    assert experiment.config_differences({"a": 1}, {"a": 1, "b": 2}) == ([], ["b"])
    assert experiment.config_differences({"a": 1, "c": 3}, {"a": 2}) == (["a", "c"], [])
    cfg = experiment.resolve_config("box-pushing-4x4", "mac-dec-q")
    run = tmp_path / "run"
    runs.create(run, cfg, [0, 1])
    doc = yaml.safe_load((run / "config.yaml").read_text())
    del doc["config"]["prefix_cuts"]  # as written before session 25
    (run / "config.yaml").write_text(yaml.safe_dump(doc))
    assert experiment._open_run_dir(run, cfg, [0, 1], resume=True) == run
    assert "before the config field 'prefix_cuts' existed; resuming with prefix_cuts=3" in capsys.readouterr().err
    with pytest.raises(runs.RunDirError, match="holds another run"):
        experiment._open_run_dir(run, dataclasses.replace(cfg, lr=cfg.lr * 2), [0, 1], resume=True)
