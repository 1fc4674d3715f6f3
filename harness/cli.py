"""The ``simxval`` command line. User mistakes end in one line on stderr and exit code 2, never a traceback.

This module parses the commands' arguments; what they print is in :mod:`harness.cli_tables`, how a run stops
(Ctrl-C, SIGTERM, the watchdog) in :mod:`harness.cli_stop`."""

from __future__ import annotations

import json
import sys
from enum import Enum
from pathlib import Path
from typing import List, Optional

import typer

from harness.bench import legend_text
from harness.cli_stop import (
    INTERRUPTED,
    NO_HANDLER,
    TERMINATED,
    announce_run,
    begin_command,
    sigterm_as_interrupt,
    start_watchdog,
    stopped_message,
)
from harness.converge.study import TARGET_FORMS
from harness.run.executors import DEFAULT_CASE_TIMEOUT_S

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
        from harness.spec.experiment import ExperimentError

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
        from harness.spec.experiment import experiment_names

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
    from harness.checks.audit import audit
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
    from harness.cli_tables import print_audit

    print_audit(rows, csv=fmt is OutputFormat.csv)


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
        "a batch, 16 on DART, Drake and PyBullet), a number, or 1 for one case at a time.",
    ),
) -> None:
    """Run an experiment on every engine, store the results and write the report."""
    start_watchdog()
    _import_user_modules(imports)
    from harness.engines import engine_names
    from harness.run.experiment import run_experiment
    from harness.spec.experiment import load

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
    from harness.run.preflight import gamma_warnings
    from harness.spec.cases import split_noise_free_duplicates

    cases = spec.cases(engines)
    warnings = gamma_warnings(cases, spec.plants(), spec.controllers)  # computed once: the run gets them
    for warning in warnings:
        typer.echo(f"simxval: warning: {warning}", err=True)
    runs, _ = split_noise_free_duplicates(cases, repeat=spec.repeat_noise_free_seeds)  # what --resume would run
    announce_run(out_dir, [case.case_id for case in runs])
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
        warnings=warnings,
    )
    _run_finished.append(True)  # every file is written and renamed, the folder's lock released, the pools shut down
    from harness.cli_tables import print_run_summary

    print_run_summary(summary)
    if summary.failures:  # a diverged or not engine-independent case is a finding; a crashed one is not
        raise typer.Exit(code=1)


@app.command("report")
def report_cmd(out: str = typer.Argument(..., help="A folder written by `simxval run`.")) -> None:
    """Regenerate the report of a finished run from its stored results (no case is rerun).

    Under the folder's lock: removes the temporaries of killed writers, checks that every stored trajectory is
    there with the sha256 its case.json records (else refuses with exit code 1, naming the case, and writes
    nothing), recompares the cases from their trajectories, then writes the report."""
    from harness.report.render import write_report
    from harness.results.store import CASES_TABLE, RunFolder, StoreError, is_regular_file
    from harness.verdict.compare import compare_results

    folder = RunFolder(out)
    if not is_regular_file(folder.root / CASES_TABLE):
        raise UserError(f"{folder.root}: no {CASES_TABLE} here; give a folder written by `simxval run`")
    folder.read_experiment()
    folder.read_cases()
    with folder.lock():
        folder.remove_temporaries()
        try:
            folder.check_trajectories()
        except StoreError as exc:  # the stored data does not support a report: like a finding, exit code 1
            typer.echo(f"simxval: error: {exc}", err=True)
            raise typer.Exit(code=1) from None
        compare_results(folder.root)
        typer.echo(f"report: {write_report(folder.root)}")


class BenchFormat(str, Enum):
    table = "table"
    json = "json"


@app.command("bench", epilog="Columns and figures:\n\n" + legend_text().replace("\n", "\n\n"))
def bench_cmd(
    engine: Optional[List[str]] = typer.Option(
        None, "--engine", "-e", help="Engine (repeatable; default: every simulator)."
    ),
    fmt: BenchFormat = typer.Option(BenchFormat.table, "--format", help="table or json."),
    no_sweep: bool = typer.Option(False, "--no-sweep", help="Skip the 1- and 2-worker sweep benchmark."),
    plant: str = typer.Option("pendulum3", "--plant", "-p", help="The plant to benchmark (a registered plant)."),
    whole_only: bool = typer.Option(
        False, "--whole-only", help="Only the whole-run figures (whole_ratio of the paper experiment and a sweep)."
    ),
    no_whole: bool = typer.Option(False, "--no-whole", help="Skip the whole-run figures."),
    no_progress: bool = typer.Option(False, "--no-progress", help="No progress bar (none either off a terminal)."),
) -> None:
    """Whole runs (the paper experiment, a 200-case sweep) against the raw engines doing the same physics, raw
    engine steps/s against the harness's closed loop, one case and batched, the engines' own API bound, and sweep
    cases/s with 1 and 2 workers, one case at a time and in batches. A progress bar on stderr (a line per step off a
    terminal); the columns are explained under the table and below."""
    from contextlib import nullcontext

    import plants
    from harness.bench import BenchBar, run_bench
    from harness.engines import engine_names

    if whole_only and no_whole:
        raise UserError("--whole-only and --no-whole: give one of them")
    engines = _check_names("engine", engine, engine_names(include_reference=True)) if engine else None
    _check_names("plant", [plant], plants.names())
    bar = BenchBar() if not no_progress and sys.stderr.isatty() else None
    with bar or nullcontext():
        result = run_bench(
            engines,
            sweep=not no_sweep,
            plant=plant,
            whole=not no_whole,
            whole_only=whole_only,
            say=bar.line if bar else lambda line: typer.echo(f"bench: {line}", err=True),
            progress=bar.update if bar else lambda done, total, what: None,
        )
    if fmt is BenchFormat.json:
        typer.echo(json.dumps(result, indent=2))
        return
    from harness.cli_tables import print_bench

    print_bench(result)


_CONVERGE_HELP = (
    "Split cross-engine gaps into a numerical part (vanishes with dt) and a modelling residual.\n\n"
    "TARGET is one case, in one of these forms:\n\n"
    + "\n\n".join(f"  {form}" for form in TARGET_FORMS)
    + "\n\nAn experiment (or EXPERIMENT:SCENARIO[:CONTROLLER]) that names several cases lists them to choose from "
    "(exit 0; --all for every one)."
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
    every: bool = typer.Option(
        False, "--all", help="With an experiment that names several cases: list every one (default: the first 24)."
    ),
) -> None:
    from harness.converge.presentation import print_study, study_json, write_study
    from harness.converge.study import converge
    from harness.converge.targets import CaseChoiceError
    from harness.results.layout import CONVERGE_FIGURE, CONVERGE_RECORD, CONVERGE_TABLE

    _import_user_modules(imports)
    if levels < 2:
        raise UserError(f"--levels {levels}; a convergence study needs at least 2 levels")
    if not dt > 0:
        raise UserError(f"--dt {dt}; give a positive time step in s")
    try:
        result = converge(target, engines=list(engine) if engine else None, dt=dt, levels=levels)
    except CaseChoiceError as choice:  # a listing asked for, not an error: exit 0
        if fmt is BenchFormat.json:
            typer.echo(json.dumps({"target": target, "cases": choice.choices}, indent=2))
        else:
            typer.echo("\n".join(choice.listing(every)))
        return
    if out is not None:
        write_study(result, out)
    if fmt is BenchFormat.json:
        typer.echo(json.dumps(study_json(result), indent=2))
        return
    from harness.cli_tables import console

    terminal = console()
    print_study(result, terminal)
    if out is not None:
        terminal.print(f"wrote {Path(out) / CONVERGE_FIGURE}, {CONVERGE_RECORD}, {CONVERGE_TABLE}")


@app.command("replay")
def replay_cmd(
    case: List[str] = typer.Argument(..., help="Stored case folders OUT/cases/<case_id> (or their case.json)."),
    imports: Optional[List[str]] = _import_option(),
) -> None:
    """Rerun stored cases from their case.json alone and say whether each reproduces its stored trajectory bit
    for bit (exit 1 if any does not)."""
    from harness.replay import replay

    _import_user_modules(imports)
    differ = 0
    for path in case:
        result = replay(path, imports=list(imports or ()))
        typer.echo(result.describe())
        differ += not result.identical
    if differ:
        raise typer.Exit(code=1)


def main(argv: Optional[List[str]] = None) -> None:
    """Console-script entry point: runs the app, turning user mistakes into one line and exit code 2, and
    Ctrl-C (SIGINT) or SIGTERM into one line and exit code 130 or 143 once the finished cases are stored (inside
    ``simxval run`` the line counts the cases kept and not; elsewhere it only says so).

    Without ``argv`` (the command line), ``simxval run`` runs watched by a forked watchdog (``start_watchdog``)."""
    import signal

    begin_command(argv is None)
    terminated: list[int] = []
    previous = sigterm_as_interrupt(terminated)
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
        if previous is not NO_HANDLER:
            signal.signal(signal.SIGTERM, previous if previous is not None else signal.SIG_DFL)
    if code == 130 and terminated:
        typer.echo(stopped_message(TERMINATED), err=True)
        code = 128 + signal.SIGTERM
    elif code == 130:
        typer.echo(stopped_message(INTERRUPTED), err=True)
    if argv is None and _run_finished:
        _exit_at_once(code if isinstance(code, int) else 0)
    sys.exit(code if isinstance(code, int) else 0)


#: set by ``simxval run`` once its run has returned (nothing of it is left to write)
_run_finished: list[bool] = []


def _exit_at_once(code: int) -> None:
    """End the process now, skipping the interpreter's teardown (freeing every module and engine object: 0.5-0.7 s
    after ``simxval run quick`` on a 2-core machine), when nothing is left to it: no thread but this one and no
    child process alive (a Dask cluster or a process pool still up means the normal exit). The atexit handlers run
    first (the watchdog's "done", logging's flush, temporary folders' cleanup), then stdout and stderr are
    flushed; if any of that fails, the normal exit follows."""
    import atexit
    import os
    import threading

    children = sys.modules.get("multiprocessing")
    if threading.active_count() > 1 or (children is not None and children.active_children()):
        return
    try:
        atexit._run_exitfuncs()
        sys.stdout.flush()
        sys.stderr.flush()
    except Exception:  # noqa: BLE001 - a closed pipe: let the normal exit report it
        return
    os._exit(code)


if __name__ == "__main__":  # pragma: no cover
    main()
