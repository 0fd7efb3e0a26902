"""``macmarl reproduce FIGURE``: train every (panel, method) run of a figure, then draw it.

Each run is a :class:`macmarl.jobs.Job` in ``OUT/<env>/<method slug>`` (all seeds vmapped in one
job), run here one after another or on Ray (:func:`macmarl.sweep.run`); complete runs are
skipped and partial ones resumed, so the command can be repeated until it finishes. Then
``OUT/<figure>.png`` is drawn as the paper does (one panel per env, mean ± 1 s.e. over seeds,
smoothed over 10 neighbouring evaluations, the optimal return dash-dot, a best-known one dotted), and
``OUT/<figure>-final-returns.md`` / ``.csv`` tabulate each method's final evaluation return.
"""

from __future__ import annotations

import csv
import dataclasses
import io
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from macmarl import plots, runs
from macmarl.errors import MacmarlError
from macmarl.experiment import DEFAULT_CHECKPOINT_EVERY
from macmarl.figures import Figure, Method, Panel, load_figure
from macmarl.jobs import Job
from macmarl.runs import atomic_write
from macmarl.scores import BAR, score

SMOOTH = 10  # evaluations averaged per point, as in the paper's figures


class ReproduceError(MacmarlError, ValueError):
    """Options of ``reproduce`` that cannot work."""


@dataclass(frozen=True)
class Cell:
    """One (panel, method) of a figure and the job that trains it."""

    panel: Panel
    method: Method
    job: Job


@dataclass(frozen=True)
class Reproduction:
    """What ``reproduce`` wrote: the figure and the table of final returns."""

    figure: Path
    table_md: Path
    table_csv: Path
    rows: list[dict]


def scaled(figure: Figure, seeds: int | None = None, episodes_scale: float = 1.0) -> Figure:
    """``figure`` with ``seeds`` seeds (0 .. seeds-1) and every panel's budget times
    ``episodes_scale`` (at least one episode)."""
    if seeds is not None and seeds < 1:
        raise ReproduceError(f"--seeds must be at least 1, got {seeds}")
    if not episodes_scale > 0:
        raise ReproduceError(f"--episodes-scale must be > 0, got {episodes_scale}")
    rows = tuple(tuple(dataclasses.replace(p, episodes=max(1, round(p.episodes * episodes_scale))) for p in row)
                 for row in figure.rows)
    return dataclasses.replace(figure, rows=rows, seeds=figure.seeds if seeds is None else tuple(range(seeds)))


def default_out(figure: Figure, seeds: int | None, episodes_scale: float) -> Path:
    """``runs/<figure>`` for the figure as published, else ``runs/<figure>-<N>seeds-x<S>``: runs
    of other budgets never share a folder."""
    if seeds is None and episodes_scale == 1.0:
        return Path("runs") / figure.name
    n = len(figure.seeds) if seeds is None else seeds
    return Path("runs") / f"{figure.name}-{n}seeds-x{episodes_scale:g}"


def cells(figure: Figure, out: Path) -> list[Cell]:
    """Every (panel, method) of ``figure`` with its job, run directory ``out/<env>/<method>``."""
    result = []
    for panel in figure.panels:
        for method in figure.methods:
            fj = figure.job(panel, method)
            job = Job.of(fj.name, fj.config, fj.seeds, out / fj.name, label=f"{method.label} on {panel.env}")
            result.append(Cell(panel, method, job))
    return result


def reproduce(
    figure: str | Path | Figure,
    seeds: int | None = None,
    episodes_scale: float = 1.0,
    out: str | Path | None = None,
    ray: str | None = None,
    report: Callable[[str], None] | None = None,
    checkpoint_every: float = DEFAULT_CHECKPOINT_EVERY,
    devices: int | None = None,
) -> Reproduction:
    """Train (or skip, or resume) every run of ``figure``, then draw it and tabulate its final returns.
    ``devices`` cuts each run's seeds over that many devices (as :func:`macmarl.sweep.run`)."""
    from macmarl import sweep

    fig = figure if isinstance(figure, Figure) else load_figure(figure)
    out_dir = Path(out) if out is not None else default_out(fig, seeds, episodes_scale)
    fig = scaled(fig, seeds, episodes_scale)
    todo = cells(fig, out_dir)
    sweep.run([c.job for c in todo], ray=ray, report=report, checkpoint_every=checkpoint_every, devices=devices)
    return draw(fig, todo, out_dir)


def draw(fig: Figure, todo: Sequence[Cell], out: Path) -> Reproduction:
    """The figure PNG and the final-return table (Markdown and CSV) from the runs' directories."""
    metrics = {c.job.name: _metrics(c.job.out) for c in todo}
    grid = []
    for row in fig.rows:
        panels = []
        for panel in row:
            series = {c.method.label: metrics[c.job.name] for c in todo if c.panel == panel}
            panels.append(plots.PanelCurves(title=panel.title, series=series, line=panel.line,
                                            line_label=panel.line_kind or "optimal"))
        grid.append(panels)
    png = plots.figure_grid(grid, out / f"{fig.name}.png", title=fig.title, smooth=SMOOTH)
    rows = [_final_row(c, metrics[c.job.name]) for c in todo]
    md = out / f"{fig.name}-final-returns.md"
    atomic_write(md, _markdown(fig, rows))
    table = out / f"{fig.name}-final-returns.csv"
    atomic_write(table, _csv(rows, fig.seeds))
    return Reproduction(figure=png, table_md=md, table_csv=table, rows=rows)


def _metrics(run: Path) -> list[dict]:
    try:
        return runs.read_metrics(run)
    except runs.RunDirError:
        return []


def _final_row(cell: Cell, rows: list[dict]) -> dict:
    """The last evaluation return of every seed of a run (NaN for seeds it has not reached) and,
    against the panel's line, how many seeds end at >= ``BAR`` x it and when each first got there
    (:func:`macmarl.scores.score`)."""
    s = score(rows, cell.job.seeds, cell.panel.line)
    return {"env": cell.panel.env, "method": cell.method.label, "algo": cell.method.algo,
            "primitive": cell.method.primitive, "episodes": s["episodes"], "episodes_total": cell.job.episodes_total,
            **{k: s[k] for k in ("mean", "se", "per_seed", "line", "reached", "first_reached")}}


def _first_reached(r: dict) -> str:
    """Median episodes at which the seeds that ever reached the bar first did, and how many."""
    firsts = [e for e in r["first_reached"].values() if e is not None]
    return f"{np.median(firsts):g} ({len(firsts)} seed{'s' * (len(firsts) > 1)})" if firsts else "never"


def _markdown(fig: Figure, rows: list[dict]) -> str:
    lines = [f"# {fig.title}: final evaluation return", "",
             f"Mean ± 1 s.e. over {len(fig.seeds)} seeds of each run's last evaluation "
             f"(`{fig.name}`; episodes trained / budget). \"reached\": seeds whose last evaluation is "
             f">= {BAR:g} x the reference; \"first\": median episodes of the first evaluation at or above it, "
             f"over the seeds that had one.", "",
             "| env | method | episodes | final return | reference | reached | first | per seed |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        done = "not run" if r["episodes"] is None else f"{r['episodes']} / {r['episodes_total']}"
        ref = "" if r["line"] is None else f"{r['line']:g}"
        reached, first = ("", "") if r["reached"] is None else (f"{r['reached']} / {len(r['per_seed'])}",
                                                                _first_reached(r))
        seeds = ", ".join(f"{v:.2f}" for v in r["per_seed"].values())
        lines.append(f"| {r['env']} | {r['method']} | {done} | {r['mean']:.2f} ± {r['se']:.2f} | {ref} | {reached} "
                     f"| {first} | {seeds} |")
    return "\n".join(lines) + "\n"


def _csv(rows: list[dict], seeds: Sequence[int]) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf)
    writer.writerow(["env", "method", "algo", "primitive", "episodes", "episodes_total", "mean", "se", "reference",
                     "reached", *(f"seed_{s}" for s in seeds), *(f"first_reached_{s}" for s in seeds)])
    for r in rows:
        writer.writerow([r["env"], r["method"], r["algo"], r["primitive"], r["episodes"], r["episodes_total"],
                         r["mean"], r["se"], r["line"], r["reached"], *(r["per_seed"].get(s) for s in seeds),
                         *(r["first_reached"].get(s) for s in seeds)])
    return buf.getvalue()
