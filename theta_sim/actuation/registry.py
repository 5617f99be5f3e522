"""Backends by name; ``create_hand('sim', ...)`` builds one from its own config dataclass.

The built-in backends are named here by module and class and imported on first use, so that a backend's heavy
dependency (mujoco, pyserial) loads only when it is used, and so that no backend module imports this one (the
registry depends on the backends, never the other way round). ``register_backend`` adds a backend of your own.
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Callable

from theta_sim.actuation.calibration import load_calibration
from theta_sim.actuation.hand import Hand
from theta_sim.errors import BackendError

_BUILTIN: dict[str, str] = {
    "sim": "theta_sim.actuation.sim:SimHand",
    "serial": "theta_sim.actuation.serial_hand:SerialHand",
}
_REGISTERED: dict[str, type[Hand]] = {}


def _checked(name: str, cls: type) -> type[Hand]:
    if not (isinstance(cls, type) and issubclass(cls, Hand)):
        raise BackendError(f"backend {name!r}: {cls!r} is not a Hand")
    if not dataclasses.is_dataclass(getattr(cls, "Config", None)):
        raise BackendError(f"backend {cls.__name__} needs a Config dataclass")
    if cls.backend != name:
        raise BackendError(f"backend {name!r}: {cls.__name__}.backend is {cls.backend!r}")
    return cls


def register_backend(name: str) -> Callable[[type[Hand]], type[Hand]]:
    """Class decorator for a backend of your own: ``@register_backend('mine')``. The class must define a ``Config``
    dataclass; its ``backend`` attribute becomes ``name``."""

    def register(cls: type[Hand]) -> type[Hand]:
        taken = _REGISTERED.get(name)
        if name in _BUILTIN or (taken is not None and taken is not cls):
            raise BackendError(f"backend {name!r} is already registered")
        cls.backend = name
        _REGISTERED[name] = _checked(name, cls)
        return cls

    return register


def backend_names() -> tuple[str, ...]:
    return tuple(sorted({*_BUILTIN, *_REGISTERED}))


def backend_class(name: str) -> type[Hand]:
    if name in _REGISTERED:
        return _REGISTERED[name]
    if name not in _BUILTIN:
        raise BackendError(f"unknown backend {name!r}; available: {', '.join(backend_names())}")
    module, _, attribute = _BUILTIN[name].partition(":")
    return _checked(name, getattr(importlib.import_module(module), attribute))


def create_hand(name: str, *, device_id: str | None = None, calibration_file=None, **options) -> Hand:
    """Build backend ``name`` with its Config(**options) and the calibration of ``device_id`` (default: the name)."""
    cls = backend_class(name)
    fields = {f.name for f in dataclasses.fields(cls.Config)}
    unknown = sorted(set(options) - fields)
    if unknown:
        raise BackendError(f"backend {name!r} has no option(s) {unknown}; its options: {', '.join(sorted(fields))}")
    calibration = load_calibration(device_id or cls.default_device_id, calibration_file)
    return cls(cls.Config(**options), calibration)
