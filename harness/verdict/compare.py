"""The verdicts of a stored run: every group of cases that differ only in the engine, compared
(``harness.verdict.metrics.compare_group``) from what the store holds, into ``comparisons.parquet`` and
``verdicts.parquet``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from harness.results.status import WITH_TRAJECTORY, Status
from harness.results.store import CASES_TABLE, COMPARISONS_TABLE, VERDICTS_TABLE, RunFolder, StoreError
from harness.verdict.contact import write_contact_table


@dataclass
class StoredRun:
    """What the comparison reads of a stored case: status, divergence time and positions (K, n) rad."""

    status: str
    status_time: float | None
    t: np.ndarray
    q: np.ndarray
    message: str = ""


def compare_results(out: str | Path) -> list[dict[str, Any]]:
    """Cross-validate every group of stored cases; writes comparisons.parquet, verdicts.parquet and, for a run
    with joint-limit scenarios, contact.parquet (``harness.verdict.contact``), so ``simxval run`` and ``simxval
    report`` derive the same verdicts.

    A case whose trajectory is missing, altered or unreadable takes part with status ``"unreadable"``, so its
    group's verdict is "unknown" (never a disagreement made of NaN). Each verdict row also says how many time
    samples were compared (``samples``), what the controller did
    (``outcome``: ``harness.verdict.metrics.group_outcome``),
    what the experiment declared for it (``expected``: the controller's ``expect`` in experiment.json, "" for none)
    and whether they match (``as_expected``: True / False, NA without a declaration or an outcome)."""
    import pandas as pd

    from harness.verdict.metrics import (
        OUTCOME_UNKNOWN,
        VERDICT_METRICS,
        Tolerances,
        compare_group,
        expectations,
        expected_outcome,
    )

    folder = RunFolder(out)
    cases = folder.read_table(CASES_TABLE)
    info = folder.experiment_info() or {}
    tolerances = info.get("scenario_tolerances", {})
    declared = expectations(info.get("controllers"))
    pair_rows, verdict_rows = [], []
    groups: dict[Any, list[dict[str, Any]]] = {}  # group id -> its rows, groups in order of first appearance
    for record in cases.to_dict("records"):  # plain dicts: pandas' per-row access was 0.3 s of a 200-case sweep
        groups.setdefault(record["group_id"], []).append(record)
    for group_id, group in groups.items():
        first = group[0]
        tol = Tolerances(**tolerances.get(first["scenario"], {}))
        stored, metrics, tracked = {}, {}, {}
        for row in group:
            status, t, q, message = row["status"], np.zeros(0), np.zeros((0, 1)), row["message"]
            if status in WITH_TRAJECTORY and len(group) > 1:  # a single-engine group has nothing to compare
                try:
                    t, q, _ = folder.load_positions(row["case_id"])
                except StoreError as exc:
                    status, message = Status.UNREADABLE, str(exc)
            status_time = row["status_time"] if pd.notna(row["status_time"]) else None
            stored[row["engine"]] = StoredRun(status, status_time, t, q, message)
            metrics[row["engine"]] = {k: float(row[k]) for k in VERDICT_METRICS if k in row and pd.notna(row[k])}
            tracked[row["engine"]] = row["tracking"] if "tracking" in row and pd.notna(row["tracking"]) else None
        comparison = compare_group(str(group_id), stored, metrics, tol, tracked=tracked)
        label = {
            "group_id": group_id,
            "scenario": first["scenario"],
            "plant": first["plant"],
            "controller": first["controller"],
            "grid_point": first["grid_point"],
            "torque_limits": first["torque_limits"],
            "noise_std": first["noise_std"],
            "seed": first["seed"],
        }
        for pair in comparison.pairs:
            pair_rows.append({**label, **pair})
        expected = expected_outcome(
            declared.get(str(first["controller"])), str(first["scenario"]), json.loads(first["grid_point"] or "{}")
        )
        verdict_rows.append(
            {
                **label,
                "engines": ",".join(comparison.engines),
                "statuses": ",".join(f"{e}={s}" for e, s in comparison.statuses.items()),
                "worst_pair": comparison.worst_pair,
                "worst_q_dev": comparison.worst_q_dev,
                "q_tolerance": tol.q_max_dev,
                "samples": comparison.samples,
                "worst_metric_spread": max((v for v in comparison.spreads.values() if math.isfinite(v)), default=0.0),
                "verdict": comparison.verdict,
                "engine_independent": comparison.engine_independent,
                "outcome": comparison.outcome,
                "expected": expected,
                "as_expected": (
                    None if not expected or comparison.outcome == OUTCOME_UNKNOWN else comparison.outcome == expected
                ),
                "reasons": "; ".join(comparison.reasons),
            }
        )
    verdicts = pd.DataFrame(verdict_rows)
    if not verdicts.empty:
        verdicts["engine_independent"] = verdicts["engine_independent"].astype("boolean")
        verdicts["as_expected"] = verdicts["as_expected"].astype("boolean")
        verdicts["samples"] = verdicts["samples"].astype("int64")
    folder.write_table(COMPARISONS_TABLE, pd.DataFrame(pair_rows))
    folder.write_table(VERDICTS_TABLE, verdicts)
    write_contact_table(out)  # the joint-limit verdicts (contact.parquet); nothing for a run without limit scenarios
    return verdict_rows
