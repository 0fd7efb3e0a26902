"""Environments: the macro-action contract, the paper's domains and a registry."""

from macmarl.envs.core import EnvState, MacroEnv, StepResult, TimeStep, random_actions
from macmarl.envs.registry import UnknownEnvError, make, names, register

# Each domain registers its scenarios on import (one line per domain module).
from macmarl.envs import overcooked  # noqa: E402,F401
from macmarl.envs import box_pushing  # noqa: E402,F401
from macmarl.envs import warehouse  # noqa: E402,F401


__all__ = [
    "EnvState",
    "MacroEnv",
    "StepResult",
    "TimeStep",
    "UnknownEnvError",
    "make",
    "names",
    "random_actions",
    "register",
]
