"""Presentation of a convergence study (:mod:`harness.converge.study`): its table, its log-log figure, the files it
writes with ``--out`` and what ``simxval converge`` prints."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from harness.converge.study import ConvergenceResult
from harness.results.layout import CONVERGE_FIGURE, CONVERGE_RECORD, CONVERGE_TABLE

if TYPE_CHECKING:
    import pandas as pd


def converge_table(result: ConvergenceResult) -> "pd.DataFrame":
    """One row per engine: engine, integrator, status, one ``error@dt`` column per level (rad), order
    (least-squares), order_finest, order_used, residual, residual_coarse and residual_romberg (rad),
    numerical (rad)."""
    import pandas as pd

    columns = [
        "engine",
        "integrator",
        "status",
        *[f"error@{h:g}" for h in result.dts],
        "order",
        "order_finest",
        "order_used",
        "residual",
        "residual_coarse",
        "residual_romberg",
        "numerical",
    ]
    rows = [{k: v for k, v in s.items() if k in columns} for s in result.summary()]
    return pd.DataFrame(rows, columns=columns)


def converge_figure(result: ConvergenceResult, path: str | Path) -> Path:
    """A log-log figure of error vs dt per engine row, with slope-1 and slope-4 guides and each row's
    extrapolated modelling residual as a dotted line. ``path`` is a file, or a folder (then
    ``converge.png`` inside it). Returns the file written."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    path = Path(path)
    if path.suffix == "" or path.is_dir():
        path.mkdir(parents=True, exist_ok=True)
        path = path / CONVERGE_FIGURE
    else:
        path.parent.mkdir(parents=True, exist_ok=True)
    h = np.asarray(result.dts)
    fig, ax = plt.subplots(figsize=(7.0, 5.0), constrained_layout=True)
    finite = []
    markers = ("o", "s", "^", "D", "v", "P", "X")
    for i, row in enumerate(result.rows):
        e = np.asarray(row.errors, dtype=float)
        good = np.isfinite(e) & (e > 0)
        if not good.any():
            continue
        color = f"C{i % 10}"
        order = f", p = {row.order:.2f}" if math.isfinite(row.order) else ""
        # rows often coincide (every Euler engine): shrinking open markers keep each one visible
        ax.loglog(
            h[good],
            e[good],
            linestyle="-",
            marker=markers[i % len(markers)],
            markersize=11 - 1.2 * (i % 6),
            markerfacecolor="none",
            linewidth=2.2 - 0.3 * (i % 6),
            color=color,
            label=f"{row.label}{order}",
        )
        finite.extend(e[good])
        if math.isfinite(row.residual) and row.residual > 0:
            ax.axhline(row.residual, color=color, linestyle=":", linewidth=1)
            finite.append(row.residual)
    if finite:
        lo, hi = min(finite), max(finite)
        h0 = h[0]
        for slope, style in ((1, "--"), (4, "-.")):
            guide = hi / 5 * (h / h0) ** slope  # below the largest error, so data do not hide it
            ax.loglog(h, guide, color="0.5", linestyle=style, linewidth=1, label=f"slope {slope}")
        ax.set_ylim(max(lo / 10, 1e-17), hi * 10)
    if math.isfinite(result.reference_accuracy) and result.reference_accuracy > 0:
        ax.axhline(result.reference_accuracy, color="k", linestyle=":", linewidth=1, label="reference accuracy")
    ax.set_xlabel("physics time step dt (s)")
    ax.set_ylabel("max |q - q_reference| over control ticks and joints (rad)")
    ax.set_title(
        f"Convergence to the continuous reference: {result.case.label}\n"
        f"{result.case.kind}, control period {result.control_dt:g} s; dotted: extrapolated residual",
        fontsize=10,
    )
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def write_study(result: ConvergenceResult, folder: str | Path) -> list[Path]:
    """``converge.png``, ``converge.json`` (the whole result) and ``converge.csv`` (the long frame) in ``folder``."""
    from harness.results.store import write_atomic

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    figure = converge_figure(result, folder / CONVERGE_FIGURE)
    text = json.dumps(result.to_dict(), indent=2, default=str)
    write_atomic(folder / CONVERGE_RECORD, lambda tmp: tmp.write_text(text))
    frame = result.to_frame()
    write_atomic(folder / CONVERGE_TABLE, lambda tmp: frame.to_csv(tmp, index=False))
    return [figure, folder / CONVERGE_RECORD, folder / CONVERGE_TABLE]


def study_json(result: ConvergenceResult) -> dict[str, Any]:
    """What ``--format json`` prints: the case, one object per engine row and the pair table."""
    return {
        "case": result.case.describe(),
        "control_dt": result.control_dt,
        "dts": list(result.dts),
        "reference_accuracy": None if not math.isfinite(result.reference_accuracy) else result.reference_accuracy,
        "engines": result.summary(),
        "pairs": result.pairs(),
    }


def print_study(result: ConvergenceResult, console=None) -> None:
    """The rich tables of a study: one row per engine (errors per dt, orders, residuals, status) and the
    cross-engine gaps at the coarsest dt and extrapolated to dt -> 0."""
    from rich.console import Console
    from rich.table import Table

    def fmt_num(x, spec=".2e"):
        return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)

    table = Table(
        title=f"{result.case.label}: {result.case.kind}, {result.case.duration:g} s, "
        f"control period {result.control_dt:g} s "
        f"(error = max |q - q_reference| at control ticks, rad)"
    )
    table.add_column("engine", no_wrap=True)
    for h in result.dts:
        table.add_column(f"dt={h:g}", justify="right")
    for name in ("order", "p finest", "residual (rad)", "romberg (rad)", "numerical (rad)", "status"):
        table.add_column(name, justify="right")
    for s in result.summary():
        table.add_row(
            s["engine"],
            *[fmt_num(e) for e in s["errors"]],
            fmt_num(s["order"], ".2f"),
            fmt_num(s["order_finest"], ".2f"),
            fmt_num(s["residual"]),
            fmt_num(s["residual_romberg"]),
            fmt_num(s["numerical"]),
            s["status"] + (" *" if s.get("message") else ""),
        )
    console = console or Console()
    console.print(table)
    for s in result.summary():
        if s.get("message"):
            console.print(f"* {s['engine']}: {s['message']}")
    pairs = [p for p in result.pairs() if p["extrapolated_gap"] is not None]
    if pairs:
        gaps = Table(
            title="cross-engine gap (rad): at the coarsest dt and extrapolated to dt -> 0", title_justify="left"
        )
        for name in ("a", "b", "at dt", "dt -> 0", "dt -> 0 (romberg)"):
            gaps.add_column(name, justify="left" if name in ("a", "b") else "right", no_wrap=name in ("a", "b"))
        for p in pairs:
            gaps.add_row(
                p["a"], p["b"], fmt_num(p["gap_at_dt"]), fmt_num(p["extrapolated_gap"]), fmt_num(p["romberg_gap"])
            )
        console.print(gaps)
    console.print(
        f"reference: Pinocchio + DOP853; accuracy (vs a 100x tighter run) {fmt_num(result.reference_accuracy)} rad; "
        f"wall time {result.wall_time_s:.1f} s"
    )
