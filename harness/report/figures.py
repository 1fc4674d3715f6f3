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

from harness.report.scenario import _deviations, _joints_shown, _Run, _Scenario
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
from harness.results.store import FIGURE_FILES, WITH_TRAJECTORY, RunFolder
from harness.spec.identity import safe_name


@dataclass(frozen=True)
class FigureOut:
    """A figure written to ``path``, its title and its caption (from the data); ``figure`` is the matplotlib Figure."""

    title: str
    path: Path
    caption: str
    figure: Any = None


def _figure(width: float, height: float):
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), layout="constrained")


def _save(fig, out: Path, pattern: str, scenario: str) -> Path:
    """The figure as ``out/<pattern with the scenario's safe name>`` (a PNG), through RunFolder.write_file."""
    return RunFolder(out).write_file(
        pattern.format(safe_name(scenario)), lambda tmp: fig.savefig(tmp, dpi=110, format="png")
    )


def _legend(fig, handles, labels, title: str) -> None:
    """The figure's legend inside the canvas, below the panels (constrained layout keeps room for it)."""
    if not labels:
        return
    columns = max(1, min(len(labels), int(fig.get_figwidth() // 3.2) or 1))
    fig.legend(
        handles,
        [_drawable(label) for label in labels],
        loc="outside lower center",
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
        Line2D([], [], color=scenario.colours[v], linestyle=scenario.style_of(v), linewidth=1.6)
        for v in scenario.variants
    ]


def figure_step_responses(out: Path, scenario: _Scenario, runs: dict[str, _Run]) -> FigureOut | None:
    """Error q_j - q_ref_j over time: rows = joints, columns = settings; every engine drawn."""
    sub = scenario.cases[scenario.cases["case_id"].isin(runs)]
    if sub.empty:
        return None
    shown, rows_caption = _joints_shown([runs[c] for c in sub["case_id"]])
    joints = runs[sub.iloc[0]["case_id"]].joints
    columns = len(scenario.settings)
    fig = _figure(max(4.4 * columns, 6.5), 2.1 * len(shown) + 1.2 + 0.22 * math.ceil(len(scenario.variants) / 3))
    axes = fig.subplots(len(shown), columns, sharex=True, squeeze=False)
    diverged = False
    for _, row in sub.iterrows():
        run = runs[row["case_id"]]
        c = scenario.settings.index(row["setting"])
        colour, style = scenario.colours[row["variant"]], scenario.style_of(row["variant"])
        t, error = _thinned(run.t, run.error, PNG_POINTS)
        for r, j in enumerate(shown):
            ax = axes[r][c]
            ax.plot(t, error[:, j], color=colour, linestyle=style, linewidth=1.3)
            if run.status != Status.OK and len(run.t):
                diverged = True
                ax.plot(run.t[-1], run.error[-1, j], marker="x", color=colour, markersize=7)
    for r, j in enumerate(shown):
        for c, setting in enumerate(scenario.settings):
            ax = axes[r][c]
            ax.axhline(0.0, color="grey", linewidth=0.6)
            ax.grid(True, alpha=0.3)
            if r == 0:
                ax.set_title(_drawable(setting), fontsize=9)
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
        "agree: the cross-engine deviation figure shows the differences."
        + (" x marks where a run diverged." if diverged else "")
    )
    path = _save(fig, out, FIGURE_FILES[0], scenario.name)
    return FigureOut(f"Step responses: {scenario.name}", path, caption, fig)


def figure_deviation(out: Path, scenario: _Scenario, runs: dict[str, _Run]) -> FigureOut | None:
    """max over joints |q_a - q_b| over time: rows = engine pairs, columns = settings; one line per case group."""
    sub = scenario.cases[scenario.cases["case_id"].isin(runs)]
    engines = sorted(sub["engine"].unique())
    if len(engines) < 2:
        return None
    pairs = list(itertools.combinations(engines, 2))
    columns = len(scenario.settings)
    fig = _figure(max(4.4 * columns, 6.5), 1.9 * len(pairs) + 1.2 + 0.22 * math.ceil(len(scenario.variants) / 3))
    axes = fig.subplots(len(pairs), columns, sharex=True, sharey=True, squeeze=False)
    axes[0][0].set_yscale("log")  # once: shared by every panel (semilogy per line re-sets the scale each time)
    worst = {(p, s): (0.0, "") for p in pairs for s in scenario.settings}
    for first, r, (a, b), dev in _deviations(sub, runs, pairs):
        c = scenario.settings.index(first["setting"])
        colour, style = scenario.colours[first["variant"]], scenario.style_of(first["variant"])
        t, peaks = _binned_max(dev.t, np.maximum(dev.over_time, DEVIATION_FLOOR), PNG_POINTS)
        axes[r][c].plot(t, peaks, color=colour, linestyle=style, linewidth=1.1)
        key = ((a, b), first["setting"])
        if dev.max_abs >= worst[key][0]:
            worst[key] = (dev.max_abs, dev.worst_joint)
    for r, pair in enumerate(pairs):
        for c, setting in enumerate(scenario.settings):
            ax = axes[r][c]
            value, joint = worst[(pair, setting)]
            head = f"{setting}\n" if r == 0 else ""
            ax.set_title(
                _drawable(f"{head}{pair[0]} vs {pair[1]}: worst {value:.2g} rad" + (f" ({joint})" if joint else "")),
                fontsize=8,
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
    )
    path = _save(fig, out, FIGURE_FILES[1], scenario.name)
    return FigureOut(f"Cross-engine deviation: {scenario.name}", path, caption, fig)


def figure_constraints(out: Path, scenario: _Scenario) -> FigureOut | None:
    """||phi(q)|| over time: one panel per case label and setting, one line per engine."""
    folder = RunFolder(out)
    sub = scenario.cases
    if "max_constraint_violation" not in sub or sub["max_constraint_violation"].isna().all():
        return None
    panels = list(dict.fromkeys(zip(sub["case_label"], sub["setting"])))
    engines = sorted(sub["engine"].unique())
    colours = {e: OKABE_ITO[i % len(OKABE_ITO)] for i, e in enumerate(engines)}
    columns = min(len(panels), 4)
    rows = math.ceil(len(panels) / columns)
    fig = _figure(max(4.2 * columns, 6.5), 2.8 * rows + 1.0)
    axes = fig.subplots(rows, columns, sharey=True, squeeze=False)
    axes[0][0].set_yscale("log")
    several_settings = len(scenario.settings) > 1
    for k, (label, setting) in enumerate(panels):
        ax = axes[k // columns][k % columns]
        for _, row in sub[(sub["case_label"] == label) & (sub["setting"] == setting)].iterrows():
            if row["status"] not in WITH_TRAJECTORY:
                continue
            frame = folder.load_trajectory(row["case_id"], columns=["t", "joint", "constraint_violation"])
            first = frame.drop_duplicates("t")
            i = engines.index(row["engine"])
            ax.plot(
                first["t"],
                np.maximum(first["constraint_violation"], DEVIATION_FLOOR),
                color=colours[row["engine"]],
                linestyle=ENGINE_LINESTYLES[i % len(ENGINE_LINESTYLES)],
                linewidth=1.2,
            )
        ax.set_title(_drawable(label + (f"\n{setting}" if several_settings else "")), fontsize=8)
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
    path = _save(fig, out, FIGURE_FILES[2], scenario.name)
    return FigureOut(f"Constraint violation: {scenario.name}", path, caption, fig)
