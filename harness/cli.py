"""The ``simxval`` command line. User mistakes end in one line on stderr and exit code 2, never a traceback."""

from __future__ import annotations

import json
import os
import sys
import time
from enum import Enum
from pathlib import Path
from typing import List, Optional

import typer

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
    _start_watchdog()
    _import_user_modules(imports)
    from harness.engines import engine_names
    from harness.run.runner import run_experiment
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
    from harness.run.runner import gamma_warnings

    for warning in gamma_warnings(spec.cases(engines), spec.plants(), spec.controllers):
        typer.echo(f"simxval: warning: {warning}", err=True)
    _announce(out_dir, [case.case_id for case in spec.cases(engines)])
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
    if summary.retired:
        typer.echo(
            f"{len(summary.retired)} stored cases the edited experiment no longer has moved to "
            f"{Path(summary.out_dir) / 'retired'} (out of every table and figure)"
        )
    for failure in summary.failures[:10]:
        typer.echo(f"  failed: {failure}", err=True)
    if len(summary.failures) > 10:
        typer.echo(f"  ... and {len(summary.failures) - 10} more (see cases.parquet)", err=True)
    if summary.report is not None:
        typer.echo(f"report: {summary.report}")
    for line in summary.unexpected:  # a finding like a divergence: printed, the exit status stays 0
        typer.echo(f"unexpected outcome: {line}", err=True)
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
    from harness.run.runner import compare_results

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
    from harness.converge.presentation import print_study, study_json, write_study
    from harness.converge.study import converge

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


def _console():
    """A rich console that never cuts a table: piped into a file, it is as wide as the widest row needs."""
    from rich.console import Console

    console = Console()
    return console if console.is_terminal else Console(width=100_000)


_INTERRUPTED = "interrupted"
_TERMINATED = "terminated (SIGTERM)"
_NO_HANDLER = object()
#: Seconds a run may take to stop after Ctrl-C or SIGTERM before its watchdog (``_start_watchdog``) kills it: an
#: interrupted run stores what finished and stops its workers in about 1 s (a local Dask cluster in up to 6 s:
#: DASK_STOP_TIMEOUT_S, then DASK_CONNECT_TIMEOUT_S); a run stuck in an engine's C code (a MuJoCo compile of a
#: 10^4-link chain took over 400 s) cannot run Python's signal handler at all.
STOP_GRACE_S = 10.0

#: (output folder, case ids) of the run this process is doing, once known (the messages after a stop count them)
_run: list[tuple[str, list[str]]] = []
#: the write end of the pipe to the watchdog of this run (``_start_watchdog``), if there is one
_report_fd: list[int] = []
#: whether main() runs as the command line (no argv): only then may ``simxval run`` fork its watchdog
_command_line: list[bool] = [False]


def _kept(out_dir: str, case_ids: list[str]) -> int:
    """How many of ``case_ids`` are stored in ``out_dir`` with a final status (what --resume keeps)."""
    from harness.results.store import FINAL_STATUSES, RunFolder

    try:
        folder = RunFolder(out_dir)
    except Exception:  # noqa: BLE001 - a folder that cannot be read keeps nothing
        return 0
    kept = 0
    for case_id in case_ids:
        try:
            record = folder.load_record(case_id)
        except Exception:  # noqa: BLE001 - an unreadable case is not kept
            record = None
        kept += record is not None and record.get("status") in FINAL_STATUSES
    return kept


def _counts(run: tuple[str, list[str]] | None) -> str:
    """'; K of N cases finished and are kept, L are not (--resume runs them)' for ``run``, or '' without one."""
    if run is None:
        return ""
    out_dir, case_ids = run
    kept, total = _kept(out_dir, case_ids), len(case_ids)
    rest = total - kept
    tail = f", {rest} not (--resume runs them)" if rest else ""
    return f"; {kept} of {total} cases finished and are kept{tail}"


def _stopped(how: str) -> str:
    """The one line after a stop (Ctrl-C, SIGTERM): neutral outside a run, with the true counts inside one."""
    return f"simxval: {how}{_counts(_run[-1] if _run else None)}"


def _announce(out_dir: str, case_ids: list[str]) -> None:
    """The run's folder and cases, for the message after a stop; also to the watchdog, if there is one."""
    _run.append((out_dir, case_ids))
    _tell_watchdog(["run", out_dir, case_ids])


def _tell_watchdog(message: list) -> None:
    if _report_fd:
        try:
            os.write(_report_fd[0], json.dumps(message).encode() + b"\n")  # the watchdog reads while it waits
        except OSError:
            pass


def _finished() -> None:
    """At a normal interpreter exit (an error or a traceback included): the watchdog has nothing to say."""
    _tell_watchdog(["done"])


def _start_watchdog() -> None:
    """On the command line: fork a watchdog of this process for ``simxval run`` (this process does the run).

    Python runs signal handlers only between bytecodes of the main thread, so a run stuck in an engine's C code
    (a MuJoCo compile of a huge model) never stops on Ctrl-C or SIGTERM, and a process that dies of a signal
    (os.abort in a controller of a serial run, a segfault, the OOM killer) says nothing. The watchdog hears of
    every signal at once through ``signal.set_wakeup_fd`` (written by the C-level handler) and of the run's
    folder and cases from ``_announce``: STOP_GRACE_S after Ctrl-C or SIGTERM it kills a run that has not ended
    (SIGKILL: exit code 137; the workers die with it) and says so in one line; if this process ends without
    exiting normally, it says that in one line, with the cases kept."""
    import atexit
    import signal
    import threading

    if not (_command_line[0] and hasattr(os, "fork")) or threading.current_thread() is not threading.main_thread():
        return
    signals_r, signals_w = os.pipe()
    info_r, info_w = os.pipe()
    sys.stdout.flush()
    sys.stderr.flush()
    parent = os.getpid()
    if os.fork() == 0:
        code = 0
        try:
            os.close(signals_w)
            os.close(info_w)
            _watchdog(parent, signals_r, info_r)
        except BaseException:  # noqa: BLE001 - the watchdog never prints a traceback of its own
            code = 1
        finally:
            os._exit(code)
    os.close(signals_r)
    os.close(info_r)
    os.set_blocking(signals_w, False)
    signal.set_wakeup_fd(signals_w, warn_on_full_buffer=False)
    _report_fd.append(info_w)
    atexit.register(_finished)


def _watchdog(parent: int, signals_r: int, info_r: int) -> None:
    """The watchdog's loop (see ``_start_watchdog``); returns when ``parent`` has ended or been killed."""
    import select
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole process group: it is the run's
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    pidfd = os.pidfd_open(parent) if hasattr(os, "pidfd_open") else None
    info = b""
    stop: tuple[int, float] | None = None
    while True:
        watched = [fd for fd in (signals_r, info_r, pidfd) if fd is not None]
        ready, _, _ = select.select(watched, [], [], 0.1)
        if signals_r in ready:
            for number in os.read(signals_r, 512):
                if stop is None and number in (signal.SIGINT, signal.SIGTERM):
                    stop = (number, time.monotonic())
        if info_r in ready:
            chunk = os.read(info_r, 1 << 16)
            info += chunk
            if not chunk:
                info_r = None
        gone = pidfd in ready if pidfd is not None else os.getppid() != parent
        if gone:
            if info_r is not None:
                os.set_blocking(info_r, False)
                try:
                    while chunk := os.read(info_r, 1 << 16):
                        info += chunk
                except BlockingIOError:
                    pass
            messages = _messages(info)
            if ["done"] not in messages:
                number = _exit_signal(parent)
                what = f"signal {number} ({_signal_name(number)})" if number else "a signal"
                typer.echo(
                    f"simxval: error: the run was killed by {what}, in an engine or controller or from outside "
                    f"(--executor process confines a crash to its case){_counts(_announced(messages))}",
                    err=True,
                )
            return
        if stop is not None and time.monotonic() - stop[1] > STOP_GRACE_S:
            os.kill(parent, signal.SIGKILL)
            how = _TERMINATED if stop[0] == signal.SIGTERM else _INTERRUPTED
            typer.echo(
                f"simxval: {how}; killed the run, which did not stop within {STOP_GRACE_S:g} s (stuck in an "
                f"engine's code?){_counts(_announced(_messages(info)))}",
                err=True,
            )
            return


def _messages(info: bytes) -> list:
    out = []
    for line in info.splitlines():
        try:
            out.append(json.loads(line))
        except ValueError:
            pass
    return out


def _announced(messages: list) -> tuple[str, list[str]] | None:
    """The (output folder, case ids) the run announced (``_announce``), if it got that far."""
    runs = [m for m in messages if isinstance(m, list) and len(m) == 3 and m[0] == "run"]
    return (str(runs[-1][1]), [str(c) for c in runs[-1][2]]) if runs else None


def _exit_signal(pid: int) -> int | None:
    """The signal that ended ``pid``, read from /proc while it is a zombie (Linux), else None."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        status = int(stat.rsplit(")", 1)[1].split()[49])  # field 52, exit_code (Linux >= 3.5)
    except (OSError, ValueError, IndexError):
        return None
    return (status & 0x7F) or None


def _signal_name(number: int) -> str:
    import signal

    try:
        return signal.Signals(number).name
    except ValueError:
        return f"signal {number}"


def _sigterm_as_interrupt(received: list[int]) -> object:
    """Make SIGTERM unwind like Ctrl-C: it raises KeyboardInterrupt in the main thread, so the workers are
    stopped and the finished cases stored (further SIGTERMs are ignored meanwhile; SIGKILL still works).
    Returns the previous handler, or _NO_HANDLER off the main thread (where none can be installed).

    Python runs the handler only between bytecodes of the main thread: a main thread stuck in C code (an engine
    compiling a huge model for the model check) never runs it; on the command line ``simxval run``'s watchdog
    (``_start_watchdog``) kills such a run STOP_GRACE_S after the signal."""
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
    Ctrl-C (SIGINT) or SIGTERM into one line and exit code 130 or 143 once the finished cases are stored (inside
    ``simxval run`` the line counts the cases kept and not; elsewhere it only says so).

    Without ``argv`` (the command line), ``simxval run`` runs watched by a forked watchdog (``_start_watchdog``)."""
    import signal

    _command_line[0] = argv is None
    _run.clear()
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
        typer.echo(_stopped(_TERMINATED), err=True)
        code = 128 + signal.SIGTERM
    elif code == 130:
        typer.echo(_stopped(_INTERRUPTED), err=True)
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":  # pragma: no cover
    main()
