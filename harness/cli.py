"""The ``simxval`` command line. User mistakes end in one line on stderr and exit code 2, never a traceback."""

from __future__ import annotations

import json
import sys
from enum import Enum
from pathlib import Path
from typing import List, Optional

import typer

from harness.converge import TARGET_FORMS
from harness.executors import DEFAULT_CASE_TIMEOUT_S

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="Cross-validate controllers on every engine (MuJoCo, PyBullet, DART, Drake) against Pinocchio.",
)


def _version_callback(value: bool) -> None:
    if value:
        from harness import __version__

        typer.echo(f"simxval {__version__}")
        raise typer.Exit()


@app.callback()
def _main_options(
    version: bool = typer.Option(
        False, "--version", callback=_version_callback, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    """Cross-validate controllers on every engine against Pinocchio."""


class OutputFormat(str, Enum):
    table = "table"
    json = "json"
    csv = "csv"


class UserError(Exception):
    """A mistake in what the user asked for; printed as one line."""


def _user_errors() -> tuple[type[BaseException], ...]:
    from harness.engines import EngineError
    from plants import PlantError, URDFError

    errors: list[type[BaseException]] = [
        UserError,
        PlantError,
        URDFError,
        EngineError,
        KeyError,
        ValueError,
        FileNotFoundError,
    ]
    try:
        from harness.experiments import ExperimentError

        errors.append(ExperimentError)
    except ImportError:  # pragma: no cover
        pass
    return tuple(errors)


def _import_option() -> List[str]:
    return typer.Option(
        None,
        "--import",
        metavar="MODULE",
        help="Import a module (name or .py file) that registers plants, controllers, estimators or "
        "engines before the command runs (repeatable).",
    )


def _import_user_modules(imports: Optional[List[str]]) -> None:
    from harness.plugins import import_user_modules

    import_user_modules(list(imports or []))


def _check_names(kind: str, given: Optional[List[str]], known: List[str]) -> List[str]:
    if not given:
        return known
    for name in given:
        if name not in known:
            raise UserError(f"unknown {kind} {name!r}; known {kind}s: {', '.join(known)}")
    return list(given)


@app.command("list")
def list_cmd(imports: Optional[List[str]] = _import_option()) -> None:
    """List plants, engines, controllers and experiments."""
    _import_user_modules(imports)
    import plants
    from harness.engines import engine_names

    typer.echo("plants:")
    for name in plants.names():
        plant = plants.get(name)
        typer.echo(f"  {name:<20} {plant.n} joints  {plant.description}")
    typer.echo("engines:")
    for name in engine_names():
        typer.echo(f"  {name}")
    for name in sorted(set(engine_names(include_reference=True)) - set(engine_names())):
        typer.echo(f"  {name}  (reference)")
    try:
        import controllers

        typer.echo("controllers:")
        for name in controllers.controller_names():
            typer.echo(f"  {name}")
        typer.echo("estimators:")
        for name in sorted(controllers.ESTIMATORS):
            typer.echo(f"  {name}")
    except (ImportError, AttributeError):  # pragma: no cover - controllers package incomplete
        pass
    try:
        from harness.experiments import experiment_names

        typer.echo("experiments:")
        for name in experiment_names():
            typer.echo(f"  {name}")
    except ImportError:
        pass


@app.command("audit")
def audit_cmd(
    plant: Optional[List[str]] = typer.Option(None, "--plant", "-p", help="Plant name (repeatable; default: all)."),
    engine: Optional[List[str]] = typer.Option(None, "--engine", "-e", help="Engine name (repeatable; default: all)."),
    samples: int = typer.Option(20, help="Random states per pair."),
    seed: int = typer.Option(0, help="Seed of the random states."),
    fmt: OutputFormat = typer.Option(OutputFormat.table, "--format", help="table, json or csv."),
    imports: Optional[List[str]] = _import_option(),
) -> None:
    """Compare each engine's M(q), bias and forward dynamics with Pinocchio's on every plant."""
    _import_user_modules(imports)
    import plants
    from harness.audit import audit
    from harness.engines import engine_names

    plant_names = _check_names("plant", plant, plants.names())
    engines = _check_names("engine", engine, engine_names(include_reference=True)) if engine else engine_names()
    rows = []
    for plant_name in plant_names:
        for engine_name in engines:
            rows.append(audit(plants.get(plant_name), engine_name, samples=samples, seed=seed).to_dict())
    if fmt is OutputFormat.json:
        typer.echo(json.dumps(rows, indent=2))
        return
    import pandas as pd

    frame = pd.DataFrame(rows).drop(columns=["settings"])
    if fmt is OutputFormat.csv:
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
    _console().print(table)


class ExecutorName(str, Enum):
    serial = "serial"
    process = "process"
    dask = "dask"


@app.command("run")
def run_cmd(
    experiment: str = typer.Argument("paper", help="A built-in experiment name or a .toml file."),
    engine: Optional[List[str]] = typer.Option(
        None, "--engine", "-e", help="Engine (repeatable; default: the experiment's)."
    ),
    out: Optional[str] = typer.Option(None, "--out", "-o", help="Output folder (default reports/<experiment>)."),
    workers: Optional[int] = typer.Option(None, "--workers", "-w", help="Worker processes (default: one per core)."),
    executor: ExecutorName = typer.Option(ExecutorName.process, "--executor", help="serial, process or dask."),
    address: Optional[str] = typer.Option(
        None, "--address", help="Dask scheduler address (tcp://...); default a local cluster."
    ),
    resume: bool = typer.Option(
        False, "--resume", help="Keep cases already finished and whole in the output folder; run the rest."
    ),
    force: bool = typer.Option(False, "--force", help="Replace the results of a different experiment held in --out."),
    no_progress: bool = typer.Option(False, "--no-progress", help="No progress bar."),
    no_report: bool = typer.Option(
        False,
        "--no-report",
        help="Store and compare the cases, but write no report (`simxval report OUT` writes it later).",
    ),
    imports: Optional[List[str]] = _import_option(),
    case_timeout: Optional[float] = typer.Option(
        None,
        "--case-timeout",
        metavar="SECONDS",
        help=f"Stop a case that runs longer and record it as an error (default {DEFAULT_CASE_TIMEOUT_S:g}; "
        "inf for none).",
    ),
    batch: str = typer.Option(
        "auto",
        "--batch",
        metavar="N",
        help="Cases a worker runs in lock-step as one batch: auto (the cases with vectorised controllers, up to 64 "
        "a batch), a number, or 1 for one case at a time.",
    ),
) -> None:
    """Run an experiment on every engine, store the results and write the report."""
    _import_user_modules(imports)
    from harness.engines import engine_names
    from harness.experiments import load
    from harness.runner import run_experiment

    spec = load(experiment)
    engines = _check_names("engine", engine, engine_names(include_reference=True)) if engine else None
    if workers is not None and workers < 1:
        raise UserError(f"--workers {workers}; give a number of worker processes >= 1")
    if case_timeout is not None and not case_timeout > 0:
        raise UserError(f"--case-timeout {case_timeout:g}; give a number of seconds > 0 (inf for none)")
    batch_size: int | str = batch
    if batch != "auto":
        try:
            batch_size = int(batch)
        except ValueError:
            batch_size = 0
        if batch_size < 1:
            raise UserError(f"--batch {batch}; give a number of cases per batch >= 1, or auto")
    out_dir = out or f"reports/{spec.folder_name}"
    from harness.runner import gamma_warnings

    for warning in gamma_warnings(spec.cases(engines), spec.plants()):
        typer.echo(f"simxval: warning: {warning}", err=True)
    summary = run_experiment(
        spec,
        out_dir,
        engines=engines,
        executor=executor.value,
        workers=workers,
        address=address,
        resume=resume,
        force=force,
        progress=not no_progress,
        case_timeout=case_timeout,
        batch=batch_size,
        report=not no_report,
        imports=list(imports or []),
    )
    statuses = ", ".join(f"{k} {v}" for k, v in sorted(summary.statuses.items()))
    typer.echo(
        f"{summary.cases} cases ({summary.ran} run, {summary.skipped} already done): {statuses}; "
        f"{summary.independent}/{summary.groups} groups engine-independent ({summary.dependent} engine-dependent, "
        f"{summary.unknown} unknown); {summary.wall_time_s:.1f} s"
    )
    for failure in summary.failures[:10]:
        typer.echo(f"  failed: {failure}", err=True)
    if len(summary.failures) > 10:
        typer.echo(f"  ... and {len(summary.failures) - 10} more (see cases.parquet)", err=True)
    if summary.report is not None:
        typer.echo(f"report: {summary.report}")
    if summary.failures:  # a diverged or not engine-independent case is a finding; a crashed one is not
        raise typer.Exit(code=1)


@app.command("report")
def report_cmd(out: str = typer.Argument(..., help="A folder written by `simxval run`.")) -> None:
    """Regenerate the report of a finished run from its stored results (nothing is rerun)."""
    from pathlib import Path

    from harness.report import write_report

    folder = Path(out)
    if not (folder / "cases.parquet").exists():
        raise UserError(f"{folder}: no cases.parquet here; give a folder written by `simxval run`")
    if not (folder / "experiment.json").is_file():
        raise UserError(f"{folder}: no experiment.json here; give a folder written by `simxval run`")
    typer.echo(f"report: {write_report(folder)}")


class BenchFormat(str, Enum):
    table = "table"
    json = "json"


@app.command("bench")
def bench_cmd(
    engine: Optional[List[str]] = typer.Option(
        None, "--engine", "-e", help="Engine (repeatable; default: every simulator)."
    ),
    fmt: BenchFormat = typer.Option(BenchFormat.table, "--format", help="table or json."),
    no_sweep: bool = typer.Option(False, "--no-sweep", help="Skip the 1- and 2-worker sweep benchmark."),
    plant: str = typer.Option("pendulum3", "--plant", "-p", help="The plant to benchmark (a registered plant)."),
) -> None:
    """Raw engine steps/s against the harness's closed loop, one case and batched, and sweep cases/s with 1 and 2
    workers, one case at a time and in batches."""
    import plants
    from harness.bench import run_bench
    from harness.engines import engine_names

    engines = _check_names("engine", engine, engine_names(include_reference=True)) if engine else None
    _check_names("plant", [plant], plants.names())
    result = run_bench(engines, sweep=not no_sweep, plant=plant)
    if fmt is BenchFormat.json:
        typer.echo(json.dumps(result, indent=2))
        return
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
        )
    console = _console()
    console.print(table)
    if "mujoco_batch" in result:
        mj = result["mujoco_batch"]
        console.print(
            f"MuJoCo, {mj['batch']} engines stepped: {mj['hooks_steps_per_s']:,.0f} case-steps/s through the "
            f"engine hooks, {mj['batch_1_thread_steps_per_s']:,.0f} through mujoco.batch on 1 thread, "
            f"{mj['batch_2_threads_steps_per_s']:,.0f} on 2"
        )
    if "memory" in result:
        mem = result["memory"]
        console.print(
            f"memory: a batch of {mem['batch']} cases of {mem['seconds']:g} s peaks at "
            f"{mem['peak_mb_log_every_1']:.0f} MB of Python heap ({mem['peak_mb_log_every_10']:.0f} MB with "
            f"log_every = 10)"
        )
    if "sweep" in result:
        sweep = result["sweep"]
        batched = sweep["batched"]
        console.print(
            f"sweep of {sweep['cases']} cases: {sweep['cases_per_s_1_worker']:.2f} cases/s with 1 worker, "
            f"{sweep['cases_per_s_2_workers']:.2f} with 2 ({sweep['speedup']:.2f}x), one case at a time; batched "
            f"{batched['cases_per_s_1_worker']:.2f} and {batched['cases_per_s_2_workers']:.2f}"
        )


_CONVERGE_HELP = (
    "Split cross-engine gaps into a numerical part (vanishes with dt) and a modelling residual.\n\n"
    "TARGET is one case, in one of these forms:\n\n"
    + "\n\n".join(f"  {form}" for form in TARGET_FORMS)
    + "\n\nAn experiment without a case selector lists its cases to choose from."
)


@app.command("converge", help=_CONVERGE_HELP)
def converge_cmd(
    target: str = typer.Argument(
        ...,
        help="One case: EXPERIMENT:SCENARIO:CONTROLLER[:N], a .toml path with the same "
        "selector, a stored case folder OUT/cases/<id>, or a JSON case file.",
    ),
    dt: float = typer.Option(1e-3, "--dt", help="Coarsest physics time step (s)."),
    levels: int = typer.Option(4, "--levels", help="Number of time steps: dt, dt/2, dt/4, ..."),
    engine: Optional[List[str]] = typer.Option(
        None, "--engine", "-e", help="Engine or engine:integrator (repeatable)."
    ),
    fmt: BenchFormat = typer.Option(BenchFormat.table, "--format", help="table or json (with the pair table)."),
    out: Optional[str] = typer.Option(
        None, "--out", "-o", help="Folder for converge.png, converge.json and converge.csv."
    ),
    imports: Optional[List[str]] = _import_option(),
) -> None:
    from harness.converge import converge
    from harness.converge_report import print_study, study_json, write_study

    _import_user_modules(imports)
    if levels < 2:
        raise UserError(f"--levels {levels}; a convergence study needs at least 2 levels")
    if not dt > 0:
        raise UserError(f"--dt {dt}; give a positive time step in s")
    result = converge(target, engines=list(engine) if engine else None, dt=dt, levels=levels)
    if out is not None:
        write_study(result, out)
    if fmt is BenchFormat.json:
        typer.echo(json.dumps(study_json(result), indent=2))
        return
    console = _console()
    print_study(result, console)
    if out is not None:
        console.print(f"wrote {Path(out) / 'converge.png'}, converge.json, converge.csv")


def _console():
    """A rich console that never cuts a table: piped into a file, it is as wide as the widest row needs."""
    from rich.console import Console

    console = Console()
    return console if console.is_terminal else Console(width=100_000)


_INTERRUPTED = "simxval: interrupted; finished cases are kept (use --resume)"
_TERMINATED = "simxval: terminated (SIGTERM); finished cases are kept (use --resume)"
_NO_HANDLER = object()


def _sigterm_as_interrupt(received: list[int]) -> object:
    """Make SIGTERM unwind like Ctrl-C: it raises KeyboardInterrupt in the main thread, so the workers are
    stopped and the finished cases stored (further SIGTERMs are ignored meanwhile; SIGKILL still works).
    Returns the previous handler, or _NO_HANDLER off the main thread (where none can be installed)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return _NO_HANDLER

    def on_sigterm(signum, frame):
        received.append(signum)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        raise KeyboardInterrupt

    return signal.signal(signal.SIGTERM, on_sigterm)


def main(argv: Optional[List[str]] = None) -> None:
    """Console-script entry point: runs the app, turning user mistakes into one line and exit code 2, and
    Ctrl-C (SIGINT) or SIGTERM into one line and exit code 130 or 143 once the finished cases are stored."""
    import signal

    terminated: list[int] = []
    previous = _sigterm_as_interrupt(terminated)
    try:
        # standalone_mode=False: typer returns the exit code (typer.Exit, Ctrl-C as 130) instead of
        # exiting, and raises usage errors for us to print as one line
        code = app(args=argv, standalone_mode=False)
    except typer.Exit as exc:
        code = exc.exit_code
    except _user_errors() as exc:
        message = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        typer.echo(f"simxval: error: {message}", err=True)
        sys.exit(2)
    except KeyboardInterrupt:
        code = 130
    except Exception as exc:
        if hasattr(exc, "format_message") and hasattr(exc, "exit_code"):  # a click/typer usage error
            message = exc.format_message()
            if not message:  # no arguments: the help has been printed
                sys.exit(exc.exit_code)
            typer.echo(f"simxval: error: {message} (see simxval --help)", err=True)
            sys.exit(2)
        raise
    finally:
        if previous is not _NO_HANDLER:
            signal.signal(signal.SIGTERM, previous if previous is not None else signal.SIG_DFL)
    if code == 130 and terminated:
        typer.echo(_TERMINATED, err=True)
        code = 128 + signal.SIGTERM
    elif code == 130:
        typer.echo(_INTERRUPTED, err=True)
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":  # pragma: no cover
    main()
