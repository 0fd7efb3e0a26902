"""Export any macmarl environment as a PettingZoo ``ParallelEnv`` (optional dependency)."""

from __future__ import annotations

from typing import Any

import numpy as np

from macmarl.envs.core import MacroEnv
from macmarl.envs.eager import EagerEnv


def to_pettingzoo(env: MacroEnv, seed: int = 0) -> Any:
    """Wrap ``env`` as a PettingZoo ``ParallelEnv``.

    Agents are named ``agent_0`` … ``agent_{N-1}`` with their own (unpadded) observation and
    action spaces. ``infos[agent]`` carries ``mac_done`` (the agent chooses again next step),
    ``cur_mac`` (the macro-action it executed) and ``action_mask``. Actions of agents whose
    macro-action is still running are ignored, as in the functional API.
    """
    try:
        from gymnasium import spaces
        from pettingzoo import ParallelEnv
    except ImportError as err:  # pragma: no cover - exercised only without the extra
        raise ImportError(
            "to_pettingzoo needs PettingZoo: pip install 'macmarl[pettingzoo]'"
        ) from err

    class MacroParallelEnv(ParallelEnv):
        metadata = {"name": env.name, "render_modes": ["rgb_array"], "is_parallelizable": True}

        def __init__(self) -> None:
            self.env = env
            self.render_mode = "rgb_array"
            self.possible_agents = [f"agent_{i}" for i in range(env.num_agents)]
            self.agents: list[str] = []
            self._eager = EagerEnv(env, seed)
            self._obs_spaces = {
                a: spaces.Box(-np.inf, np.inf, (env.obs_sizes[i],), np.float32)
                for i, a in enumerate(self.possible_agents)
            }
            self._act_spaces = {
                a: spaces.Discrete(env.num_actions[i]) for i, a in enumerate(self.possible_agents)
            }

        def observation_space(self, agent: str) -> Any:
            return self._obs_spaces[agent]

        def action_space(self, agent: str) -> Any:
            return self._act_spaces[agent]

        def _split(self, ts: Any) -> tuple[dict, dict]:
            obs, infos = {}, {}
            for i, a in enumerate(self.possible_agents):
                obs[a] = np.asarray(ts.obs[i, : env.obs_sizes[i]], np.float32)
                infos[a] = {
                    "mac_done": bool(ts.mac_done[i]),
                    "cur_mac": int(ts.cur_mac[i]),
                    "action_mask": np.asarray(ts.avail[i, : env.num_actions[i]], np.int8),
                }
            return obs, infos

        def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
            if seed is not None:
                self._eager = EagerEnv(env, seed)
            ts = self._eager.reset()
            self.agents = list(self.possible_agents)
            return self._split(ts)

        def step(self, actions: dict) -> tuple[dict, dict, dict, dict, dict]:
            ts_prev = self._eager.timestep
            acts = np.full(env.num_agents, -1, np.int32)
            for i, a in enumerate(self.possible_agents):
                if a in actions:
                    acts[i] = int(actions[a])
                elif ts_prev is not None and ts_prev.mac_done[i]:
                    raise ValueError(f"{a} is free to choose and needs an action")
            ts = self._eager.step(acts)
            obs, infos = self._split(ts)
            reward = float(ts.reward)
            terminal, truncated = bool(ts.terminal), bool(ts.done and not ts.terminal)
            rewards = {a: reward for a in self.agents}
            terms = {a: terminal for a in self.agents}
            truncs = {a: truncated for a in self.agents}
            if ts.done:
                self.agents = []
            return obs, rewards, terms, truncs, infos

        def render(self) -> np.ndarray:
            return env.render(self._eager.state)

        def close(self) -> None:
            pass

    return MacroParallelEnv()
