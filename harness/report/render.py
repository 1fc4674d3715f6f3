"""The report: Markdown and HTML with tables (pandas), static figures (matplotlib) and an interactive view of
the trajectories (Plotly, offline), from stored results only.

``write_report(out_dir)`` reads ``cases.parquet``, ``verdicts.parquet``, ``audit.json``, ``model_check.json``,
the experiment's record and the per-case trajectories, so a report can be regenerated without rerunning
anything. It writes ``report.md``, ``report.html`` (no script: every name in it is the user's text, escaped),
``interactive.html`` (the same trajectories to zoom, hover and toggle; plotly.js is inlined, so it needs no
network), one PNG per figure and scenario, and ``tables/*.csv``.

How the figures scale to sweeps: each scenario gets its own figures; inside one, the panels are the
scenario's *settings* (torque limits, noise, quantization: columns) and the joints or the engine pairs
(rows); each *case label* (controller, its parameters and, with several seeds, the seed) has one colour from
a colour-blind-safe palette (Okabe-Ito up to eight, viridis beyond) and each controller one line style; the
captions say which is which, from the data.

The parts, in the order the data flows: :mod:`harness.report.scenario` (what is read of the run folder, and how
it is faceted), :mod:`harness.report.style` (palette, line styles, figure text), :mod:`harness.report.figures`,
:mod:`harness.report.interactive`, :mod:`harness.report.tables`; this module assembles them. The names the
report's users and tests reach for are importable from here as before.
"""

from __future__ import annotations

import dataclasses
import json
from html import escape
from pathlib import Path
from typing import Any

from harness.report.contact import CONTACT_SECTION, contact_section
from harness.report.figures import (  # noqa: F401 - re-exported
    FigureOut,
    figure_constraints,
    figure_deviation,
    figure_step_responses,
)
from harness.report.interactive import interactive_figures, write_interactive
from harness.report.scenario import (  # noqa: F401 - re-exported
    MAX_JOINT_PANELS,
    _joints_shown,
    _load,
    _Run,
    _Scenario,
    _scenario,
    labelled,
)
from harness.report.style import (  # noqa: F401 - re-exported
    DEVIATION_FLOOR,
    ENGINE_LINESTYLES,
    INTERACTIVE_POINTS,
    OKABE_ITO,
    PNG_POINTS,
    _binned_max,
    _drawable,
    _palette,
    format_value,
)
from harness.report.tables import TABLE_METRICS, _fmt, _provenance, convergence_section, tables  # noqa: F401
from harness.results.status import Status
from harness.results.store import (
    INTERACTIVE_FILE,
    REPORT_FILES,
    REPORT_HTML,
    REPORT_MD,
    TABLES_FOLDER,
    RunFolder,
)

_SECTIONS = [
    (
        "Verdicts",
        "Each row is a group of cases that differ only in the engine (its controller, parameters, setting and "
        "seed). *verdict* is engine-independent when every engine that ran agrees within the tolerances, "
        "engine-dependent when there is evidence of a disagreement (a status, a divergence time, a trajectory or a "
        "metric), and unknown when the group could not be judged (a result missing, unreadable, or from an engine that "
        "does not hold the reference model). *decided by* gives the rules that decided, in order: which deviation or "
        "metric was compared with which tolerance, and whether a relative spread or an absolute floor let a metric "
        "pass. *worst_q_dev* is the largest pairwise max |q_a - q_b| over the run (rad), *q_tolerance* the scenario's "
        "q_max_dev, *samples* the time samples compared. *outcome* is what the controller did, whether or not the "
        "engines agree (tracked, not_tracking, diverged, or mixed when the engines differ), *expected* what the "
        "experiment declared (empty if nothing).",
        "verdicts",
    ),
    CONTACT_SECTION,
    (
        "Model check",
        "Before any case ran, each engine's own M(q), bias and q'' at 4 random states against Pinocchio "
        "(relative errors). An engine that fails (ok = False) does not hold the reference model: its cases have status "
        "model_mismatch and are not compared.",
        "model_check",
    ),
    ("Metrics per engine", "One row per case group and metric, engines as columns.", "metrics"),
    (
        "Model audit",
        "Worst relative error over 20 random states of each engine's mass matrix, bias forces and forward "
        "dynamics against Pinocchio. For constrained plants, *constrained_qdd_rel_err* compares the motion part (the "
        "M-orthogonal projection onto Ker J) of one constrained step's acceleration with eq. 32; "
        "*constraint_formulation_rel_err* the whole acceleration, which differs because DART and PyBullet enforce the "
        "constraint at the velocity level, MuJoCo softly at the acceleration level (reported, not judged).",
        "audit",
    ),
    (
        "Time-step convergence",
        "Each engine's max |q - q_reference| (rad) against Pinocchio integrated by DOP853, at dt, "
        "dt/2, ...: *order* is the observed order of convergence, *numerical* the gap at the coarsest dt, "
        "*residual* the "
        "Richardson-extrapolated gap at dt -> 0 (two finest levels) and *residual_romberg* the extrapolation over all "
        "levels: what is left there is a modelling difference, not a numerical one.",
        "convergence",
    ),
    (
        "Cross-engine gap, numerical vs modelling",
        "Gap between engine pairs at the coarsest dt and extrapolated to dt -> 0 (rad).",
        "convergence_pairs",
    ),
    ("Case status", "Cases per engine and status.", "status"),
]


_STYLE = (
    "<style>body{font-family:sans-serif;max-width:1300px;margin:2em auto;padding:0 1em;color:#222}"
    "table{border-collapse:collapse;font-size:12px;margin:1em 0}td,th{border:1px solid #ccc;padding:3px 6px;"
    "text-align:left;vertical-align:top}th{background:#f0f0f0}"
    "img{max-width:100%;border:1px solid #ddd}figure{margin:1em 0}figcaption{font-size:13px;color:#444;"
    "max-width:70em}code{background:#f4f4f4;padding:1px 3px}</style>"
)


#: Background of each verdict in the HTML verdict table.
_VERDICT_COLOURS = {
    "engine-independent": "background-color:#e6f4e6",
    "engine-dependent": "background-color:#fbe3e3",
    "unknown": "background-color:#fff3cd",
}
_INTERACTIVE_LINK = "Interactive view of the trajectories and deviations (zoom, hover, toggle; works offline)"


def write_report(out_dir: str | Path) -> Path:
    """Write report.md, report.html, interactive.html, the figures and tables/*.csv into ``out_dir`` (and remove
    those an earlier report wrote that this one does not); return report.md.

    StoreError (one line) if a stored trajectory a figure needs is missing, altered or unreadable (no engine is
    left out silently), or if a file cannot be written (a symbolic link in its place or on the way to it, a
    read-only folder, a folder where the file goes). ``simxval report`` checks the trajectories and recompares
    before it calls this (see harness.cli.report_cmd)."""
    out = Path(out_dir)
    folder = RunFolder(out)
    folder.refuse_links(REPORT_FILES)  # before anything is written
    cases, runs = _load(out)
    experiment = folder.experiment_info() or {}
    figures, interactive = _scenario_figures(out, cases, runs, _scenario_tolerances(experiment))
    tabs = tables(out, cases)
    study_tables, study_figure = convergence_section(out)
    tabs.update(study_tables)
    if study_figure is not None:
        figures.append(study_figure)
    contact_tables, contact_figures = contact_section(out)  # joint-limit runs only
    tabs.update(contact_tables)
    figures += [dataclasses.replace(made, figure=None) for made in contact_figures]
    written = [figure.path for figure in figures]
    for key, frame in tabs.items():
        written.append(folder.write_file(f"{TABLES_FOLDER}/{key}.csv", lambda tmp, f=frame: f.to_csv(tmp, index=False)))
    prov = _provenance(out, cases)
    name = experiment.get("name", out.name)
    interactive_path = write_interactive(out, f"simxval report: {name}", interactive)

    parts = [_head(name, experiment.get("description", ""), _summary(cases, tabs.get("verdicts")), interactive_path)]
    parts += [_figure_part(out, figure) for figure in figures]
    parts += [_table_part(title, text, key, tabs[key]) for title, text, key in _SECTIONS if key in tabs]
    parts.append(_provenance_part(prov))
    html = [line for _, part in parts for line in part]
    written.append(folder.write_text(REPORT_HTML, "\n".join([*html, "</body></html>"])))
    report_md = folder.write_text(REPORT_MD, "\n".join(line for part, _ in parts for line in part))
    if interactive_path is not None:
        written.append(interactive_path)
    folder.remove_unlisted(REPORT_FILES, [*written, report_md])
    return report_md


def _scenario_tolerances(experiment: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """scenario -> its tolerances, as the experiment's record stores them (entries that are not tables left out)."""
    tolerances = experiment.get("scenario_tolerances")
    return {k: v for k, v in tolerances.items() if isinstance(v, dict)} if isinstance(tolerances, dict) else {}


def _scenario_figures(out: Path, cases, runs, tolerances) -> tuple[list[FigureOut], list[tuple[str, Any]]]:
    """Every scenario's static figures (written, in order: step responses, deviation, constraints) and its
    interactive (title, plotly Figure) pairs."""
    figures: list[FigureOut] = []
    interactive: list[tuple[str, Any]] = []
    for name in dict.fromkeys(cases["scenario"]):
        scenario = _scenario(cases, name, tolerances)
        for made in (
            figure_step_responses(out, scenario, runs),
            figure_deviation(out, scenario, runs),
            figure_constraints(out, scenario),
        ):
            if made is not None:
                figures.append(dataclasses.replace(made, figure=None))  # written: let matplotlib free it
        interactive += interactive_figures(scenario, runs)
    return figures, interactive


def _summary(cases, verdicts) -> str:
    """One paragraph: the cases and their statuses, the verdict counts, and the plants an engine could not hold."""
    n_ok = int((cases["status"] == Status.OK).sum())
    counts = {} if verdicts is None else verdicts["verdict"].value_counts().to_dict()
    n_groups = 0 if verdicts is None else len(verdicts)
    summary = (
        f"{len(cases)} cases ({n_ok} ok, {len(cases) - n_ok} not ok) on {cases['engine'].nunique()} engines; "
        f"{counts.get('engine-independent', 0)} of {n_groups} case groups engine-independent within tolerance, "
        f"{counts.get('engine-dependent', 0)} engine-dependent, {counts.get('unknown', 0)} unknown "
        "(could not be compared)."
    )
    mismatched = cases[cases["status"] == Status.MODEL_MISMATCH]
    if not mismatched.empty:
        pairs = sorted(set(zip(mismatched["plant"], mismatched["engine"])))
        summary += (
            " Not compared because the engine does not hold the reference model: "
            + ", ".join(f"{plant} on {engine}" for plant, engine in pairs)
            + " (see the model check)."
        )
    return summary


# Each part of the report is (Markdown lines, HTML lines).
_Part = tuple[list[str], list[str]]


def _head(name: str, description: str, summary: str, interactive_path: Path | None) -> _Part:
    """The title, the experiment's description, the summary and the link to the interactive view (if written)."""
    md = [f"# simxval report: {_md(name)}", "", _md(description), "", f"**Summary.** {_md(summary)}", ""]
    html = [
        "<!doctype html><html><head><meta charset='utf-8'>",
        f"<title>simxval report: {escape(name)}</title>",
        _STYLE,
        "</head><body>",
        f"<h1>simxval report: {escape(name)}</h1>",
        f"<p>{escape(description)}</p><p><b>Summary.</b> {escape(summary)}</p>",
    ]
    if interactive_path is not None:
        md += [f"[{_INTERACTIVE_LINK}]({INTERACTIVE_FILE})", ""]
        html.append(f"<p><a href='{INTERACTIVE_FILE}'>{escape(_INTERACTIVE_LINK)}</a></p>")
    return md, html


def _figure_part(out: Path, figure: FigureOut) -> _Part:
    rel = figure.path.relative_to(out).as_posix()
    md = [f"## {_md(figure.title)}", "", f"![{_md(figure.title)}]({rel})", "", f"*{_md(figure.caption)}*", ""]
    html = [
        f"<h2>{escape(figure.title)}</h2>",
        "<figure>",
        f"<img src='{escape(rel)}' alt='{escape(figure.title)}'>",
        f"<figcaption>{escape(figure.caption)}</figcaption></figure>",
    ]
    return md, html


def _table_part(title: str, text: str, key: str, frame) -> _Part:
    """A section with one table: its explanation, the table (Markdown, and HTML styled) and its CSV's name."""
    safe = frame.map(lambda v: _md(_fmt(v)) if isinstance(v, (str, list, tuple)) else v)
    md = [
        f"## {title}",
        "",
        text,
        "",
        safe.to_markdown(index=False, floatfmt=".3g"),
        "",
        f"CSV: `tables/{key}.csv`",
        "",
    ]
    html = [
        f"<h2>{escape(title)}</h2>",
        f"<p>{escape(text)}</p>",
        _styled(frame, key).to_html(),
        f"<p>CSV: <code>tables/{key}.csv</code></p>",
    ]
    return md, html


def _styled(frame, key: str):
    """The table's pandas Styler: every cell and header escaped, numbers right-aligned, verdicts coloured."""
    # escape="html": scenario names, labels and messages are the user's text (fixed ids: a reproducible file)
    styler = (
        frame.style.format(_fmt, escape="html").format_index(escape="html", axis=1).hide(axis="index").set_uuid(key)
    )
    numeric = list(frame.select_dtypes("number").columns)
    if numeric:
        styler = styler.set_properties(subset=numeric, **{"text-align": "right"})
    if key == "verdicts":
        styler = styler.map(lambda v, colours=_VERDICT_COLOURS: colours.get(v, ""), subset=["verdict"])
        styler = styler.set_properties(subset=["decided by"], **{"text-align": "left", "min-width": "28em"})
    return styler


def _provenance_part(prov: dict[str, Any]) -> _Part:
    text = json.dumps(prov, indent=2, default=str)
    return ["## Provenance", "", "```json", text, "```", ""], ["<h2>Provenance</h2>", f"<pre>{escape(text)}</pre>"]


def _md(text: Any) -> str:
    """User text for Markdown: HTML characters as entities (a Markdown viewer may render raw HTML) and table
    pipes escaped."""
    return escape(str(text), quote=False).replace("|", "\\|")
