"""Sweeps: a YAML grid of training jobs, run one after another here or as Ray tasks on a cluster.

A sweep file (``configs/sweeps/*.yaml``) reads::

    name: bp6-actor-critic            # default folder: runs/sweeps/<name>
    envs: [box-pushing-6x6]
    methods:                          # as in a figure file: label (optional), algo, primitive, set
      - {algo: mac-iac}
      - {label: Mac-CAC lr 1e-3, algo: mac-cac, set: {actor_lr: 0.001}}
    seeds: 4                          # seeds 0..3, or a list of seeds
    block: 2                          # seeds per job (default: all in one job, vmapped)
    set: {total_episodes: 2000}       # overrides of every job
    grid: {critic_lr: [0.003, 0.001]} # every combination of these values is its own job

Jobs are env x method x grid point x seed block, each in ``<folder>/<env>/<method>[/<grid
point>][/seeds-A-B]`` and run by :func:`macmarl.jobs.run_job` (complete runs skipped, partial
ones resumed). With Ray (:func:`run_on_ray`, ``pip install -e '.[ray]'``), each job is one task
with ``max_retries``: when its worker dies, Ray runs the task again and it resumes from its last
checkpoint. The folder must be one that every Ray worker reads and writes (a single machine, or a
shared filesystem).
"""

from __future__ import annotations

import difflib
import itertools
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable, Sequence

from macmarl import devices as seed_devices
from macmarl.config import ConfigError, load_yaml
from macmarl.errors import MacmarlError
from macmarl.experiment import DEFAULT_CHECKPOINT_EVERY, Progress, algo_entry, resolve_config
from macmarl.jobs import Job, JobOutcome, JobsProgress, run_job, run_jobs

_KEYS = ("name", "envs", "methods", "seeds", "block", "set", "grid")
_METHOD_KEYS = ("label", "algo", "primitive", "set")
DEFAULT_RETRIES = 3


class SweepError(MacmarlError, ValueError):
    """A sweep file that names something unknown or has a field of the wrong kind."""


@dataclass(frozen=True)
class Sweep:
    """A loaded sweep: its name and its jobs (run directories below ``out``)."""

    name: str
    jobs: tuple[Job, ...]
    out: Path


def load_sweep(path: str | Path, out: str | Path | None = None) -> Sweep:
    """The jobs of the sweep file ``path``, with run directories below ``out`` (default
    ``runs/sweeps/<name>``); every config is resolved and checked here."""
    path = Path(path)
    where = f"sweep file {str(path)!r}"
    if not path.is_file():
        raise SweepError(f"{where} does not exist")
    try:
        data = load_yaml(path)
    except MacmarlError as err:
        raise SweepError(str(err)) from None
    for key in data:
        if key not in _KEYS:
            close = difflib.get_close_matches(str(key), _KEYS, n=1)
            raise SweepError(f"{where}: unknown key {key!r}." + (f" Did you mean {close[0]!r}?" if close else "")
                             + f" Allowed: {', '.join(_KEYS)}")
    for key in ("envs", "methods"):
        if key not in data:
            raise SweepError(f"{where} has no {key!r}; a sweep needs envs and methods (and usually seeds)")
    name = str(data.get("name", path.stem))
    folder = Path(out) if out is not None else Path("runs") / "sweeps" / name
    envs = _list_of_str(data["envs"], f"{where}: 'envs'")
    methods = [_method(m, f"{where}: method {i + 1}") for i, m in enumerate(_list(data["methods"], f"{where}: 'methods'"))]
    labels = [m[0] for m in methods]
    if len(set(labels)) != len(labels):
        raise SweepError(f"{where}: two methods have the label {next(l for l in labels if labels.count(l) > 1)!r}; "
                         f"give each its own label")
    seeds = _seeds(data.get("seeds", 1), f"{where}: 'seeds'")
    block = data.get("block", len(seeds))
    if isinstance(block, bool) or not isinstance(block, int) or block < 1:
        raise SweepError(f"{where}: 'block' (seeds per job) must be a positive integer, got {block!r}")
    common = _mapping(data.get("set", {}), f"{where}: 'set'")
    grid = _mapping(data.get("grid", {}), f"{where}: 'grid'")
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise SweepError(f"{where}: grid field {key!r} must be a non-empty list of values, got {values!r}")
    blocks = [seeds[i:i + block] for i in range(0, len(seeds), block)]
    points = [dict(zip(grid, values)) for values in itertools.product(*grid.values())]
    jobs = []
    for env in envs:
        for label, algo, primitive, overrides in methods:
            for point in points:
                try:
                    cfg = resolve_config(env, algo, overrides={**common, **overrides, **point}, primitive=primitive)
                except MacmarlError as err:
                    raise SweepError(f"{where}: {label} on {env}: {err}") from None
                for seeds_block in blocks:
                    parts = [env, _slug(label)]
                    if point:
                        parts.append(",".join(f"{k}={v}" for k, v in point.items()))
                    if len(blocks) > 1:
                        parts.append(f"seeds-{seeds_block[0]}-{seeds_block[-1]}")
                    job_name = "/".join(parts)
                    jobs.append(Job.of(job_name, cfg, seeds_block, folder / job_name, label=f"{label} on {env}"))
    return Sweep(name=name, jobs=tuple(jobs), out=folder)


def run(jobs: Sequence[Job], ray: str | None = None, report: Callable[[str], None] | None = None,
        checkpoint_every: float = DEFAULT_CHECKPOINT_EVERY, max_retries: int = DEFAULT_RETRIES,
        devices: int | None = None) -> list[JobOutcome]:
    """Run ``jobs`` here one after another, or on the Ray cluster at ``ray`` (an address, or
    ``"local"`` for a Ray instance started in this process). ``devices`` cuts every job's seeds
    over that many devices (``train --devices``; default: 1, or the count a job's run was started
    with); every job's split is checked before the first one trains."""
    if devices is not None:
        jobs = [replace(job, devices=devices) for job in jobs]
    counts = [job.devices_to_use() for job in jobs]
    for job, count in zip(jobs, counts):
        try:
            seed_devices.check_split(len(job.seeds), count)
        except ConfigError as e:
            raise ConfigError(f"job {job.name}: {e}") from None
    if ray is None:
        seed_devices.request_cpu_devices(max(counts, default=1))  # before the first job computes
        return run_jobs(jobs, report, checkpoint_every=checkpoint_every)
    return run_on_ray(jobs, ray, report, checkpoint_every=checkpoint_every, max_retries=max_retries)


# ------------------------------------------------------------------------------------- Ray
def _ray_task(job: Job, checkpoint_every: float) -> JobOutcome:
    return run_job(job, checkpoint_every=checkpoint_every)


def run_on_ray(jobs: Sequence[Job], address: str, report: Callable[[str], None] | None = None,
               checkpoint_every: float = DEFAULT_CHECKPOINT_EVERY, max_retries: int = DEFAULT_RETRIES,
               poll_s: float = 5.0) -> list[JobOutcome]:
    """One Ray task per job on the cluster at ``address``; a task whose worker dies is retried up
    to ``max_retries`` times and resumes from its checkpoint. Progress is read from the run
    directories every ``poll_s`` seconds."""
    try:
        import ray
    except ImportError:
        raise SweepError("--ray needs Ray: pip install -e '.[ray]'") from None
    if not ray.is_initialized():
        ray.init(address=None if address == "local" else address, log_to_driver=False,
                 include_dashboard=False if address == "local" else None)
    task = ray.remote(max_retries=max_retries, retry_exceptions=False)(_ray_task)
    refs = {task.remote(job, checkpoint_every): i for i, job in enumerate(jobs)}
    show = JobsProgress(jobs, report)
    for i in range(len(jobs)):
        show.start(i)
    outcomes: list[JobOutcome | None] = [None] * len(jobs)
    pending = list(refs)
    while pending:
        ready, pending = ray.wait(pending, num_returns=1, timeout=poll_s)
        for ref in ready:
            i = refs[ref]
            try:
                outcomes[i] = ray.get(ref)
            except ray.exceptions.RayError as err:  # failed for good: a Python error, or out of retries
                raise SweepError(f"job {jobs[i].name} failed on Ray ({type(err).__name__}); run the sweep again "
                                 f"to resume it. {str(err).strip().splitlines()[-1][:300]}") from None
            show.finish(i, outcomes[i])
        if not ready:
            for ref in pending:
                i = refs[ref]
                done = _episodes_done(jobs[i].out)
                if done is not None and done > show.done[i] * jobs[i].episodes_total:
                    show.update(i, Progress(done, jobs[i].episodes_total,
                                            f"episodes {done}/{jobs[i].episodes_total} (on Ray)"))
    return [o for o in outcomes if o is not None]


def _episodes_done(out: Path) -> int | None:
    from macmarl import runs

    try:
        return int(max(r["episodes"] for r in runs.read_metrics(out)))
    except (runs.RunDirError, ValueError):
        return None


# --------------------------------------------------------------------------------- parsing
def _method(raw: Any, at: str) -> tuple[str, str, bool, dict]:
    if not isinstance(raw, dict):
        raise SweepError(f"{at} must be a mapping like {{algo: mac-iac}}")
    for key in raw:
        if key not in _METHOD_KEYS:
            raise SweepError(f"{at}: unknown key {key!r}; allowed: {', '.join(_METHOD_KEYS)}")
    if "algo" not in raw:
        raise SweepError(f"{at} has no 'algo'")
    algo = str(raw["algo"])
    try:
        algo_entry(algo)
    except MacmarlError as err:
        raise SweepError(f"{at}: {err}") from None
    primitive = raw.get("primitive", False)
    if not isinstance(primitive, bool):
        raise SweepError(f"{at}: 'primitive' must be true or false, got {primitive!r}")
    label = str(raw.get("label", algo + ("-primitive" if primitive else "")))
    return label, algo, primitive, _mapping(raw.get("set", {}), f"{at}: 'set'")


def _seeds(raw: Any, at: str) -> list[int]:
    if isinstance(raw, int) and not isinstance(raw, bool) and raw >= 1:
        return list(range(raw))
    if isinstance(raw, list) and raw and all(isinstance(s, int) and not isinstance(s, bool) for s in raw) \
            and len(set(raw)) == len(raw):
        return list(raw)
    raise SweepError(f"{at} must be a number of seeds (e.g. 4 for seeds 0-3) or a list of distinct seeds, got {raw!r}")


def _list(raw: Any, at: str) -> list:
    if not isinstance(raw, list) or not raw:
        raise SweepError(f"{at} must be a non-empty list")
    return raw


def _list_of_str(raw: Any, at: str) -> list[str]:
    from macmarl.envs import names

    items = [raw] if isinstance(raw, str) else _list(raw, at)
    known = names()
    for env in items:
        if env not in known:
            close = difflib.get_close_matches(str(env), known, n=3, cutoff=0.5)
            raise SweepError(f"{at}: unknown environment {env!r}." + (f" Did you mean {', '.join(close)}?" if close else "")
                             + " Run `macmarl envs` to list all names.")
    return [str(e) for e in items]


def _mapping(raw: Any, at: str) -> dict:
    if raw is None:
        return {}
    if not isinstance(raw, dict):
        raise SweepError(f"{at} must be a mapping of config field: value")
    return {str(k): v for k, v in raw.items()}


def _slug(text: str) -> str:
    from macmarl.figures import slug

    return slug(text)
