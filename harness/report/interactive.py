"""The interactive view (``interactive.html``): the trajectories and pairwise deviations of every scenario as Plotly
figures to zoom, hover and toggle, with plotly.js inlined (it works offline) and fixed element ids (the file is
reproducible)."""

from __future__ import annotations

import itertools
from html import escape
from pathlib import Path
from typing import Any

import numpy as np

from harness.report.scenario import _deviations, _joints_shown, _Run, _Scenario
from harness.report.style import DEVIATION_FLOOR, INTERACTIVE_POINTS, PLOTLY_DASHES, _binned_max, _strided
from harness.results.store import INTERACTIVE_FILE, REPORT_HTML, RunFolder


def _hex(colour: Any) -> str:
    from matplotlib.colors import to_hex

    return to_hex(colour)


def _text(value: Any) -> str:
    """Text for a Plotly figure: Plotly renders a few HTML tags in text, so a user's names are escaped."""
    return escape(str(value))


def interactive_figures(scenario: _Scenario, runs: dict[str, _Run]) -> list[tuple[str, Any]]:
    """(title, plotly Figure) pairs for one scenario: the trajectories (rows = joints, columns = settings, one
    legend entry per case label and engine) and, with two engines or more, the pairwise deviations (rows = engine
    pairs)."""
    sub = scenario.cases[scenario.cases["case_id"].isin(runs)]
    if sub.empty:
        return []
    engines = sorted(sub["engine"].unique())
    out = [(f"{scenario.name}: trajectories", _trajectories_figure(scenario, sub, runs, engines))]
    if len(engines) >= 2:
        out.append((f"{scenario.name}: cross-engine deviation", _deviation_figure(scenario, sub, runs, engines)))
    return out


def _trajectories_figure(scenario: _Scenario, sub, runs: dict[str, _Run], engines: list[str]):
    """The error q - q_ref (rad) of the shown joints (rows) per setting (columns): colour = case, dash = engine."""
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    shown, _ = _joints_shown([runs[c] for c in sub["case_id"]])
    joints = runs[sub.iloc[0]["case_id"]].joints
    settings = scenario.settings
    titles = [_text(s) for s in settings] + [""] * (len(shown) - 1) * len(settings)
    fig = make_subplots(
        rows=len(shown),
        cols=len(settings),
        shared_xaxes=True,
        subplot_titles=titles,
        vertical_spacing=0.06,
        horizontal_spacing=0.05,
    )
    seen, traces, rows, cols = set(), [], [], []
    for _, row in sub.iterrows():
        run = runs[row["case_id"]]
        group = f"{row['case_label']} | {row['engine']}"
        colour = _hex(scenario.colours[row["variant"]])
        dash = PLOTLY_DASHES[engines.index(row["engine"]) % len(PLOTLY_DASHES)]
        for r, j in enumerate(shown):
            values, stride = _strided(run.error[:, j])
            traces.append(
                go.Scatter(
                    y=values.astype(np.float32),
                    x0=float(run.t[0]),
                    dx=float(run.t[stride] - run.t[0]) if len(run.t) > stride else 1.0,
                    mode="lines",
                    line={"color": colour, "dash": dash, "width": 1.4},
                    name=_text(group),
                    legendgroup=_text(group),
                    showlegend=group not in seen,
                    hovertemplate=f"{_text(group)}<br>{_text(row['setting'])}<br>{_text(joints[j])}"
                    "<br>t = %{x:.4g} s<br>q - q_ref = %{y:.4g} rad<extra></extra>",
                )
            )
            rows.append(r + 1)
            cols.append(settings.index(row["setting"]) + 1)
            seen.add(group)
    fig.add_traces(traces, rows=rows, cols=cols)
    for r, j in enumerate(shown):
        fig.update_yaxes(title_text=_text(f"{joints[j]}: q - q_ref (rad)"), row=r + 1, col=1)
    fig.update_xaxes(title_text="time (s)", row=len(shown), col=None)
    fig.update_layout(
        height=260 * len(shown) + 160,
        template="plotly_white",
        legend={"font": {"size": 10}},
        title={
            "text": _text(
                f"{scenario.name}: error q - q_ref (colour = case, dash = engine: "
                + ", ".join(f"{PLOTLY_DASHES[i % len(PLOTLY_DASHES)]} {e}" for i, e in enumerate(engines))
                + ")"
            )
        },
    )
    return fig


def _deviation_figure(scenario: _Scenario, sub, runs: dict[str, _Run], engines: list[str]):
    """max over joints |q_a - q_b| (rad, log scale, the max of each plotted interval) per engine pair (rows) and
    setting (columns), one line per case group."""
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    settings = scenario.settings
    pairs = list(itertools.combinations(engines, 2))
    dev_fig = make_subplots(
        rows=len(pairs),
        cols=len(settings),
        shared_xaxes=True,
        shared_yaxes=True,
        subplot_titles=[_text(s) for s in settings] + [""] * (len(pairs) - 1) * len(settings),
        vertical_spacing=0.05,
        horizontal_spacing=0.04,
    )
    seen, traces, rows, cols = set(), [], [], []
    for first, r, (a, b), dev in _deviations(sub, runs, pairs):
        label = first["case_label"]
        starts, peaks = _binned_max(dev.t, np.maximum(dev.over_time, DEVIATION_FLOOR))
        traces.append(
            go.Scatter(
                x=starts.astype(np.float32),
                y=peaks.astype(np.float32),
                mode="lines",
                line={"color": _hex(scenario.colours[first["variant"]]), "width": 1.2},
                name=_text(label),
                legendgroup=_text(label),
                showlegend=label not in seen,
                hovertemplate=f"{_text(label)}<br>{_text(a)} vs {_text(b)}<br>t = %{{x:.4g}} s"
                "<br>max_j |q_a - q_b| = %{y:.3g} rad<extra></extra>",
            )
        )
        rows.append(r + 1)
        cols.append(settings.index(first["setting"]) + 1)
        seen.add(label)
    if traces:
        dev_fig.add_traces(traces, rows=rows, cols=cols)
    dev_fig.update_yaxes(type="log", exponentformat="e")
    for r, (a, b) in enumerate(pairs):  # the pair names the row (titles per panel overlap once there are settings)
        dev_fig.update_yaxes(title_text=_text(f"{a} vs {b} (rad)"), title_font={"size": 11}, row=r + 1, col=1)
    dev_fig.update_xaxes(title_text="time (s)", row=len(pairs), col=None)
    dev_fig.update_layout(
        height=200 * len(pairs) + 160,
        template="plotly_white",
        legend={"font": {"size": 10}},
        title={"text": _text(f"{scenario.name}: max over joints |q_a - q_b| (rad), the max of each plotted interval")},
    )
    return dev_fig


def _script_json(fig) -> str:
    """The figure as JSON that is safe inside <script>: no '<', '>' or '&' left (JSON string escapes instead)."""
    import plotly.io as pio

    return pio.to_json(fig, validate=False).replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def write_interactive(out: Path, title: str, figures: list[tuple[str, Any]]) -> Path | None:
    """interactive.html: every figure, with plotly.js inlined (no network at view time), fixed element ids (the
    file is reproducible)."""
    if not figures:
        return None
    from plotly.offline import get_plotlyjs

    parts = [
        "<!doctype html><html><head><meta charset='utf-8'>",
        f"<title>{escape(title)}: interactive view</title>",
        "<style>body{font-family:sans-serif;margin:1em 2em;color:#222}</style>",
        "<script>",
        get_plotlyjs(),
        "</script></head><body>",
        f"<h1>{escape(title)}: interactive view</h1>",
        "<p>Zoom with the mouse, hover for values, click a legend entry to hide it, double-click to show it alone. "
        "Lines are down-sampled to about {} points (deviations: the maximum of each interval). The static figures "
        f"and the tables are in <a href='{REPORT_HTML}'>{REPORT_HTML}</a>.</p>".format(INTERACTIVE_POINTS),
    ]
    for i, (heading, fig) in enumerate(figures):
        parts += [
            f"<h2>{escape(heading)}</h2>",
            f"<div id='figure-{i}'></div>",
            f"<script>(function(){{var f={_script_json(fig)};Plotly.newPlot('figure-{i}',f.data,f.layout,"
            "{responsive:true,displaylogo:false});})();</script>",
        ]
    parts.append("</body></html>")
    return RunFolder(out).write_text(INTERACTIVE_FILE, "\n".join(parts))
