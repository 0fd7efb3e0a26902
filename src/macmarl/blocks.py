"""``macmarl train --procs P``: the seeds split into P contiguous blocks, trained side by side in
P processes, then merged into one run directory.

Each block is an ordinary run directory ``RUN/blocks/seeds-A-B`` trained by a child process
(``python -m macmarl.blocks BLOCK``) with :func:`macmarl.experiment.train` and
``resume="auto"``, so a killed parallel run resumes block by block. Once every block is complete,
``RUN`` gets what one process training all the seeds writes: ``metrics.csv`` (rows in the same
order), ``summary.json``, final and best parameters (seed axis concatenated), the learning curve
and ``status.json``. Per seed, the metrics and parameters equal a one-process run's wherever a
seed's computation does not depend on how many seeds are vmapped beside it (bit for bit on the
trivial algorithm; a real learner's single-seed block can differ in the last bits, see
docs/decisions.md). ``wall_s`` is the slowest block's training time.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Sequence

import jax
import numpy as np

from macmarl import experiment, runs, status
from macmarl.config import ConfigError
from macmarl.experiment import DEFAULT_CHECKPOINT_EVERY, RunResult, algo_entry
from macmarl.interrupts import StopRequest, TrainingStopped

BLOCKS = "blocks"


def seed_blocks(seeds: Sequence[int], procs: int) -> list[list[int]]:
    """``seeds`` cut into ``procs`` contiguous blocks whose sizes differ by at most one."""
    seeds = list(seeds)
    if procs < 1:
        raise ConfigError(f"--procs must be at least 1, got {procs}")
    if procs > len(seeds):
        raise ConfigError(f"--procs {procs} is more than the {len(seeds)} seed(s); give at most one process per seed")
    size, extra = divmod(len(seeds), procs)
    out, start = [], 0
    for i in range(procs):
        end = start + size + (1 if i < extra else 0)
        out.append(seeds[start:end])
        start = end
    return out


def block_dir(run: Path, block: Sequence[int]) -> Path:
    return run / BLOCKS / f"seeds-{block[0]}-{block[-1]}"


def recorded_procs(run: str | Path) -> int | None:
    """The number of processes a run was started with (``None``: a one-process run)."""
    blocks = runs.load_config(run).get("blocks")
    return len(blocks) if blocks else None


def train_in_processes(cfg: Any, seeds: Sequence[int], out: str | Path, procs: int, *, resume: experiment.Resume = False,
                       checkpoint_every: float = DEFAULT_CHECKPOINT_EVERY, progress: bool = True) -> RunResult:
    """Train ``cfg`` over ``seeds`` in ``procs`` processes (one block of seeds each) and merge the
    blocks into the run directory ``out``. ``resume`` as in :func:`macmarl.experiment.train`."""
    seeds = list(seeds)
    blocks = seed_blocks(seeds, procs)
    out = experiment._open_run_dir(Path(out), cfg, seeds, resume, extra={"blocks": blocks})
    recorded = runs.load_config(out).get("blocks")
    if recorded != blocks:
        raise runs.RunDirError(f"{out} was trained in {len(recorded or [[]])} process(es), not {procs}; "
                               f"resume it with `macmarl train --resume {out}`")
    if status.read(out).state == status.COMPLETE:
        return experiment._load_result(out, cfg, seeds)
    entry = algo_entry(cfg.algo)
    for block in blocks:  # each block's config.yaml, so children only ever resume
        if not (block_dir(out, block) / "config.yaml").is_file():
            runs.create(block_dir(out, block), cfg, block)
    with StopRequest(notify=lambda line: None) as stop, \
            status.Recorder(out, {"seeds": seeds, "blocks": blocks, "episodes_total": cfg.total_episodes}) as rec:
        children = [_spawn(block_dir(out, b), entry, checkpoint_every, progress) for b in blocks]
        forwarded = False
        try:
            while any(c.poll() is None for c in children):
                if stop.signal and not forwarded:  # children have their own session: pass the signal on
                    for c in children:
                        if c.poll() is None:
                            c.send_signal(getattr(signal, stop.signal))
                    forwarded = True
                time.sleep(0.2)
        except BaseException as err:
            for c in children:
                if c.poll() is None:
                    c.kill()
            rec.write(state="failed", error=f"{type(err).__name__}: {err}"[:500])
            raise
        codes = [c.returncode for c in children]
        if stop.signal or any(code in (130, 143) for code in codes):
            name = stop.signal or ("SIGTERM" if 143 in codes else "SIGINT")
            rec.write(state="stopped", stopped_by=name)
            raise TrainingStopped(f"stopped by {name}; every block wrote a checkpoint. Resume with: "
                                  f"macmarl train --resume {out}", name)
        if any(codes):
            bad = [str(block_dir(out, b)) for b, code in zip(blocks, codes) if code]
            rec.write(state="failed", error=f"block process(es) failed: {', '.join(bad)}")
            raise runs.RunDirError(f"training failed in {', '.join(bad)} (see the messages above); "
                                   f"resume with `macmarl train --resume {out}`")
        result = merge(out, cfg, blocks)
        rec.write(state="complete", elapsed_s=round(result.wall_s, 3))
    return result


def _spawn(block: Path, entry: experiment.AlgoEntry, checkpoint_every: float, progress: bool) -> subprocess.Popen:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p)  # the child imports what this process does
    argv = [sys.executable, "-m", "macmarl.blocks", str(block), "--entry", entry.module, entry.config,
            "--checkpoint-every", repr(checkpoint_every)] + ([] if progress else ["--quiet"])
    return subprocess.Popen(argv, env=env, start_new_session=True)  # a Ctrl-C reaches them once, from here


def merge(out: Path, cfg: Any, blocks: list[list[int]]) -> RunResult:
    """Write the one-process run directory ``out`` from its complete blocks."""
    from macmarl import plots

    results = [experiment._load_result(block_dir(out, b), cfg, b) for b in blocks]
    per_block = [r.rows for r in results]
    chunks = [len(rows) // len(b) for rows, b in zip(per_block, blocks)]
    if len(set(chunks)) != 1:
        raise runs.RunDirError(f"the blocks of {out} have different numbers of evaluations {chunks}; train them again")
    rows = []
    for k in range(chunks[0]):  # one process writes chunk by chunk, seeds in order within a chunk
        for block_rows, b in zip(per_block, blocks):
            rows.extend(block_rows[k * len(b):(k + 1) * len(b)])
    concat = lambda *xs: np.concatenate([np.asarray(x) for x in xs])  # noqa: E731
    result = RunResult(config=cfg, seeds=[s for b in blocks for s in b], rows=rows,
                       final_params=jax.tree.map(concat, *[r.final_params for r in results]),
                       best_params=jax.tree.map(concat, *[r.best_params for r in results]),
                       best_return=np.concatenate([r.best_return for r in results]),
                       wall_s=max(r.wall_s for r in results), out=out)
    runs.write_metrics(out, rows)
    runs.finish(out, result)
    env = experiment.make_env(cfg)
    plots.learning_curve(rows, out / "learning_curve.png", title=f"{cfg.algo} on {env.name}",
                         optimal=env.optimal_return)
    return result


def _main(argv: Sequence[str] | None = None) -> int:
    """A block's process: train (or resume) the run directory it is given."""
    p = argparse.ArgumentParser(prog="python -m macmarl.blocks")
    p.add_argument("run")
    p.add_argument("--entry", nargs=2, metavar=("MODULE", "CONFIG_CLASS"), required=True)
    p.add_argument("--checkpoint-every", type=float, default=DEFAULT_CHECKPOINT_EVERY)
    p.add_argument("--quiet", action="store_true")
    args = p.parse_args(argv)
    doc = runs.load_config(args.run)
    experiment.ALGOS.setdefault(doc["config"]["algo"], experiment.AlgoEntry(*args.entry))
    cfg, seeds = experiment.config_of_run(args.run)
    prefix = f"[seeds {seeds[0]}-{seeds[-1]}] "
    try:
        experiment.train(cfg, seeds, out=args.run, resume="auto", progress=not args.quiet,
                         log=lambda line: print(prefix + line, file=sys.stderr, flush=True),
                         checkpoint_every=args.checkpoint_every)
    except TrainingStopped as stop:
        from macmarl.interrupts import EXIT_CODES

        return EXIT_CODES.get(stop.signal_name, 130)
    return 0


if __name__ == "__main__":
    sys.exit(_main())
