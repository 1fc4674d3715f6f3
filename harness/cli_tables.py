"""What the ``simxval`` commands print: the audit, bench and run-summary tables and lines (``harness.cli`` parses
the arguments and calls these)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from harness.bench import BENCH_LEGEND, legend_text
from harness.results.layout import RETIRED_FOLDER


def console():
    """A rich console that never cuts a table: piped into a file, it is as wide as the widest row needs."""
    from rich.console import Console

    terminal = Console()
    return terminal if terminal.is_terminal else Console(width=100_000)


def print_audit(rows: list[dict[str, Any]], csv: bool = False) -> None:
    """The model audit's rows (``AuditResult.to_dict()`` each) as CSV or as a table of worst relative errors."""
    import pandas as pd

    frame = pd.DataFrame(rows).drop(columns=["settings"])
    if csv:
        typer.echo(frame.to_csv(index=False), nl=False)
        return
    from rich.table import Table

    table = Table(title="Model audit: worst relative error against Pinocchio")
    columns = ["mass_rel_err", "bias_rel_err", "qdd_rel_err"]
    if any(row["constrained_qdd_rel_err"] is not None for row in rows):
        columns += ["constrained_qdd_rel_err", "constraint_formulation_rel_err"]
    for column in ("plant", "engine", *columns):
        table.add_column(column, justify="left" if column in ("plant", "engine") else "right", no_wrap=True)
    for row in rows:
        table.add_row(row["plant"], row["engine"], *("-" if row[k] is None else f"{row[k]:.2e}" for k in columns))
    console().print(table)


def print_run_summary(summary: Any) -> None:
    """The lines after ``simxval run``: counts, retired cases, failures (on stderr), the report, unexpected
    outcomes (on stderr). ``summary``: the runner's RunSummary."""
    statuses = ", ".join(f"{k} {v}" for k, v in sorted(summary.statuses.items()))
    typer.echo(
        f"{summary.cases} cases ({summary.ran} run, {summary.skipped} already done): {statuses}; "
        f"{summary.independent}/{summary.groups} groups engine-independent ({summary.dependent} engine-dependent, "
        f"{summary.unknown} unknown); {summary.wall_time_s:.1f} s"
    )
    if getattr(summary, "duplicates", 0):
        typer.echo(
            f"{summary.duplicates} noise-free cases not run: each is the same run as another seed's (cases.parquet "
            "duplicate_seeds; [experiment] repeat_noise_free_seeds = true runs them)"
        )
    if summary.retired:
        typer.echo(
            f"{len(summary.retired)} stored cases the edited experiment no longer has moved to "
            f"{Path(summary.out_dir) / RETIRED_FOLDER} (out of every table and figure)"
        )
    for failure in summary.failures[:10]:
        typer.echo(f"  failed: {failure}", err=True)
    if len(summary.failures) > 10:
        typer.echo(f"  ... and {len(summary.failures) - 10} more (see cases.parquet)", err=True)
    if summary.report is not None:
        typer.echo(f"report: {summary.report}")
    for line in summary.unexpected:  # a finding like a divergence: printed, the exit status stays 0
        typer.echo(f"unexpected outcome: {line}", err=True)


def print_bench(result: dict[str, Any]) -> None:
    """``run_bench``'s result: the whole-run lines, the throughput table and the lines on MuJoCo's batch, memory
    and the sweep (each when measured)."""
    terminal = console()
    for name, whole in result.get("whole", {}).items():
        phases = ", ".join(f"{phase} {seconds:.2f}" for phase, seconds in whole["phases"].items())
        runs = whole.get("whole_s_runs")
        best_of = f" (best of {len(runs)}: {', '.join(f'{s:.2f}' for s in runs)} s)" if runs else ""
        terminal.print(
            f"whole run, {name} ({whole['cases']} cases, {whole['physics_steps']:,} physics steps): "
            f"{whole['whole_s']:.2f} s{best_of} against {whole['raw_s']:.2f} s for the raw engines: whole_ratio "
            f"{whole['whole_ratio']:.2f}; phases (s): {phases}",
            highlight=False,
        )
    if "engines" in result:
        _print_throughput(result)


def _print_throughput(result: dict[str, Any]) -> None:
    """The per-engine throughput table and the lines after it."""
    from rich.table import Table

    table = Table(
        title=f"Physics steps/s on {result['plant']}, dt = 1 ms; control_dt = dt, and 10:1 = control_dt 10 ms; "
        f"batched: {result['batch']} cases in lock-step (case-steps/s)"
    )
    columns = (
        "engine",
        "raw",
        "harness CT",
        "harness MF",
        "ratio CT",
        "ratio MF",
        "ratio CT 10:1",
        "ratio MF 10:1",
        "batched CT",
        "batched MF",
        "batched_ratio CT",
        "batched_ratio MF",
        "api_bound",
        "batched/api",
    )
    for column in columns:
        table.add_column(column, justify="left" if column == "engine" else "right")
    for name, row in result["engines"].items():
        batched = row["batched"]
        table.add_row(
            name,
            f"{row['raw_steps_per_s']:,.0f}",
            f"{row['harness_computed_torque_steps_per_s']:,.0f}",
            f"{row['harness_model_free_steps_per_s']:,.0f}",
            f"{row['ratio_computed_torque']:.2f}",
            f"{row['ratio_model_free']:.2f}",
            f"{row['substeps_10']['ratio_computed_torque']:.2f}",
            f"{row['substeps_10']['ratio_model_free']:.2f}",
            f"{batched['computed_torque']['case_steps_per_s']:,.0f}",
            f"{batched['model_free']['case_steps_per_s']:,.0f}",
            f"{row['batched_ratio_computed_torque']:.2f}",
            f"{row['batched_ratio_model_free']:.2f}",
            f"{row['api_bound_steps_per_s']:,.0f}" if "api_bound" in row else "-",
            f"{row['batched_to_api_bound']:.2f}" if "api_bound" in row else "-",
        )
    terminal = console()
    terminal.print(table)
    terminal.print(legend_text(max(len(name) for name, _ in BENCH_LEGEND) + 1), highlight=False, markup=False)
    if "mujoco_batch" in result:
        mj = result["mujoco_batch"]
        terminal.print(
            f"MuJoCo, {mj['batch']} engines stepped: {mj['hooks_steps_per_s']:,.0f} case-steps/s through the "
            f"engine hooks, {mj['batch_1_thread_steps_per_s']:,.0f} through mujoco.batch on 1 thread, "
            f"{mj['batch_2_threads_steps_per_s']:,.0f} on 2"
        )
    if "memory" in result:
        mem = result["memory"]
        terminal.print(
            f"memory: a batch of {mem['batch']} cases of {mem['seconds']:g} s peaks at "
            f"{mem['peak_mb_log_every_1']:.0f} MB of Python heap ({mem['peak_mb_log_every_10']:.0f} MB with "
            f"log_every = 10)"
        )
    if "sweep" in result:
        sweep = result["sweep"]
        batched = sweep["batched"]
        terminal.print(
            f"sweep of {sweep['cases']} cases: {sweep['cases_per_s_1_worker']:.2f} cases/s with 1 worker, "
            f"{sweep['cases_per_s_2_workers']:.2f} with 2 ({sweep['speedup']:.2f}x), one case at a time; batched "
            f"{batched['cases_per_s_1_worker']:.2f} and {batched['cases_per_s_2_workers']:.2f}"
        )
