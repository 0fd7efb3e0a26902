"""macmarl: asynchronous macro-action multi-agent reinforcement learning in JAX."""

from macmarl.envs import make

__version__ = "0.1.0"
__all__ = ["make", "__version__"]
