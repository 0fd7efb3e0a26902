"""The job runner: a complete run is skipped, a partial one resumed, a missing one trained."""

from __future__ import annotations

import pytest

from macmarl import experiment, jobs, runs
from macmarl.experiment import resolve_config, train


class Crash(Exception):
    pass


def csv_rows(run) -> list[dict]:
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in runs.read_metrics(run)]


@pytest.fixture
def job(fake_algo, tmp_path):
    return jobs.Job.of("bp4/fake", resolve_config("box-pushing-4x4", fake_algo), [3, 5], tmp_path / "job")


def test_new_then_complete_is_skipped(job, tmp_path, monkeypatch):
    assert jobs.job_state(job.out) == "new"
    first = jobs.run_job(job, checkpoint_every=0)
    assert first.action == "trained" and jobs.job_state(job.out) == "complete"
    expected = train(job.config, list(job.seeds), out=tmp_path / "direct", progress=False)
    assert csv_rows(job.out) == csv_rows(tmp_path / "direct")
    assert first.final_returns == tuple(expected.final_returns())

    def no_training(*args, **kwargs):
        raise AssertionError("a complete job must not train again")

    monkeypatch.setattr(experiment, "_Run", no_training)
    second = jobs.run_job(job)
    assert second.action == "skipped" and second.final_returns == first.final_returns


def test_partial_job_is_resumed_exactly(job, tmp_path, monkeypatch):
    real = experiment._Run.record

    def record(self, state, chunk_index, metrics):
        real(self, state, chunk_index, metrics)
        if chunk_index == 2:
            raise Crash

    monkeypatch.setattr(experiment._Run, "record", record)
    with pytest.raises(Crash):
        jobs.run_job(job, checkpoint_every=0)
    monkeypatch.setattr(experiment._Run, "record", real)
    assert jobs.job_state(job.out) == "partial"
    outcome = jobs.run_job(job, checkpoint_every=0)
    assert outcome.action == "resumed" and jobs.job_state(job.out) == "complete"
    train(job.config, list(job.seeds), out=tmp_path / "direct", progress=False)
    assert csv_rows(job.out) == csv_rows(tmp_path / "direct")


def test_run_jobs_reports_progress_over_all_jobs(fake_algo, tmp_path):
    cfg = resolve_config("box-pushing-4x4", fake_algo)
    todo = [jobs.Job.of(f"j{i}", cfg, [i], tmp_path / f"j{i}") for i in range(2)]
    lines: list[str] = []
    outcomes = jobs.run_jobs(todo, report=lines.append)
    assert [o.action for o in outcomes] == ["trained", "trained"]
    assert lines[0].startswith("[  0% | job 1/2 j0] starting")
    assert any(line.startswith("[ 50% | job 2/2 j1]") for line in lines)
    assert lines[-1].startswith("[100% | job 2/2 j1] trained")
    again: list[str] = []
    assert [o.action for o in jobs.run_jobs(todo, report=again.append)] == ["skipped", "skipped"]
    assert "already complete, skipping" in again[0]
