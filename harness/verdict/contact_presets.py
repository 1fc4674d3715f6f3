"""The band quantities across contact presets (issue 21): a scenario declared again with another
``engine_settings.contact_preset`` (a *preset sibling*, :func:`preset_siblings`, paired as
:func:`harness.verdict.contact_common.finer_scenarios` pairs a finer step) widens each band row of those quantities
(:data:`PRESET_BAND_QUANTITIES`) to the range across engines *and* presets, and adds one row per family and quantity
(engine ``"all"``) with that range, each engine's value per preset, and the engines the preset moves (the setting
named: :data:`PRESET_SETTINGS`).

Measured (``simxval run contact``, 1 ms; rebound as a fraction of the impact speed, rigid / default):

- ball_drop: DART 3.36e-4 / 3.36e-4, Drake 3.01e-3 / 3.01e-3, MuJoCo 0.152 / 0.128, PyBullet 0 / 8e-17: the band
  0 .. 0.152, moved by the preset on MuJoCo only.
- limit_strike: DART 7.9e-10 / 7.9e-10, Drake 3.1e-15 / 3.1e-15, MuJoCo 0.050 / 0.124, PyBullet 0.160 / 0.040
  (its global erp 0.8 against 0.2): the band 3.1e-15 .. 0.160, moved on MuJoCo and PyBullet.
"""

from __future__ import annotations

import json
import math
from typing import Any, Iterable, Mapping

from harness.verdict.contact_common import BAND_SETTING, GROUP_ENGINE, KIND_BAND, contact_row

#: The band quantities judged across presets.
PRESET_BAND_QUANTITIES = ("rebound",)
#: Scenario keys that may differ between preset siblings (besides ``engine_settings.contact_preset``).
PRESET_KEYS = ("name", "description")
#: The preset a scenario without ``engine_settings.contact_preset`` runs at (``EngineSettings.contact_preset``).
DEFAULT_PRESET = "rigid"
#: A band value moves with the preset when the presets' values differ by more than this (its unit: the rebound is a
#: fraction of the impact speed; DART's and Drake's differ by < 1e-12 between presets, MuJoCo's and PyBullet's by
#: 0.02 to 0.12).
PRESET_MOVE = 1e-3
#: What the "rigid" preset sets against each engine's own defaults (the "default" preset), per engine: the setting
#: that moves a band quantity on that engine (each engine's settings record has the values).
PRESET_SETTINGS = {
    "mujoco": "solref (2 dt, 1) and solimp 0.9999 (MuJoCo's own: (0.02, 1), 0.9-0.95)",
    "pybullet": "the global erp 0.8 and contactSlop 0 (PyBullet's own: erp 0.2, contactSlop 1e-5 m)",
    "dart": "the joint limits' ERP 0.8 and the PGS contact solver (DART's own: ERP 0.01, Dantzig with PGS fallback)",
    "drake": "nothing (SAP's limit constraints and the default point stiffness: both presets are the same)",
}


def scenario_preset(scenario: Mapping[str, Any]) -> str:
    """The contact preset a declared scenario runs at."""
    settings = scenario.get("engine_settings") or {}
    return str(settings.get(BAND_SETTING, DEFAULT_PRESET)) if isinstance(settings, Mapping) else DEFAULT_PRESET


def preset_siblings(scenarios: Iterable[Mapping[str, Any]]) -> dict[str, dict[str, str]]:
    """scenario name -> {preset: scenario name} of its family: the scenarios declared alike but for PRESET_KEYS and
    ``engine_settings.contact_preset`` (only families with more than one preset; the first declared of each preset)."""

    def rest(s: Mapping[str, Any]) -> str:
        kept = {k: v for k, v in s.items() if k not in PRESET_KEYS}
        settings = dict(kept.pop("engine_settings", None) or {})
        settings.pop(BAND_SETTING, None)
        if settings:
            kept["engine_settings"] = settings
        return json.dumps(kept, sort_keys=True, default=str)

    families: dict[str, dict[str, str]] = {}
    for s in scenarios:
        families.setdefault(rest(s), {}).setdefault(scenario_preset(s), str(s["name"]))
    return {name: family for family in families.values() if len(family) > 1 for name in family.values()}


def preset_band_rows(rows: list[dict[str, Any]], scenarios: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Widen the PRESET_BAND_QUANTITIES rows of ``rows`` (contact.parquet rows, in place) whose scenario has preset
    siblings to the range across the family's engines and presets, and return the family rows to add."""
    siblings = preset_siblings(scenarios)
    added: list[dict[str, Any]] = []
    done: set[tuple] = set()
    for row in rows:
        family = siblings.get(row["scenario"])
        if family is None or row["quantity"] not in PRESET_BAND_QUANTITIES or row["engine"] == GROUP_ENGINE:
            continue
        key = (tuple(sorted(family.items())), row["quantity"], row["controller"], row["grid_point"])
        if key in done:
            continue
        done.add(key)
        members = [
            r
            for r in rows
            if r["scenario"] in family.values()
            and (r["quantity"], r["controller"], r["grid_point"]) == key[1:]
            and r["engine"] != GROUP_ENGINE
        ]
        added.append(_family_row(members, family))
    return added


def _family_row(members: list[dict[str, Any]], family: Mapping[str, str]) -> dict[str, Any]:
    """Widen ``members`` (one band quantity's rows over a preset family) to their range and return the family row."""
    preset_of = {name: preset for preset, name in family.items()}
    values: dict[str, dict[str, float]] = {}
    for r in members:
        if r["value"] is not None and math.isfinite(r["value"]):
            values.setdefault(r["engine"], {})[preset_of[r["scenario"]]] = float(r["value"])
    finite = [v for by_preset in values.values() for v in by_preset.values()]
    low, high = (min(finite), max(finite)) if finite else (None, None)
    moved = {
        e: by_preset
        for e, by_preset in values.items()
        if len(by_preset) > 1 and max(by_preset.values()) - min(by_preset.values()) > PRESET_MOVE
    }
    presets = " / ".join(family)
    moved_by = "; ".join(f"{BAND_SETTING} on {e}: {PRESET_SETTINGS.get(e, 'its preset')}" for e in sorted(moved))
    for r in members:
        r["band_low"], r["band_high"] = low, high
        r["moved_by"] = moved_by or r["moved_by"]
        r["note"] = f"{r['note']}; band across engines and presets ({presets})"
    per_engine = ", ".join(
        f"{e} " + " / ".join(f"{by_preset[p]:.3g}" if p in by_preset else "-" for p in family)
        for e, by_preset in sorted(values.items())
    )
    first = members[0]
    row = contact_row(
        f"{first['quantity']}_across_presets",
        KIND_BAND,
        GROUP_ENGINE,
        None if high is None else high - low,
        first["unit"],
        band_low=low,
        band_high=high,
        moved_by=moved_by or "nothing: no engine's value moves with the preset",
        note=f"range across engines and presets ({presets}: {', '.join(family.values())}); per engine {presets}: "
        f"{per_engine}; moved by the preset on {', '.join(sorted(moved)) or 'no engine'}",
    )
    return {
        **row,
        "scenario": family[DEFAULT_PRESET] if DEFAULT_PRESET in family else first["scenario"],
        "controller": first["controller"],
        "grid_point": first["grid_point"],
        "dt": first["dt"],
    }
