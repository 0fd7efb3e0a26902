"""``macmarl info RUN``: what a run is and where it stands, from its directory alone."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from macmarl import checkpoints, runs, status
from macmarl.scores import LAST, score


def describe(run: str | Path, reference: float | None = None) -> dict[str, Any]:
    """Config, seeds, provenance, state, progress, wall time, last checkpoint, the latest
    evaluation return of every seed and the run's scores against ``reference`` (default: the
    env's optimal return, where the registry knows one), as one JSON-able document."""
    run = Path(run)
    doc = runs.load_config(run)
    current = status.read(run)
    rows = _rows(run)
    if reference is None:
        reference = _optimal(doc["config"])
    seeds = [int(x) for x in doc["seeds"]]
    scores = score(rows, seeds, reference)
    last, latest = scores.pop("episodes"), scores.pop("per_seed")
    total = current.doc.get("episodes_total", doc["config"].get("total_episodes"))
    out: dict[str, Any] = {
        "run": str(run),
        "state": current.state,
        "state_detail": current.detail,
        "config": doc["config"],
        "seeds": doc["seeds"],
        "provenance": doc.get("provenance", {}),
        "sessions": current.doc.get("sessions", []),
        "progress": {"episodes": last, "episodes_total": total},
        "wall_s": _wall(run, current, rows),
        "last_checkpoint": _checkpoint(run, current.doc),
        "returns": {"at_episodes": last, "final": current.state == status.COMPLETE,
                    "eval_return_per_seed": [None if v != v else v for v in latest.values()]},  # NaN: none yet
    }
    if current.state == status.COMPLETE and (run / "summary.json").is_file():
        out["returns"]["best_eval_return_per_seed"] = runs.read_summary(run).get("best_eval_return")
    out["scores"] = {"episodes": last} | {k: list(v.values()) if isinstance(v, dict) else (None if v != v else v)
                                          for k, v in scores.items()}
    return out


def _optimal(config: dict) -> float | None:
    """The registered env's optimal return (``None`` for an env this process does not know)."""
    from macmarl.envs import make
    from macmarl.envs.registry import UnknownEnvError

    try:
        env = make(config["env"], primitive=bool(config.get("primitive")))
    except (UnknownEnvError, KeyError):
        return None
    return env.optimal_return


def _rows(run: Path) -> list[dict]:
    try:
        return runs.read_metrics(run)
    except runs.RunDirError:  # no evaluation yet
        return []


def _wall(run: Path, current: status.RunStatus, rows: list[dict]) -> float | None:
    if current.state == status.COMPLETE and (run / "summary.json").is_file():
        return float(runs.read_summary(run)["wall_s"])
    return max((r["wall_s"] for r in rows if "wall_s" in r), default=None)


def _checkpoint(run: Path, doc: dict) -> dict | None:
    found = checkpoints.existing(run / "checkpoints")
    if not found:
        return None
    newest = found[0]
    recorded = doc.get("last_checkpoint") or {}
    info = {"file": str(newest.relative_to(run)), "bytes": newest.stat().st_size,
            "written_at": time.strftime("%Y-%m-%dT%H:%M:%S%z", time.localtime(newest.stat().st_mtime))}
    if recorded.get("file") == newest.name:
        info["episodes"] = recorded.get("episodes")
    return info


def format_text(doc: dict[str, Any]) -> str:
    """The document as aligned lines for a terminal."""
    p = doc["progress"]
    prov = doc["provenance"]
    done, total = p["episodes"], p["episodes_total"]
    progress = "no evaluation yet" if done is None else f"{done} / {total} episodes ({100 * done / max(total, 1):.0f}%)"
    ck = doc["last_checkpoint"]
    ck_line = "none" if ck is None else (f"{ck['file']} ({ck['bytes'] / 1e6:.1f} MB, written {ck['written_at']}"
                                         + (f", episode {ck['episodes']})" if ck.get("episodes") is not None else ")"))
    r = doc["returns"]
    kind = "final" if r["final"] else f"latest (episode {r['at_episodes']})"
    per_seed = ", ".join(f"{s}: {'--' if v is None else f'{v:.3f}'}" for s, v in zip(doc["seeds"], r["eval_return_per_seed"]))
    versions = ", ".join(f"{k} {prov[k]}" for k in ("macmarl", "jax", "flax", "optax", "numpy", "python") if k in prov)
    commit = prov.get("git_commit") or "unknown"
    if prov.get("git_dirty"):
        commit += " (with uncommitted changes)"
    wall = doc["wall_s"]
    lines = [
        ("run", doc["run"]),
        ("state", f"{doc['state']}: {doc['state_detail']}"),
        ("progress", progress),
        ("wall time", "--" if wall is None else f"{wall:.1f} s of training"),
        ("checkpoint", ck_line),
        ("returns", f"{kind}: {per_seed}"),
        ("seeds", ", ".join(map(str, doc["seeds"]))),
        ("versions", versions),
        ("git commit", commit),
        ("device", prov.get("device", "unknown")),
        ("sessions", str(len(doc["sessions"]))),
    ]
    lines.extend(_score_lines(doc))
    text = [f"{k:<11} {v}" for k, v in lines]
    text.append("config")
    text.extend(f"  {k:<24} {v}" for k, v in doc["config"].items())
    return "\n".join(text)


def _score_lines(doc: dict[str, Any]) -> list[tuple[str, str]]:
    """The claims table's numbers: at the bar (latest / any / last evaluations), first, best."""
    sc, seeds = doc.get("scores"), doc["seeds"]
    if not sc or sc["episodes"] is None:
        return []

    def per_seed(values: list, fmt: str) -> str:
        return ", ".join(f"{s}: {'--' if v is None else format(v, fmt)}" for s, v in zip(seeds, values))

    n = len(seeds)
    lines = [("mean", f"{sc['mean']:.3f} ± {sc['se']:.3f} (s.e. over seeds, latest evaluation)"),
             ("best", per_seed(sc["best"], ".3f"))]
    if sc["line"] is None:
        return lines + [("bar", "no reference return: pass --reference R")]
    at = sc["bar"] * sc["line"]
    return lines + [
        ("bar", f"{sc['bar']:g} × {sc['line']:.3f} = {at:.3f}: latest evaluation at it {sc['reached']} / {n}, "
                f"any evaluation {sc['found']} / {n}"),
        ("first", "episodes of the first evaluation at the bar: " + per_seed(sc["first_reached"], "d")),
        (f"last {LAST}", f"of the last {LAST} evaluations at the bar: " + per_seed(sc["last_at_bar"], "d")),
    ]
