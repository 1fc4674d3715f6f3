"""The report's tables, as DataFrames from stored files only: the model audit, the model check, the metrics
(engines as columns), the verdicts, the case statuses and a stored convergence study; and the provenance block."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from harness.report.figures import FigureOut
from harness.report.style import format_value, significant
from harness.results.store import (
    AUDIT_FILE,
    CONVERGE_FIGURE,
    CONVERGE_FOLDER,
    CONVERGE_RECORD,
    MODEL_CHECK_FILE,
    VERDICTS_TABLE,
    RunFolder,
    is_regular_file,
    read_json,
)

#: Metrics shown in the engines-as-columns table, with their units ("" when the metric is a label).
TABLE_METRICS = {
    "iae": "rad s",
    "final_error": "rad",
    "tracking": "",
    "overshoot_pct": "%",
    "rise_time": "s",
    "settling_time": "s",
    "peak_torque": "N m",
    "rms_torque": "N m",
    "time_saturated": "s",
    "max_constraint_violation": "m or rad",
}
#: Significant digits of each metric in report.md and report.html (tables/*.csv keep every digit). The rule:
#: times to 4 (a 1 ms step in a run of seconds), integrals and torques to 4, errors and percentages to 3, the
#: constraint violation (a magnitude near zero) to 2. Engines that agree to more digits than shown read as equal
#: here; the verdict table compares them at full precision.
METRIC_DIGITS = {
    "iae": 4,
    "iae_joint": 4,
    "final_error": 3,
    "overshoot_pct": 3,
    "rise_time": 4,
    "settling_time": 4,
    "peak_torque": 4,
    "rms_torque": 4,
    "time_saturated": 4,
    "max_constraint_violation": 2,
}
#: The metrics table's explanation in the report.
METRICS_TEXT = (
    "One row per case group and metric, engines as columns; per-joint IAE rows are named by the plant's joints. "
    "Significant digits per metric: times, IAE and torques 4, errors and overshoot 3, constraint violation 2 "
    "(tables/metrics.csv keeps every digit)."
)


def tables(out: Path, cases, joints: dict[str, list[str]] | None = None) -> dict[str, Any]:
    """The report's tables as DataFrames: audit, model check, metrics (engines as columns; ``joints``: plant ->
    joint names, for the per-joint IAE rows), verdicts, statuses."""
    import pandas as pd

    result: dict[str, Any] = {}
    audit_rows = read_json(out / AUDIT_FILE)
    if isinstance(audit_rows, list) and audit_rows and all(isinstance(row, dict) for row in audit_rows):
        audit = pd.DataFrame(audit_rows)
        keep = [
            c
            for c in (
                "plant",
                "engine",
                "mass_rel_err",
                "bias_rel_err",
                "qdd_rel_err",
                "constrained_qdd_rel_err",
                "constraint_formulation_rel_err",
                "error",
            )
            if c in audit
        ]
        result["audit"] = audit[keep]
    checks = read_json(out / MODEL_CHECK_FILE)
    if isinstance(checks, list) and checks and all(isinstance(row, dict) for row in checks):
        frame = pd.DataFrame(checks)
        columns = [c for c in ("plant", "engine", "ok", "mass_rel_err", "bias_rel_err", "qdd_rel_err") if c in frame]
        result["model_check"] = frame[columns]
    metrics = [m for m in TABLE_METRICS if m in cases and not cases[m].isna().all()]
    if metrics:
        result["metrics"] = _metrics_table(cases, metrics, joints or {})
    if metrics and is_regular_file(out / VERDICTS_TABLE):
        verdicts = RunFolder(out).read_table(VERDICTS_TABLE)
        if not verdicts.empty and "group_id" in verdicts:
            labels = cases.drop_duplicates("group_id").set_index("group_id")
            verdicts["variant"] = [labels["variant"].get(g, "") for g in verdicts["group_id"]]
            verdicts["setting"] = [labels["setting"].get(g, "") for g in verdicts["group_id"]]
            verdicts = verdicts.rename(columns={"reasons": "decided by"})
            shown = [
                "scenario",
                "variant",
                "setting",
                "seed",
                "verdict",
                "outcome",
                "expected",
                "decided by",
                "statuses",
                "worst_pair",
                "worst_q_dev",
                "q_tolerance",
                "samples",
            ]  # outcome, expected and samples are absent from verdicts stored before they existed
            result["verdicts"] = verdicts[[c for c in shown if c in verdicts.columns]]
    result["status"] = cases.groupby(["engine", "status"]).size().unstack(fill_value=0).reset_index()
    return result


def _metrics_table(cases, metrics: list[str], joints: dict[str, list[str]]):
    """Engines as columns, one row per case group and metric (the per-joint IAE after the total, named by the
    plant's joints)."""
    index = ["scenario", "variant", "setting", "seed"]
    per_joint = sorted((c for c in cases.columns if c.startswith("iae_joint")), key=lambda c: int(c[9:] or 0))
    columns = [c for m in metrics for c in ([m, *per_joint] if m == "iae" else [m])]
    long = cases.melt(id_vars=[*index, "plant", "engine"], value_vars=columns, var_name="metric")
    names = [_metric_label(m, plant, joints) for m, plant in zip(long["metric"], long["plant"])]
    keep = [name is not None for name in names]
    long = long[keep].assign(metric=[name for name in names if name is not None])
    long["value"] = long["value"].astype(object)
    wide = long.pivot_table(
        index=[*index, "metric"], columns="engine", values="value", aggfunc="first", sort=False, dropna=False
    )
    wide.columns.name = None
    return wide.reset_index()


def _metric_label(metric: str, plant: str, joints: dict[str, list[str]]) -> str | None:
    """The metric's row label: "iae (rad s)", "iae <joint name> (rad s)" for iae_joint<i> (None past the plant's
    joints)."""
    if metric.startswith("iae_joint"):
        names = joints.get(plant)
        i = int(metric[9:]) - 1
        if names is not None and i >= len(names):
            return None
        return f"iae {names[i] if names else metric[4:]} (rad s)"
    return f"{metric} ({TABLE_METRICS[metric]})" if TABLE_METRICS[metric] else metric


def _digits_of(label: str) -> int | None:
    """The significant digits of a metrics-table row label (see METRIC_DIGITS), None for a label metric."""
    key = label.split(" ", 1)[0]
    if key == "iae" and not label.startswith("iae (rad s)"):
        key = "iae_joint"
    return METRIC_DIGITS.get(key)


def rounded_metrics(frame):
    """The metrics table as text, every number to its metric's significant digits (METRIC_DIGITS)."""
    shown = frame.astype(object).copy()
    engines = [c for c in frame.columns if c not in ("scenario", "variant", "setting", "seed", "metric")]
    digits = [_digits_of(label) for label in frame["metric"]]
    for engine in engines:
        shown[engine] = [v if d is None else significant(v, d) for v, d in zip(frame[engine], digits)]
    return shown


def convergence_section(out: Path) -> tuple[dict[str, Any], FigureOut | None]:
    """The tables of the convergence study stored in ``out/converge`` (``simxval converge --out OUT/converge``):
    ``convergence`` (one row per engine) and ``convergence_pairs`` (the cross-engine gaps), and its log-log figure;
    ({}, None) without a study."""
    import pandas as pd

    converge_dir = out / CONVERGE_FOLDER
    study = read_json(converge_dir / CONVERGE_RECORD)
    if not (isinstance(study, dict) and isinstance(study.get("engines"), list)):
        return {}, None
    keep = ["engine", "integrator", "status", "order", "residual", "residual_romberg", "numerical"]
    rows = pd.DataFrame(study["engines"])
    found = {"convergence": rows[[c for c in keep if c in rows]]}
    if study.get("pairs"):
        found["convergence_pairs"] = pd.DataFrame(study["pairs"])
    if not is_regular_file(converge_dir / CONVERGE_FIGURE):
        return found, None
    label = (study.get("case") if isinstance(study.get("case"), dict) else {}).get("label", "")
    figure = FigureOut(
        f"Time-step convergence: {label}".rstrip(": "),
        converge_dir / CONVERGE_FIGURE,
        "Each engine's gap to the continuous reference against the time step (log-log).",
    )
    return found, figure


def _provenance(out: Path, cases, records: dict[str, Any] | None = None) -> dict[str, Any]:
    """The engines' settings, the provenance, the seeds and how the cases ran (``records``: case_id -> case.json,
    read here when not given)."""
    if records is None:
        records = {c: RunFolder(out).load_record(c) for c in cases["case_id"]}
    info: dict[str, Any] = {"engines": {}}
    for engine, group in cases.groupby("engine"):
        for case_id in group["case_id"]:
            record = records.get(case_id)
            if record and "settings" in record:
                info["engines"][engine] = record["settings"]["engine"]
                info.setdefault("provenance", record.get("provenance"))
                break
    info["seeds"] = sorted(int(s) for s in cases["seed"].unique())
    info["execution"] = _execution(cases, records)
    return info


def _execution(cases, records: dict[str, Any]) -> dict[str, Any]:
    """Which loop ran the cases (``settings.loop.batch`` of each case.json): per path ("vectorised": a controller's
    batch form in ``harness.simulate_batch``; "per-case": its scalar form, in a batch or alone through
    ``harness.simulate``) the number of cases, and the batch sizes seen."""
    paths: dict[str, int] = {}
    sizes: set[int] = set()
    for case_id in cases["case_id"]:
        record = records.get(case_id)
        batch = ((record or {}).get("settings") or {}).get("loop", {}).get("batch")
        if not isinstance(batch, dict):
            paths["not run"] = paths.get("not run", 0) + 1
            continue
        paths[str(batch.get("path"))] = paths.get(str(batch.get("path")), 0) + 1
        sizes.add(int(batch.get("size", 1)))
    return {"cases_by_path": dict(sorted(paths.items())), "batch_sizes": sorted(sizes)}


def _fmt(value: Any) -> str:
    if isinstance(value, (float, np.floating)):
        return format_value(value)
    if isinstance(value, (list, tuple, np.ndarray)):
        return format_value(value)
    return str(value)
