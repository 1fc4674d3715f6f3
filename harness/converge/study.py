"""Where does a disagreement come from? Time-step convergence against the continuous reference.

Two engines that disagree by 1e-3 rad may both be right up to their time step (semi-implicit Euler is
first order: its error shrinks by half each time dt does), or one of them may model the plant differently
(an error that stays as dt -> 0). :func:`converge` separates the two:

1. run the case on every engine at dt, dt/2, dt/4, ... (``levels`` time steps) with the control period
   ``control_dt`` FIXED, so the controller samples, and holds its torque, at identical instants on every
   level (default: the case's control period if dt divides it, else the coarsest dt);
2. run the continuous reference once: engine ``"reference"`` with ``integrator="dop853"`` (Pinocchio +
   DOP853, joint damping continuous, torque held over each control period). It integrates whole control
   periods, so its result does not depend on dt; its own accuracy is estimated by a second run at 100x
   tighter tolerances and at least four DOP853 steps per control period (``reference_check``);
3. error e(h) = max over control ticks and joints of |q_engine(h) - q_reference| in rad;
4. observed order: p_i = log(e(h_i) / e(h_i+1)) / log(h_i / h_i+1) for each pair of successive levels, and
   the least-squares slope of log e against log h (``order``);
5. Richardson extrapolation of each engine's trajectory to dt -> 0 from its two finest levels,
   q_extrap = q(h/2) + (q(h/2) - q(h)) / (2^p - 1), with p the finest pair's observed order rounded to the
   nearest integer if within 0.3 of it, else the fitted order (``order_used``);
6. the gap to the reference splits into a *numerical* part, max |q(h) - q_extrap| (vanishes with dt), and a
   *modelling residual*, max |q_extrap - q_reference| (rad): what would remain with an infinitely small
   step. ``residual_coarse`` is the same residual from the coarser pair: if the residual shrinks from one
   pair to the next it is still numerical, if it stays it is modelling. ``residual_romberg`` repeats the
   extrapolation over all levels (orders p, p + 1, ...), which removes the O(h^(p+1)) leftover that bounds
   the two-level ``residual`` (for Euler at 1e-3 s / 4 levels: 2.5e-7 rad two-level, far less with all
   levels). The extrapolated cross-engine gap of every pair of engines is in
   :meth:`ConvergenceResult.pairs`.

A residual is only meaningful above the reference's own accuracy and above what the finest level can
resolve: round-off (about 1e-13 rad over 1e3..1e4 steps) and the neglected O(h^(p+1)) term of the
extrapolation, which for first-order engines is roughly e(h_finest)^2 / (rad scale); keep the finest errors
well above 1e-12 rad (for RK4, use coarser dt).

Engines are given as ``"name"`` (its default integrator, ``"euler"``) or ``"name:integrator"``
(``"mujoco:rk4"``): each is a row of its own.

Cases (see :func:`resolve_case`): a free swing (the ``zero_torque`` controller from q0, q'0) or a closed loop
with a registered controller, from a simple dict, a stored case (``OUT/cases/<id>`` or its ``case.json``), or
one case of an experiment (``"paper:fig1:computed_torque:0"``). Every case is a :class:`harness.spec.cases.CaseSpec`,
run by :meth:`CaseSpec.run` like any case of a sweep.

A row whose observed order is far from its integrator's (sensor noise or estimator lag that does not shrink with
dt) gets status ``"not applicable"``: its residual would say nothing about modelling. Tables and figures are in
:mod:`harness.converge.presentation`; the command is ``simxval converge`` (``harness.cli``).

The parts: :mod:`harness.converge.targets` (the case and the engine rows), :mod:`harness.converge.extrapolation`
(orders, Richardson, Romberg), this module (the study and its result), :mod:`harness.converge.presentation`. The
names of the first two are importable from here too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping, Sequence, Union

import numpy as np

from harness.converge.extrapolation import (  # noqa: F401 - re-exported
    APPLICABLE_ORDER_TOL,
    NOMINAL_ORDER,
    ORDER_SNAP,
    ROUNDOFF_FLOOR,
    observed_orders,
    order_for_extrapolation,
    richardson,
    romberg,
)
from harness.converge.targets import (  # noqa: F401 - re-exported
    DEFAULT_DURATION,
    FREE_SWING_CONTROLLER,
    REFERENCE_ENGINE,
    REFERENCE_INTEGRATOR,
    TARGET_FORMS,
    ConvergeCase,
    ConvergeError,
    _row_label,
    case_from_dict,
    case_from_experiment,
    case_from_spec,
    default_engines,
    experiment_targets,
    parse_engine,
    resolve_case,
)
from harness.results.status import Status

if TYPE_CHECKING:
    import pandas as pd

    from plants import Plant

STATUS_NOT_APPLICABLE = "not applicable"


# ---------------------------------------------------------------------------------------------------------
# results


@dataclass
class EngineConvergence:
    """One engine row of a convergence study. Errors in rad, time steps in s.

    ``q`` holds the position trajectory (K, n) at the control ticks for each level (not in JSON).
    """

    label: str
    engine: str
    integrator: str
    dts: list[float]
    errors: list[float]
    status: str = Status.OK
    message: str = ""
    orders: list[float] = field(default_factory=list)
    order: float = math.nan
    order_used: float = math.nan
    residual: float = math.nan
    residual_coarse: float = math.nan
    numerical: float = math.nan
    q: list[np.ndarray] = field(default_factory=list, repr=False)
    residual_romberg: float = math.nan
    q_extrap: np.ndarray | None = field(default=None, repr=False)
    q_romberg: np.ndarray | None = field(default=None, repr=False)

    def summary(self) -> dict[str, Any]:
        row: dict[str, Any] = {
            "engine": self.label,
            "integrator": self.integrator,
            "status": self.status,
            "order": _finite(self.order),
            "order_finest": _finite(self.orders[-1]) if self.orders else None,
            "order_used": _finite(self.order_used),
            "residual": _finite(self.residual),
            "residual_coarse": _finite(self.residual_coarse),
            "residual_romberg": _finite(self.residual_romberg),
            "numerical": _finite(self.numerical),
            "dts": list(self.dts),
            "errors": [_finite(e) for e in self.errors],
            "orders": [_finite(p) for p in self.orders],
        }
        for h, e in zip(self.dts, self.errors):
            row[f"error@{h:g}"] = _finite(e)
        if self.message:
            row["message"] = self.message
        return row


def _finite(x: float) -> float | None:
    return float(x) if x is not None and math.isfinite(x) else None


@dataclass
class ConvergenceResult:
    """What :func:`converge` found. ``rows`` one per engine row; ``reference_q`` (K, n) rad at ``t`` (K,) s.

    ``reference_accuracy`` (rad) is max |q_ref - q_ref_check| (the reference against a run with 100x tighter
    tolerances and at least 4 steps per control period), NaN if not checked.
    """

    case: ConvergeCase
    dts: list[float]
    control_dt: float
    t: np.ndarray
    reference_q: np.ndarray
    rows: list[EngineConvergence]
    reference_accuracy: float = math.nan
    reference_settings: dict[str, Any] = field(default_factory=dict)
    wall_time_s: float = math.nan

    def row(self, label: str) -> EngineConvergence:
        for r in self.rows:
            if r.label == label:
                return r
        raise KeyError(f"no engine row {label!r}; rows: {', '.join(r.label for r in self.rows)}")

    def summary(self) -> list[dict[str, Any]]:
        """One dict per engine row: engine, integrator, order (fitted), order_finest, order_used, residual
        (rad), residual_coarse (rad), numerical (rad, at the coarsest dt), errors per level (rad)."""
        return [r.summary() for r in self.rows]

    def pairs(self) -> list[dict[str, Any]]:
        """Per pair of engine rows: the gap at the coarsest dt, the extrapolated (dt -> 0) gap and the same
        from the all-level (Romberg) extrapolation, rad."""
        out = []
        ok = [r for r in self.rows if r.status == Status.OK and r.q]
        for i, a in enumerate(ok):
            for b in ok[i + 1 :]:
                gap = float(np.max(np.abs(a.q[0] - b.q[0])))
                extrap = (
                    float(np.max(np.abs(a.q_extrap - b.q_extrap)))
                    if a.q_extrap is not None and b.q_extrap is not None
                    else math.nan
                )
                romb = (
                    float(np.max(np.abs(a.q_romberg - b.q_romberg)))
                    if a.q_romberg is not None and b.q_romberg is not None
                    else math.nan
                )
                out.append(
                    {
                        "a": a.label,
                        "b": b.label,
                        "gap_at_dt": gap,
                        "extrapolated_gap": _finite(extrap),
                        "romberg_gap": _finite(romb),
                    }
                )
        return out

    def to_frame(self) -> "pd.DataFrame":
        """Long format: one row per (engine, dt) with columns engine, integrator, dt, error (rad)."""
        import pandas as pd

        records = [
            {"engine": r.label, "integrator": r.integrator, "dt": h, "error": e}
            for r in self.rows
            for h, e in zip(r.dts, r.errors)
        ]
        return pd.DataFrame(records, columns=["engine", "integrator", "dt", "error"])

    def to_dict(self) -> dict[str, Any]:
        return {
            "case": self.case.describe(),
            "dts": list(self.dts),
            "control_dt": self.control_dt,
            "reference": {
                "engine": REFERENCE_ENGINE,
                "integrator": REFERENCE_INTEGRATOR,
                "accuracy": _finite(self.reference_accuracy),
                "settings": self.reference_settings,
            },
            "engines": self.summary(),
            "pairs": self.pairs(),
            "wall_time_s": self.wall_time_s,
        }


# ---------------------------------------------------------------------------------------------------------
# the study

#: run(engine, dt=..., control_dt=..., integrator=..., **options) -> object with .t (K,), .q (K, n), .status
Runner = Callable[..., Any]


def _case_runner(case: ConvergeCase) -> Runner:
    """A runner that simulates ``case`` (its CaseSpec, with the row's engine, time steps and integrator)."""

    def run(engine: str, *, dt: float, control_dt: float, integrator: str, **options):
        return case.spec.run(case.plant, engine=engine, dt=dt, control_dt=control_dt, integrator=integrator, **options)

    return run


def _check_applicable(row: "EngineConvergence", case: ConvergeCase) -> None:
    """Mark an ok row "not applicable" when its error is not dominated by the time step: its observed order is
    far from its integrator's (sensor noise and estimator lag, for example, do not shrink with dt)."""
    nominal = NOMINAL_ORDER.get(row.integrator)
    if nominal is None or row.message:  # an integrator without a fixed order, or at round-off already
        return
    finest = row.orders[-1] if row.orders else math.nan
    if all(math.isfinite(p) and abs(p - nominal) <= APPLICABLE_ORDER_TOL for p in (row.order, finest)):
        return
    why = []
    if case.sensor_noise:
        s = case.spec.scenario
        why.append(f"the case has sensor noise (noise_std {s.noise_std:g} rad, quantization {s.quantization:g} rad)")
    estimator = (case.controller or {}).get("params", {}).get("estimator")
    if estimator not in (None, "ideal", "finite_difference"):
        why.append(f"its estimator {estimator!r} adds lag of its own")
    row.status = STATUS_NOT_APPLICABLE
    row.message = (
        f"the error is not dominated by the time step: observed order {row.order:.2f} (finest pair {finest:.2f}), "
        f"{row.integrator} converges with order {nominal:g}"
        + (f"; {', '.join(why)}" if why else "")
        + "; the residual says nothing about modelling"
    )


def converge(
    case_spec_or_callable: Union[str, Path, Mapping[str, Any], ConvergeCase, Runner],
    engines: Sequence[str] | None = None,
    dt: float = 1e-3,
    levels: int = 4,
    control_dt: float | None = None,
    *,
    duration: float | None = None,
    reference_rtol: float = 1e-12,
    reference_atol: float = 1e-12,
    reference_check: bool = True,
    plant: "Plant | str | None" = None,
) -> ConvergenceResult:
    """Time-step convergence of each engine towards the continuous reference (see the module docstring).

    Args:
        case_spec_or_callable: anything :func:`resolve_case` takes, or a runner
            ``run(engine, *, dt, control_dt, integrator, **options)`` returning a Trajectory-like object
            (``.t`` (K,) s, ``.q`` (K, n) rad, ``.status``); with a runner pass ``plant`` for labels.
        engines: rows such as ``["mujoco", "mujoco:rk4", "dart"]`` (default :func:`default_engines`).
        dt: the coarsest physics time step in s; levels: number of time steps dt, dt/2, ..., dt/2^(levels-1).
        control_dt: the fixed control period in s (a whole multiple of dt); default the case's control
            period if dt divides it, else dt.
        duration: override the case's duration, s.
        reference_rtol, reference_atol: DOP853 tolerances of the reference; reference_check: also run it at
            100x tighter tolerances and report the difference as ``reference_accuracy``.

    An engine row whose engine lacks a feature of the plant is kept with status ``"unsupported"``; one that
    diverges at some level gets status ``"diverged"`` and NaN errors from that level on.
    """
    import time

    started = time.perf_counter()
    if not isinstance(levels, int) or levels < 2:
        raise ConvergeError(f"levels = {levels!r}; a convergence study needs at least 2 time steps")
    if not (dt > 0 and math.isfinite(dt)):
        raise ConvergeError(f"dt = {dt!r} s must be > 0")
    case, run = _case_and_runner(case_spec_or_callable, duration, plant)
    control_dt = _control_period(dt, control_dt, case)
    dts = [dt / 2**i for i in range(levels)]
    labels = list(engines) if engines else default_engines()
    if len(set(labels)) != len(labels):
        raise ConvergeError(f"engines {labels} name a row twice")
    reference, accuracy = _run_reference(run, control_dt, reference_rtol, reference_atol, reference_check)
    q_ref = np.asarray(reference.q)
    rows = [_engine_row(run, label, dts, control_dt, q_ref, case) for label in labels]
    return ConvergenceResult(
        case=case,
        dts=dts,
        control_dt=control_dt,
        t=np.asarray(reference.t),
        reference_q=q_ref,
        rows=rows,
        reference_accuracy=accuracy,
        reference_settings=getattr(reference, "settings", {}).get("engine", {}),
        wall_time_s=time.perf_counter() - started,
    )


def _case_and_runner(
    target: Union[str, Path, Mapping[str, Any], ConvergeCase, Runner],
    duration: float | None,
    plant: "Plant | str | None",
) -> tuple[ConvergeCase, Runner]:
    """The study's case and the runner of its rows: a user's runner (``plant`` names the case), or the case
    :func:`resolve_case` finds (with ``duration`` s instead of its own, if given) run through its CaseSpec."""
    from dataclasses import replace

    if callable(target) and not isinstance(target, (ConvergeCase, Mapping)):
        import plants as plants_pkg

        the_plant = plants_pkg.get(plant) if isinstance(plant, str) else plant
        case = ConvergeCase(
            plant=the_plant,
            spec=None,
            label=getattr(target, "__name__", "custom"),
            custom=True,
            custom_duration=duration or math.nan,
        )
        return case, target
    case = resolve_case(target)
    if duration is not None:
        spec = case.spec
        case = replace(case, spec=replace(spec, scenario=replace(spec.scenario, duration=float(duration))))
    return case, _case_runner(case)


def _control_period(dt: float, control_dt: float | None, case: ConvergeCase) -> float:
    """The fixed control period (s): ``control_dt`` if given, else the case's if ``dt`` divides it, else ``dt``.
    ConvergeError unless it is a whole multiple of ``dt``."""
    from harness.sim.loop import LoopError, control_substeps

    if control_dt is None:
        control_dt = dt
        if case.control_dt is not None:
            try:
                control_substeps(dt, case.control_dt)
                control_dt = case.control_dt
            except LoopError:
                pass
    try:
        control_substeps(dt, control_dt)
    except LoopError as exc:
        raise ConvergeError(str(exc)) from None
    return control_dt


def _run_reference(run: Runner, control_dt: float, rtol: float, atol: float, check: bool) -> tuple[Any, float]:
    """(the continuous reference's trajectory, its accuracy in rad: max |q - q_check| against a run with 100x
    tighter tolerances and at least 4 steps per control period, NaN unless ``check``)."""
    reference = run(
        REFERENCE_ENGINE,
        dt=control_dt,
        control_dt=control_dt,
        integrator=REFERENCE_INTEGRATOR,
        reference_rtol=rtol,
        reference_atol=atol,
    )
    if getattr(reference, "status", Status.OK) != Status.OK:
        raise ConvergeError(f"the continuous reference diverged: {getattr(reference, 'message', '')}")
    if not check:
        return reference, math.nan
    # tighter tolerances AND at least 4 steps per control period: a different discretisation, so the
    # difference measures the reference's error (DOP853 often takes one step per period, which a
    # tighter tolerance alone would not change)
    tight = run(
        REFERENCE_ENGINE,
        dt=control_dt,
        control_dt=control_dt,
        integrator=REFERENCE_INTEGRATOR,
        reference_rtol=max(rtol / 100, 2.3e-14),
        reference_atol=atol / 100,
        reference_max_step=control_dt / 4,
    )
    return reference, float(np.max(np.abs(np.asarray(tight.q) - np.asarray(reference.q))))


def _engine_row(
    run: Runner, label: str, dts: list[float], control_dt: float, q_ref: np.ndarray, case: ConvergeCase
) -> EngineConvergence:
    """One engine row: its runs at every time step of ``dts`` (s), their errors against ``q_ref`` (K, n) rad, and,
    when every level ran, its orders and extrapolation. A level that is unsupported or diverges ends the row."""
    from harness.engines import UnsupportedFeatureError

    name, integrator = parse_engine(label)
    row = EngineConvergence(
        label=_row_label(name, integrator), engine=name, integrator=integrator, dts=dts, errors=[math.nan] * len(dts)
    )
    for i, h in enumerate(dts):
        try:
            traj = run(name, dt=h, control_dt=control_dt, integrator=integrator)
        except UnsupportedFeatureError as exc:
            row.status, row.message = Status.UNSUPPORTED, str(exc)
            break
        q = np.asarray(traj.q)
        if getattr(traj, "status", Status.OK) != Status.OK or q.shape != q_ref.shape:
            row.status, row.message = Status.DIVERGED, f"at dt = {h:g} s: {getattr(traj, 'message', '')}"
            break
        row.q.append(q)
        row.errors[i] = float(np.max(np.abs(q - q_ref)))
    if row.status != Status.OK:
        row.q = []
        return row
    _extrapolate(row, q_ref, case)
    return row


def _extrapolate(row: EngineConvergence, q_ref: np.ndarray, case: ConvergeCase) -> None:
    """Fill an ok row's orders, the order it extrapolates with, its Richardson (two finest levels, and the coarser
    pair with three levels or more) and Romberg extrapolations and their residuals against ``q_ref`` (rad)."""
    dts, levels = row.dts, len(row.dts)
    row.orders, row.order = observed_orders(dts, row.errors)
    if min(row.errors) < ROUNDOFF_FLOOR:
        row.message = (
            f"errors reach {min(row.errors):.1e} rad, near the round-off floor (< {ROUNDOFF_FLOOR:g} rad): "
            "order and "
            "extrapolation may be unreliable; use a coarser dt"
        )
    _check_applicable(row, case)
    row.order_used = order_for_extrapolation(row.orders[-1], row.order)
    if not (math.isfinite(row.order_used) and row.order_used > 0):
        # no convergence to speak of (e.g. identical to the reference): the gap is all there is
        row.residual = row.errors[-1]
        return
    row.q_extrap = richardson(row.q[-2], row.q[-1], dts[-2] / dts[-1], row.order_used)
    row.residual = float(np.max(np.abs(row.q_extrap - q_ref)))
    row.numerical = float(np.max(np.abs(row.q[0] - row.q_extrap)))
    if levels >= 3:
        coarse = richardson(row.q[-3], row.q[-2], dts[-3] / dts[-2], row.order_used)
        row.residual_coarse = float(np.max(np.abs(coarse - q_ref)))
        row.q_romberg = romberg(row.q, 2.0, row.order_used)
        row.residual_romberg = float(np.max(np.abs(row.q_romberg - q_ref)))
