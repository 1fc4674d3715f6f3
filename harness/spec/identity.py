"""What names a case and a plant the same on every machine: the canonical hash, the id scheme, and the plant digest.

Nothing here hashes a float the code derived from the model (its last bits depend on the BLAS kernel): the digests
read the user's URDF as written and the declared fields, and the few derived numbers that remain (a built-in
constraint's anchor from forward kinematics) are rounded first (:func:`rounded`).
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from pathlib import Path
from typing import Any, Mapping

#: The version of what a case means (how declared values are resolved, how a plant is normalised), hashed into
#: every id so a change of semantics never reuses an old id. 2: ids hash the declared inputs, never a derived float.
ID_SCHEME = 2


def digest(obj: Any) -> str:
    """16 hex digits of the SHA-256 of ``obj`` as canonical JSON (sorted keys, no spaces)."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True, separators=(",", ":")).encode()).hexdigest()[:16]


def rounded(obj: Any, decimals: int = 12) -> Any:
    """``obj`` (JSON-like) with every float rounded to ``decimals`` decimals: for the few derived numbers an id must
    still hash (a built-in constraint's anchor from forward kinematics, 8e-19 m where the exact answer is 0)."""
    if isinstance(obj, float):
        return round(obj, decimals) + 0.0 if math.isfinite(obj) else obj
    if isinstance(obj, Mapping):
        return {key: rounded(value, decimals) for key, value in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [rounded(value, decimals) for value in obj]
    return obj


def safe_name(text: str) -> str:
    """``text`` as a file or folder name: letters, digits, ``._-`` kept, anything else replaced, and a short
    hash appended when anything changed, so two names never map to one file (``"a/b"`` -> ``"a_b-3f2c..."``)."""
    slug = re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("._-")[:80] or "unnamed"
    return slug if slug == text else f"{slug}-{digest(text)[:8]}"


#: Plant fields added after case ids were first published: left out of the digest at their default, so a case
#: keeps its id (and --resume its results) across versions.
_LATER_PLANT_FIELDS = {"friction": "refuse", "damping_policy": "keep"}

#: The fields of ``Plant.describe()`` in 0.1 (id scheme 1).
_SCHEME1_PLANT_FIELDS = (
    "name",
    "joints",
    "torque_limits",
    "q0",
    "qd0",
    "constraints",
    "locked_joints",
    "friction",
    "damping",
    "normalisation",
)


def _description(plant) -> dict[str, Any]:
    """``plant.describe()`` without its URDF path and without the later fields left at their defaults."""
    description = plant.describe()
    description.pop("urdf", None)
    for key, default in _LATER_PLANT_FIELDS.items():
        if description.get(key) == default:
            description.pop(key)
    return description


def plant_digest(plant) -> str:
    """A hash of everything that defines a plant: the content of the user's URDF, the spec's declared fields
    (joints, torque limits, q0, locked joints, friction policy, constraints) and :data:`ID_SCHEME` (the code's
    version of the normalisation), so a case id changes when the model does, not when a path does.

    The normalised URDFs are NOT hashed: they hold inertias merged and rotated with numpy, whose last bits depend on
    the BLAS kernel (pendulum3's normalised file differed between OPENBLAS_CORETYPE=Prescott and Haswell). The one
    derived part of a spec, a constraint's anchor computed by forward kinematics, is hashed rounded to 1e-12 (m)."""
    description = _description(plant)
    for key in ("normalisation", "damping"):  # what the code derives from the file
        description.pop(key, None)
    description["constraints"] = rounded(description.get("constraints", []))
    source = hashlib.sha256(Path(plant.urdf).read_bytes()).hexdigest()[:16]
    return digest({"id_scheme": ID_SCHEME, "urdf_sha256": source, **description})


def plant_source(plant, *, registered: bool) -> dict[str, Any]:
    """How to rebuild ``plant`` on any machine that has its files (``ScenarioSpec.build_plant``): a registered
    plant by name, a URDF plant by ``Plant.source()`` (the file's absolute path and SHA-256 and every option of
    ``Plant.from_urdf`` it was loaded with)."""
    return {"registered": plant.name} if registered else plant.source()


def legacy_plant_digest(plant) -> str:
    """The plant digest of id scheme 1 (0.1: the normalised URDF text, exact), by which a folder written then
    names its cases (``harness.spec.cases.CaseSpec.legacy_ids``)."""
    description = _description(plant)
    for key in [k for k in description if k not in _SCHEME1_PLANT_FIELDS]:
        description.pop(key)
    prepared = plant.prepared
    texts = [
        re.sub(r">\s+<", "><", path.read_text().strip()) for path in (prepared.reference_path, prepared.engine_path)
    ]
    return digest({"urdf": hashlib.sha256("".join(texts).encode()).hexdigest()[:16], **description})
