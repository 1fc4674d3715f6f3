"""The stability of the harness's explicit joint damping: :func:`check_damping` refuses a plant whose URDF damping
diverges at a time step (tau = -c q' applied before every physics step, see ``plants.urdf``)."""

from __future__ import annotations

import math

import numpy as np

from plants.spec import DampingError, Plant, PlantError

#: The largest stable c dt / m of explicit (semi-implicit Euler) damping: q'+ = (1 - c dt / m) q'.
DAMPING_STABILITY_LIMIT = 2.0


def check_damping(plant: Plant, dt: float, q=None) -> None:
    """Raise :class:`DampingError` if the plant's explicit joint damping diverges at physics time step ``dt``.

    The harness applies tau = -c q' before every physics step of ``dt`` seconds, so over one step a damped
    joint alone follows q'+ = (1 - c dt / m) q', which grows without bound when c dt / m > 2
    (``DAMPING_STABILITY_LIMIT``). ``m`` (kg m^2, or kg for a prismatic joint) is the joint's effective inertia
    from the reference model, 1 / (M^-1)_ii at ``q`` (default ``plant.q0``): the inertia the joint sees with
    every other joint free, the smallest one it can see, so the test is the strictest single-joint one. Each
    joint's c (M^-1)_ii is at most the largest eigenvalue of M^-1 C, the exact rate of the coupled system, so
    the coupled damping is checked too (``dt * lambda_max(M^-1 C) > 2``), naming the joint that dominates the
    unstable mode. Effective inertias change with q: at another pose the bound is another number.

    Args:
        plant: the plant; its ``damping`` (n,) N m s/rad (zeros with ``damping="drop"``: nothing to check).
        dt: the physics time step in s (> 0).
        q: the configuration (n,) in rad at which M(q) is taken; default ``plant.q0``.
    """
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise PlantError(f"plant {plant.name!r}: dt = {dt!r}; the time step must be a finite number > 0 (s)")
    c = plant.damping
    if not np.any(c):
        return
    m_inv = np.linalg.inv(plant.reference().mass_matrix(plant.q0 if q is None else q))
    mobility = np.diag(m_inv)
    ratio = c * dt * mobility
    worst = int(np.argmax(ratio))
    if ratio[worst] > DAMPING_STABILITY_LIMIT:
        raise _damping_error(plant, worst, dt, c[worst], 1.0 / mobility[worst], f"c dt / m = {ratio[worst]:.3g}")
    root = np.sqrt(c)
    rate, modes = np.linalg.eigh(root[:, None] * m_inv * root[None, :])
    if rate[-1] * dt > DAMPING_STABILITY_LIMIT:
        joint = int(np.argmax(np.abs(modes[:, -1])))
        raise _damping_error(
            plant,
            joint,
            dt,
            c[joint],
            1.0 / mobility[joint],
            f"with the other damped joints dt lambda_max(M^-1 C) = {rate[-1] * dt:.3g}",
        )


def _damping_error(plant: Plant, i: int, dt: float, c: float, m: float, what: str) -> DampingError:
    unit = "N s/m" if _is_prismatic(plant, plant.joints[i]) else "N m s/rad"
    inertia = "kg" if unit == "N s/m" else "kg m^2"
    return DampingError(
        f"plant {plant.name!r}: joint {plant.joints[i]!r} damping {c:g} {unit} is unstable at dt = {dt:g} s with "
        f'its inertia {m:.3g} {inertia} ({what} > {DAMPING_STABILITY_LIMIT:g}); use damping = "drop" or a '
        "smaller dt"
    )


def _is_prismatic(plant: Plant, joint: str) -> bool:
    import xml.etree.ElementTree as ET

    root = ET.fromstring(plant.prepared.texts[0])
    return any(j.get("name") == joint and j.get("type") == "prismatic" for j in root.iter("joint"))
