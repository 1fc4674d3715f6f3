"""Running an experiment: a model check per (plant, engine), cases through an executor, stored as they
finish, then compared and reported.

The output folder's layout belongs to :mod:`harness.results.store`. A run:

1. claims the folder for its experiment (a folder holding another experiment is refused unless ``force``);
2. checks, once per (plant, engine) pair, that the engine holds the plant's reference model
   (:mod:`harness.checks.model_check`); the cases of a pair that fails are stored with status ``"model_mismatch"``
   and its figures, and never compared;
3. runs every other case (with ``resume``: every case not already finished and whole) and stores it;
4. writes ``cases.parquet`` (also when interrupted), the audit if asked, the verdicts and the report.

The steps, in the order :func:`run_experiment` takes them: :func:`_plan` (steps 1 and 2, and which cases to run),
:func:`_run_and_store` (step 3 and ``cases.parquet``), :func:`_conclude` (the rest, and the :class:`RunSummary`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

from harness.results.cases_table import cases_frame
from harness.results.status import Status
from harness.results.store import CASES_TABLE, MODEL_CHECK_FILE, RunFolder, holds_case
from harness.run.batching import check_batch_size, make_batches
from harness.run.executors import DEFAULT_CASE_TIMEOUT_S, Executor, ExecutorError, default_workers, make_executor
from harness.run.preflight import gamma_warnings, model_checks, preload, write_audit
from harness.run.progress import phase, progress_bar
from harness.run.tasks import (
    BatchTask,
    CaseTask,
    RerunBatch,
    crashed_batch,
    crashed_case,
    files_written_by,
    mismatched_case,
    run_batch,
    store_here,
    summary_row,
)
from harness.run.timing import timed
from harness.sim.trajectory import html_table, shorten
from harness.spec.cases import CaseSpec, split_noise_free_duplicates
from harness.spec.experiment import Experiment
from harness.verdict.compare import compare_results


@dataclass
class RunSummary:
    out_dir: Path
    cases: int
    ran: int
    skipped: int
    statuses: dict[str, int]
    groups: int
    independent: int
    report: Path | None
    wall_time_s: float
    failures: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    dependent: int = 0
    unknown: int = 0
    #: groups whose outcome differs from what the experiment declared (``harness.verdict.metrics.unexpected_outcomes``)
    unexpected: list[str] = field(default_factory=list)
    #: ids of stored cases an edited experiment no longer has, moved to OUT/retired by --resume
    retired: list[str] = field(default_factory=list)
    #: noise-free cases not run because another seed's case is the same run (cases.parquet ``duplicate_seeds``)
    duplicates: int = 0

    # -- notebooks
    def __repr__(self) -> str:
        return shorten(
            f"RunSummary(out_dir={str(self.out_dir)!r}, cases={self.cases}, ran={self.ran}, skipped={self.skipped}, "
            f"groups={self.groups}, independent={self.independent}, dependent={self.dependent}, "
            f"unknown={self.unknown}, unexpected={len(self.unexpected)}, failures={len(self.failures)}, "
            + (f"duplicates={self.duplicates}, " if self.duplicates else "")
            + f"wall_time_s={self.wall_time_s:.1f})"
        )

    def _repr_html_(self) -> str:
        """Two summary tables: the cases by status, and the groups by verdict; then the folder and the report."""
        statuses = ", ".join(f"{status}={count}" for status, count in self.statuses.items()) or "none"
        rows = [
            ("cases", self.cases, f"ran {self.ran}, skipped {self.skipped}; {statuses}"),
            (
                "groups",
                self.groups,
                f"engine-independent {self.independent}, engine-dependent {self.dependent}, unknown {self.unknown}",
            ),
            ("unexpected outcomes", len(self.unexpected), shorten(", ".join(self.unexpected), 200)),
            ("failures", len(self.failures), shorten("; ".join(self.failures), 200)),
        ]
        if self.duplicates:
            rows.insert(1, ("noise-free duplicates", self.duplicates, "not run: the same run as the first seed's"))
        notes = [f"folder: {self.out_dir}", f"report: {self.report or 'not written'}"]
        notes += [shorten(f"warning: {warning}", 200) for warning in self.warnings[:3]]
        return html_table(f"Run in {self.wall_time_s:.1f} s", ("", "count", "detail"), rows, notes)


@dataclass(frozen=True)
class _Options:
    """The arguments of :func:`run_experiment` its steps need (see there)."""

    engines: list[str] | None
    executor: str
    workers: int | None
    address: str | None
    resume: bool
    force: bool
    progress: bool
    report: bool
    case_timeout: float | None
    batch: int | str
    imports: Sequence[str]
    warnings: Sequence[str] | None
    early_figures: bool | None = None

    def make_executor(self) -> Executor:
        """A new executor as asked; a batch may take as long as its cases one after another (the executors give
        it their timeouts summed)."""
        per_case_timeout = DEFAULT_CASE_TIMEOUT_S if self.case_timeout is None else self.case_timeout
        return make_executor(self.executor, self.workers, self.address, case_timeout=per_case_timeout)


@dataclass
class _Plan:
    """What a claimed folder is to hold, before any case runs."""

    cases: list[CaseSpec]
    #: case id -> cases.parquet row, of the cases that need no run (a model mismatch, a resumed case); the run adds
    #: a row per case it runs
    rows: dict[str, dict[str, Any]]
    todo: list[CaseTask]
    engines: list[str]
    warnings: list[str]
    retired: list[str]
    #: case id of a noise-free case that runs -> the other seeds' cases it stands for (the same run), not run
    duplicates: dict[str, list[CaseSpec]] = field(default_factory=dict)


def run_experiment(
    experiment: Experiment,
    out_dir: str | Path,
    *,
    engines: list[str] | None = None,
    executor: str = "process",
    workers: int | None = None,
    address: str | None = None,
    resume: bool = False,
    force: bool = False,
    progress: bool = True,
    report: bool = True,
    case_timeout: float | None = None,
    batch: int | str = "auto",
    imports: Sequence[str] = (),
    warnings: Sequence[str] | None = None,
    early_figures: bool | None = None,
) -> RunSummary:
    """Run every case of ``experiment`` (narrowed to ``engines``), store it, compare and report.

    ``batch``: cases per batch run in lock-step by one worker (:func:`harness.run.batching.make_batches`):
    ``"auto"`` (the default), a number, or 1 for one case at a time through ``harness.simulate``. Resume, fault
    isolation, timeouts (``case_timeout`` per case; a batch gets the sum of its cases') and atomic writes stay per
    case.

    ``imports``: the user modules (``--import``) that register what the cases use; a worker that did not fork from
    this process (Dask) imports them before it runs a case.

    ``warnings``: the model-free gain warnings of these cases if the caller already has them
    (``harness.run.preflight.gamma_warnings``, which the CLI prints before the run); None computes them. Either
    way they are ``RunSummary.warnings``.

    ``early_figures``: whether a worker process draws each scenario's figures as soon as its cases are stored, while
    the others run (:mod:`harness.report.early`; the report reuses them). None: when the report is asked, the
    executor leaves a core idle (one worker fewer than this process's cores, not Dask) and the cases' estimated
    work is at least ``EARLY_MIN_WORK_S``.

    ``resume`` keeps every stored case that is finished and whole (see ``RunFolder.finished_record``) and runs
    the rest; on an edited experiment (same name, other cases) it keeps the cases whose ids are unchanged, runs the
    new ones and moves the others to ``OUT/retired`` (``RunSummary.retired``). ``force`` removes every result the
    folder held first. A folder in use by another run is refused (``RunFolder.lock``), and so is one holding a
    different experiment. Raises StoreError (one line) for an output folder that cannot be used.
    """
    options = _Options(
        engines=engines,
        executor=executor,
        workers=workers,
        address=address,
        resume=resume,
        force=force,
        progress=progress,
        report=report,
        case_timeout=case_timeout,
        batch=check_batch_size(batch),
        imports=imports,
        warnings=warnings,
        early_figures=early_figures,
    )
    folder = RunFolder(out_dir)
    folder.check_usable()
    with folder.lock():
        started = time.perf_counter()
        plan = _plan(experiment, folder, options)
        early = _early_figures(plan, folder, options)
        try:
            _run_and_store(plan, folder, options, early)
            summary = _conclude(experiment, folder, plan, options, started, early)
        except BaseException:
            if early is not None:
                early.close(kill=True)
            raise
        if early is not None:
            early.close()
        return summary


def _early_figures(plan: "_Plan", folder: RunFolder, options: _Options):
    """The run's :class:`harness.report.early.EarlyFigures` (started, with the scenarios complete already handed
    over), or None (see ``run_experiment``'s ``early_figures``; also when its worker cannot start)."""
    from harness.report.early import EARLY_MIN_WORK_S, EarlyFigures
    from harness.run.batching import estimated_case_s

    wanted = options.early_figures
    if wanted is None:
        workers = options.workers or (1 if options.executor == "serial" else default_workers())
        wanted = (
            options.report
            and options.executor != "dask"
            and workers < default_workers()
            and sum(estimated_case_s(task) for task in plan.todo) >= EARLY_MIN_WORK_S
        )
    if not (wanted and options.report and plan.todo):
        return None
    scenario_cases: dict[str, list[str]] = {}
    for case in plan.cases:
        scenario_cases.setdefault(case.scenario.name, []).append(case.case_id)
    try:
        early = EarlyFigures(folder.root, scenario_cases, _duplicate_seeds(plan.duplicates))
    except OSError:
        return None
    early.start(plan.rows)
    return early


def _claim(folder: RunFolder, experiment: Experiment, cases: list[CaseSpec], *, force: bool, resume: bool) -> list[str]:
    """Make ``folder`` hold ``experiment`` (``RunFolder.claim``): adopt the cases of a folder written under the id
    scheme of 0.1, and with ``resume`` on an edited experiment retire the stored cases it no longer has. Returns
    the retired case ids."""
    from harness.spec.identity import legacy_plant_digest

    info = folder.experiment_info()
    old_scheme = isinstance(info, dict) and "id_scheme" not in info
    how = folder.claim(
        experiment.experiment_id(),
        experiment.name,
        force=force,
        extend=resume,
        legacy_id=experiment.legacy_experiment_id() if old_scheme else None,
    )
    if how in ("legacy", "extended") and old_scheme:
        plants = experiment.plants()
        digests = {name: legacy_plant_digest(plant) for name, plant in plants.items()}
        renames = {}
        for case in cases:
            legacy_case, legacy_group = case.legacy_ids(digests[case.scenario.name])
            if legacy_case != case.case_id:
                renames[legacy_case] = {"case_id": case.case_id, "group_id": case.group_id, "spec": case.to_dict()}
        folder.adopt_cases(renames)
    if how == "extended":
        return folder.retire_cases({case.case_id for case in experiment.cases()})
    return []


def _plan(experiment: Experiment, folder: RunFolder, options: _Options) -> _Plan:
    """Claim ``folder``, record the experiment and the model checks, store the cases that will not run (a model
    mismatch) and keep the finished ones (with resume); the rest are the plan's ``todo``."""
    from harness.plugins import portable

    folder.remove_temporaries()
    cases = experiment.cases(options.engines)
    plants_by_scenario = experiment.plants()
    retired = _claim(folder, experiment, cases, force=options.force, resume=options.resume)
    cases, duplicates = split_noise_free_duplicates(cases, repeat=experiment.repeat_noise_free_seeds)
    warnings = (
        gamma_warnings(cases, plants_by_scenario, experiment.controllers)
        if options.warnings is None
        else list(options.warnings)
    )
    engines = list(dict.fromkeys(options.engines or experiment.engines))
    _write_experiment_info(folder, experiment, engines)
    checks = model_checks(cases, plants_by_scenario)
    folder.write_json(MODEL_CHECK_FILE, [check.to_dict() for check in checks.values()])
    rows: dict[str, dict[str, Any]] = {}
    todo = []
    imports = portable(list(options.imports))
    for case in cases:
        plant = plants_by_scenario[case.scenario.name]
        check = checks.get((plant.name, case.engine))
        if check is not None and check.ok is False:
            rows[case.case_id] = mismatched_case(folder, case, check)
            continue
        record = folder.finished_record(case) if options.resume else None
        if record is not None and record["status"] != Status.MODEL_MISMATCH:
            rows[case.case_id] = summary_row(record)
        else:
            todo.append(CaseTask(case, plant, str(folder.root), imports))
    return _Plan(cases, rows, todo, engines, warnings, retired, duplicates)


def _write_experiment_info(folder: RunFolder, experiment: Experiment, engines: list[str]) -> None:
    """experiment.json: what the folder holds (its id and id scheme, the experiment as declared, the chosen engines
    and each scenario's tolerances), read by resume, the comparison and the report."""
    from harness.spec.cases import ID_SCHEME

    folder.write_experiment(
        {
            "experiment_id": experiment.experiment_id(),
            "id_scheme": ID_SCHEME,
            "name": experiment.name,
            "source": experiment.source,
            "description": experiment.description,
            "engines": engines,
            "scenarios": experiment.scenarios,
            "controllers": experiment.controllers,
            "tolerances": experiment.tolerances,
            "seeds": experiment.seeds,
            "scenario_tolerances": {s["name"]: experiment.tolerances_for(s).to_dict() for s in experiment.scenarios},
        }
    )


def _run_and_store(plan: _Plan, folder: RunFolder, options: _Options, early=None) -> None:
    """Run ``plan.todo`` (each case stored by its worker), their rows into ``plan.rows``; then write cases.parquet,
    also when interrupted."""
    workers = options.workers or (1 if options.executor == "serial" else default_workers())
    batches = make_batches(plan.todo, options.batch, workers)
    executor = options.make_executor()
    # a serial run's cases are stored by the early worker, on the core the cases leave idle
    writer = early.store if early is not None and options.executor == "serial" else None
    if plan.todo:
        preload(sorted({task.case.engine for task in plan.todo}), store=writer is None)
    bar = progress_bar(options.progress, len(plan.todo))
    try:
        with timed("cases"), files_written_by(writer):
            rerun = _run_batches(executor, batches, plan.rows, bar, early)
            _rerun_alone(rerun, folder, options, plan.rows, bar, early)
    finally:
        bar.close()
        if writer is not None:  # what the worker did not store (it failed, died or was interrupted): stored here
            for out_dir, record, table in early.unstored():
                plan.rows[record["case_id"]] = store_here(out_dir, record, table)
        _keep_unreported(folder, plan)
        with timed("store"):
            rows = [plan.rows[c.case_id] for c in plan.cases if c.case_id in plan.rows]
            _write_cases_table(folder, rows, plan.duplicates)


def _run_batches(
    executor: Executor, batches: list[BatchTask], rows: dict[str, dict[str, Any]], bar, early=None
) -> list:
    """Run ``batches``, each case's row into ``rows`` (and told to ``early``, the run's EarlyFigures if any);
    returns ``(task, why)`` for each case of a batch whose worker died or timed out (``RerunBatch``), to be rerun
    alone."""
    rerun: list[tuple[CaseTask, str]] = []
    for batch_task, result in executor.run(run_batch, batches, crashed_batch):
        if isinstance(result, RerunBatch):
            rerun += [(task, result.message) for task in batch_task.tasks]
            continue
        for task, row in zip(batch_task.tasks, result):
            rows[task.case.case_id] = row
            bar.advance(row)
        if early is not None:
            early.stored([task.case.case_id for task in batch_task.tasks], rows)
    return rerun


def _rerun_alone(
    rerun: list[tuple[CaseTask, str]],
    folder: RunFolder,
    options: _Options,
    rows: dict[str, dict[str, Any]],
    bar,
    early=None,
) -> None:
    """The cases of batches whose worker died or timed out (``rerun``: ``(task, why)``), one by one on a new
    executor: only the culprit crashes again. A case stored before its batch's worker died is kept as stored."""
    again = [
        BatchTask((task,), rerun_after=f"its batch: {why}")
        for task, why in rerun
        if folder.finished_record(task.case) is None
    ]
    for task, _ in rerun:
        if folder.finished_record(task.case) is not None:  # stored before its batch's worker died
            rows[task.case.case_id] = summary_row(folder.load_record(task.case.case_id))
            bar.advance(rows[task.case.case_id])
    if not again:
        return
    try:
        for batch_task, result in options.make_executor().run(run_batch, again, crashed_batch):
            rows[batch_task.tasks[0].case.case_id] = result[0]
            bar.advance(result[0])
            if early is not None:
                early.stored([batch_task.tasks[0].case.case_id], rows)
    except ExecutorError:  # the executor is gone (a lost Dask scheduler): the batch's crash is theirs
        for task, why in rerun:
            if task.case.case_id not in rows:
                rows[task.case.case_id] = crashed_case(task, why)
                bar.advance(rows[task.case.case_id])


def _keep_unreported(folder: RunFolder, plan: _Plan) -> None:
    """Keep whatever finished, even when interrupted: cases whose workers finished while the pool was shutting
    down are on disk but were never reported back."""
    for case in plan.cases:
        if case.case_id not in plan.rows:
            record = folder.load_record(case.case_id)
            if record is not None and holds_case(record, case):
                plan.rows[case.case_id] = summary_row(record)


def _write_cases_table(
    folder: RunFolder, rows: list[dict[str, Any]], duplicates: dict[str, list[CaseSpec]] | None = None
) -> None:
    """cases.parquet: one row per case (:func:`harness.results.cases_table.cases_frame`; nothing for a run without
    cases), with noise-free ``duplicates`` (case id -> the other seeds' cases it stands for) in its
    ``duplicate_seeds`` column."""
    frame = cases_frame(rows, _duplicate_seeds(duplicates))
    if frame is not None:
        folder.write_table(CASES_TABLE, frame)


def _duplicate_seeds(duplicates: dict[str, list[CaseSpec]] | None) -> dict[str, list[int]]:
    """case id -> the seeds of the noise-free cases it stands for."""
    return {case_id: [case.seed for case in same] for case_id, same in (duplicates or {}).items()}


def _conclude(
    experiment: Experiment, folder: RunFolder, plan: _Plan, options: _Options, started: float, early=None
) -> RunSummary:
    """The audit (if the experiment asks), the verdicts, the report (if asked, with the figures ``early`` drew); the
    run's summary. ``started``: ``time.perf_counter()`` when the run began."""
    from harness.verdict.metrics import unexpected_outcomes

    out = folder.root
    if experiment.audit:
        write_audit(out, experiment, plan.engines)
    with phase(options.progress, f"comparing {len({c.group_id for c in plan.cases})} case groups", "compare"):
        verdicts = compare_results(out)
    report_path = None
    if options.report:
        from harness.report.render import write_report

        with phase(options.progress, "writing the report", "report"):
            report_path = write_report(out, early=early)
    rows = plan.rows.values()
    statuses: dict[str, int] = {}
    for row in rows:
        statuses[row["status"]] = statuses.get(row["status"], 0) + 1
    failures = [
        f"{r['scenario']}/{r['controller']}/{r['engine']}: {r['message']}" for r in rows if r["status"] == Status.ERROR
    ]
    return RunSummary(
        out_dir=out,
        cases=len(plan.cases),
        ran=len(plan.todo),
        skipped=len(plan.cases) - len(plan.todo),
        statuses=statuses,
        groups=len(verdicts),
        independent=sum(1 for v in verdicts if v["engine_independent"] is True),
        dependent=sum(1 for v in verdicts if v["engine_independent"] is False),
        unknown=sum(1 for v in verdicts if v["engine_independent"] is None),
        report=report_path,
        wall_time_s=time.perf_counter() - started,
        failures=failures,
        warnings=plan.warnings,
        retired=plan.retired,
        unexpected=unexpected_outcomes(verdicts),
        duplicates=sum(len(same) for same in plan.duplicates.values()),
    )
