"""The claims table's numbers of a run (macmarl.scores) against a brute-force count, and
`macmarl info` printing them."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from macmarl import experiment, runs
from macmarl.cli import main
from macmarl.experiment import train
from macmarl.scores import score


def rows_of(evals: dict[int, list[float]], every: int = 100) -> list[dict]:
    return [{"seed": s, "episodes": every * (k + 1), "eval_return": v} for s, vs in evals.items()
            for k, v in enumerate(vs)]


def brute_force(evals: dict[int, list[float]], line: float, bar: float, last: int) -> dict:
    at = bar * line
    finals = [vs[-1] for vs in evals.values()]
    return {
        "reached": sum(f >= at for f in finals),
        "found": sum(any(v >= at for v in vs) for vs in evals.values()),
        "first_reached": {s: next((100 * (k + 1) for k, v in enumerate(vs) if v >= at), None) for s, vs in evals.items()},
        "last_at_bar": {s: sum(v >= at for v in vs[-last:]) for s, vs in evals.items()},
        "best": {s: max(vs) for s, vs in evals.items()},
        "mean": float(np.mean(finals)),
        "se": float(np.std(finals, ddof=1) / math.sqrt(len(finals))),
    }


@pytest.mark.parametrize("seed", range(5))
def test_score_matches_a_brute_force_count_on_random_runs(seed):
    rng = np.random.default_rng(seed)
    evals = {s: list(rng.uniform(0, 12, size=15)) for s in (0, 3, 7, 8)}
    got = score(rows_of(evals)[::-1], [0, 3, 7, 8], line=10.0, last=4)  # row order does not matter
    want = brute_force(evals, 10.0, 0.9, 4)
    for key in ("reached", "found", "first_reached", "last_at_bar", "best"):
        assert got[key] == want[key], key
    assert got["mean"] == pytest.approx(want["mean"]) and got["se"] == pytest.approx(want["se"])
    assert got["episodes"] == 1500 and got["per_seed"] == {s: vs[-1] for s, vs in evals.items()}


def test_score_of_the_hand_made_run():
    evals = {0: [1.0, 9.0, 9.5], 1: [9.2, 3.0, 8.0], 2: [0.0, 1.0, 2.0]}
    got = score(rows_of(evals), [0, 1, 2], line=10.0)
    assert got["reached"] == 1 and got["found"] == 2  # 9.5 at the end; seed 1 was at 9.2 once
    assert got["first_reached"] == {0: 200, 1: 100, 2: None}
    assert got["last_at_bar"] == {0: 2, 1: 1, 2: 0}


def test_score_without_a_line_or_evaluations():
    evals = {0: [1.0, 2.0]}
    got = score(rows_of(evals), [0, 1], line=None)
    assert got["reached"] is None and got["found"] is None and got["last_at_bar"] is None
    assert got["best"] == {0: 2.0, 1: None} and math.isnan(got["per_seed"][1]) and got["mean"] == 2.0
    empty = score([], [0], line=5.0)
    assert empty["episodes"] is None and empty["reached"] is None and math.isnan(empty["mean"])


@pytest.fixture
def run(monkeypatch, tmp_path):
    monkeypatch.setitem(experiment.ALGOS, "fake", experiment.AlgoEntry("fake_algo", "FakeConfig"))
    cfg = experiment.resolve_config("box-pushing-4x4", "fake")
    train(cfg, [3, 5], out=tmp_path / "run", progress=False)
    return tmp_path / "run"


def test_info_reports_the_seeds_at_the_bar_of_the_envs_optimal_or_a_given_reference(run, capsys):
    assert main(["info", str(run), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    sc = doc["scores"]
    assert sc["line"] == pytest.approx(281.9694, abs=1e-3)  # box-pushing-4x4's optimal return
    assert sc["reached"] == 0 and sc["found"] == 0 and sc["first_reached"] == [None, None]
    finals = doc["returns"]["eval_return_per_seed"]
    assert sc["mean"] == pytest.approx(np.mean(finals))

    low = min(r["eval_return"] for r in runs.read_metrics(run)) - 1.0  # every evaluation is above it
    assert main(["info", str(run), "--reference", str(low / 0.9), "--json"]) == 0
    sc = json.loads(capsys.readouterr().out)["scores"]
    assert sc["reached"] == 2 and sc["found"] == 2 and sc["first_reached"] == [0, 0]

    assert main(["info", str(run)]) == 0
    text = capsys.readouterr().out
    assert "bar         0.9 × 281.969 = 253.772: latest evaluation at it 0 / 2, any evaluation 0 / 2" in text
    assert "first       episodes of the first evaluation at the bar: 3: --, 5: --" in text
