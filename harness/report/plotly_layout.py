"""Plotly subplot layouts as plain dicts, the same keys ``plotly.subplots.make_subplots`` writes (axis domains,
anchors, shared axes, panel titles) and the look of its "plotly_white" template, without building plotly's
validated objects: on the paper's report that machinery (and the import of plotly.graph_objects it needs) was a
quarter of a second a process for a few dicts. plotly.js reads them as they are."""

from __future__ import annotations

from typing import Any

_GRID = {"gridcolor": "#EBF0F8", "linecolor": "#EBF0F8", "zerolinecolor": "#EBF0F8", "zerolinewidth": 2}
#: The layout part of plotly's "plotly_white" template that these figures use (plotly 6: the same values).
WHITE_TEMPLATE = {
    "layout": {
        "xaxis": {**_GRID, "ticks": "", "title": {"standoff": 15}, "automargin": True},
        "yaxis": {**_GRID, "ticks": "", "title": {"standoff": 15}, "automargin": True},
        "plot_bgcolor": "white",
        "paper_bgcolor": "white",
        "font": {"color": "#2a3f5f"},
        "hovermode": "closest",
        "title": {"x": 0.05},
    }
}


def axis_suffix(cols: int, row: int, col: int) -> str:
    """The number plotly gives panel (row, col), 1-based from the top left, row by row ("" for the first)."""
    k = (row - 1) * cols + col
    return "" if k == 1 else str(k)


def trace_axes(cols: int, row: int, col: int) -> dict[str, str]:
    """The trace keys that put a trace in panel (row, col): {"xaxis": "x3", "yaxis": "y3"}."""
    suffix = axis_suffix(cols, row, col)
    return {"xaxis": f"x{suffix}", "yaxis": f"y{suffix}"}


def subplots(rows: int, cols: int, *, titles, vertical_spacing: float, horizontal_spacing: float, shared_y=False):
    """The layout of a rows x cols grid with x axes shared down each column (tick labels on the bottom row only),
    y axes shared along each row when ``shared_y``, and ``titles`` (one per panel, row by row; "" for none)
    above their panels, as make_subplots(shared_xaxes=True, shared_yaxes=shared_y) lays them out."""
    width = (1.0 - horizontal_spacing * (cols - 1)) / cols
    height = (1.0 - vertical_spacing * (rows - 1)) / rows
    layout: dict[str, Any] = {"template": WHITE_TEMPLATE, "annotations": []}
    for row in range(1, rows + 1):
        top = 1.0 - (row - 1) * (height + vertical_spacing)
        for col in range(1, cols + 1):
            left = (col - 1) * (width + horizontal_spacing)
            suffix = axis_suffix(cols, row, col)
            xaxis: dict[str, Any] = {"anchor": f"y{suffix}", "domain": [left, left + width]}
            yaxis: dict[str, Any] = {"anchor": f"x{suffix}", "domain": [max(top - height, 0.0), top]}
            if row < rows:
                xaxis.update(matches=f"x{axis_suffix(cols, rows, col)}", showticklabels=False)
            if shared_y and col > 1:
                yaxis.update(matches=f"y{axis_suffix(cols, row, 1)}", showticklabels=False)
            layout[f"xaxis{suffix}"], layout[f"yaxis{suffix}"] = xaxis, yaxis
            title = titles[(row - 1) * cols + col - 1] if (row - 1) * cols + col - 1 < len(titles) else ""
            if title:
                layout["annotations"].append(
                    {
                        "font": {"size": 16},
                        "showarrow": False,
                        "text": title,
                        "x": left + width / 2,
                        "xanchor": "center",
                        "xref": "paper",
                        "y": top,
                        "yanchor": "bottom",
                        "yref": "paper",
                    }
                )
    return layout
