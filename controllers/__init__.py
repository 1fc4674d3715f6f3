"""Controllers and derivative estimators: the engine-free side of the closed loop.

>>> import controllers
>>> controllers.controller_names()
['computed_torque', 'constrained_model_free', 'contact_press', 'model_free', 'pd', 'zero_torque']
>>> c = controllers.make_controller("model_free", gamma=10.0, kp=25.0, kd=10.0)
>>> c.describe()["estimator"]
{'name': 'finite_difference'}

The model-free gain's usable range is a window: :func:`gamma_window` (low, high) and :func:`gamma_best` predict it
from the discrete closed loop linearised about a target (:mod:`controllers.stability`); :func:`gamma_bound` is the
upper side of the simpler delay-only model.

A controller sees only :class:`Measurement` objects (and, if model-based, ``plant.reference()``); it never
sees an engine. Importing this package imports numpy only: scipy and Pinocchio load when a controller or
estimator that needs them is reset.

New controllers join the registry with ``register_controller(name, cls_or_"module:Class")``; the
entry-point form is imported only when first asked for. ``controllers.testing`` holds conformance checks
that every controller and estimator should pass.
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping
from typing import Any

from controllers._common import ControllerError
from controllers.base import Controller, Estimator, Measurement
from controllers.computed_torque import ComputedTorque
from controllers.estimators import (
    ESTIMATORS,
    EstimatorError,
    UnknownEstimatorError,
    estimator_names,
    make_estimator,
    register_estimator,
    unregister_estimator,
)
from controllers.model_free import GammaWarning, ModelFree, gamma_bound, gamma_bound_over
from controllers.pd import PD
from controllers.stability import LinearLoop, closed_loop, gamma_best, gamma_window, spectral_radius
from simxval.registry import Registry, UnknownNameError, accept_class

__all__ = [
    "CONTROLLERS",
    "ESTIMATORS",
    "ComputedTorque",
    "Controller",
    "ControllerError",
    "Estimator",
    "EstimatorError",
    "GammaWarning",
    "LinearLoop",
    "Measurement",
    "ModelFree",
    "PD",
    "UnknownControllerError",
    "UnknownEstimatorError",
    "closed_loop",
    "controller_names",
    "estimator_names",
    "gamma_bound",
    "gamma_best",
    "gamma_bound_over",
    "gamma_window",
    "make_controller",
    "make_estimator",
    "register_controller",
    "register_estimator",
    "spectral_radius",
    "unregister_controller",
    "unregister_estimator",
]


class UnknownControllerError(ControllerError, UnknownNameError):
    """An unknown controller name; the message suggests the closest and lists the known ones."""


#: name -> controller class or lazy "module:Class" (entry-point group ``simxval.controllers``).
_REGISTRY: Registry[type] = Registry(
    "controller",
    error=ControllerError,
    unknown_error=UnknownControllerError,
    group="simxval.controllers",
    accept=accept_class(ControllerError, "controller"),
)

#: name -> controller class, read-only (use :func:`register_controller` to add).
CONTROLLERS: Mapping[str, type] = _REGISTRY.resolved()


def register_controller(name: str, cls: type | str, *, overwrite: bool = False) -> None:
    """Add a controller class (or a lazy ``"module:Class"`` entry point) under ``name``.

    Raises ControllerError if the name is taken and ``overwrite`` is False, or ``cls`` is not a class.
    """
    _REGISTRY.register(name, cls, overwrite=overwrite)


def unregister_controller(name: str) -> None:
    """Remove a registered controller; unknown and built-in names raise."""
    _REGISTRY.unregister(name)


def controller_names() -> list[str]:
    return _REGISTRY.names()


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
            raise ControllerError(
                f"controller spec {spec!r} has no 'name'; known controllers: {', '.join(controller_names())}"
            )
        name = spec.pop("name")
        params = {**spec, **params}
    else:
        name = spec
    cls = _REGISTRY.get(name)
    sig = inspect.signature(cls.__init__)
    valid = [p for p in sig.parameters if p != "self"]
    takes_kwargs = any(p.kind is p.VAR_KEYWORD for p in sig.parameters.values())
    unknown = sorted(set(params) - set(valid))
    if unknown and not takes_kwargs:
        raise ControllerError(
            f"controller {name!r} has no parameter(s) {', '.join(unknown)}; valid params: {', '.join(valid)}"
        )
    missing = [
        p.name
        for p in sig.parameters.values()
        if p.name != "self"
        and p.default is p.empty
        and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)
        and p.name not in params
    ]
    if missing:
        raise ControllerError(
            f"controller {name!r} needs parameter(s) {', '.join(missing)}; valid params: {', '.join(valid)}"
        )
    return cls(**params)


from controllers.constrained_model_free import ConstrainedModelFree  # noqa: E402  (section V, eq. 58 / 66)
from controllers.contact_press import ContactPress  # noqa: E402  (issue 21: press and stick/slip ramp)
from controllers.zero_torque import ZeroTorque  # noqa: E402

__all__ += ["ConstrainedModelFree", "ContactPress", "ZeroTorque"]
for _cls in (ComputedTorque, ModelFree, PD, ConstrainedModelFree, ContactPress, ZeroTorque):
    _REGISTRY.register(_cls.name, _cls, builtin=True)
