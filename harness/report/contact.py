"""The report's contact section, for a run with joint-limit or environment-contact scenarios: the table of
``contact.parquet`` (one row per scenario, controller and quantity: its kind, each engine's value, the reference or
the band, pass or fail) and, per scenario, a figure over time on every engine of the penetration and the force the
contact applied: the implied limit torque of a joint limit, the normal force of a collision sphere against the
environment (recomputed from the stored trajectories by :mod:`harness.verdict.contact` and
:mod:`harness.verdict.contact_env`), with the force each engine's own API reported (logged per tick, see
:mod:`harness.verdict.contact_engine_forces`) drawn as dots over it. Nothing without ``contact.parquet``.

Like the report's other figures (harness.report.jobs), a contact figure has a fixed layout and its PNG holds a stamp
of its inputs (:func:`contact_stamp`): a report on an unchanged folder reuses it without reading a trajectory.
"""

from __future__ import annotations

import hashlib
import json
import math
import textwrap
from pathlib import Path
from typing import Any

import numpy as np

import harness.engines.contact_log
import harness.verdict.contact
from harness.engines.contact_log import LIMIT_FIELD
from harness.report.figures import TITLE_Y, FigureOut, _decades, _grid, _legend, _save
from harness.report.jobs import code_version, reused_figure
from harness.report.style import DEVIATION_FLOOR, ENGINE_LINESTYLES, OKABE_ITO, _drawable, format_value
from harness.results.layout import CASES_TABLE, CONTACT_FIGURE, CONTACT_TABLE
from harness.results.status import Status
from harness.results.store import RunFolder, StoreError, is_regular_file
from harness.spec.identity import safe_name
from harness.verdict.contact import GROUP_ENGINE, KIND_BAND, case_contact, limits_kept, load_run, stored_plant
from harness.verdict.contact_env import has_environment, sphere_contact

#: About how many dots of an engine-reported force a figure's line gets.
REPORTED_DOTS = 60
#: The report section of the contact table: (title, explanation, table key), as in harness.report.render.
CONTACT_SECTION = (
    "Contact and joint limits",
    "One row per scenario, controller and quantity of the joint-limit and contact scenarios (contact.parquet). "
    "*kind* says how it is judged: exact (a fixed tolerance: the cross-engine deviation before contact and the free "
    "motion against Pinocchio's semi-implicit Euler <= 1e-12, the onset within 1 tick of the free crossing, the "
    "limit torque and the resting normal force within 1e-4 relative of statics, the tangential force within 1e-4 "
    "of the normal force, the slip onset ratio / mu within its window), convergent (the peak penetration and the "
    "resting offset of a limit, and a sphere's peak penetration beyond the free step's own overshoot, must shrink "
    "at least linearly from dt to the finer step of the sibling scenario; the deviation after the release must "
    "fall to 1e-2 of the largest after it) or band (the range across engines, no equality test; *moved by* names "
    "the setting that moves it; a scenario declared again at the other contact_preset widens the rebound's band "
    "to engines and presets, and its rebound_across_presets row gives each engine's value per preset). Each "
    "engine's value is in *unit*; *reference* is the free crossing (tick), "
    "statics (N m, N), the finer step's value or the deviation after release, *band* the range across engines (the "
    "acceptance window of the slip onset); *result* is pass, fail (naming the engines) or band. The forces come "
    "from the implied constraint torque tau_c = M(q) (q'_next - q') / dt + b(q, q') - tau, a sphere's contact force "
    "J_p^-T tau_c at its contact point p. The engine_* rows judge the force each engine's own API reported "
    "(MuJoCo mj_contactForce and the limit rows' efc_force, PyBullet getContactPoints, DART's collision result "
    "and constraint forces, Drake's ContactResults) against statics (normal force 1e-4 relative, force vector "
    "1e-3 N, limit torque 1e-4 relative; Drake's hydroelastic contact 1e-2 N for both forces) and against tau_c "
    "(as a generalized force, within 1e-8 of its largest value; hydroelastic 1e-6); a row without a value is a "
    "force that engine's API does not report (the note says why). The "
    "residual rows (band) are Le Lidec et al.'s, from the reported force: Signorini f_n |d| (N m), friction cone "
    "max(0, |f_t| - mu f_n) (N), maximum dissipation |f_t + mu f_n v_t / |v_t|| on sliding steps (N).",
    "contact",
)


def contact_section(out: Path, records: dict[str, Any] | None = None) -> tuple[dict[str, Any], list[FigureOut]]:
    """The contact table (key ``"contact"``) and the contact figures, each reused when its PNG holds the stamp of
    its inputs (:func:`contact_stamp`; ``records``: case_id -> case.json, read here if not given), else drawn
    (then the FigureOut holds its Figure); ({}, []) without contact.parquet. StoreError (one line) if a stored
    trajectory a figure to draw needs is unreadable."""
    out = Path(out)
    folder = RunFolder(out)
    if not is_regular_file(out / CONTACT_TABLE):
        return {}, []
    rows = folder.read_table(CONTACT_TABLE)
    cases = folder.read_table(CASES_TABLE)
    version = contact_code_version()
    figures = []
    for scenario in map(str, dict.fromkeys(rows["scenario"])):
        sub = cases[cases["scenario"] == scenario]
        of_records = records if records is not None else {c: folder.load_record(c) for c in sub["case_id"]}
        stamp = contact_stamp(version, scenario, sub, rows[rows["scenario"] == scenario], of_records)
        made = reused_figure(out / CONTACT_FIGURE.format(safe_name(scenario)), stamp)
        if made is None:
            from matplotlib import style

            with style.context("default"):  # the same pixels whatever the caller's rcParams, as harness.report.jobs
                made = figure_contact(out, folder, sub, scenario, stamp)
        if made is not None:
            figures.append(made)
    return {"contact": contact_table(rows)}, figures


def contact_code_version() -> str:
    """SHA-256 of the report's code (harness.report.jobs.code_version) and of the modules a contact figure's
    numbers come from: harness.verdict.contact* (penetration, implied force) and harness.engines.contact_log."""
    digest = hashlib.sha256(code_version().encode())
    sources = sorted(Path(harness.verdict.contact.__file__).parent.glob("contact*.py"))
    for path in [*sources, Path(harness.engines.contact_log.__file__)]:
        digest.update(path.name.encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


#: The parts of a case.json a contact figure depends on: the spec (its plant is rebuilt from it), the engine's
#: settings (the contact model recorded there) and the SHA-256 of its trajectory.
_RECORD_KEYS = ("spec", "settings", "files")


def contact_stamp(version: str, scenario: str, cases, rows, records: dict[str, Any]) -> str:
    """The stamp of ``scenario``'s contact figure: SHA-256 of the code ``version`` (:func:`contact_code_version`),
    the scenario, its cases (every column), its contact.parquet ``rows`` and :data:`_RECORD_KEYS` of each case's
    record (``records``: case_id -> case.json)."""
    kept = [{k: (records.get(c) or {}).get(k) for k in _RECORD_KEYS} for c in cases["case_id"]]
    inputs = [version, "contact", scenario, cases.to_json(orient="records"), rows.to_json(orient="records"), kept]
    return hashlib.sha256(json.dumps(inputs, default=str, sort_keys=True).encode()).hexdigest()


def contact_table(rows) -> Any:
    """contact.parquet with engines as columns: scenario, controller, quantity, kind, unit, one value per engine,
    reference, band, tolerance, result, moved by and note."""
    import pandas as pd

    key = ["scenario", "dt", "controller", "grid_point", "quantity"]
    engines = sorted(e for e in rows["engine"].unique() if e != GROUP_ENGINE)
    steps = rows.groupby("scenario", sort=False)["dt"].nunique()  # a scenario with a dt grid names each dt
    table = []
    for (scenario, dt, controller, grid_point, quantity), group in rows.groupby(key, sort=False, dropna=False):
        first = group.iloc[0]
        values = dict(zip(group["engine"], group["value"]))
        line = {
            "scenario": f"{scenario} (dt {dt:g} s)" if steps.get(scenario, 1) > 1 else scenario,
            "controller": _label(controller, grid_point),
            "quantity": quantity,
            "kind": first["kind"],
            "unit": first["unit"],
        }
        references = dict(zip(group["engine"], group["reference"]))
        line.update({e: _cell(values.get(e), first["unit"], references.get(e)) for e in engines})
        if GROUP_ENGINE in values:
            line["all engines"] = _cell(values[GROUP_ENGINE], first["unit"])
        line.update(
            reference=_reference(group),
            band=_band(first),
            tolerance=_cell(first["tolerance"], ""),
            result=_result(group),
            **{"moved by": first["moved_by"] if isinstance(first["moved_by"], str) else ""},
            note=first["note"],
        )
        table.append(line)
    frame = pd.DataFrame(table)
    if "all engines" in frame:
        frame["all engines"] = frame["all engines"].fillna("")
        frame.insert(5 + len(engines), "all engines", frame.pop("all engines"))
    return frame


def _cell(value: Any, unit: str, reference: Any = None) -> str:
    """A value as the table shows it: ticks as whole numbers (with their offset from a reference tick: "335 (+1)"),
    others to 3 significant digits, "" for none."""
    if _missing(value):
        return ""
    if unit != "tick":
        return format_value(value)
    return f"{int(value)}" if _missing(reference) else f"{int(value)} ({int(value) - int(reference):+d})"


def _missing(value: Any) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value))


def _label(controller: Any, grid_point: Any) -> str:
    point = "" if grid_point in (None, "", "{}") else f" {grid_point}"
    return f"{controller}{point}"


def _reference(group) -> str:
    """The reference of each engine's row, once if they agree."""
    values = [v for v in group["reference"] if not _missing(v)]
    if not values:
        return ""
    unit = group.iloc[0]["unit"]
    shown = list(dict.fromkeys(_cell(v, unit) for v in values))
    if len(shown) == 1:
        return shown[0]
    return "; ".join(f"{e}: {_cell(v, unit)}" for e, v in zip(group["engine"], group["reference"]))


def _band(row) -> str:
    low, high = row["band_low"], row["band_high"]
    if _missing(low) or _missing(high):
        return ""
    return f"{_cell(low, row['unit'])} .. {_cell(high, row['unit'])}"


def _result(group) -> str:
    """pass, fail (with the failing engines), band, or "-" when nothing could be judged."""
    if (group["kind"] == KIND_BAND).all():
        return "band"
    judged = group[group["passed"].notna()]
    if judged.empty:
        return "-"
    failed = judged.loc[~judged["passed"].astype(bool), "engine"].tolist()
    return "pass" if not failed else "fail: " + ", ".join(failed)


def _series(run, plant, reference) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(penetration (K,), contact force (K - 1,), the engine-reported one (K - 1,) or None) of one case: the struck
    joint's penetration and implied limit torque for a plant keeping its limits, else its collision sphere's
    penetration and normal force."""
    if limits_kept(plant):
        found = case_contact(run, plant, reference)
        reported = run.reported.get(LIMIT_FIELD)
        return found.penetration, found.limit_torque, None if reported is None else reported[:-1, found.joint]
    found = sphere_contact(run, plant, reference)
    reported = run.reported.get("contact_normal_force")
    return found.penetration, found.normal_force, None if reported is None else reported[:-1]


def figure_contact(out: Path, folder: RunFolder, cases, scenario: str, stamp: str = "") -> FigureOut | None:
    """Penetration (log) and the contact's force over time (the implied limit torque, or a sphere's normal force),
    one line per engine (colour and line style), one column per controller of ``scenario`` (and per step of a dt
    grid), in a fixed layout (harness.report.figures._grid); None when no case of it has a usable trajectory. The
    PNG holds its title, caption and ``stamp`` (:func:`contact_stamp`)."""
    plant = stored_plant(folder, cases)
    ok = cases[cases["status"] == Status.OK]
    if plant is None or ok.empty or not (limits_kept(plant) or has_environment(plant)):
        return None
    limit = limits_kept(plant)
    reference = plant.reference()
    columns = list(dict.fromkeys(zip(ok["controller"], ok["grid_point"], ok["dt"].astype(float))))
    several_steps = ok["dt"].nunique() > 1  # a dt grid: one column per controller and step
    engines = sorted(ok["engine"].unique())
    what = _FIGURE_TEXT[limit]
    width = max(5.5 * len(columns), 6.5)
    suptitle = textwrap.wrap(f"{scenario}: {what['title']} on every engine ({', '.join(engines)})", _chars(width))
    top_lines = len(suptitle) - 1  # a line more for each wrapped line of the suptitle
    fig, axes = _grid(width, 1.8, 2, len(columns), top_lines=top_lines, legend=engines, sharex="col")
    handles = []
    for _, row in ok.iterrows():
        try:
            run = load_run(folder, row)
            depth, force, reported = _series(run, plant, reference)
        except ValueError as exc:  # ticks that are not one physics step: no implied torque to draw
            if isinstance(exc, StoreError):
                raise
            continue
        c = columns.index((row["controller"], row["grid_point"], float(row["dt"])))
        e = engines.index(run.engine)
        style = dict(color=OKABE_ITO[e % len(OKABE_ITO)], linestyle=ENGINE_LINESTYLES[e % len(ENGINE_LINESTYLES)])
        (line,) = axes[0][c].plot(run.t, np.maximum(depth, DEVIATION_FLOOR), linewidth=1.2, **style)
        axes[1][c].plot(run.t[:-1], force, linewidth=1.2, **style)
        if reported is not None:  # the engine's own API, as dots over the implied line
            ticks = np.arange(0, len(reported), max(1, len(reported) // REPORTED_DOTS))
            if np.isfinite(reported).any():  # and the largest, an impact's single step
                ticks = np.union1d(ticks, [int(np.nanargmax(np.abs(reported)))])
            dots = {"color": style["color"], "marker": ".", "markersize": 4, "linestyle": "none"}
            axes[1][c].plot(run.t[ticks], reported[ticks], **dots)
        if c == 0:
            handles.append((line, run.engine))
    if not handles:
        return None
    for c, (controller, grid_point, dt) in enumerate(columns):
        axes[0][c].set_yscale("log")
        _decades(axes[0][c])
        title = _label(controller, grid_point) + (f", dt {dt:g} s" if several_steps else "")
        axes[0][c].set_title(_drawable(title), fontsize=9, y=TITLE_Y)
        axes[1][c].grid(True, alpha=0.3)
        axes[1][c].set_xlabel("time (s)")
    axes[0][0].set_ylabel(what["depth_label"], fontsize=8)
    axes[1][0].set_ylabel(what["force_label"], fontsize=8)
    _legend(fig, [h for h, _ in handles], [name for _, name in handles], "engine")
    fig.suptitle(_drawable("\n".join(suptitle)), fontsize=10)
    caption = (
        f"{scenario}: top, {what['depth']} (log axis, drawn from {DEVIATION_FLOOR:g}); bottom, {what['force']}. "
        "One colour and line style per engine (legend), one column per controller; dots: the force the engine's "
        f"own API reported (about {REPORTED_DOTS} per run and its largest; none where the API reports none)."
    )
    heading = f"{what['heading']}: {scenario}"
    path = _save(fig, out, CONTACT_FIGURE, scenario, heading, caption, stamp)
    return FigureOut(heading, path, caption, fig)


#: The width of one character of the suptitle (inches, font size 10), and the room kept either side of it.
SUPTITLE_CHAR_IN, SUPTITLE_SIDES_IN = 0.078, 0.4


def _chars(width: float) -> int:
    """How many characters of the suptitle fit on one line of a figure ``width`` inches wide."""
    return max(20, int((width - SUPTITLE_SIDES_IN) / SUPTITLE_CHAR_IN))


#: The words of a contact figure: a joint limit (True) or a collision sphere against the environment (False).
_FIGURE_TEXT = {
    True: {
        "title": "the joint limit",
        "heading": "Joint limit",
        "depth_label": "penetration (rad)",
        "force_label": "implied limit torque (N m)",
        "depth": "the penetration max(q - upper, lower - q, 0) of the struck joint (rad)",
        "force": "the implied limit torque M(q) (q'_next - q') / dt + b(q, q') - tau of each step (zero off the limit)",
    },
    False: {
        "title": "the contact with the environment",
        "heading": "Contact",
        "depth_label": "penetration (m)",
        "force_label": "normal force (N)",
        "depth": "the penetration radius - signed distance of the collision sphere's centre to the nearest surface (m)",
        "force": "the contact's normal force, J_p^-T tau_c at the sphere's contact point p along the surface normal "
        "(zero off contact)",
    },
}
