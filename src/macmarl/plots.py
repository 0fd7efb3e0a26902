"""Learning curves: mean ± standard error over seeds of the evaluation return."""

from __future__ import annotations

import textwrap
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np


def standard_error(values: np.ndarray, axis: int = 0) -> np.ndarray:
    """Standard error of the mean along ``axis``: sample std (ddof 1) / √count, ignoring NaNs;
    0 where fewer than two values are present."""
    values = np.asarray(values, dtype=float)
    count = np.sum(~np.isnan(values), axis=axis)
    centred = values - np.nanmean(values, axis=axis, keepdims=True)
    ss = np.nansum(centred**2, axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        se = np.sqrt(ss / (count - 1) / count)
    return np.where(count >= 2, se, 0.0)


def curve(rows: Iterable[Mapping], smooth: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(episodes, mean, s.e.) over seeds; ``smooth`` averages each seed over that many neighbours."""
    rows = list(rows)
    seeds = sorted({r["seed"] for r in rows})
    episodes = np.array(sorted({r["episodes"] for r in rows}))
    table = np.full((len(seeds), len(episodes)), np.nan)
    for r in rows:
        table[seeds.index(r["seed"]), np.searchsorted(episodes, r["episodes"])] = r["eval_return"]
    if smooth > 1:
        kernel = np.ones(smooth) / smooth
        pad = np.pad(table, ((0, 0), (smooth // 2, smooth - 1 - smooth // 2)), mode="edge")
        table = np.stack([np.convolve(row, kernel, mode="valid") for row in pad])
    mean = np.nanmean(table, axis=0)
    se = standard_error(table, axis=0)
    return episodes, mean, se


def learning_curve(
    rows: Iterable[Mapping] | Mapping[str, Iterable[Mapping]],
    path: str | Path,
    title: str = "",
    optimal: float | None = None,
    smooth: int = 1,
) -> Path:
    """Draw one curve (``rows``) or several (``{label: rows}``) to a PNG."""
    plt = _pyplot()
    series = rows if isinstance(rows, Mapping) else {"": rows}
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    _draw_panel(ax, series, title, optimal, "optimal", smooth)
    if len(series) > 1 or optimal is not None:
        ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


@dataclass(frozen=True)
class PanelCurves:
    """One panel of a figure: its title, a curve per method (``{label: metrics rows}``) and the
    reference return (``line``, named ``line_label``: dash-dot for "optimal", dotted otherwise), if any."""

    title: str
    series: Mapping[str, Sequence[Mapping]]
    line: float | None = None
    line_label: str = "optimal"


def figure_grid(rows: Sequence[Sequence[PanelCurves]], path: str | Path, title: str = "", smooth: int = 10) -> Path:
    """A figure as the paper draws it: a grid of panels (``rows`` of :class:`PanelCurves`), mean
    ± 1 s.e. over seeds smoothed over ``smooth`` neighbours, the same colour for a method in every
    panel, and one legend below the grid."""
    plt = _pyplot()
    ncols = max(len(r) for r in rows)
    labels = list(dict.fromkeys(label for r in rows for p in r for label in p.series))
    # the legend and the title are kept within the grid's width (a one-panel figure is narrow)
    legend_cols = max(1, min(len(labels) + 1, 6, 2 * ncols))
    legend_h = 0.1 + 0.25 * -(-(len(labels) + 1) // legend_cols)  # inches, a row per line of entries
    width, height = 3.6 * ncols, 3.0 * len(rows) + 0.5 + legend_h
    fig, axes = plt.subplots(len(rows), ncols, figsize=(width, height), dpi=110, squeeze=False)
    colours = {label: f"C{i % 10}" for i, label in enumerate(labels)}
    handles: dict[str, object] = {}
    for r, row in enumerate(rows):
        for c in range(ncols):
            ax = axes[r][c]
            if c >= len(row):
                ax.axis("off")
                continue
            panel = row[c]
            handles.update(_draw_panel(ax, panel.series, panel.title, panel.line, panel.line_label, smooth,
                                       colours))
            ax.title.set_fontsize(10)
            ax.tick_params(labelsize=8)
            ax.xaxis.label.set_fontsize(8)
            ax.yaxis.label.set_fontsize(8)
    if title:
        fig.suptitle(textwrap.fill(title, width=int(11 * width), break_on_hyphens=False))
    fig.legend(list(handles.values()), list(handles), loc="lower center", ncol=min(len(handles), legend_cols),
               fontsize=9, frameon=False)
    fig.tight_layout(rect=(0, legend_h / height, 1, 1))
    return _save(fig, path)


def _draw_panel(ax, series: Mapping[str, Iterable[Mapping]], title: str, line: float | None, line_label: str,
                smooth: int, colours: Mapping[str, str] | None = None) -> dict[str, object]:
    """Mean ± s.e. curves of ``series`` and the reference line on ``ax`` (dash-dot for an optimal
    return, dotted for a best-known one, so a figure's legend tells them apart); returns the
    legend handles by label."""
    handles: dict[str, object] = {}
    for label, rs in series.items():
        rs = list(rs)
        if not rs:
            continue
        x, mean, se = curve(rs, smooth)
        colour = (colours or {}).get(label)
        (handle,) = ax.plot(x, mean, label=label or None, color=colour, linewidth=1.2)
        ax.fill_between(x, mean - se, mean + se, alpha=0.25, color=handle.get_color())
        handles[label] = handle
    if line is not None:
        style = "-." if line_label == "optimal" else ":"
        handles[line_label] = ax.axhline(line, color="k", linestyle=style, linewidth=1, label=line_label)
    ax.set_xlabel("training episodes")
    ax.set_ylabel("evaluation return")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    return handles


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str | Path) -> Path:
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp)
    plt.close(fig)
    tmp.replace(path)
    return path
