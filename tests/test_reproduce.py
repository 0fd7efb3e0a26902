"""``macmarl reproduce`` on a tiny figure of the trivial algorithm: runs, skip / resume, PNG, tables."""

from __future__ import annotations

import csv
import os
import textwrap
from pathlib import Path

import numpy as np
import pytest

from macmarl import experiment, runs
from macmarl.cli import main
from macmarl.experiment import resolve_config, train
from macmarl.figures import load_figure
from macmarl.reproduce import default_out, reproduce, scaled

FIGURE = """\
title: "Tiny figure"
seeds: 3
methods:
  - {label: Slow walk, algo: fake}
  - {label: Fast walk, algo: fake, set: {step_size: 0.5}}
rows:
  - - {env: box-pushing-4x4, episodes: 40, optimal: 1.5}
    - {env: box-pushing-6x6, episodes: 60, best_known: 2.0}
"""


@pytest.fixture
def figure_file(fake_algo, tmp_path, monkeypatch):
    configs = tmp_path / "configs"
    for env in ("box-pushing-4x4", "box-pushing-6x6"):
        (configs / env).mkdir(parents=True)
        (configs / env / "fake.yaml").write_text("eval_freq: 10\nn_envs: 2\n")
    monkeypatch.setattr(experiment, "CONFIG_DIR", configs)
    path = tmp_path / "tiny.yaml"
    path.write_text(FIGURE)
    return path


def test_scaled_budgets_and_seeds(figure_file):
    fig = scaled(load_figure(figure_file), seeds=2, episodes_scale=0.5)
    assert [p.episodes for p in fig.panels] == [20, 30] and fig.seeds == (0, 1)
    assert default_out(load_figure(figure_file), 2, 0.5).name == "tiny-2seeds-x0.5"
    with pytest.raises(ValueError, match="episodes-scale"):
        scaled(fig, episodes_scale=0)


def test_reproduce_trains_every_cell_then_draws_and_tabulates(figure_file, tmp_path):
    out = tmp_path / "out"
    lines: list[str] = []
    done = reproduce(figure_file, seeds=2, out=out, report=lines.append)
    assert done.figure.is_file() and done.figure.stat().st_size > 10_000
    assert sum("starting" in line for line in lines) == 4 and lines[-1].startswith("[100% | job 4/4")
    # every cell equals a direct training run of its config
    cfg = resolve_config("box-pushing-6x6", "fake", overrides={"step_size": 0.5, "total_episodes": 60})
    direct = train(cfg, [0, 1], progress=False)
    row = next(r for r in done.rows if r["env"] == "box-pushing-6x6" and r["method"] == "Fast walk")
    assert list(row["per_seed"].values()) == direct.final_returns().tolist()
    finals = direct.final_returns()
    assert row["mean"] == pytest.approx(finals.mean())
    assert row["se"] == pytest.approx(np.std(finals, ddof=1) / np.sqrt(2))
    assert row["episodes"] == 60 and row["line"] == 2.0
    with open(done.table_csv) as f:
        table = list(csv.DictReader(f))
    assert [(r["env"], r["method"]) for r in table] == [
        ("box-pushing-4x4", "Slow walk"), ("box-pushing-4x4", "Fast walk"),
        ("box-pushing-6x6", "Slow walk"), ("box-pushing-6x6", "Fast walk")]
    assert float(table[3]["seed_1"]) == finals[1]
    md = done.table_md.read_text()
    assert "| box-pushing-6x6 | Fast walk | 60 / 60 |" in md and md.count("\n|") == 6
    # the runs are where the figure says, and a second call trains nothing
    assert (out / "box-pushing-4x4" / "slow-walk" / "metrics.csv").is_file()
    again: list[str] = []
    reproduce(figure_file, seeds=2, out=out, report=again.append)
    assert sum("already complete, skipping" in line for line in again) == 4


def test_reproduce_resumes_a_partial_cell(figure_file, tmp_path, monkeypatch):
    out = tmp_path / "out"
    real = experiment._Run.record

    def record(self, state, chunk_index, metrics):
        real(self, state, chunk_index, metrics)
        if chunk_index == 2 and self.cfg.env == "box-pushing-6x6":
            raise KeyboardInterrupt

    monkeypatch.setattr(experiment._Run, "record", record)
    with pytest.raises(KeyboardInterrupt):
        reproduce(figure_file, seeds=2, out=out, checkpoint_every=0, report=lambda line: None)
    monkeypatch.setattr(experiment._Run, "record", real)
    lines: list[str] = []
    reproduce(figure_file, seeds=2, out=out, report=lines.append)
    assert sum("already complete, skipping" in line for line in lines) == 2
    assert sum("resuming" in line for line in lines) == 1 and sum("starting" in line for line in lines) == 1
    fresh = reproduce(figure_file, seeds=2, out=tmp_path / "fresh", report=lambda line: None)
    for cell in ("box-pushing-6x6/slow-walk", "box-pushing-6x6/fast-walk"):
        a = [{k: v for k, v in r.items() if k != "wall_s"} for r in runs.read_metrics(out / cell)]
        b = [{k: v for k, v in r.items() if k != "wall_s"} for r in runs.read_metrics(tmp_path / "fresh" / cell)]
        assert a == b
    assert fresh.table_csv.read_text() == (out / "tiny-final-returns.csv").read_text()


def test_cli_reproduce(figure_file, tmp_path, capsys):
    assert main(["reproduce", str(figure_file), "--seeds", "2", "--episodes-scale", "0.5",
                 "--out", str(tmp_path / "cli")]) == 0
    printed = capsys.readouterr().out
    assert "| box-pushing-4x4 | Slow walk | 20 / 20 |" in printed
    assert (tmp_path / "cli" / "tiny.png").is_file() and (tmp_path / "cli" / "tiny-final-returns.csv").is_file()
    assert main(["reproduce", "fig99"]) == 2


# Measured on the 2-core development machine under load (load average 9-12, four engineers at
# work): 1 to 9 min per Box Pushing job and about 13 min per Overcooked job, so the 36 jobs of
# fig10 take hours, far more than a CI budget (docs/benchmarks.md). The timeout is what that
# measurement projects, with a margin.
# CI leaves it out (`-m "slow and not figure"`); run it with `python -m pytest -m figure`.
# MACMARL_FIG10_OUT=DIR keeps the runs in DIR instead of a temporary folder, so a run killed part
# way (a session ending) resumes there: complete jobs are skipped, partial ones go on from their
# checkpoints, and the assertions below hold the same.
FIG10_TIMEOUT_S = 5 * 3600


@pytest.mark.slow
@pytest.mark.figure
def test_reproduce_fig10_end_to_end(tmp_path):
    import subprocess
    import sys

    out = Path(os.environ.get("MACMARL_FIG10_OUT", tmp_path / "fig10"))
    done = subprocess.run([sys.executable, "-m", "macmarl", "reproduce", "fig10", "--episodes-scale", "0.02",
                           "--seeds", "2", "--out", str(out)], capture_output=True, text=True,
                          timeout=FIG10_TIMEOUT_S)
    assert done.returncode == 0, done.stderr[-3000:]
    assert (out / "fig10.png").stat().st_size > 50_000
    with open(out / "fig10-final-returns.csv") as f:
        table = list(csv.DictReader(f))
    fig = load_figure("fig10")
    assert len(table) == len(fig.panels) * len(fig.methods)
    for row in table:
        budget = round(next(p.episodes for p in fig.panels if p.env == row["env"]) * 0.02)
        assert int(row["episodes_total"]) == budget and int(row["episodes"]) >= budget
        assert np.isfinite([float(row["seed_0"]), float(row["seed_1"])]).all()
    assert "| warehouse-e | Mac-IAICC |" in (out / "fig10-final-returns.md").read_text()


def test_final_row_counts_seeds_at_the_bar_and_when_they_first_got_there():
    from types import SimpleNamespace

    from macmarl.reproduce import _final_row, _markdown

    cell = SimpleNamespace(panel=SimpleNamespace(env="e", line=10.0),
                           method=SimpleNamespace(label="M", algo="m", primitive=False),
                           job=SimpleNamespace(seeds=(0, 1, 2), episodes_total=300))
    evals = {0: [1.0, 9.0, 9.5], 1: [9.2, 3.0, 8.0], 2: [0.0, 1.0, 2.0]}  # at episodes 100, 200, 300
    rows = [{"seed": s, "episodes": 100 * (k + 1), "eval_return": v} for s, vs in evals.items()
            for k, v in enumerate(vs)]
    row = _final_row(cell, rows)
    assert row["per_seed"] == {0: 9.5, 1: 8.0, 2: 2.0} and row["reached"] == 1  # 9.5 >= 0.9 x 10 only
    assert row["first_reached"] == {0: 200, 1: 100, 2: None}
    fig = SimpleNamespace(title="T", name="t", seeds=(0, 1, 2))
    assert "| e | M | 300 / 300 | 6.50 ± 2.29 | 10 | 1 / 3 | 150 (2 seeds) | 9.50, 8.00, 2.00 |" in _markdown(fig, [row])
    assert _final_row(cell, [])["reached"] is None  # a run not started yet
    cell.panel.line = None
    assert _final_row(cell, rows)["reached"] is None


def test_optimal_and_best_known_lines_are_drawn_apart():
    from macmarl import plots

    fig, ax = plots._pyplot().subplots()
    rows = [{"seed": 0, "episodes": 10, "eval_return": 1.0}]
    optimal = plots._draw_panel(ax, {"M": rows}, "a", 2.0, "optimal", smooth=1)["optimal"]
    best = plots._draw_panel(ax, {"M": rows}, "b", 3.0, "best known", smooth=1)["best known"]
    plots._pyplot().close(fig)
    assert optimal.get_linestyle() == "-." and best.get_linestyle() == ":"
