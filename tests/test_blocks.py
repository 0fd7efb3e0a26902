"""``macmarl train --procs P``: seed blocks in parallel processes, merged into one run directory
that equals (per seed) a one-process run; stopped with SIGINT and resumed."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import pytest

from macmarl import blocks, experiment, runs, status
from macmarl.cli import main
from macmarl.experiment import resolve_config, train

ARGS = ["train", "box-pushing-4x4", "fake", "--seeds", "5", "--seed", "2", "--quiet", "--checkpoint-every", "0"]


def strip_wall(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


def assert_same_run(a: Path, b: Path) -> None:
    assert strip_wall(runs.read_metrics(a)) == strip_wall(runs.read_metrics(b))
    for name in ("params_final.msgpack", "params_best.msgpack"):
        x, y = runs.load_params(a / name), runs.load_params(b / name)
        assert jax.tree.structure(x) == jax.tree.structure(y)
        for u, v in zip(jax.tree.leaves(x), jax.tree.leaves(y)):
            assert u.dtype == v.dtype and u.shape == v.shape and u.tobytes() == v.tobytes()
    sa, sb = (json.loads((r / "summary.json").read_text()) for r in (a, b))
    assert {k: v for k, v in sa.items() if k != "wall_s"} == {k: v for k, v in sb.items() if k != "wall_s"}


def test_seed_blocks():
    assert blocks.seed_blocks(range(5), 2) == [[0, 1, 2], [3, 4]]
    assert blocks.seed_blocks([7, 8, 9], 3) == [[7], [8], [9]]
    with pytest.raises(ValueError, match="at most one process per seed"):
        blocks.seed_blocks([0, 1], 3)


def test_procs_2_equals_procs_1(fake_algo, tmp_path):
    assert main([*ARGS, "--procs", "2", "--out", str(tmp_path / "p2")]) == 0
    assert main([*ARGS, "--procs", "1", "--out", str(tmp_path / "p1")]) == 0
    assert_same_run(tmp_path / "p2", tmp_path / "p1")
    assert status.read(tmp_path / "p2").state == status.COMPLETE
    assert sorted(p.name for p in (tmp_path / "p2" / "blocks").iterdir()) == ["seeds-2-4", "seeds-5-6"]
    assert runs.load_config(tmp_path / "p2")["blocks"] == [[2, 3, 4], [5, 6]]
    assert (tmp_path / "p2" / "learning_curve.png").is_file()
    # a complete parallel run is loaded, not trained again, by train(resume="auto") and --resume
    cfg = resolve_config("box-pushing-4x4", "fake")
    again = train(cfg, [2, 3, 4, 5, 6], out=tmp_path / "p2", resume="auto", progress=False)
    assert again.extra["already_complete"]
    assert main(["train", "--resume", str(tmp_path / "p2"), "--quiet"]) == 0


def test_sigint_then_resume_equals_uninterrupted(monkeypatch, tmp_path):
    # the trivial algorithm sleeping 0.5 s per chunk: 20 chunks, time enough to signal it midway
    monkeypatch.setitem(experiment.ALGOS, "dying", experiment.AlgoEntry("dying_algo", "DyingConfig"))
    run = tmp_path / "p2"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
    code = ("import sys, experiment_patch; from macmarl.cli import main; sys.exit(main(sys.argv[1:]))")
    (tmp_path / "experiment_patch.py").write_text(
        "from macmarl import experiment\n"
        "experiment.ALGOS['dying'] = experiment.AlgoEntry('dying_algo', 'DyingConfig')\n")
    env["PYTHONPATH"] += os.pathsep + str(tmp_path)
    args = [a if a != "fake" else "dying" for a in ARGS]
    long = ["--episodes", "200", "--set", "sleep_s=0.5"]
    proc = subprocess.Popen([sys.executable, "-c", code, *args, *long, "--procs", "2", "--out", str(run)], env=env,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 240
    while time.time() < deadline and not all(
            list((run / "blocks" / b / "checkpoints").glob("checkpoint-*.npz")) for b in ("seeds-2-4", "seeds-5-6")):
        assert proc.poll() is None, proc.stderr.read()
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert f"macmarl train --resume {run}" in err
    assert status.read(run).state == status.KILLED
    done = [max(r["episodes"] for r in runs.read_metrics(run / "blocks" / b)) for b in ("seeds-2-4", "seeds-5-6")]
    assert max(done) < 200  # stopped midway
    assert main(["train", "--resume", str(run), "--quiet", "--checkpoint-every", "0"]) == 0
    assert status.read(run).state == status.COMPLETE
    assert main([*args, *long[:2], "--set", "sleep_s=0", "--out", str(tmp_path / "p1")]) == 0
    assert_same_run(run, tmp_path / "p1")
