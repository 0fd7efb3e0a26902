"""The paper's Figures 7–13 as data: panels (envs), methods (presets), seeds and budgets.

A figure file (``configs/figures/<name>.yaml``) reads::

    title: "Fig. 7: ..."
    seeds: 20
    methods:
      - {label: Mac-Dec-Q, algo: mac-dec-q}
      - {label: Dec-HDRQN (primitive), algo: mac-dec-q, primitive: true}
      - {label: Dec-Explore, algo: mac-dec-ddrqn, set: {cen_explore: false}}
    rows:
      - - {env: box-pushing-8x8, episodes: 40000, optimal: 259.6915}
        - {env: overcooked-a, episodes: 100000, best_known: 180.4713}

Every method runs on every panel with the preset ``configs/<env>/<algo>[-primitive].yaml``, its
``set`` overrides and the panel's episode budget. :func:`load_figure` checks all of it (names,
presets, types, every resolved config) and raises one :class:`FigureError` naming the fix;
:meth:`Figure.jobs` lists the (panel, method) runs a reproduction has to train.
"""

from __future__ import annotations

import difflib
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Mapping

from macmarl.config import load_yaml
from macmarl.errors import MacmarlError
from macmarl.experiment import FIGURE_DIR, algo_entry, preset_path, resolve_config

LineKind = Literal["optimal", "best known"]

_FIGURE_KEYS = ("title", "seeds", "methods", "rows")
_METHOD_KEYS = ("label", "algo", "primitive", "set")
_PANEL_KEYS = ("env", "episodes", "optimal", "best_known", "title")


class FigureError(MacmarlError, ValueError):
    """A figure file names something that does not exist, or has a field of the wrong kind."""


@dataclass(frozen=True)
class Method:
    """One curve of every panel: an algorithm's preset, optionally primitive, plus overrides."""

    label: str
    algo: str
    primitive: bool = False
    overrides: tuple[tuple[str, Any], ...] = ()  # the file's ``set``, as sorted pairs


@dataclass(frozen=True)
class Panel:
    """One subplot: an environment, its episode budget and the reference line, if known."""

    env: str
    episodes: int
    title: str
    line: float | None = None  # the optimal (drawn dash-dot) or best-known (dotted) return
    line_kind: LineKind | None = None


@dataclass(frozen=True)
class Job:
    """One (panel, method) training run of a figure: ``config`` is resolved and ready for
    :func:`macmarl.experiment.train` over ``seeds``."""

    figure: str
    env: str
    algo: str
    primitive: bool
    label: str
    config: Any
    seeds: tuple[int, ...]
    preset: Path

    @property
    def name(self) -> str:
        """A path-safe id, unique within the figure: ``<env>/<method label slug>``."""
        return f"{self.env}/{slug(self.label)}"


@dataclass(frozen=True)
class Figure:
    """A figure of the paper: a grid of panels (``rows``), the methods drawn in each, the seeds."""

    name: str
    title: str
    seeds: tuple[int, ...]
    methods: tuple[Method, ...]
    rows: tuple[tuple[Panel, ...], ...]
    source: Path

    @property
    def panels(self) -> tuple[Panel, ...]:
        """The panels row by row, left to right."""
        return tuple(p for row in self.rows for p in row)

    def job(self, panel: Panel, method: Method) -> Job:
        """The resolved run of ``method`` on ``panel`` (the preset, the method's overrides, the
        panel's budget)."""
        overrides = {**dict(method.overrides), "total_episodes": panel.episodes}
        config = resolve_config(panel.env, method.algo, overrides=overrides, primitive=method.primitive)
        return Job(figure=self.name, env=panel.env, algo=method.algo, primitive=method.primitive,
                   label=method.label, config=config, seeds=self.seeds,
                   preset=preset_path(panel.env, method.algo, method.primitive))

    def jobs(self) -> list[Job]:
        """Every (panel, method) run, panel by panel in reading order, methods in file order."""
        return [self.job(panel, method) for panel in self.panels for method in self.methods]


def natural_key(text: str) -> tuple:
    """Sort key comparing digit runs as numbers: fig7 before fig10, 6x6 before 10x10."""
    return tuple(int(t) if t.isdigit() else t for t in re.split(r"(\d+)", text))


def slug(text: str) -> str:
    """``"Dec-HDRQN (primitive)"`` -> ``"dec-hdrqn-primitive"``."""
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")


# ------------------------------------------------------------------------------ loading
def figure_names() -> list[str]:
    """The shipped figures (``configs/figures/*.yaml``), in numeric order: fig7, fig8, ..., fig13."""
    return sorted((p.stem for p in FIGURE_DIR.glob("*.yaml")), key=natural_key)


def figures() -> list[Figure]:
    """Every shipped figure, loaded and checked."""
    return [load_figure(name) for name in figure_names()]


def load_figure(name_or_path: str | Path) -> Figure:
    """A shipped figure by name (``"fig7"``) or a figure file by path, checked in full."""
    path = _figure_path(name_or_path)
    where = f"figure file {str(path)!r}"
    try:
        data = load_yaml(path)
    except MacmarlError as err:
        raise FigureError(str(err)) from None
    _no_unknown_keys(data, _FIGURE_KEYS, where)
    for key in ("title", "seeds", "methods", "rows"):
        if key not in data:
            raise FigureError(f"{where} has no {key!r}; a figure needs {', '.join(_FIGURE_KEYS)}")
    title = _text(data["title"], f"{where}: 'title'")
    seeds = _positive_int(data["seeds"], f"{where}: 'seeds' (the number of seeds, e.g. 20)")
    methods = _methods(data["methods"], where)
    rows = _rows(data["rows"], where)
    figure = Figure(name=path.stem, title=title, seeds=tuple(range(seeds)), methods=methods, rows=rows,
                    source=path)
    _check_jobs(figure, where)
    return figure


def _figure_path(name_or_path: str | Path) -> Path:
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") or path.parent != Path("."):
        if not path.is_file():
            raise FigureError(f"figure file {str(path)!r} does not exist; see `macmarl presets` for the figures")
        return path
    shipped = FIGURE_DIR / f"{name_or_path}.yaml"
    if shipped.is_file():
        return shipped
    names = figure_names()
    close = difflib.get_close_matches(str(name_or_path), names, n=3, cutoff=0.5)
    hint = f" Did you mean {', '.join(map(repr, close))}?" if close else ""
    raise FigureError(f"unknown figure {str(name_or_path)!r}.{hint} Known: {', '.join(names) or 'none'}"
                      f" (or give the path of a figure file)")


def _methods(raw: Any, where: str) -> tuple[Method, ...]:
    if not isinstance(raw, list) or not raw:
        raise FigureError(f"{where}: 'methods' must be a non-empty list of {{label, algo[, primitive, set]}}")
    methods, labels = [], set()
    for i, item in enumerate(raw):
        at = f"{where}: method {i + 1}"
        if not isinstance(item, dict):
            raise FigureError(f"{at} must be a mapping like {{label: Mac-Dec-Q, algo: mac-dec-q}}")
        _no_unknown_keys(item, _METHOD_KEYS, at)
        for key in ("label", "algo"):
            if key not in item:
                raise FigureError(f"{at} has no {key!r}")
        label = _text(item["label"], f"{at}: 'label'")
        if label in labels:
            raise FigureError(f"{at}: label {label!r} is used twice; give every method its own label")
        labels.add(label)
        algo = _text(item["algo"], f"{at}: 'algo'")
        try:
            algo_entry(algo)
        except MacmarlError as err:
            raise FigureError(f"{at} ({label}): {err}") from None
        primitive = item.get("primitive", False)
        if not isinstance(primitive, bool):
            raise FigureError(f"{at} ({label}): 'primitive' must be true or false, got {primitive!r}")
        overrides = item.get("set", {}) or {}
        if not isinstance(overrides, dict):
            raise FigureError(f"{at} ({label}): 'set' must be a mapping of config field: value")
        if "total_episodes" in overrides:
            raise FigureError(f"{at} ({label}): the budget is the panel's 'episodes'; remove total_episodes from 'set'")
        methods.append(Method(label=label, algo=algo, primitive=primitive,
                              overrides=tuple(sorted((str(k), v) for k, v in overrides.items()))))
    return tuple(methods)


def _rows(raw: Any, where: str) -> tuple[tuple[Panel, ...], ...]:
    from macmarl.envs import names

    if not isinstance(raw, list) or not raw or not all(isinstance(r, list) and r for r in raw):
        raise FigureError(f"{where}: 'rows' must be a non-empty list of rows, each a non-empty list of panels")
    known, seen, rows = names(), set(), []
    for r, row in enumerate(raw):
        panels = []
        for c, item in enumerate(row):
            at = f"{where}: panel {c + 1} of row {r + 1}"
            if not isinstance(item, dict):
                raise FigureError(f"{at} must be a mapping like {{env: box-pushing-8x8, episodes: 40000}}")
            _no_unknown_keys(item, _PANEL_KEYS, at)
            for key in ("env", "episodes"):
                if key not in item:
                    raise FigureError(f"{at} has no {key!r}")
            env = _text(item["env"], f"{at}: 'env'")
            if env not in known:
                close = difflib.get_close_matches(env, known, n=3, cutoff=0.5)
                hint = f" Did you mean {', '.join(map(repr, close))}?" if close else ""
                raise FigureError(f"{at}: unknown environment {env!r}.{hint} Run `macmarl envs` to list all names.")
            if env in seen:
                raise FigureError(f"{at}: environment {env!r} has two panels; a figure shows each env once")
            seen.add(env)
            episodes = _positive_int(item["episodes"], f"{at} ({env}): 'episodes' (the training budget)")
            if "optimal" in item and "best_known" in item:
                raise FigureError(f"{at} ({env}): give 'optimal' or 'best_known', not both")
            kind: LineKind | None = None
            line = None
            for key, name in (("optimal", "optimal"), ("best_known", "best known")):
                if key in item:
                    value = item[key]
                    if isinstance(value, bool) or not isinstance(value, (int, float)):
                        raise FigureError(f"{at} ({env}): {key!r} must be a number, got {value!r}")
                    line, kind = float(value), name  # type: ignore[assignment]
            title = _text(item.get("title", env), f"{at} ({env}): 'title'")
            panels.append(Panel(env=env, episodes=episodes, title=title, line=line, line_kind=kind))
        rows.append(tuple(panels))
    return tuple(rows)


def _check_jobs(figure: Figure, where: str) -> None:
    """Every method has a preset on every panel, and every job's config resolves."""
    for panel in figure.panels:
        for method in figure.methods:
            preset = preset_path(panel.env, method.algo, method.primitive)
            if not preset.is_file():
                kind = " primitive" if method.primitive else ""
                raise FigureError(
                    f"{where}: method {method.label!r} ({method.algo}{kind}) has no preset for panel {panel.env!r} "
                    f"(expected {preset}); add that preset, or remove the panel or the method")
            try:
                figure.job(panel, method)
            except MacmarlError as err:
                raise FigureError(f"{where}: method {method.label!r} on {panel.env!r}: {err}") from None


def _no_unknown_keys(data: Mapping[str, Any], allowed: tuple[str, ...], where: str) -> None:
    for key in data:
        if key not in allowed:
            close = difflib.get_close_matches(str(key), allowed, n=1)
            hint = f" Did you mean {close[0]!r}?" if close else ""
            raise FigureError(f"{where}: unknown key {key!r}.{hint} Allowed: {', '.join(allowed)}")


def _text(value: Any, what: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise FigureError(f"{what} must be a non-empty string, got {value!r}")
    return value


def _positive_int(value: Any, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise FigureError(f"{what} must be a positive integer, got {value!r}")
    return value
