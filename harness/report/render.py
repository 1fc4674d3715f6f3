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
a colour-blind-safe qualitative palette (Okabe-Ito; past eight series the colours repeat with a marker) and each
controller one line style; beyond twelve variants a figure draws twelve evenly spaced ones and says so (the sweep
figure, :mod:`harness.report.sweep`, shows every case); the captions say which is which, from the data.

The parts, in the order the data flows: :mod:`harness.report.scenario` (what is read of the run folder, and how
it is faceted), :mod:`harness.report.style` (palette, line styles, figure text), :mod:`harness.report.figures`,
:mod:`harness.report.interactive`, :mod:`harness.report.tables`; this module assembles them. The names the
report's users and tests reach for are importable from here as before.
"""

from __future__ import annotations

import dataclasses
import json
import math
from html import escape
from pathlib import Path
from typing import Any

import numpy as np

from harness.report.contact import CONTACT_SECTION, contact_section
from harness.report.figures import (  # noqa: F401 - re-exported
    FigureOut,
    figure_constraints,
    figure_deviation,
    figure_step_responses,
)
from harness.report.interactive import interactive_cases, interactive_figures, reused_interactive, write_interactive
from harness.report.jobs import figure_jobs, jobs_stamp, reuse, start_drawing
from harness.report.plant_changes import PLANT_CHANGES_TEXT, joint_names, plant_changes_tables, plant_records
from harness.report.scenario import (  # noqa: F401 - re-exported
    MAX_JOINT_PANELS,
    _joints_shown,
    _load,
    _Run,
    _Scenario,
    _scenario,
    labelled,
    load_runs,
    scenario_tolerances,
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
from harness.report.tables import (  # noqa: F401 - re-exported
    METRICS_TEXT,
    TABLE_METRICS,
    _fmt,
    _provenance,
    convergence_section,
    rounded_metrics,
    tables,
)
from harness.results.status import Status
from harness.results.store import (
    INTERACTIVE_FILE,
    REPORT_FILES,
    REPORT_HTML,
    REPORT_MD,
    TABLES_FOLDER,
    VERDICTS_TABLE,
    RunFolder,
    is_regular_file,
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
    ("Metrics per engine", METRICS_TEXT, "metrics"),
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


def write_report(out_dir: str | Path, workers: int | None = None, early=None) -> Path:
    """Write report.md, report.html, interactive.html, the figures and tables/*.csv into ``out_dir`` (and remove
    those an earlier report wrote that this one does not); return report.md.

    A figure whose inputs did not change since it was written is not drawn again (its PNG holds their stamp,
    harness.report.jobs), nor is the interactive view; the others are drawn in ``workers`` worker processes
    (default: harness.report.jobs.draw_all's rule; 0 draws here). ``early``: the run's
    :class:`harness.report.early.EarlyFigures`, whose worker may still be drawing figures of this report: those
    are waited for after the tables and reused if their stamps match, else drawn here; the worker draws the other
    figures to draw too (it has matplotlib loaded), and whatever it does not draw is drawn here.

    StoreError (one line) if a stored trajectory a figure needs is missing, altered or unreadable (no engine is
    left out silently), or if a file cannot be written (a symbolic link in its place or on the way to it, a
    read-only folder, a folder where the file goes). ``simxval report`` checks the trajectories and recompares
    before it calls this (see harness.cli.report_cmd)."""
    out = Path(out_dir)
    folder = RunFolder(out)
    folder.refuse_links(REPORT_FILES)  # before anything is written
    cases = labelled(folder.read_cases())
    records = {case_id: folder.load_record(case_id) for case_id in cases["case_id"]}
    experiment = folder.experiment_info() or {}
    verdicts = folder.read_table(VERDICTS_TABLE) if is_regular_file(out / VERDICTS_TABLE) else None
    tolerances = scenario_tolerances(experiment)
    scenarios = [_scenario(cases, name, tolerances) for name in dict.fromkeys(cases["scenario"])]
    jobs = figure_jobs(out, scenarios, verdicts, records)
    drawing_early = early.pending() if early is not None else set()
    stale = [job for job in jobs if not reuse(job)]
    later = [job for job in stale if job.needs_runs and job.scenario.name in drawing_early]
    stale = [job for job in stale if all(job is not other for other in later)]
    handed, handed_key = [], None
    if early is not None and stale:  # the early worker has matplotlib loaded: it draws the rest meanwhile
        handed_key = early.draw(stale)
        handed, stale = (stale, []) if handed_key is not None else ([], stale)
    name = experiment.get("name", out.name)
    interactive_stamp = jobs_stamp(jobs)
    interactive_path = reused_interactive(out, interactive_stamp)
    view_later = interactive_path is None and early is not None and early.view_pending()

    def load(case_ids: set[str]) -> dict[str, _Run]:
        return load_runs(folder, cases[cases["case_id"].isin(case_ids)])

    drawing = start_drawing(stale, out, load, workers)
    here = interactive_path is None and not view_later
    view_cases = {c for scenario in scenarios for c in interactive_cases(scenario)}
    wanted = view_cases if here else set()
    try:
        runs = drawing.draw_ours(out, wanted)
        if here:
            interactive_path = _interactive_view(out, name, scenarios, runs, interactive_stamp)
    except BaseException:
        drawing.abandon()
        raise
    drawing.finish(out)
    records_of = records.get
    joint_names_of = joint_names(plant_records(cases, records_of))
    tabs = tables(out, cases, joint_names_of)
    tabs.update(plant_changes_tables(cases, records_of))
    study_tables, study_figure = convergence_section(out)
    tabs.update(study_tables)
    contact_tables, contact_figures = contact_section(out, records)  # joint-limit and contact runs only
    tabs.update(contact_tables)
    if later or view_later or handed:  # the early worker's: reused if it holds the stamp, else drawn here
        early.wait()
        for job, made in zip(handed, early.figures(handed_key) or [None] * len(handed)):
            job.made = made
        left = [job for job in handed if job.made is None]
        _draw_here([job for job in later if not reuse(job)] + left, out, load)
        if view_later:
            interactive_path = reused_interactive(out, interactive_stamp) or _interactive_view(
                out, name, scenarios, load(view_cases), interactive_stamp
            )
    figures = [job.made for job in jobs if job.made is not None]
    if study_figure is not None:
        figures.append(study_figure)
    figures += [dataclasses.replace(made, figure=None) for made in contact_figures]
    written = [figure.path for figure in figures]
    for key, frame in tabs.items():
        written.append(folder.write_file(f"{TABLES_FOLDER}/{key}.csv", lambda tmp, f=frame: f.to_csv(tmp, index=False)))
    prov = _provenance(out, cases, records)

    parts = [_head(name, experiment.get("description", ""), _summary(cases, tabs.get("verdicts")), interactive_path)]
    parts += [_figure_part(out, figure) for figure in figures]
    parts += [_table_part(title, text, key, tabs[key]) for title, text, key in _sections(tabs)]
    parts.append(_provenance_part(prov))
    html = [line for _, part in parts for line in part]
    written.append(folder.write_text(REPORT_HTML, "\n".join([*html, "</body></html>"])))
    report_md = folder.write_text(REPORT_MD, "\n".join(line for part, _ in parts for line in part))
    if interactive_path is not None:
        written.append(interactive_path)
    folder.remove_unlisted(REPORT_FILES, [*written, report_md])
    return report_md


def _draw_here(jobs, out: Path, load) -> None:
    """Draw ``jobs`` in this process (the figures the early worker did not draw); ``load(case_ids)`` reads runs."""
    if jobs:
        start_drawing(jobs, out, load, 0).draw_ours(out)


def _interactive_view(out: Path, name: str, scenarios, runs, stamp: str) -> Path | None:
    """interactive.html of ``scenarios`` drawn from ``runs``, with ``stamp``."""
    interactive = [pair for scenario in scenarios for pair in interactive_figures(scenario, runs)]
    return write_interactive(out, f"simxval report: {name}", interactive, stamp)


def _sections(tabs: dict[str, Any]) -> list[tuple[str, str, str]]:
    """(title, text, key) of every table section present, in the report's order: the fixed sections, with one
    "what simxval changed" section per plant after the model check."""
    changes = [
        (f"What simxval changed in {key[len('plant_changes_') :]}", PLANT_CHANGES_TEXT, key)
        for key in tabs
        if key.startswith("plant_changes_")
    ]
    out = []
    for title, text, key in _SECTIONS:
        out.append((title, text, key))
        if key == "model_check":
            out += changes
    return [(title, text, key) for title, text, key in out if key in tabs]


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
    if "duplicate_seeds" in cases:
        left_out = sum(len(json.loads(seeds)) for seeds in cases["duplicate_seeds"] if seeds)
        if left_out:
            summary += (
                f" {left_out} noise-free cases were not run: each differs from a case above only in its seed, which "
                "drives nothing but the sensor noise (cases.parquet duplicate_seeds lists them; "
                "repeat_noise_free_seeds = true runs them)."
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
    shown = rounded_metrics(frame) if key == "metrics" else frame
    safe = shown.map(lambda v: _md(_fmt(v)) if isinstance(v, (str, list, tuple)) else v)
    md = [
        f"## {title}",
        "",
        text,
        "",
        _markdown_table(safe, right=shown.columns.difference(_METRIC_LABELS) if key == "metrics" else ()),
        "",
        f"CSV: `tables/{key}.csv`",
        "",
    ]
    html = [
        f"<h2>{escape(title)}</h2>",
        f"<p>{escape(text)}</p>",
        _html_table(shown, key, numeric=list(frame.select_dtypes("number").columns)),
        f"<p>CSV: <code>tables/{key}.csv</code></p>",
    ]
    return md, html


def _markdown_table(frame, right=()) -> str:
    """The table as a Markdown pipe table: numbers to 3 significant digits, they and the ``right`` columns
    right-aligned, cells as given (already escaped). Written directly: tabulate's type detection cost 0.3 s on
    the paper's tables."""
    numeric = set(frame.select_dtypes("number").columns) | set(right)

    def cell(value: Any) -> str:
        if isinstance(value, (float, np.floating)):
            return "nan" if math.isnan(value) else f"{value:.3g}"
        return str(value).replace("\n", " ")

    lines = [
        "| " + " | ".join(str(c) for c in frame.columns) + " |",
        "|" + "|".join("---:" if c in numeric else ":---" for c in frame.columns) + "|",
    ]
    lines += ["| " + " | ".join(cell(v) for v in values) + " |" for values in frame.itertuples(index=False, name=None)]
    return "\n".join(lines)


def _html_table(frame, key: str, numeric: list[str]) -> str:
    """The table as HTML: every header and cell escaped (names and messages are the user's text), numbers
    right-aligned, verdicts coloured. Written directly: pandas' Styler took 0.8 s for a 200-case metrics table."""
    right = set(numeric) | ({c for c in frame.columns if c not in _METRIC_LABELS} if key == "metrics" else set())
    head = "".join(f"<th>{escape(str(c))}</th>" for c in frame.columns)
    lines = [f"<table id='T_{escape(key)}'>", f"<thead><tr>{head}</tr></thead>", "<tbody>"]
    for values in frame.itertuples(index=False, name=None):
        cells = []
        for column, value in zip(frame.columns, values):
            style = "text-align:right" if column in right else ""
            if column == "verdict":
                style = _VERDICT_COLOURS.get(value, "")
            elif column == "decided by":
                style = "min-width:28em"
            cells.append(
                f"<td style='{style}'>{escape(_fmt(value))}</td>" if style else f"<td>{escape(_fmt(value))}</td>"
            )
        lines.append("<tr>" + "".join(cells) + "</tr>")
    lines.append("</tbody></table>")
    return "\n".join(lines)


#: The metrics table's label columns (the others are engines, right-aligned).
_METRIC_LABELS = ("scenario", "variant", "setting", "seed", "metric")


def _provenance_part(prov: dict[str, Any]) -> _Part:
    text = json.dumps(prov, indent=2, default=str)
    return ["## Provenance", "", "```json", text, "```", ""], ["<h2>Provenance</h2>", f"<pre>{escape(text)}</pre>"]


def _md(text: Any) -> str:
    """User text for Markdown: HTML characters as entities (a Markdown viewer may render raw HTML) and table
    pipes escaped."""
    return escape(str(text), quote=False).replace("|", "\\|")
