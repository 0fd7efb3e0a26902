"""Names of the registered environments: ``make("box-pushing-6x6", primitive=True)``."""

from __future__ import annotations

import difflib
import inspect
from typing import Any, Callable

from macmarl.envs.core import MacroEnv
from macmarl.errors import MacmarlError

Factory = Callable[..., MacroEnv]
_REGISTRY: dict[str, tuple[Factory, dict[str, Any]]] = {}
_BUILT: dict[tuple, MacroEnv] = {}  # envs are immutable: equal arguments share one instance


class UnknownEnvError(MacmarlError, KeyError):
    """Raised by :func:`make` for a name nobody registered."""


class EnvOptionError(MacmarlError, ValueError):
    """An option the environment's constructor rejects."""


def register(name: str, factory: Factory, **defaults: Any) -> None:
    """Register ``factory(**defaults, **kwargs)`` under ``name`` (names are unique)."""
    if name in _REGISTRY:
        raise ValueError(f"environment {name!r} is already registered")
    _REGISTRY[name] = (factory, defaults)


def names() -> list[str]:
    """All registered environment names, sorted."""
    return sorted(_REGISTRY)


def make(name: str, **kwargs: Any) -> MacroEnv:
    """Build a registered environment; keyword arguments override its defaults
    (``primitive=True`` gives the primitive-action variant of every domain; ``primitive=False``
    is accepted by every env, also one whose factory has no such option).

    Environments hold no mutable state, so calls with equal arguments return the same instance,
    and with it the compiled functions it keeps for eager calls (see ``MacroEnv.step``)."""
    if name not in _REGISTRY:
        close = difflib.get_close_matches(name, names(), n=3, cutoff=0.5)
        hint = f" Did you mean {', '.join(repr(c) for c in close)}?" if close else ""
        raise UnknownEnvError(
            f"unknown environment {name!r}.{hint} Run `macmarl envs` to list all names."
        )
    factory, defaults = _REGISTRY[name]
    options = {**defaults, **kwargs}
    sig = _signature(factory)
    if options.get("primitive") is False and not _takes(sig, "primitive"):
        del options["primitive"]  # a macro-only env (a user's, say): False asks for what it is
    try:
        key: tuple | None = (name, tuple(sorted(_arguments(sig, options).items())))
        hash(key)
    except TypeError:  # an unhashable option (e.g. a list): build a fresh instance
        key = None
    if key is not None and key in _BUILT:
        return _BUILT[key]
    try:
        env = factory(**options)
    except (TypeError, ValueError) as err:
        raise EnvOptionError(f"bad option for environment {name!r}: {err}") from None
    if key is not None:
        _BUILT[key] = env
    return env


def _signature(factory: Factory) -> inspect.Signature | None:
    """``factory``'s signature, or ``None`` where it has none to read (the call then decides)."""
    try:
        return inspect.signature(factory)
    except (TypeError, ValueError):
        return None


def _takes(sig: inspect.Signature | None, option: str) -> bool:
    """Whether a factory of signature ``sig`` accepts the keyword ``option``."""
    return sig is None or any(p.name == option or p.kind is p.VAR_KEYWORD for p in sig.parameters.values())


def _arguments(sig: inspect.Signature | None, options: dict[str, Any]) -> dict[str, Any]:
    """Every argument of a call ``factory(**options)`` (``sig`` the factory's signature), its
    defaults filled in, so that options equal to a default (``primitive=False``) name the same env
    as leaving them out."""
    if sig is None:
        return options
    try:
        bound = sig.bind(**options)
    except TypeError:  # options the factory rejects: the call itself reports them
        return options
    bound.apply_defaults()
    return dict(bound.arguments)
