"""The trivial algorithm of ``fake_algo.py``, whose process SIGKILLs itself once, mid-run, or
takes its time (``sleep_s`` per chunk, so that a test can signal it midway).

When a chunk's update reaches ``die_at_episode`` episodes and the file ``die_marker`` does not
exist yet, the process creates the file and kills itself with SIGKILL: a worker dying mid-job,
exactly once. With the file in place it trains exactly like an ordinary run of the same config.
"""

from __future__ import annotations

import os
import signal
import time
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import jax
import numpy as np

import fake_algo


@dataclass(frozen=True)
class DyingConfig(fake_algo.FakeConfig):
    algo: str = "dying"
    die_marker: str = ""
    die_at_episode: int = 30
    sleep_s: float = 0.0


def make_train(cfg: DyingConfig, env: Any) -> SimpleNamespace:
    inner = fake_algo.make_train(cfg, env)

    def maybe_die(episodes: np.ndarray) -> None:
        time.sleep(cfg.sleep_s)
        marker = Path(cfg.die_marker)
        if cfg.die_marker and np.max(episodes) >= cfg.die_at_episode and not marker.exists():
            marker.write_text(str(os.getpid()))
            os.kill(os.getpid(), signal.SIGKILL)

    def update(s: Any, k: int) -> tuple[Any, dict]:
        s, metrics = inner.update(s, k)
        jax.debug.callback(maybe_die, s.episodes)
        return s, metrics

    return SimpleNamespace(init=inner.init, update=update, evaluate=inner.evaluate,
                           iteration_episodes=inner.iteration_episodes)
