"""Run a training config over many seeds in one process (vmapped), chunk by chunk.

Between chunks the driver evaluates every seed, logs a metrics row per seed, shows progress,
and keeps each seed's best parameters. A run directory holds the resolved config, the
metrics (CSV), the final and best parameters, the learning curve, checkpoints of the whole
training state (``checkpoints/``, :mod:`macmarl.checkpoints`) and the run's state
(``status.json``, :mod:`macmarl.status`); :func:`train` resumes a stopped or killed run exactly.

Every algorithm plugs in through :data:`ALGOS`: a config dataclass and a ``make_train(cfg, env)``
returning an object with ``init(key)``, ``update(state, k)``, ``evaluate(state, key)``,
``greedy_act(state)`` and ``iteration_episodes`` (training episodes per iteration).
"""

from __future__ import annotations

import contextlib
import difflib
import importlib
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Literal, Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from macmarl.config import ConfigError, build_config, load_yaml, to_dict
from macmarl.envs import make
from macmarl.envs.core import MacroEnv
from macmarl.envs.wrappers import LastActionObs
from macmarl.errors import MacmarlError
from macmarl.interrupts import StopRequest, TrainingStopped
from macmarl.plots import standard_error

def _config_dir() -> Path:
    """The presets folder: ``$MACMARL_CONFIGS``, else the repository's ``configs/``."""
    env_dir = os.environ.get("MACMARL_CONFIGS")
    if env_dir:
        return Path(env_dir)
    return Path(__file__).resolve().parents[2] / "configs"


CONFIG_DIR = _config_dir()
FIGURE_DIR = CONFIG_DIR / "figures"  # the paper's figures (macmarl.figures), not presets
SWEEP_DIR = CONFIG_DIR / "sweeps"  # example sweep files (macmarl.sweep), not presets


@dataclass(frozen=True)
class AlgoEntry:
    """Where an algorithm lives: ``module`` defines ``config`` (a dataclass) and ``make_train``."""

    module: str
    config: str

    def load(self) -> tuple[type, Callable[[Any, MacroEnv], Any]]:
        mod = importlib.import_module(self.module)
        return getattr(mod, self.config), mod.make_train


_VALUE = AlgoEntry("macmarl.algos.value_based", "ValueConfig")
ALGOS: dict[str, AlgoEntry] = {
    "mac-dec-q": _VALUE,
    "mac-cen-q": _VALUE,
    "mac-dec-ddrqn": _VALUE,
    "parallel-mac-dec-ddrqn": _VALUE,
    "mac-iac": AlgoEntry("macmarl.algos.actor_critic", "ActorCriticConfig"),
    "mac-cac": AlgoEntry("macmarl.algos.actor_critic", "ActorCriticConfig"),
    "naive-mac-iacc": AlgoEntry("macmarl.algos.actor_critic", "ActorCriticConfig"),
    "mac-iaicc": AlgoEntry("macmarl.algos.actor_critic", "ActorCriticConfig"),
    "mac-ippo": AlgoEntry("macmarl.algos.ppo", "PPOConfig"),
    "mac-mappo": AlgoEntry("macmarl.algos.ppo", "PPOConfig"),
}


class UnknownAlgoError(MacmarlError, KeyError):
    """An algorithm name nobody registered."""


def algo_entry(name: str) -> AlgoEntry:
    if name not in ALGOS:
        close = difflib.get_close_matches(name, ALGOS, n=3, cutoff=0.5)
        hint = f" Did you mean {', '.join(map(repr, close))}?" if close else ""
        raise UnknownAlgoError(f"unknown algorithm {name!r}.{hint} Known: {', '.join(sorted(ALGOS))}")
    return ALGOS[name]


# ------------------------------------------------------------------------------- presets
def preset_path(env: str, algo: str, primitive: bool = False) -> Path:
    """``configs/<env>/<algo>[-primitive].yaml``: the paper's setting for this pair."""
    return CONFIG_DIR / env / f"{algo}{'-primitive' if primitive else ''}.yaml"


def presets() -> list[tuple[str, str]]:
    """All (env, preset name) pairs shipped in ``configs/`` (the figures and sweeps folders hold no presets)."""
    return sorted((p.parent.name, p.stem) for p in CONFIG_DIR.glob("*/*.yaml")
                  if p.parent not in (FIGURE_DIR, SWEEP_DIR))


def load_preset(path: Path, env: str, algo: str, primitive: bool = False) -> dict[str, Any]:
    """A preset file's values. A file that says ``extends: <env>/<name>`` (the tuned presets of
    ``configs/tuned/``) is that shipped preset with the fields it lists changed; it only goes with
    the pair it extends."""
    values = load_yaml(path)
    if "extends" not in values:
        return values
    base, own = values.pop("extends"), f"{env}/{preset_path(env, algo, primitive).stem}"
    if base != own:
        raise ConfigError(f"config file {str(path)!r} extends the preset {base!r}, so it is for that pair, not "
                          f"{own!r}; train the pair it names with it, or leave --config out")
    return {**load_yaml(preset_path(env, algo, primitive)), **values}


def resolve_config(
    env: str,
    algo: str,
    config_file: str | Path | None = None,
    overrides: Mapping[str, Any] | None = None,
    primitive: bool = False,
) -> Any:
    """The config for ``algo`` on ``env``: the class defaults, then the preset (the file given,
    or the paper's preset for the pair where one exists), then ``overrides``."""
    cls, _ = algo_entry(algo).load()
    values: dict[str, Any] = {}
    path = Path(config_file) if config_file else preset_path(env, algo, primitive)
    if config_file or path.is_file():
        values.update(load_preset(path, env, algo, primitive))
    values.update(overrides or {})
    values.update(env=env, algo=algo)
    if primitive:
        values["primitive"] = True
    return build_config(cls, values)


def make_env(cfg: Any) -> MacroEnv:
    """The env ``cfg`` trains on: its name, variant and horizon, wrapped as ``cfg`` asks."""
    kwargs: dict[str, Any] = {"primitive": bool(getattr(cfg, "primitive", False))}
    if getattr(cfg, "horizon", None) is not None:
        kwargs["horizon"] = cfg.horizon
    env = make(cfg.env, **kwargs)
    return LastActionObs(env) if getattr(cfg, "obs_last_action", False) else env


def build_algo(cfg: Any, env: MacroEnv | None = None) -> Any:
    """The algorithm object of ``cfg`` (``init`` / ``update`` / ``evaluate``) on ``env``, by default
    the env ``cfg`` names."""
    return algo_entry(cfg.algo).load()[1](cfg, make_env(cfg) if env is None else env)


# ------------------------------------------------------------------------------- the run
@dataclass
class RunResult:
    """What a finished run hands back (also written to its directory)."""

    config: Any
    seeds: list[int]
    rows: list[dict]  # one per seed and evaluation
    final_params: Any
    best_params: Any
    best_return: np.ndarray
    wall_s: float
    out: Path | None = None
    extra: dict = field(default_factory=dict)

    def final_returns(self) -> np.ndarray:
        last = max(r["episodes"] for r in self.rows)
        by_seed = {r["seed"]: r["eval_return"] for r in self.rows if r["episodes"] == last}
        return np.array([by_seed[s] for s in self.seeds])


class LearnedPolicy:
    """A trained algorithm's greedy policy as an eager :class:`~macmarl.envs.core.Policy`."""

    def __init__(self, algo: Any, state: Any, seed: int = 0):
        self._act = jax.jit(algo.greedy_act(state))
        self._carry0 = algo.carry0
        self._key = jax.random.PRNGKey(seed)
        self.reset()

    def reset(self) -> None:
        self._carry = self._carry0

    def act(self, timestep: Any) -> np.ndarray:
        self._key, sub = jax.random.split(self._key)
        ts = jax.tree.map(jnp.asarray, timestep)
        self._carry, actions = self._act(self._carry, ts, sub)
        return np.asarray(actions)


def restore(run: str | Path, which: str = "final") -> tuple[Any, Any, Any, list[int]]:
    """Rebuild ``(cfg, algo, states, seeds)`` of a finished run; ``states`` is stacked over seeds
    with the saved ``final`` or ``best`` parameters."""
    from macmarl import runs

    doc, params = runs.load(run)
    if which == "best":
        params = runs.load_params(Path(run) / "params_best.msgpack")
    raw = doc["config"]
    cfg = resolve_config(raw["env"], raw["algo"], overrides={k: v for k, v in raw.items() if v is not None})
    algo = build_algo(cfg)
    seeds = list(doc["seeds"])
    states = jax.vmap(algo.init)(jax.vmap(jax.random.PRNGKey)(jnp.asarray(seeds)))
    try:
        for name, p in params.items():
            learner = getattr(states, name)
            p = jax.tree.map(lambda new, old: jnp.asarray(new).reshape(old.shape).astype(old.dtype),
                             p, learner.params)
            states = states.replace(**{name: learner.replace(params=p)})
    except (AttributeError, ValueError, TypeError):
        raise runs.RunDirError(f"the parameters in {run} do not fit its config; the run is corrupt") from None
    return cfg, algo, states, seeds


def _params_of(state: Any) -> Any:
    """The policy parameters a run saves: every online net of the train state."""
    nets = {}
    for name in ("dec", "cen", "actor", "critic"):
        learner = getattr(state, name, None)
        if learner is not None:
            nets[name] = learner.params
    return nets


def config_of_run(run: str | Path) -> tuple[Any, list[int]]:
    """The exact config and seeds recorded in a run directory's ``config.yaml``."""
    from macmarl import runs

    doc = runs.load_config(run)
    raw = doc["config"]
    cls, _ = algo_entry(raw.get("algo", "")).load()
    return build_config(cls, raw), list(doc["seeds"])


@dataclass(frozen=True)
class Progress:
    """One progress update of :func:`train`: episodes trained of ``total`` and the status line."""

    episodes: int
    total: int
    line: str


Resume = bool | Literal["auto"]
DEFAULT_CHECKPOINT_EVERY = 300.0  # seconds


def recorded_devices(run_config: dict) -> int:
    """The devices a run was started with, from its ``config.yaml`` (written only when more than 1)."""
    return int(run_config.get("devices", 1))


def train(
    cfg: Any,
    seeds: Sequence[int] = (0,),
    out: str | Path | None = None,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
    *,
    resume: Resume = False,
    checkpoint_every: float = DEFAULT_CHECKPOINT_EVERY,
    loggers: Sequence[str] = (),
    on_progress: Callable[[Progress], None] | None = None,
    devices: int | None = None,
) -> RunResult:
    """Train ``cfg`` for every seed (vmapped) and evaluate every ``eval_freq`` episodes.

    With a run directory ``out``, the whole training state is checkpointed every
    ``checkpoint_every`` seconds (between chunks; 0 = after every chunk) and at the end, and
    SIGINT / SIGTERM stop training after a checkpoint (raising :class:`TrainingStopped`).
    ``resume=True`` continues the run in ``out`` from its last good checkpoint (a complete run
    is loaded, not trained again); ``resume="auto"`` does that when ``out`` holds a run and
    starts one otherwise. A resumed run ends with exactly the metrics and parameters of an
    uninterrupted one (same machine and versions); only ``wall_s`` differs. ``loggers`` mirrors
    the metrics rows to ``"tensorboard"`` and/or ``"wandb"`` (:mod:`macmarl.loggers`).
    ``on_progress`` receives every progress update (a :class:`Progress`) instead of ``log``.
    ``devices`` cuts the seeds into that many equal blocks trained side by side, one per device
    (:mod:`macmarl.devices`; default 1, or the count a resumed run was started with).
    """
    from macmarl import devices as seed_devices
    from macmarl import loggers as metric_loggers
    from macmarl import plots, runs, status

    seeds = list(seeds)
    if not seeds:
        raise ConfigError("give at least one seed")
    if not checkpoint_every >= 0:
        raise ConfigError(f"checkpoint_every must be >= 0 seconds (0 = after every chunk), got {checkpoint_every}")
    if out is None and (resume or loggers):
        raise ConfigError("resuming and logging need a run directory: pass out=...")
    metric_loggers.require(loggers)
    existing = runs.load_config(out) if out is not None and resume and (Path(out) / "config.yaml").exists() else None
    complete = existing is not None and status.read(Path(out)).state == status.COMPLETE
    recorded = None if existing is None else recorded_devices(existing)
    devices = (recorded or 1) if devices is None else devices
    if not complete:  # a complete run is only loaded
        seed_devices.prepare(len(seeds), devices)  # before the env is built: JAX takes its devices at start
    if recorded is not None and devices != recorded:
        print(f"warning: {out} was trained on {recorded} device(s), resuming on {devices}: the result may differ "
              f"from an uninterrupted run", file=sys.stderr)
    env = make_env(cfg)
    algo = build_algo(cfg, env)
    out_dir = _open_run_dir(Path(out), cfg, seeds, resume, {"devices": devices} if devices > 1 else None) \
        if out is not None else None
    if complete:
        return _load_result(out_dir, cfg, seeds)
    if existing is not None and existing.get("blocks"):
        from macmarl import blocks  # a run of `train --procs`: continue it in its processes

        return blocks.train_in_processes(cfg, seeds, out_dir, len(existing["blocks"]), resume=True,
                                         checkpoint_every=checkpoint_every, progress=progress)
    per_iter = algo.iteration_episodes
    chunk = max(cfg.eval_freq // per_iter, 1)
    n_chunks = -(-cfg.total_episodes // (chunk * per_iter))
    notify = log or (lambda line: print(line, file=sys.stderr, flush=True))

    total = n_chunks * chunk * per_iter
    keys = jax.vmap(jax.random.PRNGKey)(jnp.asarray(seeds))
    n = len(seeds)
    init = seed_devices.over_seeds(algo.init, n, devices)
    update = seed_devices.over_seeds(lambda s: algo.update(s, chunk), n, devices, donate=True)  # old state not reused
    run = _Run(cfg, seeds, keys, seed_devices.over_seeds(algo.evaluate, n, devices), out_dir, n_chunks)
    run.show = _Progress(cfg, len(seeds), total, enabled=progress or on_progress is not None, log=log,
                         on_progress=on_progress)
    recorder = status.Recorder(out_dir, {"chunks": n_chunks, "episodes_total": total, "seeds": seeds}) \
        if out_dir is not None else None
    with StopRequest(enabled=out_dir is not None) as stop, (recorder or contextlib.nullcontext()):
        try:
            state = run.restore(jax.eval_shape(init, keys), notify) if out_dir is not None else None
            if loggers:
                run.logger = metric_loggers.open_loggers(loggers, out_dir, to_dict(cfg), run.first_new_episode)
            if state is None:
                run.start_clock(0.0)
                state = init(keys)
                run.start_best(state)
                run.record(state, 0, None)
            elif progress:
                notify(f"resuming {out_dir} at episode {run.episodes_done} of {total}")
            last_checkpoint = time.perf_counter()
            for c in range(run.chunks_done, n_chunks):
                state, metrics = update(state)
                run.record(state, c + 1, metrics)
                if out_dir is None:
                    continue
                if c + 1 == n_chunks or stop.signal or time.perf_counter() - last_checkpoint >= checkpoint_every:
                    path = run.checkpoint(state, keep=1 if c + 1 == n_chunks else 2)
                    recorder.write(last_checkpoint={"file": path.name, "at": status.now(), "chunk": c + 1,
                                                    "episodes": run.episodes_done}, elapsed_s=round(run.wall(), 3))
                    last_checkpoint = time.perf_counter()
                if stop.signal:
                    recorder.write(state="stopped", stopped_by=stop.signal)
                    raise TrainingStopped(f"stopped by {stop.signal} at episode {run.episodes_done}; checkpoint "
                                          f"{path.name} written. Resume with: macmarl train --resume {out_dir}",
                                          stop.signal)
        except TrainingStopped:
            raise
        except BaseException as err:
            if recorder is not None:
                recorder.write(state="failed", error=f"{type(err).__name__}: {err}"[:500])
            raise
        finally:
            run.show.close()
            if run.logger is not None:
                run.logger.close()
    result = RunResult(config=cfg, seeds=seeds, rows=run.rows, final_params=jax.tree.map(np.asarray, _params_of(state)),
                       best_params=run.best_params, best_return=run.best_return, wall_s=run.wall(), out=out_dir)
    if out_dir is not None:
        runs.finish(out_dir, result)
        plots.learning_curve(run.rows, out_dir / "learning_curve.png", title=f"{cfg.algo} on {env.name}",
                             optimal=env.optimal_return)
        recorder.write(state="complete", elapsed_s=round(result.wall_s, 3))
    return result


def resume(run: str | Path, **options: Any) -> RunResult:
    """Continue the run in ``run`` from its last checkpoint with its own config and seeds
    (``train(cfg, seeds, out=run, resume=True, **options)``)."""
    cfg, seeds = config_of_run(run)
    return train(cfg, seeds, out=run, resume=True, **options)


def _open_run_dir(out: Path, cfg: Any, seeds: list[int], resume: Resume, extra: dict | None = None) -> Path:
    """Create the run directory (``extra``: more fields of its ``config.yaml``), or check that
    the run to resume in it is this one."""
    from macmarl import runs, status

    exists = (out / "config.yaml").exists()
    if not resume or (resume == "auto" and not exists):
        return runs.create(out, cfg, seeds, extra)
    if not exists:
        raise runs.RunDirError(f"{out} holds no run to resume (no config.yaml); start it without --resume")
    doc = runs.load_config(out)
    mine = to_dict(cfg)
    differ, added = config_differences(doc["config"], mine)
    if differ or list(doc["seeds"]) != seeds:
        what = ", ".join(f"{k}: {doc['config'].get(k)!r} there, {mine.get(k)!r} here" for k in differ[:3])
        raise runs.RunDirError(f"{out} holds another run ({what or 'seeds ' + str(doc['seeds'])}); "
                               f"resume it with `macmarl train --resume {out}` or choose another --out")
    current = status.read(out)
    if current.state == status.RUNNING:
        raise runs.RunDirError(f"{out} is still being trained ({current.detail}); stop that process first")
    for name in added:
        print(f"warning: {out} was started before the config field {name!r} existed; resuming with "
              f"{name}={mine[name]!r}", file=sys.stderr)
    for name, old, new in _changed_versions(doc.get("provenance", {}), runs.provenance()):
        print(f"warning: {out} was started with {name} {old}, resuming with {new}: the result may differ "
              f"from an uninterrupted run", file=sys.stderr)
    return out


def config_differences(saved: dict, mine: dict) -> tuple[list[str], list[str]]:
    """(the fields whose values differ between a run's saved config and ``mine``, the fields of
    ``mine`` the saved one lacks). A run written before a field existed is the same run, resumed
    with that field's value in ``mine`` (its default, when ``mine`` was built from the run)."""
    added = sorted(k for k in mine if k not in saved)
    return sorted(k for k in saved if mine.get(k) != saved[k]), added


def _changed_versions(then: dict, now: dict) -> list[tuple[str, Any, Any]]:
    keys = ("macmarl", "jax", "flax", "optax", "numpy", "python", "git_commit", "git_dirty", "device")
    return [(k, then.get(k), now.get(k)) for k in keys if k in then and then.get(k) != now.get(k)]


def _load_result(out: Path, cfg: Any, seeds: list[int]) -> RunResult:
    """The result of a complete run, read back from its directory."""
    from macmarl import runs

    rows = [{k: int(v) if k in ("seed", "episodes", "env_steps") else v for k, v in r.items()}
            for r in runs.read_metrics(out)]
    summary = runs.read_summary(out)
    return RunResult(config=cfg, seeds=seeds, rows=rows, final_params=runs.load_params(out / "params_final.msgpack"),
                     best_params=runs.load_params(out / "params_best.msgpack"),
                     best_return=np.asarray(summary["best_eval_return"]), wall_s=float(summary["wall_s"]), out=out,
                     extra={"already_complete": True})


class _Run:
    """The driver's own state between chunks: metrics rows, best parameters, clock, checkpoints."""

    CHECKPOINTS = "checkpoints"

    def __init__(self, cfg: Any, seeds: list[int], keys: Any, evaluate: Callable, out: Path | None, n_chunks: int):
        self.cfg, self.seeds, self.out, self.n_chunks = cfg, seeds, out, n_chunks
        self.evaluate = evaluate
        self.eval_keys = jax.vmap(lambda k: jax.random.fold_in(k, 1))(keys)
        self.rows: list[dict] = []
        self.best_return = np.full(len(seeds), -np.inf)
        self.best_params: Any = None
        self.chunks_done = 0
        self.episodes_done = 0
        self.first_new_episode = 0  # loggers: steps from here on are new
        self.t0 = time.perf_counter()
        self.show: Any = None
        self.logger: Any = None

    def start_clock(self, elapsed: float) -> None:
        self.t0 = time.perf_counter() - elapsed

    def wall(self) -> float:
        return time.perf_counter() - self.t0

    def start_best(self, state: Any) -> None:
        self.best_params = jax.tree.map(np.array, _params_of(state))

    def record(self, state: Any, chunk_index: int, metrics: dict | None) -> None:
        """Evaluate every seed, append its rows, keep the best parameters, show and log them."""
        from macmarl import runs

        n = len(self.seeds)
        returns = np.asarray(self.evaluate(state, jax.vmap(jax.random.fold_in)(self.eval_keys, jnp.full(n, chunk_index))))
        episodes = np.asarray(state.episodes)
        env_steps = np.asarray(state.env_steps)
        wall = self.wall()
        new = []
        for i, seed in enumerate(self.seeds):
            row = {"seed": seed, "episodes": int(episodes[i]), "env_steps": int(env_steps[i]),
                   "eval_return": float(returns[i]), "wall_s": round(wall, 3)}
            if metrics is not None:
                row.update({k: float(np.mean(np.asarray(v)[i])) for k, v in metrics.items()})
            new.append(row)
        self.rows.extend(new)
        better = returns >= self.best_return
        self.best_return[:] = np.maximum(self.best_return, returns)
        params = jax.tree.map(np.asarray, _params_of(state))
        self.best_params = jax.tree.map(lambda b, p: np.where(better.reshape((-1,) + (1,) * (p.ndim - 1)), p, b),
                                        self.best_params, params)
        self.chunks_done, self.episodes_done = chunk_index, int(episodes.max())
        self.show.update(self.episodes_done, int(env_steps.sum()), returns, wall)
        if self.logger is not None:
            for row in new:
                self.logger.write(row)
        if self.out is not None:
            runs.write_metrics(self.out, self.rows)

    # ---------------------------------------------------------------- checkpoints
    def _sections(self, state: Any) -> dict[str, Any]:
        return {"state": state, "best_params": self.best_params, "best_return": self.best_return}

    def checkpoint(self, state: Any, keep: int) -> Path:
        """Write the whole training state; keep the newest ``keep`` checkpoints."""
        from macmarl import checkpoints

        directory = self.out / self.CHECKPOINTS
        meta = {"chunk": self.chunks_done, "chunks": self.n_chunks, "episodes": self.episodes_done,
                "elapsed_s": self.wall(), "seeds": self.seeds, "config": to_dict(self.cfg), "rows": self.rows}
        path = checkpoints.save(checkpoints.path_for(directory, self.chunks_done), self._sections(state), meta)
        for old in checkpoints.existing(directory)[keep:]:
            old.unlink()
        return path

    def restore(self, template: Any, notify: Callable[[str], None]) -> Any | None:
        """Load the newest good checkpoint (moving damaged ones aside as ``*.corrupt``); returns
        the training state, or None to start from scratch."""
        from macmarl import checkpoints, runs

        directory = self.out / self.CHECKPOINTS
        checkpoints.remove_stale_temporaries(directory)
        found = checkpoints.existing(directory)
        params = _params_of(template)
        templates = {"state": template, "best_params": params,
                     "best_return": jax.ShapeDtypeStruct((len(self.seeds),), np.float64)}
        for path in found:
            try:
                meta, trees = checkpoints.load(path, templates, convert={"state": jax.device_put})
                saved = meta.get("config")
                if meta.get("seeds") != self.seeds or not isinstance(saved, dict) \
                        or config_differences(saved, to_dict(self.cfg))[0]:
                    raise checkpoints.CheckpointMismatch(f"{path} belongs to another run (other seeds or config)")
            except checkpoints.CheckpointMismatch:
                raise
            except checkpoints.CheckpointError as err:
                bad = path.with_name(path.name + ".corrupt")
                path.replace(bad)
                notify(f"warning: refused checkpoint: {err}; moved it to {bad.name}"
                       + (", using the previous one" if path != found[-1] else ""))
                continue
            self.rows = meta["rows"]
            self.best_params = trees["best_params"]
            self.best_return = np.array(trees["best_return"])
            self.chunks_done, self.episodes_done = meta["chunk"], meta["episodes"]
            self.first_new_episode = meta["episodes"] + 1
            self.start_clock(meta["elapsed_s"])
            runs.write_metrics(self.out, self.rows)  # drops rows the stopped process wrote after it
            return trees["state"]
        if found:
            notify(f"warning: no usable checkpoint in {directory}: training {self.out} again from the start")
        return None


class _Progress:
    """One status line: episodes, latest eval return, steps/s, ETA (a line per update off a TTY)."""

    def __init__(self, cfg: Any, n_seeds: int, total: int, enabled: bool, log: Callable[[str], None] | None,
                 on_progress: Callable[[Progress], None] | None = None):
        self.cfg, self.n_seeds, self.total = cfg, n_seeds, total
        self.on_progress = on_progress
        self.enabled = enabled
        self.tty = sys.stderr.isatty()
        self.log = log
        self.last_len = 0
        self.marks: list[tuple[float, int, int]] = []  # (wall, episodes, env steps) per update

    def update(self, episodes: int, env_steps: int, returns: np.ndarray, wall: float) -> None:
        if not self.enabled:
            return
        self.marks.append((wall, episodes, env_steps))
        frac = episodes / max(self.total, 1)
        rate, eta = 0.0, float("nan")
        if len(self.marks) >= 3:  # the first chunk includes compilation: time from the second on
            (w0, e0, _), (w1, _, s1), (w2, e2, s2) = self.marks[1], self.marks[-2], self.marks[-1]
            rate = (s2 - s1) / max(w2 - w1, 1e-9)
            eta = (self.total - e2) * (w2 - w0) / max(e2 - e0, 1)
        se = float(standard_error(returns))
        line = (f"{self.cfg.algo} {self.cfg.env} x{self.n_seeds} seeds | episodes {episodes}/{self.total} "
                f"({100 * frac:.0f}%) | eval {returns.mean():.2f} ± {se:.2f} | {rate:,.0f} env steps/s | "
                f"elapsed {_fmt(wall)} | ETA {_fmt(eta)}")
        if self.on_progress is not None:
            self.on_progress(Progress(episodes, self.total, line))
        elif self.log is not None:
            self.log(line)
        elif self.tty:
            sys.stderr.write("\r" + line.ljust(self.last_len))
            sys.stderr.flush()
            self.last_len = len(line)
        else:
            print(line, file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.enabled and self.tty and self.log is None and self.on_progress is None:
            sys.stderr.write("\n")


def _fmt(seconds: float) -> str:
    if not np.isfinite(seconds):
        return "--"
    seconds = int(seconds)
    return f"{seconds // 3600}h{seconds % 3600 // 60:02d}m" if seconds >= 3600 else f"{seconds // 60}m{seconds % 60:02d}s"

