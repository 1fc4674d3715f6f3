"""No verdict without a model check: does an engine hold the reference model of the plant?

A cross-engine comparison only means something if every engine simulates the same model. An engine can load a
different one without a word (PyBullet broke numbers of long one-line URDFs at its 8 KB read seams: a 40-joint
chain loaded with a 20 % wrong mass matrix, then "diverged"). So before a plant runs on an engine, the runner
(and ``harness.simulate``, unless ``check_model=False``) compares a few of the engine's own M(q), bias and q''
with Pinocchio's: :func:`check_model`. An engine that fails is not compared: its cases get status
``"model_mismatch"`` with the figures.

The thresholds sit between numerical noise and a wrong model: correctly loaded engines agree with Pinocchio to
<= 1.1e-10 (M), 3.2e-11 (bias) and 2.7e-9 (q'', PyBullet on the Panda) relative on every plant measured, while
every wrong model seen differed by >= 4e-3 (PyBullet's seam 0.2, inertia recomputed from shapes 4.3e-2, a
forgotten MuJoCo armature of 0.01 9.7e-3, link damping 6.1e-3). The full audit (``harness.checks.audit``) reports the
same quantities over 20 states.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

from harness.engines import CAP_AUDIT, EngineError
from harness.results.status import Status

if TYPE_CHECKING:
    from plants import Plant

#: Relative errors above which an engine's model is not the reference model.
MODEL_CHECK_MASS_REL = 1e-6
MODEL_CHECK_BIAS_REL = 1e-6
MODEL_CHECK_QDD_REL = 1e-5
#: Random states per check (the full audit uses 20).
MODEL_CHECK_SAMPLES = 4

STATUS_MODEL_MISMATCH = Status.MODEL_MISMATCH


class ModelMismatchError(EngineError):
    """An engine's model of a plant is not the reference model (see :func:`check_model`)."""


@dataclass(frozen=True)
class ModelCheck:
    """The outcome of :func:`check_model`: ``ok`` is True, False (a mismatch) or None (the engine has no
    audit queries, so it could not be checked); relative errors as in ``harness.checks.audit.AuditResult``."""

    plant: str
    engine: str
    ok: bool | None
    mass_rel_err: float | None = None
    bias_rel_err: float | None = None
    qdd_rel_err: float | None = None
    message: str = ""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _verdict(plant: "Plant", engine: str, errors: dict[str, float]) -> ModelCheck:
    limits = {
        "mass_rel_err": MODEL_CHECK_MASS_REL,
        "bias_rel_err": MODEL_CHECK_BIAS_REL,
        "qdd_rel_err": MODEL_CHECK_QDD_REL,
    }
    over = [
        f"{k.removesuffix('_rel_err')} {errors[k]:.2g} > {limits[k]:g}" for k in limits if not errors[k] <= limits[k]
    ]
    if over:
        message = (
            f"engine {engine!r} does not hold the reference model of {plant.name!r} (relative error against "
            f"Pinocchio: {', '.join(over)}); its results are not compared"
        )
        return ModelCheck(plant.name, engine, False, **errors, message=message)
    return ModelCheck(
        plant.name,
        engine,
        True,
        **errors,
        message=f"model matches Pinocchio (M {errors['mass_rel_err']:.1e}, bias {errors['bias_rel_err']:.1e}, "
        f"q'' {errors['qdd_rel_err']:.1e} relative)",
    )


def check_engine_model(plant: "Plant", sim, samples: int = MODEL_CHECK_SAMPLES, seed: int = 0) -> ModelCheck:
    """Check a built engine instance ``sim`` holding ``plant`` (its state is kept)."""
    if CAP_AUDIT not in sim.capabilities:
        return ModelCheck(
            plant.name, sim.name, None, message=f"engine {sim.name!r} has no audit queries: model not checked"
        )
    from harness.checks.audit import audit_engine

    result = audit_engine(plant, sim, samples=samples, seed=seed, constrained=False)
    return _verdict(
        plant,
        sim.name,
        {"mass_rel_err": result.mass_rel_err, "bias_rel_err": result.bias_rel_err, "qdd_rel_err": result.qdd_rel_err},
    )


#: (plant, engine name, gravity) -> ModelCheck, per process
_CHECKS: dict[tuple[Any, str, tuple[float, ...]], ModelCheck] = {}


def check_model(plant: "Plant", engine: str, gravity=(0.0, 0.0, -9.81), *, sim=None) -> ModelCheck:
    """Check that ``engine`` holds ``plant``'s reference model, on ``sim`` if given (an instance of that engine
    holding the plant) or on an engine built here. Cached per process and (plant, engine, gravity): a sweep pays
    for it once. Build errors of the engine propagate (EngineError)."""
    key = (plant, engine, tuple(float(g) for g in gravity))
    if key in _CHECKS:
        return _CHECKS[key]
    if sim is not None:
        result = check_engine_model(plant, sim)
    else:
        from harness.checks.audit import without_environment
        from harness.engines import EngineSettings, make_engine

        built = make_engine(engine, without_environment(plant), EngineSettings(gravity=key[2]))
        try:
            result = check_engine_model(plant, built)
        finally:
            built.close()
    _CHECKS[key] = result
    return result
