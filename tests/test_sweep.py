"""``macmarl sweep``: sweep files, a local sweep of two jobs (skip / resume), and the same sweep on a
local Ray head whose worker dies once mid-job."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from macmarl import experiment, runs
from macmarl.cli import main
from macmarl.experiment import resolve_config, train
from macmarl.sweep import SweepError, load_sweep

SWEEP = """\
name: tiny
envs: [box-pushing-4x4]
methods:
  - {algo: fake}
  - {label: fast, algo: fake, set: {step_size: 0.5}}
seeds: [3, 5]
set: {eval_freq: 10}
"""


def strip_wall(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


@pytest.fixture
def sweep_file(fake_algo, tmp_path):
    path = tmp_path / "tiny.yaml"
    path.write_text(SWEEP)
    return path


def direct(tmp_path: Path, name: str, **overrides) -> list[dict]:
    cfg = resolve_config("box-pushing-4x4", "fake", overrides={"eval_freq": 10, **overrides})
    return strip_wall(train(cfg, [3, 5], out=tmp_path / "direct" / name, progress=False).rows)


def test_example_sweep_file_loads():
    sweep = load_sweep(experiment.SWEEP_DIR / "box-pushing-6x6-actor-critic.yaml", out="somewhere")
    assert len(sweep.jobs) == 8
    assert sweep.jobs[0].name == "box-pushing-6x6/mac-iac/critic_lr=0.003/seeds-0-3"
    assert sweep.jobs[-1].seeds == (4, 5, 6, 7) and sweep.jobs[-1].config.critic_lr == 0.001
    assert all(j.config.total_episodes == 10000 and str(j.out).startswith("somewhere/") for j in sweep.jobs)


def test_grid_and_blocks(sweep_file, tmp_path):
    sweep_file.write_text(SWEEP.replace("seeds: [3, 5]", "seeds: 3\nblock: 2\ngrid: {n_envs: [2, 4]}"))
    jobs = load_sweep(sweep_file, out=tmp_path).jobs
    assert [(j.name, j.seeds) for j in jobs[:4]] == [
        ("box-pushing-4x4/fake/n_envs=2/seeds-0-1", (0, 1)), ("box-pushing-4x4/fake/n_envs=2/seeds-2-2", (2,)),
        ("box-pushing-4x4/fake/n_envs=4/seeds-0-1", (0, 1)), ("box-pushing-4x4/fake/n_envs=4/seeds-2-2", (2,))]
    assert len(jobs) == 8 and jobs[-1].config.step_size == 0.5


@pytest.mark.parametrize("text, message", [
    (SWEEP.replace("envs:", "env:"), "unknown key 'env'. Did you mean 'envs'"),
    (SWEEP.replace("box-pushing-4x4", "box-pushing-5x5"), "unknown environment 'box-pushing-5x5'"),
    (SWEEP.replace("algo: fake}", "algo: fakes}"), "unknown algorithm 'fakes'"),
    (SWEEP.replace("seeds: [3, 5]", "seeds: 0"), "'seeds' must be a number of seeds"),
    (SWEEP + "grid: {lr: 0.1}\n", "grid field 'lr' must be a non-empty list"),
    (SWEEP.replace("eval_freq: 10", "eval_freqs: 10"), "eval_freqs"),
])
def test_bad_sweep_files_are_refused(sweep_file, text, message):
    sweep_file.write_text(text)
    with pytest.raises(SweepError, match=message):
        load_sweep(sweep_file)


def test_local_sweep_runs_skips_and_resumes(sweep_file, tmp_path, capsys):
    out = tmp_path / "sweep"
    assert main(["sweep", str(sweep_file), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "box-pushing-4x4/fake: trained" in printed and "box-pushing-4x4/fast: trained" in printed
    assert strip_wall(runs.read_metrics(out / "box-pushing-4x4" / "fake")) == direct(tmp_path, "slow")
    assert strip_wall(runs.read_metrics(out / "box-pushing-4x4" / "fast")) == direct(tmp_path, "fast", step_size=0.5)
    # delete one job's result files: it is resumed from its final checkpoint, the other is skipped
    for name in ("summary.json", "status.json", "params_final.msgpack"):
        (out / "box-pushing-4x4" / "fast" / name).unlink()
    assert main(["sweep", str(sweep_file), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "box-pushing-4x4/fake: skipped" in printed and "box-pushing-4x4/fast: resumed" in printed
    assert strip_wall(runs.read_metrics(out / "box-pushing-4x4" / "fast")) == direct(tmp_path, "fast2", step_size=0.5)
    assert main(["sweep", str(sweep_file), "--list"]) == 0
    assert "runs/sweeps/tiny/box-pushing-4x4/fast" in capsys.readouterr().out


# --------------------------------------------------------------------------------------- Ray
def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def ray_head():
    """A Ray head on loopback in its own process group, its workers importing the tests' algorithms;
    no token authentication (loopback only), in the head and in this driver alike."""
    with pytest.MonkeyPatch.context() as monkeypatch:
        monkeypatch.setenv("RAY_AUTH_MODE", "disabled")  # before Ray is imported: it reads the mode once
        monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "0")
        yield from _ray_head()


def _ray_head():
    import tempfile

    ray = pytest.importorskip("ray")
    port = free_port()
    temp = tempfile.mkdtemp(prefix="rayt", dir="/tmp")  # short: Ray's socket paths must fit 107 bytes
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
    head = subprocess.Popen(
        [sys.executable, "-m", "ray.scripts.scripts", "start", "--head", "--block", f"--port={port}",
         "--node-ip-address=127.0.0.1", "--num-cpus=2", "--include-dashboard=false", f"--temp-dir={temp}",
         "--object-store-memory=100000000", "--disable-usage-stats"],
        env=env, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    address = f"127.0.0.1:{port}"
    try:
        deadline = time.time() + 120
        while True:
            assert head.poll() is None, f"ray start failed: {head.stderr.read()}"
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            assert time.time() < deadline, "the Ray head did not open its port in 120 s"
            time.sleep(0.5)
        yield address
    finally:
        if ray.is_initialized():
            ray.shutdown()
        if head.poll() is None:
            os.killpg(head.pid, signal.SIGTERM)  # the head and everything it started (its own session)
        try:
            head.wait(timeout=5)
        except subprocess.TimeoutExpired:
            os.killpg(head.pid, signal.SIGKILL)
            head.wait()
        leftover = subprocess.run(["pgrep", "-g", str(head.pid)], capture_output=True, text=True).stdout.split()
        for pid in leftover:  # processes of that group that outlived the head
            with contextlib.suppress(ProcessLookupError):
                os.kill(int(pid), signal.SIGKILL)
        shutil.rmtree(temp, ignore_errors=True)


def test_ray_sweep_survives_a_dead_worker(fake_algo, ray_head, tmp_path, monkeypatch):
    monkeypatch.setitem(experiment.ALGOS, "dying", experiment.AlgoEntry("dying_algo", "DyingConfig"))
    marker = tmp_path / "died-once"
    text = SWEEP.replace("algo: fake}", f"algo: dying, set: {{die_marker: '{marker}'}}}}")
    (tmp_path / "ray.yaml").write_text(text)
    out = tmp_path / "on-ray"
    assert main(["sweep", str(tmp_path / "ray.yaml"), "--ray", ray_head, "--out", str(out),
                 "--checkpoint-every", "0"]) == 0
    assert marker.is_file()  # a worker really died mid-job ...
    dying = out / "box-pushing-4x4" / "dying"
    sessions = json.loads((dying / "status.json").read_text())["sessions"]
    assert len(sessions) == 2 and sessions[0]["pid"] == int(marker.read_text())  # ... and the retry resumed
    assert main(["sweep", str(tmp_path / "ray.yaml"), "--out", str(tmp_path / "local")]) == 0
    for job in ("dying", "fast"):
        a = strip_wall(runs.read_metrics(out / "box-pushing-4x4" / job))
        b = strip_wall(runs.read_metrics(tmp_path / "local" / "box-pushing-4x4" / job))
        assert a == b and len(a) == 2 * 5


def test_reproduce_on_ray(fake_algo, ray_head, tmp_path, monkeypatch):
    from test_reproduce import FIGURE

    from macmarl.reproduce import reproduce

    configs = tmp_path / "configs"
    for env in ("box-pushing-4x4", "box-pushing-6x6"):
        (configs / env).mkdir(parents=True)
        (configs / env / "fake.yaml").write_text("eval_freq: 10\nn_envs: 2\n")
    monkeypatch.setattr(experiment, "CONFIG_DIR", configs)
    (tmp_path / "tiny.yaml").write_text(FIGURE)
    on_ray = reproduce(tmp_path / "tiny.yaml", seeds=2, out=tmp_path / "ray", ray=ray_head, report=lambda line: None)
    local = reproduce(tmp_path / "tiny.yaml", seeds=2, out=tmp_path / "local", report=lambda line: None)
    assert on_ray.figure.is_file()
    assert on_ray.table_csv.read_text() == local.table_csv.read_text()
    assert on_ray.table_md.read_text() == local.table_md.read_text()
