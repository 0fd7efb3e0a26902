"""How the seeds of a run did against a reference return: the numbers of the claims table.

A seed *reaches* the reference when an evaluation return is at least ``BAR`` × it; ``reached``
counts the seeds whose latest evaluation does, ``found`` those with any evaluation that does.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from macmarl import plots

BAR = 0.9  # the claims table's bar, as a fraction of the reference return
LAST = 10  # evaluations counted by ``last_at_bar``


def score(rows: Sequence[dict], seeds: Sequence[int], line: float | None, bar: float = BAR,
          last: int = LAST) -> dict[str, Any]:
    """Scores of the evaluation ``rows`` (``seed``, ``episodes``, ``eval_return`` each) of ``seeds``.

    ``per_seed``/``mean``/``se`` are of the latest evaluation (NaN for a seed it lacks); against
    ``line`` (``None``: those keys are ``None``): ``reached``, ``found``, ``first_reached`` (episodes
    of each seed's first evaluation at the bar), ``last_at_bar`` (how many of each seed's ``last``
    latest evaluations are at it). ``best`` is each seed's best evaluation.
    """
    ordered = sorted(rows, key=lambda r: r["episodes"])
    latest = ordered[-1]["episodes"] if ordered else None
    history: dict[int, list[float]] = {int(s): [] for s in seeds}
    for r in ordered:
        history.setdefault(int(r["seed"]), []).append(float(r["eval_return"]))
    final = {int(r["seed"]): float(r["eval_return"]) for r in ordered if r["episodes"] == latest}
    per_seed = {s: final.get(int(s), float("nan")) for s in seeds}
    present = np.asarray([v for v in per_seed.values() if not np.isnan(v)], dtype=float)
    out: dict[str, Any] = {
        "episodes": None if latest is None else int(latest), "line": line, "bar": bar, "per_seed": per_seed,
        "mean": float(present.mean()) if present.size else float("nan"),
        "se": float(plots.standard_error(present)) if present.size else float("nan"),
        "best": {s: max(history[int(s)]) if history[int(s)] else None for s in seeds},
        "reached": None, "found": None, "first_reached": {s: None for s in seeds}, "last_at_bar": None,
    }
    if line is None or not present.size:
        return out
    at = bar * line
    first: dict[int, int] = {}
    for r in ordered:
        if r["eval_return"] >= at:
            first.setdefault(int(r["seed"]), int(r["episodes"]))
    out.update(reached=int(np.sum(present >= at)), found=sum(int(s) in first for s in seeds),
               first_reached={s: first.get(int(s)) for s in seeds},
               last_at_bar={s: sum(v >= at for v in history[int(s)][-last:]) for s in seeds})
    return out
