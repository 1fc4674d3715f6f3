"""The model audit: does an engine's own model of a plant equal Pinocchio's?"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from harness.engines import CAP_AUDIT, EngineSettings, make_engine

#: Joint velocities (rad/s) and torques (N m per unit of the largest torque limit, or N m) are drawn
#: uniformly from these ranges; positions from [-pi, pi).
AUDIT_QD_RANGE = 2.0
AUDIT_TAU_RANGE = 5.0


@dataclass(frozen=True)
class AuditResult:
    """Worst relative error over the samples of the engine's M, bias (C q' + g) and q'' against Pinocchio.

    Each error is max over samples of ||engine - reference|| / max(||reference||, 1e-12) (Frobenius norm
    for M). ``settings`` is the engine's ``settings_record()``.

    For a constrained plant the engine takes one step with its constraints active from a feasible state
    (phi = 0, J q' = 0), giving q'' = (q'+ - q') / dt (exact for semi-implicit Euler), compared with the
    constrained dynamics of eq. 32-38 (``ConstraintModel.forward_dynamics``):

    - ``constrained_qdd_rel_err``: the motion part, P q'' with P = I - M^-1 J^T (J M^-1 J^T)^-1 J the
      M-orthogonal projector onto Ker J. Constraint forces J^T lambda add only M^-1 J^T (...) to q'', which
      P removes, so this is independent of how an engine solves for lambda and tests that its constraint
      acts exactly along J^T (the right point, axis, ratio);
    - ``constraint_formulation_rel_err``: the whole q''. Engines solve the constraint differently: DART and
      PyBullet enforce J q'+ = 0 at the velocity level (an impulse), MuJoCo a soft acceleration-level
      equality (solref/solimp), eq. 32 J q'' = -psi exactly. The difference lies in the constraint
      direction and does not accumulate along a trajectory; it is reported, not judged.

    Both are None for an unconstrained plant.
    """

    plant: str
    engine: str
    samples: int
    seed: int
    mass_rel_err: float
    bias_rel_err: float
    qdd_rel_err: float
    constrained_qdd_rel_err: float | None = None
    constraint_formulation_rel_err: float | None = None
    settings: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-12))


#: Feasible audit states are drawn this far (rad) from the plant's q0 and then projected onto phi = 0.
CONSTRAINED_Q_SPREAD = 0.3


def _constrained_audit(plant, sim, rng, samples: int, ref) -> tuple[float, float]:
    from plants.constraints import ConstraintModel

    model = plant.constraint_model()
    if ref is not plant.reference():  # another gravity: the same constraints on that reference
        model = ConstraintModel(plant)
        model.ref = ref
    dt = sim.settings.dt
    worst_motion = worst_full = 0.0
    for _ in range(samples):
        q = model.project(np.array(plant.q0) + rng.uniform(-CONSTRAINED_Q_SPREAD, CONSTRAINED_Q_SPREAD, plant.n))
        jac = model.jacobian(q)
        null = np.eye(plant.n) - np.linalg.pinv(jac) @ jac  # q' in the tangent space: J q' = 0
        qd = null @ rng.uniform(-AUDIT_QD_RANGE, AUDIT_QD_RANGE, plant.n)
        tau = rng.uniform(-AUDIT_TAU_RANGE, AUDIT_TAU_RANGE, plant.n)
        sim.set_state(q, qd)
        sim.step(tau)
        qdd_engine = (sim.get_state()[1] - qd) / dt
        qdd_ref, _ = model.forward_dynamics(q, qd, tau)
        minv = np.linalg.inv(ref.mass_matrix(q))
        motion = np.eye(plant.n) - minv @ jac.T @ np.linalg.solve(jac @ minv @ jac.T, jac)
        worst_motion = max(worst_motion, _rel(motion @ qdd_engine, motion @ qdd_ref))
        worst_full = max(worst_full, _rel(qdd_engine, qdd_ref))
    sim.set_state(np.array(plant.q0), np.array(plant.qd0))
    return worst_motion, worst_full


def audit(plant, engine: str, samples: int = 20, seed: int = 0, settings: EngineSettings | None = None) -> AuditResult:
    """Compare engine ``engine``'s mass matrix, bias forces and forward dynamics with Pinocchio's at
    ``samples`` seeded random states of ``plant`` (a Plant or a registered name)."""
    import plants as plants_pkg

    if isinstance(plant, str):
        plant = plants_pkg.get(plant)
    if samples < 1:
        raise ValueError(f"samples = {samples}; the audit needs at least 1 sample")
    sim = make_engine(engine, without_environment(plant), settings)
    try:
        return audit_engine(plant, sim, samples=samples, seed=seed)
    finally:
        sim.close()


def without_environment(plant):
    """``plant`` with nothing to touch: the audit and the model check compare dynamics (M, bias, q''), which a
    plant's environment does not change, so every engine can check a contact plant's model."""
    environment = getattr(plant, "environment", None)
    if environment is None or environment.empty:
        return plant
    from plants.environment import Environment

    return plant.with_(environment=Environment())


def _reference_for(plant, gravity):
    """The plant's Pinocchio reference under the engine's gravity (plant.reference() has the default one)."""
    if tuple(float(g) for g in gravity) == EngineSettings().gravity:
        return plant.reference()
    from plants.reference import ReferenceDynamics

    return ReferenceDynamics(plant.prepared.reference_path, plant.joints, plant.damping, gravity=gravity)


def audit_engine(plant, sim, samples: int = 20, seed: int = 0, *, constrained: bool = True) -> AuditResult:
    """:func:`audit` of an engine instance ``sim`` already holding ``plant`` (its state is restored after);
    ``constrained=False`` skips the constrained-step part (the model check needs only the tree model)."""
    if samples < 1:
        raise ValueError(f"samples = {samples}; the audit needs at least 1 sample")
    if CAP_AUDIT not in sim.capabilities:
        sim.require(CAP_AUDIT, "the model audit")
    ref = _reference_for(plant, sim.settings.gravity)
    q_kept, qd_kept = sim.get_state()
    rng = np.random.default_rng(seed)
    worst = {"mass": 0.0, "bias": 0.0, "qdd": 0.0}
    for _ in range(samples):
        q = rng.uniform(-np.pi, np.pi, plant.n)
        qd = rng.uniform(-AUDIT_QD_RANGE, AUDIT_QD_RANGE, plant.n)
        tau = rng.uniform(-AUDIT_TAU_RANGE, AUDIT_TAU_RANGE, plant.n)
        worst["mass"] = max(worst["mass"], _rel(sim.mass_matrix(q), ref.mass_matrix(q)))
        worst["bias"] = max(worst["bias"], _rel(sim.bias(q, qd), ref.bias(q, qd)))
        # engines' own forward dynamics carry no damping: the harness adds it as a torque
        qdd_ref = ref.forward_dynamics(q, qd, tau - ref.damping_torque(qd))
        worst["qdd"] = max(worst["qdd"], _rel(sim.forward_dynamics(q, qd, tau), qdd_ref))
    motion, formulation = (
        _constrained_audit(plant, sim, rng, samples, ref) if plant.constraints and constrained else (None, None)
    )
    sim.set_state(q_kept, qd_kept)
    return AuditResult(
        plant=plant.name,
        engine=sim.name,
        samples=samples,
        seed=seed,
        mass_rel_err=worst["mass"],
        bias_rel_err=worst["bias"],
        qdd_rel_err=worst["qdd"],
        constrained_qdd_rel_err=motion,
        constraint_formulation_rel_err=formulation,
        settings=sim.settings_record(),
    )
