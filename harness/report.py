"""The report: Markdown and HTML with tables (pandas) and figures (matplotlib), from stored results only.

``write_report(out_dir)`` reads ``cases.parquet``, ``verdicts.parquet``, ``comparisons.parquet``,
``audit.json`` and the per-case trajectories, so a report can be regenerated without rerunning anything.
"""

from __future__ import annotations

import json
from html import escape
from pathlib import Path
from typing import Any

import numpy as np

from harness.experiments import safe_name
from harness.store import CASES_TABLE, VERDICTS_TABLE, WITH_TRAJECTORY, RunFolder, StoreError, read_json, write_atomic

#: Metrics shown in the engines-as-columns table, with their units.
TABLE_METRICS = {
    "iae": "rad s",
    "final_error": "rad",
    "overshoot_pct": "%",
    "rise_time": "s",
    "settling_time": "s",
    "peak_torque": "N m",
    "rms_torque": "N m",
    "time_saturated": "s",
    "max_constraint_violation": "m or rad",
}

_LINESTYLES = ["-", ":", "--", "-.", (0, (1, 1)), (0, (5, 1)), (0, (3, 1, 1, 1))]

#: Okabe & Ito's colour-blind-safe palette (Color Universal Design), black last.
OKABE_ITO = ("#0072B2", "#E69F00", "#009E73", "#D55E00", "#CC79A7", "#56B4E9", "#F0E442", "#000000")
#: Line styles told apart in print and by colour-blind readers: one per engine or engine pair.
ENGINE_LINESTYLES = ("-", "--", ":", "-.", (0, (5, 1, 1, 1, 1, 1)), (0, (1, 3)), (0, (8, 2)))


def _variant(row) -> str:
    point = json.loads(row["grid_point"]) if isinstance(row["grid_point"], str) else {}
    params = json.loads(row["params"]) if isinstance(row["params"], str) else {}
    label = row["controller"]
    if "gamma" in params and row["controller_type"] in ("model_free", "constrained_model_free"):
        label += f" γ={params['gamma']:.3g}"
    for key, value in sorted(point.items()):
        if key != "gamma_fraction":
            label += f" {key}={value:g}" if isinstance(value, (int, float)) else f" {key}={value}"
    if row.get("noise_std", 0):
        label += f" noise={row['noise_std']:g}"
    return label


def _limits_label(value: str) -> str:
    return {"none": "no torque limits", "plant": "torque limits (plant)"}.get(value, f"torque limits {value} N m")


def _load(out: Path):
    folder = RunFolder(out)
    cases = folder.read_table(CASES_TABLE)
    cases["variant"] = [_variant(row) for _, row in cases.iterrows()]
    trajectories = {}
    for case_id, status in zip(cases["case_id"], cases["status"]):
        if status not in WITH_TRAJECTORY:
            continue
        try:
            t, q, _ = folder.load_positions(case_id)
        except StoreError:  # missing or damaged: the verdict table says so; the figures leave it out
            continue
        trajectories[case_id] = (t, q)
    return cases, trajectories


def _spec(out: Path, case_id: str) -> dict[str, Any]:
    record = RunFolder(out).load_record(case_id)
    return {} if record is None else record["spec"]


def _step_joint(spec: dict[str, Any]) -> int:
    scenario = spec["scenario"]
    return int(np.argmax(np.abs(np.array(scenario["target"]) - np.array(scenario["q0"]))))


def figure_step_responses(out: Path, cases, trajectories, scenario: str) -> Path | None:
    """Fig. 1 style: position error of the stepped joint; rows = engines, columns = torque-limit settings."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sub = cases[cases["scenario"] == scenario]
    if sub.empty:
        return None
    engines = sorted(sub["engine"].unique())
    limits = list(dict.fromkeys(sub["torque_limits"]))
    first = _spec(out, sub.iloc[0]["case_id"])
    if not first:  # the case folders are gone: no record of the step
        return None
    joint = _step_joint(first)
    fig, axes = plt.subplots(len(engines), len(limits), figsize=(6.0 * len(limits), 2.8 * len(engines) + 0.6), sharex=True, squeeze=False)
    variants = list(dict.fromkeys(sub["variant"]))
    model_free = [v for v in variants if "computed" not in v]
    colors = {v: plt.cm.plasma(0.05 + 0.75 * i / max(len(model_free) - 1, 1)) for i, v in enumerate(model_free)}
    colors.update({v: "black" for v in variants if "computed" in v})
    for r, engine in enumerate(engines):
        for c, limit in enumerate(limits):
            ax = axes[r][c]
            rows = sub[(sub["engine"] == engine) & (sub["torque_limits"] == limit)]
            for i, (_, row) in enumerate(rows.iterrows()):
                if row["case_id"] not in trajectories:
                    continue
                t, q = trajectories[row["case_id"]]
                target = first["scenario"]["target"][joint] if row["group_id"] == sub.iloc[0]["group_id"] else \
                    _spec(out, row["case_id"])["scenario"]["target"][joint]
                style = "-" if row["controller_type"] == "computed_torque" else ":"
                label = row["variant"] + ("" if row["status"] == "ok" else f" ({row['status']})")
                ax.plot(t, q[:, joint] - target, linestyle=style, color=colors[row["variant"]], linewidth=1.6, label=label)
            ax.axhline(0.0, color="grey", linewidth=0.6)
            ax.set_title(f"{engine}: {_limits_label(limit)}", fontsize=10)
            ax.set_ylabel(f"joint {joint + 1} error (rad)")
            ax.grid(True, alpha=0.3)
            if r == len(engines) - 1:
                ax.set_xlabel("time (s)")
    handles, labels = axes[0][0].get_legend_handles_labels()
    if labels:
        fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 5), fontsize=9, frameon=False)
    fig.suptitle(f"{scenario}: step response of joint {joint + 1} per engine\n(solid: computed torque, dotted: model-free)", fontsize=11)
    fig.tight_layout(rect=(0, 0.06 + 0.01 * (len(labels) // 5), 1, 0.95))
    path = out / f"step_response_{safe_name(scenario)}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def figure_deviation(out: Path, cases, trajectories, scenario: str) -> Path | None:
    """Largest cross-engine deviation max_j |q_a - q_b| over time, one line per engine pair and variant."""
    import itertools

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sub = cases[(cases["scenario"] == scenario) & (cases["status"] == "ok")]
    if sub["engine"].nunique() < 2:
        return None
    limits = list(dict.fromkeys(sub["torque_limits"]))
    pairs = sub["engine"].nunique() * (sub["engine"].nunique() - 1) // 2
    legend_rows = (sub["variant"].nunique() * pairs + 2) // 3
    height = 4.2 + 0.2 * legend_rows
    fig, axes = plt.subplots(1, len(limits), figsize=(6.5 * len(limits), height), squeeze=False, sharey=True)
    for c, limit in enumerate(limits):
        ax = axes[0][c]
        part = sub[sub["torque_limits"] == limit]
        for i, (variant, group) in enumerate(part.groupby("variant", sort=False)):
            by_engine = {row["engine"]: row["case_id"] for _, row in group.iterrows() if row["case_id"] in trajectories}
            for j, (a, b) in enumerate(itertools.combinations(sorted(by_engine), 2)):
                t, qa = trajectories[by_engine[a]]
                _, qb = trajectories[by_engine[b]]
                k = min(len(qa), len(qb))
                dev = np.max(np.abs(qa[:k] - qb[:k]), axis=1)
                ax.semilogy(t[:k], np.maximum(dev, 1e-17), linestyle=_LINESTYLES[j % len(_LINESTYLES)], color=plt.cm.tab10(i % 10), linewidth=1.2, label=f"{variant}: {a} vs {b}")
        ax.set_title(f"{scenario}: {_limits_label(limit)}", fontsize=10)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("max over joints |q_a - q_b| (rad)")
        ax.grid(True, which="both", alpha=0.3)
    handles, labels = axes[0][0].get_legend_handles_labels()
    if labels:
        fig.legend(handles, labels, loc="lower center", ncol=3, fontsize=7, frameon=False)
    fig.suptitle(f"{scenario}: cross-engine deviation\n(1e-17 rad floor = identical)", fontsize=11)
    fig.tight_layout(rect=(0, min((0.2 * legend_rows + 0.25) / height, 0.6), 1, 0.9))
    path = out / f"deviation_{safe_name(scenario)}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def figure_constraints(out: Path, cases, scenario: str) -> Path | None:
    """||phi(q)|| over time per engine and variant, for constrained scenarios."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pandas as pd

    folder = RunFolder(out)
    sub = cases[cases["scenario"] == scenario]
    if "max_constraint_violation" not in sub or sub["max_constraint_violation"].isna().all():
        return None
    variants = list(dict.fromkeys(sub["variant"]))
    fig, axes = plt.subplots(1, len(variants), figsize=(5.5 * len(variants), 3.6), squeeze=False, sharey=True)
    for c, variant in enumerate(variants):
        ax = axes[0][c]
        for i, (_, row) in enumerate(sub[sub["variant"] == variant].iterrows()):
            if row["status"] not in WITH_TRAJECTORY:
                continue
            try:
                frame = folder.load_trajectory(row["case_id"], columns=["t", "joint", "constraint_violation"])
            except StoreError:
                continue
            first = frame.drop_duplicates("t")
            ax.semilogy(first["t"], np.maximum(first["constraint_violation"], 1e-17), color=plt.cm.tab10(i), label=row["engine"])
        ax.set_title(f"{scenario}: {variant}", fontsize=10)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("constraint violation ||phi(q)|| (m)")
        ax.grid(True, which="both", alpha=0.3)
        if ax.get_legend_handles_labels()[1]:
            ax.legend(fontsize=8)
    fig.tight_layout()
    path = out / f"constraints_{safe_name(scenario)}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def tables(out: Path, cases) -> dict[str, Any]:
    """The report's tables as DataFrames: audit, metrics (engines as columns), verdicts, statuses."""
    import pandas as pd

    result: dict[str, Any] = {}
    audit_path = out / "audit.json"
    if audit_path.exists():
        audit = pd.DataFrame(json.loads(audit_path.read_text()))
        keep = [c for c in ("plant", "engine", "mass_rel_err", "bias_rel_err", "qdd_rel_err", "constrained_qdd_rel_err",
                            "constraint_formulation_rel_err", "error") if c in audit]
        result["audit"] = audit[keep]
    checks = read_json(out / "model_check.json")
    if checks:
        result["model_check"] = pd.DataFrame(checks)[["plant", "engine", "ok", "mass_rel_err", "bias_rel_err", "qdd_rel_err"]]
    metrics = [m for m in TABLE_METRICS if m in cases]
    if not metrics:
        result["status"] = cases.groupby(["engine", "status"]).size().unstack(fill_value=0).reset_index()
        return result
    long = cases.melt(id_vars=["scenario", "variant", "torque_limits", "engine"], value_vars=metrics, var_name="metric")
    long["metric"] = [f"{m} ({TABLE_METRICS[m]})" for m in long["metric"]]
    wide = long.pivot_table(index=["scenario", "variant", "torque_limits", "metric"], columns="engine", values="value", aggfunc="first", sort=False)
    wide.columns.name = None
    result["metrics"] = wide.reset_index()
    verdict_path = out / VERDICTS_TABLE
    if verdict_path.exists():
        verdicts = pd.read_parquet(verdict_path)
        if not verdicts.empty:
            names = cases.drop_duplicates("group_id").set_index("group_id")["variant"]
            verdicts.insert(1, "variant", [names.get(g, "") for g in verdicts["group_id"]])
            result["verdicts"] = verdicts[["scenario", "variant", "torque_limits", "noise_std", "seed", "statuses", "worst_pair",
                                           "worst_q_dev", "q_tolerance", "verdict", "reasons"]]
    result["status"] = cases.groupby(["engine", "status"]).size().unstack(fill_value=0).reset_index()
    return result


def _provenance(out: Path, cases) -> dict[str, Any]:
    info: dict[str, Any] = {"engines": {}}
    for engine, group in cases.groupby("engine"):
        for case_id in group["case_id"]:
            record = RunFolder(out).load_record(case_id)
            if record and "settings" in record:
                info["engines"][engine] = record["settings"]["engine"]
                info.setdefault("provenance", record.get("provenance"))
                break
    seeds = sorted(int(s) for s in cases["seed"].unique())
    info["seeds"] = seeds
    return info


def _fmt(value: Any) -> str:
    if isinstance(value, (float, np.floating)):
        if np.isnan(value):
            return "-"
        return f"{value:.3g}" if 1e-3 <= abs(value) < 1e4 or value == 0 else f"{value:.2e}"
    return str(value)


def write_report(out_dir: str | Path) -> Path:
    """Write report.md, report.html, the figures and tables/*.csv into ``out_dir``; return report.md."""
    out = Path(out_dir)
    cases, trajectories = _load(out)
    experiment = json.loads((out / "experiment.json").read_text()) if (out / "experiment.json").exists() else {}
    figures: list[tuple[str, Path]] = []
    for scenario in dict.fromkeys(cases["scenario"]):
        for title, maker in (
            ("Step responses", lambda s: figure_step_responses(out, cases, trajectories, s)),
            ("Cross-engine deviation", lambda s: figure_deviation(out, cases, trajectories, s)),
            ("Constraint violation", lambda s: figure_constraints(out, cases, s)),
        ):
            path = maker(scenario)
            if path is not None:
                figures.append((f"{title}: {scenario}", path))
    tabs = tables(out, cases)
    converge_dir = out / "converge"
    if (converge_dir / "converge.json").exists():
        study = json.loads((converge_dir / "converge.json").read_text())
        import pandas as pd

        keep = ["engine", "integrator", "status", "order", "residual", "residual_romberg", "numerical"]
        rows = pd.DataFrame(study["engines"])
        tabs["convergence"] = rows[[c for c in keep if c in rows]]
        if study.get("pairs"):
            tabs["convergence_pairs"] = pd.DataFrame(study["pairs"])
        if (converge_dir / "converge.png").exists():
            figures.append((f"Time-step convergence: {study.get('case', {}).get('label', '')}".rstrip(": "), converge_dir / "converge.png"))
    (out / "tables").mkdir(exist_ok=True)
    for name, frame in tabs.items():
        frame.to_csv(out / "tables" / f"{name}.csv", index=False)
    prov = _provenance(out, cases)

    n_ok = int((cases["status"] == "ok").sum())
    verdicts = tabs.get("verdicts")
    counts = {} if verdicts is None else verdicts["verdict"].value_counts().to_dict()
    n_groups = 0 if verdicts is None else len(verdicts)
    summary = (
        f"{len(cases)} cases ({n_ok} ok, {len(cases) - n_ok} not ok) on {cases['engine'].nunique()} engines; "
        f"{counts.get('engine-independent', 0)} of {n_groups} case groups engine-independent within tolerance, "
        f"{counts.get('engine-dependent', 0)} engine-dependent, {counts.get('unknown', 0)} unknown (could not be compared)."
    )
    mismatched = cases[cases["status"] == "model_mismatch"]
    if not mismatched.empty:
        pairs = sorted(set(zip(mismatched["plant"], mismatched["engine"])))
        summary += (" Not compared because the engine does not hold the reference model: "
                    + ", ".join(f"{plant} on {engine}" for plant, engine in pairs) + " (see the model check).")
    sections = [
        ("Verdicts", "Each row is a group of cases that differ only in the engine. *worst_q_dev* is the largest pairwise max |q_a - q_b| over the run (rad). *verdict* is engine-independent when every engine that ran agrees within the tolerances, engine-dependent when there is evidence of a disagreement (a status, a divergence time, a trajectory or a metric), and unknown when the group could not be judged (a result missing, unreadable, or from an engine that does not hold the reference model). *reasons* gives the rule that decided.", "verdicts"),
        ("Model check", "Before any case ran, each engine's own M(q), bias and q'' at 4 random states against Pinocchio (relative errors). An engine that fails (ok = False) does not hold the reference model: its cases have status model_mismatch and are not compared.", "model_check"),
        ("Metrics per engine", "One row per case group and metric, engines as columns.", "metrics"),
        ("Model audit", "Worst relative error over 20 random states of each engine's mass matrix, bias forces and forward dynamics against Pinocchio. For constrained plants, *constrained_qdd_rel_err* compares the motion part (the M-orthogonal projection onto Ker J) of one constrained step's acceleration with eq. 32; *constraint_formulation_rel_err* the whole acceleration, which differs because DART and PyBullet enforce the constraint at the velocity level, MuJoCo softly at the acceleration level (reported, not judged).", "audit"),
        ("Time-step convergence", "Each engine's max |q - q_reference| (rad) against Pinocchio integrated by DOP853, at dt, dt/2, ...: *order* is the observed order of convergence, *numerical* the gap at the coarsest dt, *residual* the Richardson-extrapolated gap at dt -> 0 (two finest levels) and *residual_romberg* the extrapolation over all levels: what is left there is a modelling difference, not a numerical one.", "convergence"),
        ("Cross-engine gap, numerical vs modelling", "Gap between engine pairs at the coarsest dt and extrapolated to dt -> 0 (rad).", "convergence_pairs"),
        ("Case status", "Cases per engine and status.", "status"),
    ]

    md = [f"# simxval report: {_md(experiment.get('name', out.name))}", "", _md(experiment.get("description", "")), "",
          f"**Summary.** {_md(summary)}", ""]
    html = [
        "<!doctype html><html><head><meta charset='utf-8'>",
        f"<title>simxval report: {escape(experiment.get('name', out.name))}</title>",
        "<style>body{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}"
        "table{border-collapse:collapse;font-size:12px;margin:1em 0}td,th{border:1px solid #ccc;padding:3px 6px;text-align:right}"
        "th{background:#f0f0f0}td:first-child,th:first-child{text-align:left}img{max-width:100%;border:1px solid #ddd}"
        ".ok{background:#e6f4e6}.bad{background:#fbe3e3}code{background:#f4f4f4;padding:1px 3px}</style></head><body>",
        f"<h1>simxval report: {escape(experiment.get('name', out.name))}</h1>",
        f"<p>{escape(experiment.get('description', ''))}</p><p><b>Summary.</b> {escape(summary)}</p>",
    ]
    for title, path in figures:
        rel = path.relative_to(out).as_posix()
        md += [f"## {_md(title)}", "", f"![{_md(title)}]({rel})", ""]
        html += [f"<h2>{escape(title)}</h2>", f"<img src='{escape(rel)}' alt='{escape(title)}'>"]
    for title, text, key in sections:
        if key not in tabs:
            continue
        frame = tabs[key]
        safe = frame.map(lambda v: _md(v) if isinstance(v, str) else v)
        md += [f"## {title}", "", text, "", safe.to_markdown(index=False, floatfmt=".3g"), "", f"CSV: `tables/{key}.csv`", ""]
        # escape="html": scenario names, labels and messages are the user's text (fixed ids: a reproducible file)
        styler = frame.style.format(_fmt, escape="html").format_index(escape="html", axis=1).hide(axis="index").set_uuid(key)
        if key == "verdicts":
            colours = {"engine-independent": "background-color:#e6f4e6", "engine-dependent": "background-color:#fbe3e3",
                       "unknown": "background-color:#fff3cd"}
            styler = styler.map(lambda v: colours.get(v, ""), subset=["verdict"])
        html += [f"<h2>{escape(title)}</h2>", f"<p>{escape(text)}</p>", styler.to_html(), f"<p>CSV: <code>tables/{key}.csv</code></p>"]
    md += ["## Provenance", "", "```json", json.dumps(prov, indent=2, default=str), "```", ""]
    html += ["<h2>Provenance</h2>", f"<pre>{escape(json.dumps(prov, indent=2, default=str))}</pre>", "</body></html>"]
    report_md = out / "report.md"
    write_atomic(report_md, lambda tmp: tmp.write_text("\n".join(md)))
    write_atomic(out / "report.html", lambda tmp: tmp.write_text("\n".join(html)))
    return report_md


def _md(text: Any) -> str:
    """User text for Markdown: HTML characters as entities (a Markdown viewer may render raw HTML) and table
    pipes escaped."""
    return escape(str(text), quote=False).replace("|", "\\|")
