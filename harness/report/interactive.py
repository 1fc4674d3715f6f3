"""The interactive view (``interactive.html``): the trajectories and pairwise deviations of every scenario as Plotly
figures to zoom, hover and toggle, with plotly.js inlined (it works offline) and fixed element ids (the file is
reproducible)."""

from __future__ import annotations

import itertools
from html import escape
from pathlib import Path
from typing import Any

import numpy as np

from harness.report.plotly_layout import axis_suffix, subplots, trace_axes
from harness.report.scenario import _deviations, _joints_shown, _Run, _Scenario
from harness.report.style import (
    DEVIATION_FLOOR,
    INTERACTIVE_POINTS,
    MAX_VARIANTS_DRAWN,
    PLOTLY_DASHES,
    _binned_max,
    _strided,
)
from harness.results.fileio import open_regular
from harness.results.store import INTERACTIVE_FILE, REPORT_HTML, WITH_TRAJECTORY, RunFolder, is_regular_file


def _hex(colour: Any) -> str:
    from matplotlib.colors import to_hex

    return to_hex(colour)


def _text(value: Any) -> str:
    """Text for a Plotly figure: Plotly renders a few HTML tags in text, so a user's names are escaped."""
    return escape(str(value))


def interactive_cases(scenario: _Scenario) -> set[str]:
    """The case ids the interactive view draws (the scenario's drawn variants)."""
    sub = scenario.cases
    return set(sub.loc[sub["variant"].isin(scenario.drawn) & sub["status"].isin(WITH_TRAJECTORY), "case_id"])


def interactive_figures(scenario: _Scenario, runs: dict[str, _Run]) -> list[tuple[str, Any]]:
    """(title, plotly Figure) pairs for one scenario: the trajectories (rows = joints, columns = settings, one
    legend entry per case label and engine) and, with two engines or more, the pairwise deviations (rows = engine
    pairs)."""
    sub = scenario.cases[scenario.cases["case_id"].isin(runs) & scenario.cases["variant"].isin(scenario.drawn)]
    if sub.empty:
        return []
    engines = sorted(sub["engine"].unique())
    out = [(f"{scenario.name}: trajectories", _trajectories_figure(scenario, sub, runs, engines))]
    if len(engines) >= 2:
        out.append((f"{scenario.name}: cross-engine deviation", _deviation_figure(scenario, sub, runs, engines)))
    return out


def _trajectories_figure(scenario: _Scenario, sub, runs: dict[str, _Run], engines: list[str]):
    """The error q - q_ref (rad) of the shown joints (rows) per setting (columns): colour = case, dash = engine."""
    shown, _ = _joints_shown([runs[c] for c in sub["case_id"]])
    joints = runs[sub.iloc[0]["case_id"]].joints
    settings = scenario.settings
    titles = [_text(s) for s in settings]
    layout = subplots(len(shown), len(settings), titles=titles, vertical_spacing=0.06, horizontal_spacing=0.05)
    seen, traces = set(), []
    for _, row in sub.iterrows():
        run = runs[row["case_id"]]
        group = f"{row['case_label']} | {row['engine']}"
        colour = _hex(scenario.colours[row["variant"]])
        dash = PLOTLY_DASHES[engines.index(row["engine"]) % len(PLOTLY_DASHES)]
        for r, j in enumerate(shown):
            values, stride = _strided(run.error[:, j])
            traces.append(
                {
                    "type": "scatter",
                    "y": values.astype(np.float32),
                    "x0": float(run.t[0]),
                    "dx": float(run.t[stride] - run.t[0]) if len(run.t) > stride else 1.0,
                    "mode": "lines",
                    "line": {"color": colour, "dash": dash, "width": 1.4},
                    "name": _text(group),
                    "legendgroup": _text(group),
                    "showlegend": group not in seen,
                    "hovertemplate": f"{_text(group)}<br>{_text(row['setting'])}<br>{_text(joints[j])}"
                    "<br>t = %{x:.4g} s<br>q - q_ref = %{y:.4g} rad<extra></extra>",
                    **trace_axes(len(settings), r + 1, settings.index(row["setting"]) + 1),
                }
            )
            seen.add(group)
    for r, j in enumerate(shown):
        _axis(layout, "y", len(settings), r + 1, 1)["title"] = {"text": _text(f"{joints[j]}: q - q_ref (rad)")}
    for c in range(len(settings)):
        _axis(layout, "x", len(settings), len(shown), c + 1)["title"] = {"text": "time (s)"}
    dashes = ", ".join(f"{PLOTLY_DASHES[i % len(PLOTLY_DASHES)]} {e}" for i, e in enumerate(engines))
    layout.update(
        height=260 * len(shown) + 160,
        legend={"font": {"size": 10}},
        title={"text": _text(f"{scenario.name}: error q - q_ref (colour = case, dash = engine: {dashes})")},
    )
    return {"data": traces, "layout": layout}


def _deviation_figure(scenario: _Scenario, sub, runs: dict[str, _Run], engines: list[str]):
    """max over joints |q_a - q_b| (rad, log scale, the max of each plotted interval) per engine pair (rows) and
    setting (columns), one line per case group."""
    settings = scenario.settings
    pairs = list(itertools.combinations(engines, 2))
    titles = [_text(s) for s in settings]
    layout = subplots(
        len(pairs), len(settings), titles=titles, vertical_spacing=0.05, horizontal_spacing=0.04, shared_y=True
    )
    seen, traces = set(), []
    for first, r, (a, b), dev in _deviations(sub, runs, pairs):
        label = first["case_label"]
        starts, peaks = _binned_max(dev.t, np.maximum(dev.over_time, DEVIATION_FLOOR))
        traces.append(
            {
                "type": "scatter",
                "x": starts.astype(np.float32),
                "y": peaks.astype(np.float32),
                "mode": "lines",
                "line": {"color": _hex(scenario.colours[first["variant"]]), "width": 1.2},
                "name": _text(label),
                "legendgroup": _text(label),
                "showlegend": label not in seen,
                "hovertemplate": f"{_text(label)}<br>{_text(a)} vs {_text(b)}<br>t = %{{x:.4g}} s"
                "<br>max_j |q_a - q_b| = %{y:.3g} rad<extra></extra>",
                **trace_axes(len(settings), r + 1, settings.index(first["setting"]) + 1),
            }
        )
        seen.add(label)
    for r in range(len(pairs)):
        for c in range(len(settings)):
            _axis(layout, "y", len(settings), r + 1, c + 1).update(type="log", exponentformat="e")
    for r, (a, b) in enumerate(pairs):  # the pair names the row (titles per panel overlap once there are settings)
        _axis(layout, "y", len(settings), r + 1, 1)["title"] = {
            "text": _text(f"{a} vs {b} (rad)"),
            "font": {"size": 11},
        }
    for c in range(len(settings)):
        _axis(layout, "x", len(settings), len(pairs), c + 1)["title"] = {"text": "time (s)"}
    layout.update(
        height=200 * len(pairs) + 160,
        legend={"font": {"size": 10}},
        title={"text": _text(f"{scenario.name}: max over joints |q_a - q_b| (rad), the max of each plotted interval")},
    )
    return {"data": traces, "layout": layout}


def _axis(layout: dict[str, Any], kind: str, cols: int, row: int, col: int) -> dict[str, Any]:
    """The layout entry of panel (row, col)'s x or y axis (``kind``). Traces and layouts are plain dicts:
    building plotly's validated objects was most of the interactive view's cost."""
    return layout[f"{kind}axis{axis_suffix(cols, row, col)}"]


def _script_json(fig) -> str:
    """The figure (a {"data", "layout"} dict) as JSON that is safe inside <script>: no '<', '>' or '&' left
    (JSON string escapes instead)."""
    import plotly.io as pio

    return pio.to_json(fig, validate=False).replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


#: The meta tag holding the stamp of the interactive view's inputs (harness.report.jobs.jobs_stamp).
_STAMP_META = "<meta name='simxval-inputs' content='{}'>"


def reused_interactive(out: Path, stamp: str) -> Path | None:
    """interactive.html if it is there with ``stamp`` (in its first line), else None (it must be written)."""
    path = out / INTERACTIVE_FILE
    if not is_regular_file(path):
        return None
    try:
        with open_regular(path) as handle:
            first = handle.read(400).decode("utf-8", "replace")
    except OSError:
        return None
    return path if _STAMP_META.format(stamp) in first else None


def encoded(figures: list[tuple[str, Any]]) -> list[tuple[str, str]]:
    """``figures`` (heading, figure) with each figure as the JSON :func:`write_interactive` writes of it: the early
    worker encodes a scenario's figures as soon as they are made, so the view at the end only joins them."""
    return [(heading, figure if isinstance(figure, str) else _script_json(figure)) for heading, figure in figures]


def write_interactive(out: Path, title: str, figures: list[tuple[str, Any]], stamp: str = "") -> Path | None:
    """interactive.html: every figure (a figure, or its JSON from :func:`encoded`), with plotly.js inlined (no
    network at view time), fixed element ids (the file is reproducible) and the stamp of its inputs."""
    if not figures:
        return None
    from plotly.offline import get_plotlyjs

    parts = [
        "<!doctype html><html><head><meta charset='utf-8'>" + (_STAMP_META.format(stamp) if stamp else ""),
        f"<title>{escape(title)}: interactive view</title>",
        "<style>body{font-family:sans-serif;margin:1em 2em;color:#222}</style>",
        "<script>",
        get_plotlyjs(),
        "</script></head><body>",
        f"<h1>{escape(title)}: interactive view</h1>",
        "<p>Zoom with the mouse, hover for values, click a legend entry to hide it, double-click to show it alone. "
        "Lines are down-sampled to about {} points (deviations: the maximum of each interval). A scenario with more "
        f"than {MAX_VARIANTS_DRAWN} controller variants shows {MAX_VARIANTS_DRAWN} of them, evenly spaced, as the "
        "static figures do. The static figures "
        f"and the tables are in <a href='{REPORT_HTML}'>{REPORT_HTML}</a>.</p>".format(INTERACTIVE_POINTS),
    ]
    for i, (heading, fig) in enumerate(encoded(figures)):
        parts += [
            f"<h2>{escape(heading)}</h2>",
            f"<div id='figure-{i}'></div>",
            f"<script>(function(){{var f={fig};Plotly.newPlot('figure-{i}',f.data,f.layout,"
            "{responsive:true,displaylogo:false});})();</script>",
        ]
    parts.append("</body></html>")
    return RunFolder(out).write_text(INTERACTIVE_FILE, "\n".join(parts))
