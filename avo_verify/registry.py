"""Controllers by name.

Built-in and third-party controllers are registered as entry points of the group
``avo_verify.controllers`` (see ``pyproject.toml``): each names a factory (a class or a
function that takes no required argument and returns a Controller). Entry points keep the
dependency direction of the layers (``avo_verify`` never imports ``comparators``; it is
found by name only when asked for), keep solver imports out of ``avo-verify --help``, and let
any installed package add a method without touching this one.

A name of the form ``package.module:attribute`` loads a user's controller instead; see
:func:`load_controller`.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from functools import lru_cache
from importlib.metadata import entry_points
from typing import Any

from .controller import Controller, PerEpisode

__all__ = ["GROUP", "UnknownController", "available", "import_attribute", "load_controller"]

GROUP = "avo_verify.controllers"


class UnknownController(LookupError):
    """No controller of that name (or the plugin could not be loaded)."""


@lru_cache(maxsize=1)
def _entry_points() -> dict[str, Any]:
    return {ep.name: ep for ep in entry_points(group=GROUP)}


def available() -> list[str]:
    """Registered controller names, sorted."""
    return sorted(_entry_points())


def import_attribute(
    spec: str, what: str, error: Callable[[str], Exception] = UnknownController
) -> Any:
    """The object ``package.module:attribute`` names (``attribute`` may be dotted).

    The one loader of user code named in a spec or on the command line (controllers,
    properties). Failures raise ``error(message)``, the message naming ``what`` and
    ``spec``: ``plugin 'm:x': cannot import 'm' (...)`` or ``... 'm' has no attribute 'x'``.
    """
    module, _, attr = spec.partition(":")
    try:
        obj: Any = importlib.import_module(module)
    except Exception as exc:
        raise error(f"{what} {spec!r}: cannot import {module!r} ({exc!r})") from None
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise error(f"{what} {spec!r}: {module!r} has no attribute {attr!r}")
        obj = getattr(obj, part)
    return obj


def _factory(name: str) -> Callable[[], Any]:
    if ":" in name:
        return import_attribute(name, "plugin")
    eps = _entry_points()
    if name not in eps:
        raise UnknownController(
            f"unknown method {name!r} (registered: {', '.join(available())}; "
            "or give package.module:attribute)"
        )
    try:
        return eps[name].load()
    except Exception as exc:
        raise UnknownController(
            f"method {name!r}: cannot load {eps[name].value} ({exc!r})"
        ) from None


def load_controller(name: str, /, **params: Any) -> Controller:
    """A fresh controller instance for a registered name or ``package.module:attribute``.

    A plugin attribute may be a batched Controller instance, a Controller class or factory
    (called with no arguments), a class with ``act(self, obs) -> float`` (one instance per
    episode, see :class:`avo_verify.controller.PerEpisode`) or a plain ``f(obs) -> float``.

    Parameters
    ----------
    name : str
        Registered name or ``package.module:attribute``.
    **params
        Keyword arguments of the class or factory (``load_controller("vo",
        time_horizon=10.0, name="vo-short")``); refused for an instance or a plain policy.

    Raises
    ------
    UnknownController
        No such controller, or parameters it does not take.
    """
    obj = _factory(name)

    def made(factory: Callable[..., Any]) -> Any:
        try:
            return factory(**params)
        except TypeError as exc:
            if not params:
                raise
            raise UnknownController(f"method {name!r}: bad parameters {params} ({exc})") from None

    takes_params = isinstance(obj, type) or (callable(obj) and ":" not in name)
    if params and not takes_params:
        raise UnknownController(f"method {name!r} takes no parameters (got {sorted(params)})")
    if _is_batched(obj):
        return obj
    if isinstance(obj, type):
        if _is_batched_class(obj):
            return made(obj)
        if callable(getattr(obj, "act", None)):
            return PerEpisode(factory=lambda: made(obj).act, name=name)
    elif callable(obj):
        if ":" not in name:
            inst = made(obj)
            if _is_batched(inst):
                return inst
            raise UnknownController(f"method {name!r}: factory returned {type(inst).__name__}")
        return PerEpisode(policy=obj, name=name)
    raise UnknownController(f"{name!r} is not a controller (got {type(obj).__name__})")


def _is_batched(obj: Any) -> bool:
    return not isinstance(obj, type) and all(
        callable(getattr(obj, m, None)) for m in ("reset", "act")
    )


def _is_batched_class(cls: type) -> bool:
    return all(callable(getattr(cls, m, None)) for m in ("reset", "act"))
