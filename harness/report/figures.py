"""The report's static figures (matplotlib, no pyplot state), one PNG per scenario each: step responses (rows =
joints, columns = settings), the cross-engine deviation (rows = engine pairs) and the constraint violation of
constrained plants; each with a caption written from the data."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from harness.report.scenario import _deviations, _joints_shown, _Run, _Scenario, load_runs
from harness.report.style import (
    DEVIATION_FLOOR,
    ENGINE_LINESTYLES,
    OKABE_ITO,
    PNG_POINTS,
    _binned_max,
    _drawable,
    _thinned,
)
from harness.results.status import Status
from harness.results.store import FIGURE_FILES, RunFolder
from harness.spec.identity import safe_name

#: The PNG text key holding the digest of a figure's inputs (harness.report.jobs redraws a figure only when it
#: changed).
STAMP_KEY = "simxval-inputs"


@dataclass(frozen=True)
class FigureOut:
    """A figure written to ``path``, its title and its caption (from the data); ``figure`` is the matplotlib Figure."""

    title: str
    path: Path
    caption: str
    figure: Any = None


#: Fixed margins of every figure (inches): the y tick labels and label on the left, the suptitle on top, the tick
#: labels and x label at the bottom, and per line of a panel title. A fixed layout instead of matplotlib's
#: constrained layout, whose solver measured 10 % of the report's profile (every tick label's extent, per draw).
LEFT_IN, RIGHT_IN, SUPTITLE_IN, XAXIS_IN, TITLE_LINE_IN = 0.95, 0.2, 0.5, 0.52, 0.17
#: Panel titles at the top edge of their axes: a title whose position is given is not moved clear of the tick
#: labels, a search through every tick's extent that was a third of the deviation figure's drawing time (no panel
#: has tick labels on top).
TITLE_Y = 1.0
#: Legend below the panels (inches): its title, one line of entries at font size 8, the handle and spacing of an
#: entry, one character of a label; labels are wrapped at LEGEND_WRAP characters.
LEGEND_TITLE_IN, LEGEND_LINE_IN, LEGEND_HANDLE_IN, LEGEND_CHAR_IN, LEGEND_WRAP = 0.26, 0.17, 0.75, 0.062, 56


def _wrapped(labels: list[str]) -> list[str]:
    """Legend labels broken into lines of at most LEGEND_WRAP characters (a long gain list stays in the canvas)."""
    import textwrap

    return ["\n".join(textwrap.wrap(str(label), LEGEND_WRAP)) or str(label) for label in labels]


def _legend_shape(width: float, labels: list[str]) -> tuple[int, int]:
    """(columns, text lines) of a legend of ``labels`` (wrapped) across a figure ``width`` inches wide: as many
    columns as the longest label leaves room for, at most one per 3.2 inches."""
    if not labels:
        return 1, 0
    wrapped = _wrapped(labels)
    longest = max(len(line) for label in wrapped for line in label.split("\n"))
    entry = LEGEND_HANDLE_IN + LEGEND_CHAR_IN * longest
    columns = max(1, min(len(labels), int((width - 0.3) // entry), int(width // 3.2) or 1))
    lines_per_entry = max(label.count("\n") + 1 for label in wrapped)
    return columns, math.ceil(len(labels) / columns) * lines_per_entry


def _legend_height(width: float, labels: list[str]) -> float:
    return LEGEND_TITLE_IN + LEGEND_LINE_IN * _legend_shape(width, labels)[1] + 0.1 if labels else 0.0


def _grid(width, panel_height, rows, columns, *, title_lines=1, top_lines=0, legend=(), sharex=False, sharey=False):
    """(Figure, (rows, columns) axes) with every panel ``panel_height`` inches tall and fixed margins: room for
    the suptitle, ``title_lines`` lines of panel title above each row (``top_lines`` more above the first), the
    x axis below the last row and a legend of the labels ``legend`` under it."""
    from matplotlib.figure import Figure

    top = SUPTITLE_IN + TITLE_LINE_IN * (title_lines + top_lines)
    bottom = XAXIS_IN + _legend_height(width, list(legend))
    gap_y = TITLE_LINE_IN * title_lines + (0.12 if sharex else XAXIS_IN)  # shared x: no tick labels between rows
    gap_x = 0.3 if sharey else 0.75
    height = top + bottom + rows * panel_height + (rows - 1) * gap_y
    fig = Figure(figsize=(width, height))
    panel_width = (width - LEFT_IN - RIGHT_IN - (columns - 1) * gap_x) / columns
    fig.subplots_adjust(
        left=LEFT_IN / width,
        right=1 - RIGHT_IN / width,
        bottom=bottom / height,
        top=1 - top / height,
        hspace=gap_y / panel_height,
        wspace=gap_x / panel_width,
    )
    return fig, fig.subplots(rows, columns, sharex=sharex, sharey=sharey, squeeze=False)


def _save(fig, out: Path, pattern: str, scenario: str, title: str = "", caption: str = "", stamp: str = "") -> Path:
    """The figure as ``out/<pattern with the scenario's safe name>`` (a PNG), through RunFolder.write_file, with
    its title, caption and the digest of its inputs (``stamp``, see harness.report.jobs) as PNG text."""
    metadata = {"Title": title, "Description": caption, STAMP_KEY: stamp}
    return RunFolder(out).write_file(
        pattern.format(safe_name(scenario)), lambda tmp: fig.savefig(tmp, dpi=110, format="png", metadata=metadata)
    )


def _legend(fig, handles, labels, title: str) -> None:
    """The figure's legend inside the canvas, below the panels, in the room :func:`_grid` keeps for it."""
    if not labels:
        return
    columns, _ = _legend_shape(fig.get_figwidth(), labels)
    fig.legend(
        handles,
        [_drawable(label) for label in _wrapped(labels)],
        loc="lower center",
        bbox_to_anchor=(0.5, 0.06 / fig.get_figheight()),
        ncols=columns,
        fontsize=8,
        title=_drawable(title),
        title_fontsize=8,
        frameon=False,
    )


def _decades(ax) -> None:
    """A log axis with a tick every few decades and no minor ticks (hundreds of minor ticks per panel made a
    24-panel figure take half a minute to lay out)."""
    from matplotlib.ticker import LogLocator, NullLocator

    ax.yaxis.set_major_locator(LogLocator(base=10, numticks=6))
    ax.yaxis.set_minor_locator(NullLocator())
    ax.grid(True, which="major", alpha=0.3)


def _variant_handles(scenario: _Scenario):
    from matplotlib.lines import Line2D

    return [
        Line2D([], [], color=scenario.colours[v], linestyle=scenario.style_of(v), linewidth=1.6, **_marks(scenario, v))
        for v in scenario.drawn
    ]


def _marks(scenario: _Scenario, variant: str, points: int = 0) -> dict[str, Any]:
    """The marker keywords of a variant's line (none for the first eight): ``points`` samples, marked 12 times."""
    marker = scenario.markers.get(variant, "")
    if not marker:
        return {}
    return {"marker": marker, "markersize": 4, "markevery": max(1, points // 12) if points else None}


def _drawn_rows(scenario: _Scenario, sub):
    """The rows of ``sub`` whose variant is drawn, in the variants' order."""
    drawn = sub[sub["variant"].isin(scenario.drawn)]
    rank = {v: i for i, v in enumerate(scenario.drawn)}
    return drawn.iloc[np.argsort([rank[v] for v in drawn["variant"]], kind="stable")]


#: An engine's step response that stays within this fraction of its panel's range of one already drawn (same
#: variant and setting) is not drawn again: at 176 pixels a panel it would cover the same pixels (0.1 pixel). The
#: four engines of the paper agree to 1e-12 rad, so this draws a quarter of its lines; the deviation figure shows
#: the differences.
SAME_LINE = 5e-4


def _panel_spans(lines, settings: list[str], shown: list[int]) -> dict[tuple[int, int], float]:
    """(column, joint) -> the range (max - min, rad) of the errors drawn in that panel (absent: nothing finite)."""
    bounds: dict[tuple[int, int], tuple[float, float]] = {}
    for row, _, _, error in lines:
        c = settings.index(row["setting"])
        for j in shown:
            values = error[:, j][np.isfinite(error[:, j])]
            if len(values):
                low, high = bounds.get((c, j), (np.inf, -np.inf))
                bounds[(c, j)] = (min(low, values.min()), max(high, values.max()))
    return {key: high - low for key, (low, high) in bounds.items()}


def _covered(t: np.ndarray, values: np.ndarray, earlier, tolerance: float) -> bool:
    """Whether a line (t, values) lies within ``tolerance`` of one of ``earlier`` on the same samples."""
    for t_drawn, drawn in earlier:
        if len(t_drawn) == len(t) and np.array_equal(t_drawn, t):
            with np.errstate(invalid="ignore"):
                if np.nanmax(np.abs(values - drawn), initial=0.0) <= tolerance:
                    return True
    return False


def figure_step_responses(out: Path, scenario: _Scenario, runs: dict[str, _Run], stamp: str = "") -> FigureOut | None:
    """Error q_j - q_ref_j over time: rows = joints, columns = settings; every engine drawn."""
    sub = scenario.cases[scenario.cases["case_id"].isin(runs)]
    if sub.empty:
        return None
    shown, rows_caption = _joints_shown([runs[c] for c in sub["case_id"]])
    joints = runs[sub.iloc[0]["case_id"]].joints
    columns = len(scenario.settings)
    fig, axes = _grid(max(4.4 * columns, 6.5), 1.6, len(shown), columns, legend=scenario.legend_labels, sharex=True)
    diverged = False
    lines = [
        (row, runs[row["case_id"]], *_thinned(runs[row["case_id"]].t, runs[row["case_id"]].error, PNG_POINTS))
        for _, row in _drawn_rows(scenario, sub).iterrows()
    ]
    span = _panel_spans(lines, scenario.settings, shown)
    drawn: dict[tuple[str, int, int], list[tuple[np.ndarray, np.ndarray]]] = {}
    for row, run, t, error in lines:
        c = scenario.settings.index(row["setting"])
        colour, style = scenario.colours[row["variant"]], scenario.style_of(row["variant"])
        marks = _marks(scenario, row["variant"], len(t))
        for r, j in enumerate(shown):
            ax = axes[r][c]
            earlier = drawn.setdefault((row["variant"], c, j), [])
            if run.status != Status.OK or not _covered(t, error[:, j], earlier, span.get((c, j), 0.0) * SAME_LINE):
                ax.plot(t, error[:, j], color=colour, linestyle=style, linewidth=1.3, **marks)
                earlier.append((t, error[:, j]))
            if run.status != Status.OK and len(run.t):
                diverged = True
                ax.plot(run.t[-1], run.error[-1, j], marker="x", color=colour, markersize=7)
    for r, j in enumerate(shown):
        for c, setting in enumerate(scenario.settings):
            ax = axes[r][c]
            ax.axhline(0.0, color="grey", linewidth=0.6)
            ax.grid(True, alpha=0.3)
            if r == 0:
                ax.set_title(_drawable(setting), fontsize=9, y=TITLE_Y)
            if c == 0:
                ax.set_ylabel(_drawable(f"{joints[j]}: q - q_ref (rad)"), fontsize=8)
            if r == len(shown) - 1:
                ax.set_xlabel("time (s)")
    engines = sorted(sub["engine"].unique())
    _legend(fig, _variant_handles(scenario), scenario.legend_labels, "controller and parameters")
    fig.suptitle(_drawable(f"{scenario.name}: step response on every engine ({', '.join(engines)})"), fontsize=10)
    caption = (
        f"{scenario.name}: the error q - q_ref of each joint over time; {rows_caption}, columns = settings. "
        f"Colour = controller and parameters (legend; {scenario.seeds_caption()}); {scenario.style_caption()}. "
        "Every engine "
        f"({', '.join(engines)}) is drawn in the same colour and style, so the lines coincide where the engines "
        "agree (a line within 0.05 % of its panel's range of one already drawn is not drawn again: it would cover the "
        "same pixels); the cross-engine deviation figure shows the differences."
        + (" x marks where a run diverged." if diverged else "")
        + scenario.drawn_caption()
    )
    title = f"Step responses: {scenario.name}"
    path = _save(fig, out, FIGURE_FILES[0], scenario.name, title, caption, stamp)
    return FigureOut(title, path, caption, fig)


def figure_deviation(out: Path, scenario: _Scenario, runs: dict[str, _Run], stamp: str = "") -> FigureOut | None:
    """max over joints |q_a - q_b| over time: rows = engine pairs, columns = settings; one line per case group."""
    sub = scenario.cases[scenario.cases["case_id"].isin(runs)]
    engines = sorted(sub["engine"].unique())
    if len(engines) < 2:
        return None
    pairs = list(itertools.combinations(engines, 2))
    columns = len(scenario.settings)
    fig, axes = _grid(
        max(4.4 * columns, 6.5),
        1.45,
        len(pairs),
        columns,
        top_lines=1,  # the first row's titles name the setting
        legend=scenario.legend_labels,
        sharex=True,
        sharey=True,
    )
    axes[0][0].set_yscale("log")  # once: shared by every panel (semilogy per line re-sets the scale each time)
    worst = {(p, s): (0.0, "") for p in pairs for s in scenario.settings}
    drawn = set(scenario.drawn)
    for first, r, (a, b), dev in _deviations(sub, runs, pairs):
        key = ((a, b), first["setting"])
        if dev.max_abs >= worst[key][0]:  # every case group counts in the panel's worst, drawn or not
            worst[key] = (dev.max_abs, dev.worst_joint)
        if first["variant"] not in drawn:
            continue
        c = scenario.settings.index(first["setting"])
        colour, style = scenario.colours[first["variant"]], scenario.style_of(first["variant"])
        t, peaks = _binned_max(dev.t, np.maximum(dev.over_time, DEVIATION_FLOOR), PNG_POINTS)
        axes[r][c].plot(
            t, peaks, color=colour, linestyle=style, linewidth=1.1, **_marks(scenario, first["variant"], len(t))
        )
    for r, pair in enumerate(pairs):
        for c, setting in enumerate(scenario.settings):
            ax = axes[r][c]
            value, joint = worst[(pair, setting)]
            head = f"{setting}\n" if r == 0 else ""
            ax.set_title(
                _drawable(f"{head}{pair[0]} vs {pair[1]}: worst {value:.2g} rad" + (f" ({joint})" if joint else "")),
                fontsize=8,
                y=TITLE_Y,
            )
            if scenario.q_max_dev is not None:
                ax.axhline(scenario.q_max_dev, color="black", linewidth=0.8, linestyle=(0, (4, 2)))
            _decades(ax)
            if c == 0:
                ax.set_ylabel("max_j |q_a - q_b| (rad)", fontsize=8)
            if r == len(pairs) - 1:
                ax.set_xlabel("time (s)")
    _legend(fig, _variant_handles(scenario), scenario.legend_labels, "controller and parameters")
    fig.suptitle(_drawable(f"{scenario.name}: cross-engine deviation, every pair of {', '.join(engines)}"), fontsize=10)
    tolerance = (
        f" The dashed black line is the scenario's q_max_dev = {scenario.q_max_dev:.3g} rad."
        if scenario.q_max_dev is not None
        else ""
    )
    caption = (
        f"{scenario.name}: the largest deviation over joints, max_j |q_a - q_b| (rad, log scale; drawn down to "
        f"{DEVIATION_FLOOR:g} rad, which means identical), for every engine pair (rows; each panel's title names "
        f"its worst deviation and joint) and setting (columns). Colour = controller and parameters (legend; "
        f"{scenario.seeds_caption()}); {scenario.style_caption()}. Each line is drawn through the maximum of every "
        f"short interval, so no peak is lost. Runs that diverged are compared up to the divergence.{tolerance}"
        + scenario.drawn_caption()
    )
    title = f"Cross-engine deviation: {scenario.name}"
    path = _save(fig, out, FIGURE_FILES[1], scenario.name, title, caption, stamp)
    return FigureOut(title, path, caption, fig)


def figure_constraints(
    out: Path, scenario: _Scenario, runs: dict[str, _Run] | None = None, stamp: str = ""
) -> FigureOut | None:
    """||phi(q)|| over time: one panel per case label and setting, one line per engine (``runs`` as
    harness.report.scenario.load_runs reads them; read here when not given)."""
    sub = scenario.cases
    if "max_constraint_violation" not in sub or sub["max_constraint_violation"].isna().all():
        return None
    panels = list(dict.fromkeys(zip(sub["case_label"], sub["setting"])))
    engines = sorted(sub["engine"].unique())
    colours = {e: OKABE_ITO[i % len(OKABE_ITO)] for i, e in enumerate(engines)}
    if runs is None:
        runs = load_runs(RunFolder(out), sub)
    columns = min(len(panels), 4)
    rows = math.ceil(len(panels) / columns)
    several_settings = len(scenario.settings) > 1
    width = max(4.2 * columns, 6.5)
    fig, axes = _grid(width, 2.0, rows, columns, title_lines=3 if several_settings else 2, legend=engines, sharey=True)
    axes[0][0].set_yscale("log")
    for k, (label, setting) in enumerate(panels):
        ax = axes[k // columns][k % columns]
        for _, row in sub[(sub["case_label"] == label) & (sub["setting"] == setting)].iterrows():
            run = runs.get(row["case_id"])
            if run is None or run.constraint_violation is None:
                continue
            i = engines.index(row["engine"])
            t, phi = _thinned(run.t, run.constraint_violation, PNG_POINTS)
            ax.plot(
                t,
                np.maximum(phi, DEVIATION_FLOOR),
                color=colours[row["engine"]],
                linestyle=ENGINE_LINESTYLES[i % len(ENGINE_LINESTYLES)],
                linewidth=1.2,
            )
        ax.set_title(_drawable(label + (f"\n{setting}" if several_settings else "")), fontsize=8, y=TITLE_Y)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("||phi(q)|| (m or rad)" if k % columns == 0 else "")
        _decades(ax)
    for k in range(len(panels), rows * columns):
        axes[k // columns][k % columns].set_visible(False)
    from matplotlib.lines import Line2D

    handles = [
        Line2D([], [], color=colours[e], linestyle=ENGINE_LINESTYLES[i % len(ENGINE_LINESTYLES)])
        for i, e in enumerate(engines)
    ]
    _legend(fig, handles, engines, "engine")
    fig.suptitle(_drawable(f"{scenario.name}: constraint violation per engine"), fontsize=10)
    caption = (
        f"{scenario.name}: the constraint violation ||phi(q)|| over time (log scale), one panel per controller, "
        "parameters and seed; colour and line style = engine (legend)."
    )
    title = f"Constraint violation: {scenario.name}"
    path = _save(fig, out, FIGURE_FILES[2], scenario.name, title, caption, stamp)
    return FigureOut(title, path, caption, fig)
