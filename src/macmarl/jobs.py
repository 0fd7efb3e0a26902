"""One training job (a resolved config over a block of seeds, in its own run directory) and the
one way to run it: :func:`run_job`, which calls :func:`macmarl.experiment.train` with
``resume="auto"``, so a complete run is skipped, a partial one resumed and a missing one started.

``macmarl sweep``, ``macmarl reproduce`` and ``macmarl train --procs`` all go through it, in this
process, in spawned processes or in Ray tasks (:mod:`macmarl.sweep`).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Literal, Sequence

import numpy as np

from macmarl import experiment, runs, status
from macmarl.experiment import DEFAULT_CHECKPOINT_EVERY, AlgoEntry, Progress, algo_entry, train

JobState = Literal["new", "partial", "complete"]
Action = Literal["trained", "resumed", "skipped"]


@dataclass(frozen=True)
class Job:
    """One run: ``config`` (resolved) trained over ``seeds`` in ``out``; ``name`` is its id in a
    sweep or figure (also its folder below the sweep's folder)."""

    name: str
    config: Any
    seeds: tuple[int, ...]
    out: Path
    entry: AlgoEntry | None = None  # where the algorithm lives, for processes that lack its registration
    label: str = ""  # a display name (a figure's method label); ``name`` when empty
    devices: int | None = None  # devices its seeds are cut over (``train --devices``); None: 1, or its run's

    @classmethod
    def of(cls, name: str, config: Any, seeds: Sequence[int], out: str | Path, label: str = "") -> "Job":
        """A job with the algorithm's registry entry attached (so spawned and Ray workers find it)."""
        return cls(name=name, config=config, seeds=tuple(int(s) for s in seeds), out=Path(out),
                   entry=algo_entry(config.algo), label=label)

    @property
    def episodes_total(self) -> int:
        return int(self.config.total_episodes)

    def devices_to_use(self) -> int:
        """The devices this job trains on: its own count, else the count its run was started with, else 1."""
        if self.devices is not None:
            return self.devices
        if (self.out / "config.yaml").is_file():
            return experiment.recorded_devices(runs.load_config(self.out))
        return 1


@dataclass(frozen=True)
class JobOutcome:
    """What running a job did, and the final evaluation return of each of its seeds."""

    name: str
    out: Path
    action: Action
    final_returns: tuple[float, ...]
    wall_s: float
    extra: dict = field(default_factory=dict)


def job_state(out: str | Path) -> JobState:
    """``complete`` (nothing to train), ``partial`` (a run to resume) or ``new`` (no run yet)."""
    out = Path(out)
    if not (out / "config.yaml").is_file():
        return "new"
    return "complete" if status.read(out).state == status.COMPLETE else "partial"


def register(job: Job) -> None:
    """Make ``job``'s algorithm known in this process (a worker may not have run the code that
    registered it, e.g. a plugin or a test's algorithm)."""
    if job.entry is not None and job.config.algo not in experiment.ALGOS:
        experiment.ALGOS[job.config.algo] = job.entry


def run_job(
    job: Job,
    progress: bool = False,
    log: Callable[[str], None] | None = None,
    on_progress: Callable[[Progress], None] | None = None,
    checkpoint_every: float = DEFAULT_CHECKPOINT_EVERY,
) -> JobOutcome:
    """Train ``job`` to completion in its run directory: skip it if complete, resume it if partial,
    start it otherwise."""
    register(job)
    before = job_state(job.out)
    result = train(job.config, list(job.seeds), out=job.out, progress=progress or on_progress is not None,
                   log=log, on_progress=on_progress, resume="auto", checkpoint_every=checkpoint_every,
                   devices=job.devices)
    action: Action = {"new": "trained", "partial": "resumed", "complete": "skipped"}[before]
    return JobOutcome(name=job.name, out=job.out, action=action,
                      final_returns=tuple(float(r) for r in np.asarray(result.final_returns())),
                      wall_s=float(result.wall_s))


def run_jobs(jobs: Sequence[Job], report: Callable[[str], None] | None = None,
             checkpoint_every: float = DEFAULT_CHECKPOINT_EVERY) -> list[JobOutcome]:
    """Run ``jobs`` one after another in this process, with one progress line over all of them."""
    show = JobsProgress(jobs, report)
    outcomes = []
    for i, job in enumerate(jobs):
        show.start(i)
        outcome = run_job(job, on_progress=lambda p, i=i: show.update(i, p), checkpoint_every=checkpoint_every)
        show.finish(i, outcome)
        outcomes.append(outcome)
    show.close()
    return outcomes


class JobsProgress:
    """Progress over a list of jobs, weighted by episodes x seeds: one line per update."""

    def __init__(self, jobs: Sequence[Job], report: Callable[[str], None] | None = None):
        self.jobs = list(jobs)
        self.report = report or (lambda line: print(line, file=sys.stderr, flush=True))
        self.weight = [j.episodes_total * len(j.seeds) for j in self.jobs]
        self.done = [0.0] * len(self.jobs)  # fraction of each job trained

    def fraction(self) -> float:
        total = sum(self.weight) or 1
        return sum(w * d for w, d in zip(self.weight, self.done)) / total

    def _head(self, i: int) -> str:
        job = self.jobs[i]
        return f"[{100 * self.fraction():3.0f}% | job {i + 1}/{len(self.jobs)} {job.label or job.name}]"

    def start(self, i: int) -> None:
        state = job_state(self.jobs[i].out)
        what = {"new": "starting", "partial": "resuming", "complete": "already complete, skipping"}[state]
        self.report(f"{self._head(i)} {what} ({len(self.jobs[i].seeds)} seeds, {self.jobs[i].out})")

    def update(self, i: int, p: Progress) -> None:
        self.done[i] = min(p.episodes / max(p.total, 1), 1.0)
        self.report(f"{self._head(i)} {p.line}")

    def finish(self, i: int, outcome: JobOutcome) -> None:
        self.done[i] = 1.0
        mean = float(np.mean(outcome.final_returns))
        self.report(f"{self._head(i)} {outcome.action}: final eval return {mean:.3f} "
                    f"(per seed: {', '.join(f'{r:.2f}' for r in outcome.final_returns)})")

    def close(self) -> None:
        pass
