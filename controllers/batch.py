"""Batched controllers and estimators: B cases evaluated together at every tick (``harness.simulate_batch``).

:func:`batch_controllers` and :func:`batch_estimators` turn B instances, each already reset for its own case, into
one object with the :class:`controllers.base.BatchController` (or ``BatchEstimator``) interface. They group the
instances by what can be vectorised together - the class, and the instance's ``batch_key()`` when it has one
(for example a savgol window, or a matrix gain against a per-joint one) - and build each group with its class's
``batch(instances)`` classmethod. A group whose class has no ``batch`` of its own (:func:`vectorises`) runs case
by case, calling each instance's
own ``compute`` (or ``update``) with its row of the measurement, so its results are those of the scalar loop
(Gymnasium's ``SyncVectorEnv`` contract). ``paths`` says, per case, which of the two ran.

>>> batch = batch_controllers([ModelFree(gamma=g, kp=25.0, kd=10.0) for g in gammas])  # doctest: +SKIP
>>> batch.paths                                                                       # doctest: +SKIP
['vectorised', 'vectorised', ...]
"""

from __future__ import annotations

from typing import Any, Callable, Sequence

import numpy as np

from controllers._common import ControllerError
from controllers.base import BatchMeasurement

#: the path of a case whose controller (or estimator) class has a ``batch`` classmethod
VECTORISED = "vectorised"
#: the path of a case evaluated by its own instance, one case after another
PER_CASE = "per-case"


def _owner(cls: type, name: str) -> type | None:
    """The class in ``cls``'s MRO that defines ``name``."""
    return next((klass for klass in cls.__mro__ if name in vars(klass)), None)


def vectorises(cls: type) -> bool:
    """Whether ``cls`` has a vectorised form that computes what its own ``compute`` (estimators: ``update``)
    does: a ``batch`` classmethod defined by the class that defines that method, or by a subclass of it. A
    subclass that overrides ``compute`` but inherits ``batch`` (a PD that raises on cue, say) runs case by case,
    since the inherited form would skip its override."""
    batch = _owner(cls, "batch")
    if batch is None or not callable(getattr(cls, "batch", None)):
        return False
    method = _owner(cls, "compute") or _owner(cls, "update")
    return method is None or issubclass(batch, method)


def batch_key(instance: Any) -> tuple:
    """What must be equal for two reset instances to share one vectorised group: their class and, if the class
    vectorises (:func:`vectorises`), the instance's ``batch_key()`` (None when it does not define one)."""
    cls = type(instance)
    if not vectorises(cls):
        return (cls, PER_CASE)
    key = getattr(instance, "batch_key", None)
    return (cls, key() if callable(key) else None)


def _groups(instances: Sequence[Any]) -> list[tuple[np.ndarray, list[Any]]]:
    """(row indices, instances) per batch key, in order of first appearance."""
    by_key: dict[tuple, list[int]] = {}
    for i, instance in enumerate(instances):
        by_key.setdefault(batch_key(instance), []).append(i)
    return [(np.array(rows), [instances[i] for i in rows]) for rows in by_key.values()]


def _check_distinct(instances: Sequence[Any], what: str) -> None:
    if len({id(x) for x in instances}) != len(instances):
        raise ControllerError(f"the same {what} instance appears twice in one batch; each case needs its own")
    if not instances:
        raise ControllerError(f"a batch needs at least one {what}")


class PerCaseControllers:
    """The fallback: each instance's own ``compute`` on its row, one case after another (same results as the
    scalar loop)."""

    path = PER_CASE

    def __init__(self, instances: Sequence[Any]) -> None:
        self._items = list(instances)

    @property
    def size(self) -> int:
        return len(self._items)

    def compute(self, measurement: BatchMeasurement) -> np.ndarray:
        n = measurement.q.shape[1]
        out = np.empty((len(self._items), n))
        for i, controller in enumerate(self._items):
            tau = np.asarray(controller.compute(measurement.row(i)), dtype=float)
            if tau.shape != (n,):
                raise ControllerError(f"controller {controller.name!r} returned shape {tau.shape}; expected ({n},)")
            out[i] = tau
        return out

    def keep(self, rows: np.ndarray) -> None:
        self._items = [self._items[i] for i in rows]


class PerCaseEstimators:
    """The estimator fallback: each instance's own ``update`` on its row."""

    path = PER_CASE

    def __init__(self, instances: Sequence[Any]) -> None:
        self._items = list(instances)

    @property
    def size(self) -> int:
        return len(self._items)

    def update(self, measurement: BatchMeasurement) -> tuple[np.ndarray, np.ndarray]:
        pairs = [estimator.update(measurement.row(i)) for i, estimator in enumerate(self._items)]
        return (
            np.array([np.asarray(p[0], dtype=float) for p in pairs]),
            np.array([np.asarray(p[1], dtype=float) for p in pairs]),
        )

    def keep(self, rows: np.ndarray) -> None:
        self._items = [self._items[i] for i in rows]


class _Grouped:
    """Several groups in one batch: each group sees its own rows of the measurement; results are scattered back.

    ``_groups`` holds (current row indices in this batch, group object) with increasing indices."""

    def __init__(self, groups: list[tuple[np.ndarray, Any]], size: int) -> None:
        self._groups = [(_selector(indices), group) for indices, group in groups]
        self._size = size

    @property
    def size(self) -> int:
        return self._size

    def keep(self, rows: np.ndarray) -> None:
        rows = np.asarray(rows)
        groups = []
        for selector, group in self._groups:
            indices = np.arange(self._size)[selector]
            kept = np.isin(indices, rows)
            if not kept.any():
                continue
            if not kept.all():
                group.keep(np.flatnonzero(kept))
            groups.append((_selector(np.searchsorted(rows, indices[kept])), group))
        self._groups = groups
        self._size = len(rows)


def _selector(indices: np.ndarray) -> slice | np.ndarray:
    """``indices`` (increasing) as a slice when they are consecutive: a group's rows are then views of the
    batch's arrays instead of copies made every tick."""
    indices = np.asarray(indices, dtype=int)
    if len(indices) and indices[-1] - indices[0] + 1 == len(indices):
        return slice(int(indices[0]), int(indices[-1]) + 1)
    return indices


class GroupedControllers(_Grouped):
    """Controllers of several batch keys in one batch (e.g. computed torque and model-free cases of one plant)."""

    def compute(self, measurement: BatchMeasurement) -> np.ndarray:
        out = np.empty(measurement.q.shape)
        for indices, group in self._groups:
            out[indices] = group.compute(measurement.take(indices))
        return out


class GroupedEstimators(_Grouped):
    """Estimators of several batch keys in one batch."""

    def update(self, measurement: BatchMeasurement) -> tuple[np.ndarray, np.ndarray]:
        qd, qdd = np.empty(measurement.q.shape), np.empty(measurement.q.shape)
        for indices, group in self._groups:
            qd[indices], qdd[indices] = group.update(measurement.take(indices))
        return qd, qdd


class _Tracked:
    """A batch object plus, per case, the path that computes it (kept in step with ``keep``)."""

    def __init__(self, inner: Any, paths: list[str], sub_paths: list[str | None]) -> None:
        self.inner = inner
        self.paths = paths
        #: per case, the path of the estimator inside the controller (None: no estimator, or an estimator batch)
        self.estimator_paths = sub_paths

    @property
    def size(self) -> int:
        return self.inner.size

    def keep(self, rows) -> None:
        rows = np.asarray(rows, dtype=int)
        if len(rows) == len(self.paths):
            return
        self.inner.keep(rows)
        self.paths = [self.paths[i] for i in rows]
        self.estimator_paths = [self.estimator_paths[i] for i in rows]


class ControllerBatch(_Tracked):
    """B controllers as one :class:`controllers.base.BatchController`; ``paths[i]`` is ``"vectorised"`` or
    ``"per-case"`` for case i, ``estimator_paths[i]`` the same for its estimator (None without one)."""

    def compute(self, measurement: BatchMeasurement) -> np.ndarray:
        return self.inner.compute(measurement)


class EstimatorBatch(_Tracked):
    """B estimators as one :class:`controllers.base.BatchEstimator`; ``paths`` as in :class:`ControllerBatch`."""

    def update(self, measurement: BatchMeasurement) -> tuple[np.ndarray, np.ndarray]:
        return self.inner.update(measurement)


def _build(instances: Sequence[Any], fallback: Callable[[list], Any], grouped: type) -> tuple[Any, list, list]:
    built, paths, sub_paths = [], [None] * len(instances), [None] * len(instances)
    for rows, members in _groups(instances):
        cls = type(members[0])
        if vectorises(cls):
            group, path = cls.batch(members), VECTORISED
        else:
            group, path = fallback(members), PER_CASE
        inner_paths = getattr(getattr(group, "estimator", None), "paths", None)
        for position, i in enumerate(rows):
            paths[i] = path
            if inner_paths is not None:
                sub_paths[i] = inner_paths[position]
            elif getattr(members[position], "estimator", None) is not None:
                sub_paths[i] = PER_CASE if path == PER_CASE else VECTORISED
        built.append((rows, group))
    inner = built[0][1] if len(built) == 1 else grouped(built, len(instances))
    return inner, paths, sub_paths


def batch_controllers(instances: Sequence[Any]) -> ControllerBatch:
    """One batched controller from B controllers, each already ``reset(plant_i, control_dt)`` for its case (same
    plant dynamics and control_dt). Raises ControllerError for a repeated instance or an empty list."""
    _check_distinct(instances, "controller")
    inner, paths, sub_paths = _build(list(instances), PerCaseControllers, GroupedControllers)
    return ControllerBatch(inner, paths, sub_paths)


def batch_estimators(instances: Sequence[Any]) -> EstimatorBatch:
    """One batched estimator from B estimators, each already ``reset(n, dt, q0_i)`` (same n and dt)."""
    _check_distinct(instances, "estimator")
    inner, paths, _ = _build(list(instances), PerCaseEstimators, GroupedEstimators)
    return EstimatorBatch(inner, paths, [None] * len(paths))


def stacked(instances: Sequence[Any], attribute: str) -> np.ndarray:
    """``np.array`` of one attribute of every instance (a (B, ...) copy of their per-case arrays)."""
    return np.array([getattr(instance, attribute) for instance in instances], dtype=float)


def shared(instances: Sequence[Any], attribute: str, owner: str) -> Any:
    """The value of an attribute that must be equal in every instance of a batch (a time step, a flag)."""
    first = getattr(instances[0], attribute)
    for instance in instances[1:]:
        value = getattr(instance, attribute)
        if value is not first and value != first:
            raise ControllerError(
                f"{owner}: instances of one batch differ in {attribute.lstrip('_')} ({first!r} vs "
                f"{value!r}); batch only instances reset alike"
            )
    return first


def check_batch_shape(measurement: BatchMeasurement, size: int, n: int, owner: str) -> None:
    """ControllerError unless ``measurement.q`` is (size, n)."""
    q = measurement.q
    shape = q.shape if isinstance(q, np.ndarray) else np.shape(q)
    if shape != (size, n):
        raise ControllerError(f"{owner}: batch measurement.q has shape {shape}, expected ({size}, {n})")
