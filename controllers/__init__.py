"""Controllers and derivative estimators: the engine-free side of the closed loop.

>>> import controllers
>>> controllers.controller_names()
['computed_torque', 'constrained_model_free', 'model_free', 'pd']
>>> c = controllers.make_controller("model_free", gamma=10.0, kp=25.0, kd=10.0)
>>> c.describe()["estimator"]
{'name': 'finite_difference'}

A controller sees only :class:`Measurement` objects (and, if model-based, ``plant.reference()``); it never
sees an engine. Importing this package imports numpy only: scipy and Pinocchio load when a controller or
estimator that needs them is reset.

New controllers join the registry with ``register_controller(name, cls_or_"module:Class")``; the
entry-point form is imported only when first asked for. ``controllers.testing`` holds conformance checks
that every controller and estimator should pass.
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Iterator, Mapping
from typing import Any

from controllers._common import ControllerError
from controllers.base import Controller, Estimator, Measurement
from controllers.computed_torque import ComputedTorque
from controllers.estimators import ESTIMATORS, EstimatorError, estimator_names, make_estimator
from controllers.model_free import GammaWarning, ModelFree, gamma_bound, gamma_bound_over
from controllers.pd import PD

__all__ = [
    "CONTROLLERS",
    "ESTIMATORS",
    "ComputedTorque",
    "Controller",
    "ControllerError",
    "Estimator",
    "EstimatorError",
    "GammaWarning",
    "Measurement",
    "ModelFree",
    "PD",
    "UnknownControllerError",
    "controller_names",
    "estimator_names",
    "gamma_bound",
    "gamma_bound_over",
    "make_controller",
    "make_estimator",
    "register_controller",
    "unregister_controller",
]


class UnknownControllerError(ControllerError, KeyError):
    """An unknown controller name; the message lists the known ones."""

    def __str__(self) -> str:  # KeyError would repr() the message
        return str(self.args[0]) if self.args else ""


# name -> class or "module:Class" entry point (resolved and cached on first use)
_registry: dict[str, type | str] = {}


def _resolve(name: str) -> type:
    entry = _registry[name]
    if isinstance(entry, str):
        module, _, attr = entry.partition(":")
        try:
            cls = getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as exc:
            raise ControllerError(f"controller {name!r}: cannot load entry point {entry!r}: {exc}") from exc
        _registry[name] = cls
        return cls
    return entry


class _ControllerRegistry(Mapping):
    """Read-only view: name -> controller class (entry points are imported on access)."""

    def __getitem__(self, name: str) -> type:
        _load_entry_points()
        if name not in _registry:
            raise UnknownControllerError(f"unknown controller {name!r}; known controllers: {', '.join(controller_names())}")
        return _resolve(name)

    def __iter__(self) -> Iterator[str]:
        return iter(sorted(_registry))

    def __len__(self) -> int:
        return len(_registry)

    def __contains__(self, name: object) -> bool:
        return name in _registry

    def __repr__(self) -> str:
        return f"CONTROLLERS({', '.join(sorted(_registry))})"


#: name -> controller class, read-only (use :func:`register_controller` to add).
CONTROLLERS: Mapping[str, type] = _ControllerRegistry()


def register_controller(name: str, cls: type | str, overwrite: bool = False) -> None:
    """Add a controller class (or a lazy ``"module:Class"`` entry point) under ``name``.

    Raises ControllerError if the name is taken and ``overwrite`` is False.
    """
    if not isinstance(name, str) or not name:
        raise ControllerError(f"controller name must be a non-empty string, got {name!r}")
    if isinstance(cls, str):
        if ":" not in cls:
            raise ControllerError(f"controller {name!r}: entry point {cls!r} must look like 'module:Class'")
    elif not isinstance(cls, type):
        raise ControllerError(f"controller {name!r}: expected a class or a 'module:Class' string, got {cls!r}")
    if name in _registry and not overwrite:
        raise ControllerError(f"controller {name!r} is already registered; pass overwrite=True to replace it")
    _registry[name] = cls


def unregister_controller(name: str) -> None:
    if name not in _registry:
        raise UnknownControllerError(f"unknown controller {name!r}; known controllers: {', '.join(controller_names())}")
    del _registry[name]


_entry_points_loaded = False


def _load_entry_points() -> None:
    """Add controllers that installed packages declare in the ``simxval.controllers`` entry-point group
    (``name = "module:Class"``), lazily: nothing is imported until the controller is asked for."""
    global _entry_points_loaded
    if _entry_points_loaded:
        return
    _entry_points_loaded = True
    from importlib.metadata import entry_points

    for ep in entry_points(group="simxval.controllers"):
        _registry.setdefault(ep.name, ep.value)


def controller_names() -> list[str]:
    _load_entry_points()
    return sorted(_registry)


def make_controller(spec: str | Mapping[str, Any], **params: Any) -> Controller:
    """Build a controller from a name and keyword parameters, or from a dict such as a ``describe()``.

    >>> make_controller("pd", kp=10.0, kd=1.0).name
    'pd'

    Raises:
        UnknownControllerError: unknown name (the message lists the known ones).
        ControllerError: parameters the controller does not take (the message lists the valid ones).
    """
    if isinstance(spec, Mapping):
        spec = dict(spec)
        if "name" not in spec:
            raise ControllerError(f"controller spec {spec!r} has no 'name'; known controllers: {', '.join(controller_names())}")
        name = spec.pop("name")
        params = {**spec, **params}
    else:
        name = spec
    cls = CONTROLLERS[name]
    sig = inspect.signature(cls.__init__)
    valid = [p for p in sig.parameters if p != "self"]
    takes_kwargs = any(p.kind is p.VAR_KEYWORD for p in sig.parameters.values())
    unknown = sorted(set(params) - set(valid))
    if unknown and not takes_kwargs:
        raise ControllerError(f"controller {name!r} has no parameter(s) {', '.join(unknown)}; valid params: {', '.join(valid)}")
    missing = [
        p.name for p in sig.parameters.values()
        if p.name != "self" and p.default is p.empty and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY) and p.name not in params
    ]
    if missing:
        raise ControllerError(f"controller {name!r} needs parameter(s) {', '.join(missing)}; valid params: {', '.join(valid)}")
    return cls(**params)


register_controller("computed_torque", ComputedTorque)
register_controller("model_free", ModelFree)
register_controller("pd", PD)

from controllers.constrained_model_free import ConstrainedModelFree  # noqa: E402  (section V, eq. 58 / 66)

__all__.append("ConstrainedModelFree")
register_controller("constrained_model_free", ConstrainedModelFree)
