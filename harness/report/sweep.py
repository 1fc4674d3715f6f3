"""The sweep figure: each metric (IAE, final error, settling time, ...) against each swept parameter of a scenario,
one line per engine and controller, with every case's outcome and its group's verdict marked. Drawn from the
cases table and the verdicts only (no trajectory is read), so it stays cheap and readable at hundreds of cases.

The rules, stated in the caption too:

- A parameter is *swept* when its cases hold at least :data:`MIN_SWEEP_VALUES` distinct numbers: a grid key of
  a controller (``grid_point``, as declared: ``gamma_fraction``, ``kp``, ...), or the scenario's noise or
  quantization.
- The line of an engine and controller goes through the **median** over the cases that share the parameter's
  value (the other parameters, the seeds and the settings), and a band spans their min to max.
- Every case is a point: a dot when the run tracked the target, a hollow circle when it ran but did not track, a
  cross when its status is not ok (diverged, error, ...; at the bottom of the panel when the metric is missing).
- A black triangle at the top of a panel marks a parameter value where a case group's verdict is
  engine-dependent (with one engine every verdict is unknown, and nothing is marked).
- A metric axis is logarithmic when all its values are positive and span more than two decades.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from harness.report.figures import FigureOut, _grid, _legend, _save
from harness.report.scenario import _Scenario
from harness.report.style import ENGINE_LINESTYLES, OKABE_ITO, _drawable
from harness.results.layout import SWEEP_FIGURE
from harness.results.status import Status

#: A parameter with at least this many distinct values gets a column of the sweep figure.
MIN_SWEEP_VALUES = 5
#: The metrics drawn (rows), with their axis labels, when the cases hold them.
SWEEP_METRICS = {
    "iae": "IAE (rad s)",
    "final_error": "final error (rad)",
    "settling_time": "settling time (s)",
    "overshoot_pct": "overshoot (%)",
    "peak_torque": "peak torque (N m)",
    "max_constraint_violation": "max ||phi|| (m or rad)",
}
#: The scenario-level settings that can be swept (cases.parquet columns).
_SETTING_PARAMETERS = ("noise_std", "quantization")


def swept_parameters(sub) -> dict[str, np.ndarray]:
    """name -> (len(sub),) float values (NaN where a case lacks it) of every parameter of ``sub`` (one
    scenario's cases) with at least MIN_SWEEP_VALUES distinct numbers, in name order."""
    points = [json.loads(p) if isinstance(p, str) and p else {} for p in sub["grid_point"]]
    names = sorted({k for point in points for k, v in point.items() if _number(v)})
    found = {name: np.array([float(p[name]) if _number(p.get(name)) else math.nan for p in points]) for name in names}
    for column in _SETTING_PARAMETERS:
        if column in sub:
            found[column] = sub[column].to_numpy(dtype=float)
    return {name: v for name, v in found.items() if len(np.unique(v[np.isfinite(v)])) >= MIN_SWEEP_VALUES}


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def sweep_metrics(sub) -> list[str]:
    """The SWEEP_METRICS that ``sub`` holds a finite value of."""
    return [m for m in SWEEP_METRICS if m in sub and np.isfinite(sub[m].to_numpy(dtype=float)).any()]


def figure_sweep(out: Path, scenario: _Scenario, verdicts=None, stamp: str = "") -> FigureOut | None:
    """Rows = metrics, columns = swept parameters; None when the scenario sweeps nothing (see the module's rules).
    ``verdicts``: the verdicts table (group_id, verdict), or None."""
    sub = scenario.cases
    parameters = swept_parameters(sub)
    metrics = sweep_metrics(sub)
    if not parameters or not metrics:
        return None
    engines = sorted(sub["engine"].unique())
    series = list(dict.fromkeys(zip(sub["engine"], sub["controller"])))
    series.sort(key=lambda s: (engines.index(s[0]), scenario.controllers.index(s[1])))
    dependent = _engine_dependent(sub, verdicts)
    handles, labels = _handles(series, engines, scenario)
    fig, axes = _grid(max(4.2 * len(parameters), 6.5), 1.4, len(metrics), len(parameters), legend=labels, sharex="col")
    for c, (name, values) in enumerate(parameters.items()):
        for r, metric in enumerate(metrics):
            ax = axes[r][c]
            y = sub[metric].to_numpy(dtype=float)
            for engine, controller in series:
                rows = ((sub["engine"] == engine) & (sub["controller"] == controller)).to_numpy()
                _draw_series(
                    ax, values[rows], y[rows], sub[rows], _colour(engines, engine), scenario.styles[controller]
                )
            _finish_panel(ax, y, values[dependent])
            if c == 0:
                ax.set_ylabel(_drawable(SWEEP_METRICS[metric]), fontsize=8)
            if r == len(metrics) - 1:
                ax.set_xlabel(_drawable(name))
    _legend(fig, handles, labels, "engine / controller and outcome")
    fig.suptitle(_drawable(f"{scenario.name}: metrics against the swept parameters ({len(sub)} cases)"), fontsize=10)
    caption = (
        f"{scenario.name}: each metric (rows) against each swept parameter (columns: "
        f"{', '.join(parameters)}; a parameter with at least {MIN_SWEEP_VALUES} values). One line per engine "
        "(colour) and controller (line style) through the median over the cases that share the value, the band "
        "their min to max. Each case is a point: dot = tracked, hollow circle = ran but did not track, cross = "
        "status not ok (at the bottom of the panel when its metric is missing); a gap in a line is a value where no "
        "ok case has the metric (a settling time never reached). A black triangle at the top marks a "
        "value where a case group is engine-dependent"
        + (f" ({int(dependent.sum())} cases)." if dependent.any() else " (none here).")
    )
    title = f"Metrics against the swept parameters: {scenario.name}"
    path = _save(fig, out, SWEEP_FIGURE, scenario.name, title, caption, stamp)
    return FigureOut(title, path, caption, fig)


def _colour(engines: list[str], engine: str) -> str:
    return OKABE_ITO[engines.index(engine) % len(OKABE_ITO)]


def _engine_dependent(sub, verdicts) -> np.ndarray:
    """(len(sub),) bool: the case's group is engine-dependent."""
    if verdicts is None or "verdict" not in verdicts or "group_id" not in verdicts:
        return np.zeros(len(sub), dtype=bool)
    bad = set(verdicts.loc[verdicts["verdict"] == "engine-dependent", "group_id"])
    return sub["group_id"].isin(bad).to_numpy()


def _draw_series(ax, x: np.ndarray, y: np.ndarray, rows, colour: str, style: int) -> None:
    """One engine and controller: the median line and min-max band over x, and every case's point."""
    ok = (rows["status"] == Status.OK).to_numpy()
    finite = np.isfinite(x) & np.isfinite(y)
    line_rows = ok & finite
    if line_rows.any():  # a value where no ok case has the metric breaks the line (NaN)
        xs = np.unique(x[ok & np.isfinite(x)])
        groups = [y[line_rows & (x == value)] for value in xs]
        low, mid, high = (np.array([f(g) if len(g) else np.nan for g in groups]) for f in (np.min, np.median, np.max))
        ax.plot(xs, mid, color=colour, linestyle=ENGINE_LINESTYLES[style % 7], lw=1.2)
        if any(len(g) > 1 for g in groups):
            ax.fill_between(xs, low, high, color=colour, alpha=0.15, lw=0)
    tracked = rows["tracked"].fillna(False).astype(bool).to_numpy() if "tracked" in rows else np.ones(len(x), bool)
    point = dict(linestyle="none", markersize=3.5, color=colour)
    for shown, face in ((line_rows & tracked, colour), (line_rows & ~tracked, "none")):
        if shown.any():
            ax.plot(x[shown], y[shown], marker="o", markerfacecolor=face, **point)
    failed = ~ok & np.isfinite(x)
    if failed.any():
        at_value = failed & np.isfinite(y)
        if at_value.any():
            ax.plot(x[at_value], y[at_value], marker="x", **{**point, "markersize": 6})
        missing = failed & ~np.isfinite(y)
        if missing.any():
            from matplotlib.transforms import blended_transform_factory

            bottom = blended_transform_factory(ax.transData, ax.transAxes)
            ax.plot(
                x[missing],
                np.full(int(missing.sum()), 0.04),
                marker="x",
                transform=bottom,
                **{**point, "markersize": 6},
            )


def _finish_panel(ax, y: np.ndarray, dependent_x: np.ndarray) -> None:
    """Log scale where the values span decades, the engine-dependent marks, a light grid."""
    finite = y[np.isfinite(y)]
    if len(finite) and finite.min() > 0 and finite.max() / finite.min() > 100:
        ax.set_yscale("log")
    dependent_x = np.unique(dependent_x[np.isfinite(dependent_x)])
    if len(dependent_x):
        from matplotlib.transforms import blended_transform_factory

        top = blended_transform_factory(ax.transData, ax.transAxes)
        ax.plot(dependent_x, np.full(len(dependent_x), 0.96), "v", color="black", markersize=5, transform=top)
    ax.grid(True, alpha=0.3)


def _handles(series, engines: list[str], scenario: _Scenario) -> tuple[list[Any], list[str]]:
    from matplotlib.lines import Line2D

    handles = [
        Line2D([], [], color=_colour(engines, e), linestyle=ENGINE_LINESTYLES[scenario.styles[c] % 7], lw=1.4)
        for e, c in series
    ]
    labels = [f"{engine} / {controller}" for engine, controller in series]
    marks = [
        (Line2D([], [], color="grey", marker="o", linestyle="none"), "tracked"),
        (Line2D([], [], color="grey", marker="o", markerfacecolor="none", linestyle="none"), "did not track"),
        (Line2D([], [], color="grey", marker="x", linestyle="none"), "status not ok"),
        (Line2D([], [], color="black", marker="v", linestyle="none"), "engine-dependent group"),
    ]
    return handles + [h for h, _ in marks], labels + [label for _, label in marks]
