"""Learning curves: mean ± standard error over seeds of the evaluation return."""

from __future__ import annotations

from pathlib import Path
from typing import Iterable, Mapping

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
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    series = rows if isinstance(rows, Mapping) else {"": rows}
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    for label, rs in series.items():
        x, mean, se = curve(rs, smooth)
        ax.plot(x, mean, label=label or None)
        ax.fill_between(x, mean - se, mean + se, alpha=0.25)
    if optimal is not None:
        ax.axhline(optimal, color="k", linestyle="-.", linewidth=1, label="optimal")
    ax.set_xlabel("training episodes")
    ax.set_ylabel("evaluation return")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    if len(series) > 1 or optimal is not None:
        ax.legend(fontsize=8)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp)
    plt.close(fig)
    tmp.replace(path)
    return path
