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
    """

    plant: str
    engine: str
    samples: int
    seed: int
    mass_rel_err: float
    bias_rel_err: float
    qdd_rel_err: float
    settings: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-12))


def audit(plant, engine: str, samples: int = 20, seed: int = 0, settings: EngineSettings | None = None) -> AuditResult:
    """Compare engine ``engine``'s mass matrix, bias forces and forward dynamics with Pinocchio's at
    ``samples`` seeded random states of ``plant`` (a Plant or a registered name)."""
    import plants as plants_pkg

    if isinstance(plant, str):
        plant = plants_pkg.get(plant)
    if samples < 1:
        raise ValueError(f"samples = {samples}; the audit needs at least 1 sample")
    ref = plant.reference()
    sim = make_engine(engine, plant, settings)
    try:
        if CAP_AUDIT not in sim.capabilities:
            sim.require(CAP_AUDIT, "the model audit")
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
        return AuditResult(
            plant=plant.name,
            engine=engine,
            samples=samples,
            seed=seed,
            mass_rel_err=worst["mass"],
            bias_rel_err=worst["bias"],
            qdd_rel_err=worst["qdd"],
            settings=sim.settings_record(),
        )
    finally:
        sim.close()
