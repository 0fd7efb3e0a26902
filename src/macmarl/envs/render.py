"""Episodes as frames and GIFs. Domains draw single frames with ``env.render(state)``."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
from PIL import Image

from macmarl.envs.core import MacroEnv, Policy
from macmarl.envs.eager import EagerEnv
from macmarl.envs.rollout import play_episode


def episode_frames(env: MacroEnv, policy: Policy, seed: int = 0) -> tuple[list[np.ndarray], float]:
    """Run one episode with ``policy``; return its frames and discounted return."""
    frames: list[np.ndarray] = []
    ret = play_episode(EagerEnv(env, seed), policy, lambda e: frames.append(env.render(e.state)))
    return frames, ret


def save_gif(frames: list[np.ndarray], path: str | os.PathLike, fps: float = 4.0) -> Path:
    """Write frames to a GIF atomically (a temporary file renamed into place)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    images = [Image.fromarray(np.asarray(f, np.uint8)) for f in frames]
    fd, tmp = tempfile.mkstemp(suffix=".gif", dir=path.parent)
    os.close(fd)
    try:
        images[0].save(
            tmp, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0
        )
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise
    return path
