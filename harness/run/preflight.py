"""What a run checks and prepares before its cases: the model check of every (plant, engine) pair, the model-free
gain warnings, the imports every worker needs (``preload``, before workers fork) and the model audit.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from harness.results.store import AUDIT_FILE, RunFolder
from harness.run.timing import timed
from harness.spec.cases import CaseSpec
from harness.spec.experiment import Experiment


def model_checks(cases: list[CaseSpec], plants_by_scenario: dict[str, Any]) -> dict[tuple[str, str], Any]:
    """(plant name, engine) -> ModelCheck for every pair the cases use. A pair whose engine cannot even be
    built for the plant (whatever it raises: an EngineError, Drake's RuntimeError, ...) is left out: its cases
    run and report their own status (unsupported or error, naming the engine); the other engines go on."""
    from harness.checks.model_check import check_model
    from harness.engines import get_engine_class

    with timed("imports"):  # the engines' first imports (0.45 s of the paper's 0.53 s here) serve the cases too
        for engine in sorted({case.engine for case in cases}):
            try:
                get_engine_class(engine)
            except Exception:  # a missing simulator: its pairs' checks below say so (left out, as before)
                pass
    out = {}
    with timed("model check"):
        for case in cases:
            plant = plants_by_scenario[case.scenario.name]
            key = (plant.name, case.engine)
            if key in out:
                continue
            gravity = tuple(case.scenario.engine_settings.get("gravity", (0.0, 0.0, -9.81)))
            try:
                out[key] = check_model(plant, case.engine, gravity)
            except Exception:  # fault isolation: one engine's failure stays its own (its cases say what it was)
                out[key] = None
    return {k: v for k, v in out.items() if v is not None}


def gamma_warnings(
    cases: list[CaseSpec], plants_by_scenario: dict[str, Any], controllers: Sequence[dict[str, Any]] | None = None
) -> list[str]:
    """One line per distinct model-free case (scenario, controller and grid point) whose gain the linearised closed
    loop predicts unstable (the run goes ahead: a diverging case is a finding, reported with status 'diverged').
    Each line starts with the case, e.g. ``"fig1/model_free gamma_fraction=0.1: gamma = ..."``.

    ``controllers``: the experiment's controller tables (``Experiment.controllers``); a case whose ``expect``
    declares it "not_tracking" or "diverged" gets no warning (it is deliberate, and its verdict row says whether it
    came out so). Without them every case is checked.

    The prediction is ``controllers.spectral_radius`` of the whole discrete loop (the controller's own gain in any
    form, kp, kd and estimator, the scenario's control_dt and dt), linearised at the scenario's target: the state
    the gain's window is computed at (``controllers.gamma_window``). A gain above the upper end of its shape's
    window "exceeds the stability bound"; one below the stable range is reported as drifting instead. Where the
    loop cannot be linearised (a nonlinear estimator, a constrained plant) the delay-only check ``ModelFree.load``
    at the target decides.
    """
    import controllers as controllers_pkg
    from harness.verdict.metrics import OUTCOME_DIVERGED, OUTCOME_NOT_TRACKING, expectations, expected_outcome

    declared = expectations(controllers)
    seen, out, loops = set(), [], _Loops()
    for case in cases:
        params = case.controller.params
        if "gamma" not in params:
            continue
        expect = expected_outcome(
            declared.get(case.controller.label), case.scenario.name, dict(case.controller.grid_point)
        )
        if expect in (OUTCOME_NOT_TRACKING, OUTCOME_DIVERGED):
            continue
        key = (
            case.label,
            json.dumps(dict(params), sort_keys=True),
            case.scenario.control_dt,
            case.scenario.dt,
            case.scenario.target,
        )
        if key in seen:
            continue
        seen.add(key)
        try:
            cls = controllers_pkg.CONTROLLERS[case.controller.type]
        except KeyError:
            continue
        if not (isinstance(cls, type) and issubclass(cls, controllers_pkg.ModelFree)):
            continue  # the bound is about the model-free law; another controller's "gamma" means something else
        plant = plants_by_scenario[case.scenario.name]
        line = _gamma_warning(case, plant, params, loops)
        if line:
            out.append(line)
    return sorted(set(out))


class _Loops:
    """The linearised loops, gain bounds and window ends of one ``gamma_warnings`` call, each computed once per
    distinct argument set: a sweep over a scalar gain shares one loop (its gain only scales it), so its 200 cases
    cost one loop and one window end instead of 200 (the same numbers: the same calls on the same arguments)."""

    def __init__(self) -> None:
        self._memo: dict[tuple, Any] = {}

    def _once(self, key: tuple, compute) -> Any:
        """compute()'s value (or the ValueError/TypeError it raised, raised again) for ``key``, computed once."""
        if key not in self._memo:
            try:
                self._memo[key] = compute()
            except (ValueError, TypeError) as exc:
                self._memo[key] = exc
        found = self._memo[key]
        if isinstance(found, (ValueError, TypeError)):
            raise found
        return found

    def bound(self, plant: Any, control_dt: float, target: Any) -> float:
        import controllers

        key = ("bound", id(plant), control_dt, _frozen(target))
        return self._once(key, lambda: controllers.gamma_bound(plant, control_dt, target))

    def loop(self, plant: Any, scenario: Any, params: dict[str, Any], shape: Any) -> Any:
        import controllers

        arguments = {
            "kp": params.get("kp", 1.0),
            "kd": params.get("kd", 1.0),
            "estimator": params.get("estimator", "finite_difference"),
            "q": scenario.target,
            "dt": scenario.dt,
            "shape": shape,
        }
        key = ("loop", id(plant), scenario.control_dt, *((name, _frozen(v)) for name, v in arguments.items()))
        return self._once(key, lambda: controllers.closed_loop(plant, scenario.control_dt, **arguments))

    def upper(self, loop: Any) -> float:
        return self._once(("upper", id(loop)), loop.upper)

    def bracket(self, loop: Any) -> tuple[float, float]:
        return self._once(("bracket", id(loop)), loop.upper_bracket)


def _frozen(value: Any) -> Any:
    """A hashable stand-in that tells apart every value a gain argument can take (a number, a name, a list or
    array of numbers with its shape and dtype, a dict of those)."""
    if isinstance(value, dict):
        return ("dict", tuple((key, _frozen(v)) for key, v in sorted(value.items())))
    if isinstance(value, (str, bool, int, float, type(None))):
        return (type(value).__name__, value)
    if isinstance(value, (list, tuple, np.ndarray)):
        array = np.asarray(value)
        if array.dtype != object:
            return ("array", array.shape, array.dtype.str, array.tobytes())
        return ("seq", tuple(_frozen(v) for v in value))
    return ("object", id(value))


def _gamma_warning(case: CaseSpec, plant: Any, params: dict[str, Any], loops: _Loops) -> str | None:
    """The warning of one case (None when the loop linearised at the target is stable), named by ``case.label``."""
    import controllers
    from controllers._common import jsonable

    s = case.scenario
    name = case.label
    gamma = params["gamma"]
    scalar = np.ndim(gamma) == 0
    shown = f"{float(gamma):.4g}" if scalar else json.dumps(jsonable(np.asarray(gamma, dtype=float)))
    bound = loops.bound(plant, s.control_dt, s.target)
    bound_text = f"gamma_bound = {bound:.4g} = 2 / (control_dt lambda_max(M^-1)) at the target"
    scale = float(gamma) if scalar else 1.0
    try:
        loop = loops.loop(plant, s, params, None if scalar else gamma)
        rho = loop.spectral_radius(scale)
    except (ValueError, TypeError):  # no linear model: the delay-only check at the target
        load = controllers.make_controller(case.controller.type, **params).load(plant, s.control_dt, s.target)
        if load < 1.0:
            return None
        return (
            f"{name}: gamma = {shown} exceeds the stability bound: {load:.3g} x the delay-only bound "
            f"({bound_text}); expect divergence"
        )
    if rho < 1.0:
        return None
    rate = -math.log(rho) / s.control_dt
    try:
        # below the bracket the gain is below the upper end whatever its exact value: no root (nor scipy) needed
        low, top = loops.bracket(loop)
        high = loops.upper(loop) if scale >= low else top
    except ValueError:
        high = None
    if high is None:
        return (
            f"{name}: gamma = {shown} cannot be stable: the closed loop linearised at the target has spectral radius "
            f"{rho:.6g} >= 1 and no gain of this shape is stable there ({bound_text}); expect drift or "
            'divergence (controllers.gamma_window; try gamma_shape = "inertia")'
        )
    if scale < high:
        return (
            f"{name}: gamma = {shown} is below the stable range: the closed loop linearised at the target grows "
            f"by {-rate:.3g}/s (spectral radius {rho:.6g} per tick); expect drift, not tracking "
            "(controllers.gamma_window gives the usable range)"
        )
    extra = f"; {bound_text}" if scalar else ""
    upper = f"; the upper end for this gain's shape is {high / scale:.4g} x it"
    return (
        f"{name}: gamma = {shown} exceeds the stability bound: the closed loop linearised at the target has "
        f"spectral radius {rho:.4g} >= 1{upper}{extra}; expect divergence"
    )


def preload(engines: list[str], store: bool = True) -> None:
    """Import what every case needs before workers are forked, so each worker does not pay for it again (with
    ``store``, pandas and pyarrow for the store; each engine's simulator), and look up the provenance every case
    records (timed as the run's "imports" phase, ``harness.run.timing``). A serial run whose early worker stores
    its cases imports pandas only for cases.parquet, after the cases, while that worker draws the last figures."""
    with timed("imports"):
        if store:
            import pandas  # noqa: F401
            import pyarrow.parquet  # noqa: F401

        from harness.engines import get_engine_class
        from harness.results.provenance import git_revision, package_versions

        for engine in engines:
            get_engine_class(engine)
        git_revision()
        package_versions()


def write_audit(out: Path, experiment: Experiment, engines: list[str]) -> None:
    from harness.checks.audit import audit
    from harness.engines import EngineError

    rows = []
    with timed("audit"):  # the model audit an experiment asks for (``audit = true``: 20 states per pair)
        for plant in {p.name: p for p in experiment.plants().values()}.values():
            for engine in engines:
                try:
                    rows.append(audit(plant, engine).to_dict())
                except EngineError as exc:
                    rows.append({"plant": plant.name, "engine": engine, "error": str(exc)})
    RunFolder(out).write_json(AUDIT_FILE, rows)
