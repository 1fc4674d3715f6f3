"""The picture of a cross-validation (``CrossValidation.plot``): each joint's error on every engine and the
pairwise deviations against the tolerance, in the report's palette; a recorded log (``against=``) as markers."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from harness.results.status import Status
from harness.verdict.deviation import CrossValidationError

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

#: The legend label of a recorded log (``cross_validate(..., against=log)``) in the figure.
RECORDED_LABEL = "recorded"
#: At most this many markers of a recorded log per panel (a 500 Hz log of 10 s would be a solid band).
MAX_LOG_MARKERS = 250


def plot_cross_validation(result: Any, joints: Sequence[str] | None = None) -> "Figure":
    """``result.plot()`` of a :class:`harness.crossval.CrossValidation`: a matplotlib Figure. Top row, each
    joint's error q - q_ref (rad) on every engine; bottom, max over joints of |q_a - q_b| (rad) for every engine
    pair, on a log scale with the ``q_max_dev`` line.

    ``joints`` chooses which joints get a panel (default every joint, up to 6; beyond that the 6 with the
    largest error). Uses no pyplot state (safe in tests; notebooks show the returned figure).

    With ``result.recorded`` (a log given as ``against=``): its error q_log - q_ref as markers labelled
    :data:`RECORDED_LABEL` in the top row (the log's q_ref where finite, else the first engine's interpolated
    linearly onto the log's times), and each engine's max over joints of |q - q_log| in the bottom panel.
    """
    from matplotlib.figure import Figure

    from harness.report.style import ENGINE_LINESTYLES, OKABE_ITO

    shown = _joints_to_plot(result, joints)
    columns = max(len(shown), 1)
    fig = Figure(figsize=(3.6 * columns + 0.8, 5.6), layout="constrained")
    grid = fig.add_gridspec(2, columns)
    engines = list(result.trajectories)
    colours = {e: OKABE_ITO[i % len(OKABE_ITO)] for i, e in enumerate(result.engines)}
    for c, joint in enumerate(shown):
        ax = fig.add_subplot(grid[0, c])
        for i, engine in enumerate(engines):
            trajectory = result.trajectories[engine]
            j = trajectory.joints.index(joint)
            ax.plot(
                trajectory.t,
                trajectory.error[:, j],
                color=colours[engine],
                linestyle=ENGINE_LINESTYLES[i % len(ENGINE_LINESTYLES)],
                linewidth=1.4,
                label=f"{engine} ({result.statuses[engine]})" if result.statuses[engine] != Status.OK else engine,
            )
        if getattr(result, "recorded", None) is not None and engines:
            _plot_log_error(ax, result, joint)
        ax.set_title(f"joint {joint!r}", fontsize=9)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("q - q_ref (rad)" if c == 0 else "")
        ax.grid(True, alpha=0.3)
        if c == 0 and engines:
            ax.legend(fontsize=8, loc="best")
    ax = fig.add_subplot(grid[1, :])
    pairs = result.deviations()
    for i, ((a, b), dev) in enumerate(pairs.items()):
        ax.semilogy(
            dev.t,
            np.maximum(dev.over_time, 1e-17),
            color=OKABE_ITO[(i + 1) % len(OKABE_ITO)],
            linestyle=ENGINE_LINESTYLES[i % len(ENGINE_LINESTYLES)],
            linewidth=1.2,
            label=f"{a} vs {b} (worst joint {dev.worst_joint})",
        )
    for engine, dev in getattr(result, "against", {}).items():
        every = _marker_stride(len(dev.t))
        ax.semilogy(
            dev.t[::every],
            np.maximum(dev.over_time[::every], 1e-17),
            color=colours.get(engine, "black"),
            linestyle="none",
            marker=".",
            markersize=3,
            label=f"{engine} vs {RECORDED_LABEL} ({dev.interpolation} interpolation error "
            f"{dev.interpolation_error:.2g} rad)",
        )
    ax.axhline(
        result.tolerances.q_max_dev,
        color="black",
        linewidth=0.8,
        linestyle="--",
        label=f"q_max_dev {result.tolerances.q_max_dev:.3g} rad",
    )
    if not engines:  # nothing to draw: the panel says why each engine has no run instead of staying blank
        ax.text(0.5, 0.5, no_run_text(result), ha="center", va="center", wrap=True, fontsize=8, transform=ax.transAxes)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("max over joints |q_a - q_b| (rad)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="best", ncol=2 if len(ax.lines) > 6 else 1)
    fig.suptitle(f"{result.plant}, controller {result.controller.get('name', '?')}: {result.verdict}", fontsize=10)
    return fig


def no_run_text(result: Any) -> str:
    """What a figure without any run says: each engine asked for, its status and its message."""
    lines = [f"no engine ran the case ({len(result.engines)} asked for):"]
    for engine in result.engines:
        message = result.messages.get(engine, "")
        lines.append(f"{engine}: {result.statuses[engine]}" + (f" ({message})" if message else ""))
    return "\n".join(lines)


def _marker_stride(samples: int) -> int:
    """Every how many samples a marker goes, so a panel has at most :data:`MAX_LOG_MARKERS`."""
    return max(1, -(-samples // MAX_LOG_MARKERS))


def _plot_log_error(ax: "Axes", result: Any, joint: str) -> None:
    """The recorded log's q - q_ref of ``joint`` (rad) as markers: the log's own q_ref where it is finite, else the
    first engine's reference interpolated linearly onto the log's times (within the run's time span)."""
    log = result.recorded
    j = list(log.joints).index(joint)
    run = next(iter(result.trajectories.values()))
    reference = np.asarray(log.q_ref, dtype=float)[:, j]
    if not np.all(np.isfinite(reference)):
        interpolated = np.interp(log.t, run.t, run.q_ref[:, run.joints.index(joint)], left=np.nan, right=np.nan)
        reference = np.where(np.isfinite(reference), reference, interpolated)
    every = _marker_stride(len(log.t))
    ax.plot(
        log.t[::every],
        (np.asarray(log.q, dtype=float)[:, j] - reference)[::every],
        color="black",
        linestyle="none",
        marker=".",
        markersize=3,
        alpha=0.7,
        label=RECORDED_LABEL,
    )


def _joints_to_plot(result: Any, joints: Sequence[str] | None) -> list[str]:
    """The joints that get a panel: ``joints`` (checked), else every joint up to 6, else the 6 with the
    largest |q - q_ref| on any engine."""
    if not result.trajectories:
        return []
    names = list(next(iter(result.trajectories.values())).joints)
    if joints is not None:
        unknown = [j for j in joints if j not in names]
        if unknown:
            raise CrossValidationError(f"unknown joint(s) {unknown}; the plant's joints: {names}")
        return list(joints)
    if len(names) <= 6:
        return names
    worst = np.zeros(len(names))
    for trajectory in result.trajectories.values():
        worst = np.maximum(worst, np.nanmax(np.abs(trajectory.error), axis=0))
    keep = sorted(np.argsort(-worst)[:6])
    return [names[i] for i in keep]
