"""What simxval changed in each plant: one table per plant, from the plant record stored in every case.json
(``settings.plant``, written by ``plants.spec.Plant.describe``): the normalisation's changes
(``plants.urdf_prepare``: fixed links merged, position limits removed, damping moved, meshes dropped, ...), the
joints locked, and the friction and damping policies. Also the plant's joint names, which the metrics table
uses."""

from __future__ import annotations

from typing import Any

from harness.report.style import format_value

#: The section's explanation in the report.
PLANT_CHANGES_TEXT = (
    "What simxval changed in the plant before any engine loaded it, from the plant record stored with every case "
    "(case.json, settings.plant): *normalisation* is each change made to the URDF the engines read (and the "
    "reference model), *locked* a joint fixed at a position, *friction* and *damping* what was done with the "
    "URDF's joint friction and damping. Every engine loads the same changed model."
)

_FRICTION = {
    "refuse": "none in the URDF (a URDF with joint friction is refused: friction = 'refuse')",
    "drop": "joint friction removed from the URDF (friction = 'drop')",
}


def plant_records(cases, load_record) -> dict[str, dict[str, Any]]:
    """plant name -> its stored record (case.json ``settings.plant``) from the first case of each plant that has
    one; ``load_record(case_id)`` reads a case.json (None if unreadable)."""
    found: dict[str, dict[str, Any]] = {}
    for plant, case_id in zip(cases["plant"], cases["case_id"]):
        if plant in found:
            continue
        record = load_record(case_id) or {}
        plant_record = (record.get("settings") or {}).get("plant")
        if isinstance(plant_record, dict):
            found[plant] = plant_record
    return found


def plant_changes(record: dict[str, Any]) -> list[tuple[str, str]]:
    """(what, detail) rows of one plant record: normalisation changes, locked joints, friction, damping, and the
    kept position limits and collision shapes where the plant keeps them. A locked joint, dropped friction or dropped
    damping that the normalisation already lists (with its values) is not repeated from the policies."""
    normalisation = [str(line) for line in record.get("normalisation") or []]
    rows = [("normalisation", line) for line in normalisation]

    def listed(prefix: str) -> bool:
        return any(line.startswith(prefix) for line in normalisation)

    for joint, value in (record.get("locked_joints") or {}).items():
        if not listed(f"joint {str(joint)!r} locked at"):
            rows.append(("locked", f"{joint} at {format_value(value)} rad (or m), removed from the moving joints"))
    friction = record.get("friction")
    if friction is not None and not (friction == "drop" and listed("Coulomb friction dropped")):
        rows.append(("friction", _FRICTION.get(str(friction), str(friction))))
    damping = record.get("damping") or []
    policy = record.get("damping_policy")
    if policy == "drop":
        if not listed("joint damping dropped"):
            rows.append(("damping", "joint damping removed from the URDF (damping = 'drop')"))
    elif any(float(d) for d in damping):
        rows.append(("damping", f"kept, applied by the harness as -damping * qd, damping = {format_value(damping)}"))
    else:
        rows.append(("damping", "none in the URDF"))
    if record.get("limits") == "keep":
        rows.append(("position limits", "kept (limits = 'keep')"))
    if record.get("collision") not in (None, "none"):
        rows.append(("collision", f"collision shapes kept: {record.get('collision')}"))
    if not rows:
        rows.append(("nothing", "the plant was loaded as written"))
    return rows


def plant_changes_tables(cases, load_record) -> dict[str, Any]:
    """``plant_changes_<plant>`` -> DataFrame (what, detail) for each plant of ``cases``."""
    import pandas as pd

    return {
        f"plant_changes_{plant}": pd.DataFrame(plant_changes(record), columns=["what", "detail"])
        for plant, record in plant_records(cases, load_record).items()
    }


def joint_names(records: dict[str, dict[str, Any]]) -> dict[str, list[str]]:
    """plant name -> its moving joints' names, in the order of the per-joint metrics (iae_joint1, ...)."""
    return {plant: [str(j) for j in record.get("joints") or []] for plant, record in records.items()}
