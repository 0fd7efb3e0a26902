"""``train --devices D``: the seeds cut into D blocks trained side by side, one per device, equal
per seed to a one-device run; clear errors where the devices or seeds do not fit."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import jax
import pytest

from macmarl import devices, runs
from macmarl.cli import main
from macmarl.config import ConfigError
from macmarl.experiment import resolve_config, train
from test_blocks import ARGS, assert_same_run

TWO_RUNS = """
import sys
from macmarl import experiment
from macmarl.cli import main
experiment.ALGOS['fake'] = experiment.AlgoEntry('fake_algo', 'FakeConfig')
args, api, d2, d1 = sys.argv[1:-3], *sys.argv[-3:]
cfg = experiment.resolve_config('box-pushing-4x4', 'fake')
experiment.train(cfg, [2, 3, 4, 5], out=api, devices=2, progress=False, checkpoint_every=0)  # no set-up call
assert main([*args, '--devices', '2', '--out', d2]) == 0
assert main([*args, '--out', d1]) == 0
"""


def test_two_cpu_devices_equal_one_per_seed(fake_algo, tmp_path):
    jax.devices()  # this process's backend runs with one CPU device
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
    api, d2, d1 = tmp_path / "api", tmp_path / "d2", tmp_path / "d1"
    args = [a if a != "5" else "4" for a in ARGS]  # 4 seeds: 2 per device
    done = subprocess.run([sys.executable, "-c", TWO_RUNS, *args, str(api), str(d2), str(d1)], env=env,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert_same_run(d2, d1)
    assert_same_run(api, d1)
    assert runs.load_config(d2)["devices"] == 2 and runs.load_config(api)["devices"] == 2
    assert "devices" not in runs.load_config(d1)
    # a complete run is loaded, not trained again, in a process with one device
    assert main(["train", "--resume", str(d2), "--quiet"]) == 0


SWEEP_RUNS = """
import sys
from macmarl import experiment
from macmarl.cli import main
experiment.ALGOS['fake'] = experiment.AlgoEntry('fake_algo', 'FakeConfig')
sweep, d2, d1 = sys.argv[1:]
assert main(['sweep', sweep, '--devices', '2', '--out', d2]) == 0  # the first computation of this process
assert main(['sweep', sweep, '--out', d1]) == 0
"""


def test_a_sweep_on_two_devices_equals_one_per_seed_and_checks_every_split_first(fake_algo, tmp_path, capsys):
    jax.devices()
    sweep = tmp_path / "tiny.yaml"
    sweep.write_text("name: tiny\nenvs: [box-pushing-4x4]\nmethods: [{algo: fake}]\nseeds: [2, 3, 4, 5]\n"
                     "set: {eval_freq: 10}\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
    d2, d1 = tmp_path / "d2", tmp_path / "d1"
    done = subprocess.run([sys.executable, "-c", SWEEP_RUNS, str(sweep), str(d2), str(d1)], env=env,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    job = Path("box-pushing-4x4") / "fake"
    assert_same_run(d2 / job, d1 / job)
    assert runs.load_config(d2 / job)["devices"] == 2 and "devices" not in runs.load_config(d1 / job)
    # seeds that do not split: refused, naming the job, before any job trains
    uneven = tmp_path / "uneven.yaml"
    uneven.write_text(sweep.read_text().replace("seeds: [2, 3, 4, 5]", "seeds: [2, 3, 4, 5, 6, 7, 8]\nblock: 4"))
    assert main(["sweep", str(uneven), "--devices", "2", "--out", str(tmp_path / "odd")]) == 2
    assert "job box-pushing-4x4/fake/seeds-6-8: 3 seeds do not split evenly over 2 devices" in capsys.readouterr().err
    assert not (tmp_path / "odd").exists()


def test_devices_that_do_not_fit_are_refused_before_anything_is_written(fake_algo, tmp_path):
    jax.devices()  # this process's backend runs with one CPU device
    cfg = resolve_config("box-pushing-4x4", "fake")
    with pytest.raises(ConfigError, match="3 seeds do not split evenly over 2 devices"):
        train(cfg, [0, 1, 2], out=tmp_path / "odd", devices=2, progress=False)
    with pytest.raises(ConfigError, match="2 devices asked for, JAX has 1 cpu"):
        train(cfg, [0, 1], out=tmp_path / "many", devices=2, progress=False)
    with pytest.raises(ConfigError, match="devices must be at least 1"):
        train(cfg, [0, 1], devices=-1, progress=False)
    assert not list(tmp_path.iterdir())
    devices.request_cpu_devices(2)  # too late in this process: nothing happens, prepare says so
    with pytest.raises(ConfigError, match=r"JAX has 1 cpu device\(s\): .*request_cpu_devices\(2\)"):
        devices.prepare(2, 2)


def test_cli_devices_errors(fake_algo, tmp_path, capsys):
    jax.devices()
    assert main([*ARGS, "--devices", "2", "--procs", "2", "--out", str(tmp_path / "r")]) == 2
    assert "drop --procs or --devices" in capsys.readouterr().err
    assert main([*ARGS, "--devices", "2", "--out", str(tmp_path / "r")]) == 2
    assert "5 seeds do not split evenly over 2 devices" in capsys.readouterr().err
    four = [a if a != "5" else "4" for a in ARGS]
    assert main([*four, "--devices", "2", "--out", str(tmp_path / "r")]) == 2
    assert "2 devices asked for, JAX has 1 cpu device(s)" in capsys.readouterr().err
    assert not Path(tmp_path / "r").exists()
