"""The picture of a cross-validation (``CrossValidation.plot``): each joint's error on every engine and the
pairwise deviations against the tolerance, in the report's palette."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from harness.results.status import Status
from harness.verdict.deviation import CrossValidationError

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def plot_cross_validation(result: Any, joints: Sequence[str] | None = None) -> "Figure":
    """``result.plot()`` of a :class:`harness.crossval.CrossValidation`: a matplotlib Figure. Top row, each
    joint's error q - q_ref (rad) on every engine; bottom, max over joints of |q_a - q_b| (rad) for every engine
    pair, on a log scale with the ``q_max_dev`` line.

    ``joints`` chooses which joints get a panel (default every joint, up to 6; beyond that the 6 with the
    largest error). Uses no pyplot state (safe in tests; notebooks show the returned figure).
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
        ax.set_title(f"joint {joint!r}", fontsize=9)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("q - q_ref (rad)" if c == 0 else "")
        ax.grid(True, alpha=0.3)
        if c == 0 and engines:
            ax.legend(fontsize=8, loc="best")
    ax = fig.add_subplot(grid[1, :])
    for i, ((a, b), dev) in enumerate(result.deviations().items()):
        ax.semilogy(
            dev.t,
            np.maximum(dev.over_time, 1e-17),
            color=OKABE_ITO[(i + 1) % len(OKABE_ITO)],
            linestyle=ENGINE_LINESTYLES[i % len(ENGINE_LINESTYLES)],
            linewidth=1.2,
            label=f"{a} vs {b} (worst joint {dev.worst_joint})",
        )
    ax.axhline(
        result.tolerances.q_max_dev,
        color="black",
        linewidth=0.8,
        linestyle="--",
        label=f"q_max_dev {result.tolerances.q_max_dev:.3g} rad",
    )
    ax.set_xlabel("time (s)")
    ax.set_ylabel("max over joints |q_a - q_b| (rad)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    fig.suptitle(f"{result.plant}, controller {result.controller.get('name', '?')}: {result.verdict}", fontsize=10)
    return fig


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
