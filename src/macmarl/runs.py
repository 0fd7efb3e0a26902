"""Run directories: resolved config, metrics CSV, parameters; every write is atomic."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import platform
import subprocess
import tempfile
from pathlib import Path
from typing import IO, Any, Iterator, Sequence

import numpy as np
import yaml
from flax import serialization

from macmarl.config import to_dict
from macmarl.errors import MacmarlError


class RunDirError(MacmarlError, ValueError):
    """A run directory or checkpoint that is missing, incomplete or corrupt."""


TEMP_PREFIX = "."  # temporary files are hidden: ``.<name>.<random>`` beside their target


@contextlib.contextmanager
def atomic_writer(path: Path, binary: bool = True, durable: bool = False) -> Iterator[IO]:
    """A file object on a temporary file beside ``path``, renamed onto ``path`` once the block
    ends without error (deleted otherwise): readers see the old file or the whole new one.
    ``durable`` also flushes the data and the rename to disk (``fsync``)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f"{TEMP_PREFIX}{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb" if binary else "w") as f:
            yield f
            if durable:
                f.flush()
                os.fsync(f.fileno())
        os.replace(tmp, path)
        if durable:
            _fsync_dir(path.parent)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _fsync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:  # not every platform opens directories
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write(path: Path, data: bytes | str) -> None:
    """Write ``data`` to a temporary file beside ``path`` and rename it into place."""
    with atomic_writer(path, binary=isinstance(data, bytes)) as f:
        f.write(data)


def provenance() -> dict[str, Any]:
    """Library versions and the git commit the run was made with."""
    import flax
    import jax
    import optax

    import macmarl

    def git(*args: str) -> str | None:
        try:
            done = subprocess.run(["git", *args], capture_output=True, text=True, timeout=5, cwd=Path(__file__).parent)
        except (OSError, subprocess.SubprocessError):
            return None
        return done.stdout.strip() if done.returncode == 0 else None

    commit = git("rev-parse", "HEAD") or None
    dirty = git("status", "--porcelain", "--untracked-files=no") if commit else None
    return {"macmarl": macmarl.__version__, "jax": jax.__version__, "flax": flax.__version__,
            "optax": optax.__version__, "numpy": np.__version__, "python": platform.python_version(),
            "git_commit": commit, "git_dirty": None if dirty is None else bool(dirty),
            "device": jax.devices()[0].device_kind}


def create(out: str | Path, cfg: Any, seeds: Sequence[int], extra: dict | None = None) -> Path:
    """Make the run directory and write ``config.yaml`` (the resolved config, seeds, versions,
    and the ``extra`` fields, e.g. the seed blocks of ``train --procs``)."""
    out = Path(out)
    if (out / "config.yaml").exists():
        raise RunDirError(f"{out} already holds a run; choose another --out or delete it")
    doc = {"config": to_dict(cfg), "seeds": list(seeds), **(extra or {}), "provenance": provenance()}
    atomic_write(out / "config.yaml", yaml.safe_dump(doc, sort_keys=False))
    return out


def write_metrics(out: Path, rows: list[dict]) -> None:
    columns = list(dict.fromkeys(k for r in rows for k in r))
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns)
    writer.writeheader()
    writer.writerows(rows)
    atomic_write(out / "metrics.csv", buf.getvalue())


def read_metrics(run: str | Path) -> list[dict]:
    """The rows of a run's ``metrics.csv`` (numbers as floats), for plotting or analysis."""
    path = Path(run) / "metrics.csv"
    if not path.is_file():
        raise RunDirError(f"{path} is missing: {run} is not a run directory of `macmarl train`")
    try:
        rows = list(csv.DictReader(io.StringIO(path.read_text())))
        parsed = [{k: float(v) for k, v in r.items() if v not in ("", None)} for r in rows]
        if not parsed or not all("episodes" in r and "eval_return" in r for r in parsed):
            raise ValueError("missing columns")
    except (ValueError, TypeError):
        raise RunDirError(f"{path} is corrupt (needs numeric episodes and eval_return columns)") from None
    return parsed


def save_params(path: Path, params: Any) -> None:
    atomic_write(path, serialization.msgpack_serialize(_to_plain(params)))


def _to_plain(tree: Any) -> Any:
    if isinstance(tree, dict):
        return {k: _to_plain(v) for k, v in tree.items()}
    return np.asarray(tree)


def finish(out: Path, result: Any) -> None:
    """Write the final and best parameters and a summary of the run."""
    save_params(out / "params_final.msgpack", result.final_params)
    save_params(out / "params_best.msgpack", result.best_params)
    summary = {
        "seeds": result.seeds,
        "final_eval_return": result.final_returns().tolist(),
        "best_eval_return": np.asarray(result.best_return).tolist(),
        "wall_s": round(result.wall_s, 3),
    }
    atomic_write(out / "summary.json", json.dumps(summary, indent=2))


def read_summary(run: str | Path) -> dict:
    """The ``summary.json`` of a finished run."""
    path = Path(run) / "summary.json"
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise RunDirError(f"{path} is missing: the run did not finish; resume it with `macmarl train --resume {run}`") from None
    except ValueError:
        raise RunDirError(f"{path} is corrupt; resume the run to write it again") from None


def load(run: str | Path) -> tuple[dict, dict]:
    """The ``config.yaml`` document and the final parameters of a finished run."""
    return load_config(run), load_params(Path(run) / "params_final.msgpack")


def load_config(run: str | Path) -> dict:
    """The ``config.yaml`` document of a run (finished or still training)."""
    run = Path(run)
    if not (run / "config.yaml").is_file():
        raise RunDirError(f"{run} is not a run directory (no config.yaml); pass the --out folder of `macmarl train`")
    try:
        doc = yaml.safe_load((run / "config.yaml").read_text())
        if not (isinstance(doc, dict) and "config" in doc and "seeds" in doc):
            raise ValueError("not a run document")
    except (ValueError, yaml.YAMLError):
        raise RunDirError(f"{run / 'config.yaml'} is corrupt; re-run `macmarl train`") from None
    return doc


def load_params(path: Path) -> dict:
    if not path.is_file():
        raise RunDirError(f"{path} is missing: the run did not finish; train it again")
    try:
        return serialization.msgpack_restore(path.read_bytes())
    except Exception:
        raise RunDirError(f"{path} is corrupt (not a macmarl parameter file); train the run again") from None
