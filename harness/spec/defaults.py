"""The defaults of an experiment file's keys, stated once: the parser, the case builder, the case specs and the
schema (and so docs/experiments.md, generated from it) all read them here. The tolerances' defaults are the fields
of ``harness.verdict.metrics.Tolerances``, the tracking band's are ``harness.verdict.metrics.TRACKING_ERROR`` and
``TRACKING_TIME_FRACTION``.
"""

from __future__ import annotations

from dataclasses import dataclass

# ``gamma_shape`` of a controller's params when not given (Gamma = gamma I): stated where ModelFree resolves it
from controllers.model_free import DEFAULT_GAMMA_SHAPE  # noqa: F401


@dataclass(frozen=True)
class ScenarioDefaults:
    """What a ``[[scenario]]`` gets for a key it does not give.

    Attributes:
        duration: s, simulated time.
        dt: s, physics time step (``control_dt`` defaults to ``dt``).
        torque_limits: ``"none"``: the harness applies no limit.
        noise_std: rad, std of the Gaussian position noise (0: none).
        quantization: rad, sensor resolution (0: none).
        log_every: control ticks between two logged samples (1: every tick).
        friction: ``"refuse"`` a URDF with Coulomb friction (``"drop"`` removes it).
        damping: ``"keep"`` a URDF's joint damping (``"drop"`` removes it).
        limits: ``"remove"`` a URDF's joint position limits (``"keep"`` keeps them for engines that enforce them).
        collision: ``"none"``: a URDF's collision shapes are dropped (``"primitives"`` keeps spheres, boxes and
            cylinders for contact with the scenario's ``environment``, which is empty when not given).
    """

    duration: float = 5.0
    dt: float = 1e-3
    torque_limits: str = "none"
    noise_std: float = 0.0
    quantization: float = 0.0
    log_every: int = 1
    friction: str = "refuse"
    damping: str = "keep"
    limits: str = "remove"
    collision: str = "none"


SCENARIO_DEFAULTS = ScenarioDefaults()

#: ``[experiment] seeds`` when not given: one case per grid point, seed 0.
DEFAULT_SEEDS = (0,)
#: ``[experiment] audit`` when not given: only the short audit that gates every (plant, engine) pair.
DEFAULT_AUDIT = False
#: ``[experiment] repeat_noise_free_seeds`` when not given: a noise-free case (noise_std = 0), which no seed changes,
#: runs for the experiment's first seed only (``harness.spec.cases.split_noise_free_duplicates``).
DEFAULT_REPEAT_NOISE_FREE_SEEDS = False
