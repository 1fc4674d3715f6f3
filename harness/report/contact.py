"""The report's contact section, for a run with joint-limit scenarios: the table of ``contact.parquet`` (one row per
scenario, controller and quantity: its kind, each engine's value, the reference or the band, pass or fail) and, per
limit scenario, a figure of the penetration and the implied limit torque over time on every engine (recomputed
from the stored trajectories by :mod:`harness.verdict.contact`). Nothing without ``contact.parquet``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from harness.report.figures import FigureOut, _decades, _figure, _legend, _save
from harness.report.style import DEVIATION_FLOOR, ENGINE_LINESTYLES, OKABE_ITO, _drawable, format_value
from harness.results.layout import CASES_TABLE, CONTACT_FIGURE, CONTACT_TABLE
from harness.results.status import Status
from harness.results.store import RunFolder, StoreError, is_regular_file
from harness.verdict.contact import GROUP_ENGINE, KIND_BAND, case_contact, load_run, stored_plant

#: The report section of the contact table: (title, explanation, table key), as in harness.report.render.
CONTACT_SECTION = (
    "Joint limits",
    "One row per scenario, controller and quantity of the joint-limit scenarios (contact.parquet). *kind* says how "
    "it is judged: exact (a fixed tolerance: the cross-engine deviation before contact <= 1e-12 rad, the onset "
    "within 1 tick of the free crossing, the limit torque at rest within 1e-4 relative of statics g(q) - tau), "
    "convergent (the peak penetration and the resting offset must shrink at least linearly from dt to the finer "
    "step of the sibling scenario; the deviation after the release must fall to 1e-2 of the largest after it) or "
    "band (the range across engines, no equality test; *moved by* names the setting that moves it). Each engine's "
    "value is in *unit*; *reference* is the free crossing (tick), statics (N m), the finer step's value or the "
    "deviation after release, *band* the range across engines; *result* is pass, fail (naming the engines) or "
    "band. The limit torque is the implied constraint torque M(q) (q'_next - q') / dt + b(q, q') - tau.",
    "contact",
)


def contact_section(out: Path) -> tuple[dict[str, Any], list[FigureOut]]:
    """The contact table (key ``"contact"``) and the written contact figures; ({}, []) without contact.parquet.
    StoreError (one line) if a stored trajectory a figure needs is unreadable."""
    folder = RunFolder(out)
    if not is_regular_file(Path(out) / CONTACT_TABLE):
        return {}, []
    rows = folder.read_table(CONTACT_TABLE)
    cases = folder.read_table(CASES_TABLE)
    figures = []
    for scenario in dict.fromkeys(rows["scenario"]):
        made = figure_contact(Path(out), folder, cases[cases["scenario"] == scenario], str(scenario))
        if made is not None:
            figures.append(made)
    return {"contact": contact_table(rows)}, figures


def contact_table(rows) -> Any:
    """contact.parquet with engines as columns: scenario, controller, quantity, kind, unit, one value per engine,
    reference, band, tolerance, result, moved by and note."""
    import pandas as pd

    key = ["scenario", "controller", "grid_point", "quantity"]
    engines = sorted(e for e in rows["engine"].unique() if e != GROUP_ENGINE)
    table = []
    for (scenario, controller, grid_point, quantity), group in rows.groupby(key, sort=False):
        first = group.iloc[0]
        values = dict(zip(group["engine"], group["value"]))
        line = {
            "scenario": scenario,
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


def figure_contact(out: Path, folder: RunFolder, cases, scenario: str) -> FigureOut | None:
    """Penetration (log) and implied limit torque over time, one line per engine (colour and line style), one
    column per controller of ``scenario``; None when no case of it has a usable trajectory."""
    plant = stored_plant(folder, cases)
    ok = cases[cases["status"] == Status.OK]
    if plant is None or ok.empty:
        return None
    reference = plant.reference()
    columns = list(dict.fromkeys(zip(ok["controller"], ok["grid_point"])))
    engines = sorted(ok["engine"].unique())
    fig = _figure(max(5.5 * len(columns), 6.5), 5.4)
    axes = fig.subplots(2, len(columns), sharex="col", squeeze=False)
    handles = []
    for _, row in ok.iterrows():
        try:
            run = load_run(folder, row)
            found = case_contact(run, plant, reference)
        except ValueError as exc:  # ticks that are not one physics step: no implied torque to draw
            if isinstance(exc, StoreError):
                raise
            continue
        c = columns.index((row["controller"], row["grid_point"]))
        e = engines.index(run.engine)
        style = dict(color=OKABE_ITO[e % len(OKABE_ITO)], linestyle=ENGINE_LINESTYLES[e % len(ENGINE_LINESTYLES)])
        (line,) = axes[0][c].plot(run.t, np.maximum(found.penetration, DEVIATION_FLOOR), linewidth=1.2, **style)
        axes[1][c].plot(run.t[:-1], found.limit_torque, linewidth=1.2, **style)
        if c == 0:
            handles.append((line, run.engine))
    if not handles:
        return None
    for c, (controller, grid_point) in enumerate(columns):
        axes[0][c].set_yscale("log")
        _decades(axes[0][c])
        axes[0][c].set_title(_drawable(_label(controller, grid_point)), fontsize=9)
        axes[1][c].grid(True, alpha=0.3)
        axes[1][c].set_xlabel("time (s)")
    axes[0][0].set_ylabel("penetration (rad)", fontsize=8)
    axes[1][0].set_ylabel("implied limit torque (N m)", fontsize=8)
    _legend(fig, [h for h, _ in handles], [name for _, name in handles], "engine")
    fig.suptitle(_drawable(f"{scenario}: the joint limit on every engine ({', '.join(engines)})"), fontsize=10)
    caption = (
        f"{scenario}: top, the penetration max(q - upper, lower - q, 0) of the struck joint (log axis, drawn from "
        f"{DEVIATION_FLOOR:g} rad); bottom, the implied limit torque M(q) (q'_next - q') / dt + b(q, q') - tau of "
        "each step (zero off the limit). One colour and line style per engine (legend), one column per controller."
    )
    path = _save(fig, out, CONTACT_FIGURE, scenario)
    return FigureOut(f"Joint limit: {scenario}", path, caption, fig)
