"""Running an experiment: cases through an executor, stored as they finish, then compared and reported.

Output folder layout::

    OUT/cases/<case_id>/trajectory.parquet   long-format trajectory (Trajectory.to_frame())
    OUT/cases/<case_id>/case.json            spec, status, metrics, settings, provenance (written last)
    OUT/cases.parquet                        one row per case
    OUT/comparisons.parquet                  one row per engine pair per group (deviations)
    OUT/verdicts.parquet                     one row per group (engine-independent or not, and why)
    OUT/audit.json                           the model audit of every plant used (if asked)
    OUT/report.md, report.html, *.png, tables/*.csv

Every file is written to a temporary name and renamed, so an interrupted run leaves only whole files and
``--resume`` skips every case whose ``case.json`` exists.
"""

from __future__ import annotations

import json
import math
import os
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from harness.experiments import Case, Experiment

STATUS_UNSUPPORTED = "unsupported"
STATUS_ERROR = "error"


@dataclass(frozen=True)
class CaseTask:
    """Everything a worker needs for one case (picklable: the Plant is a frozen dataclass)."""

    case: Case
    plant: Any
    out_dir: str


def _write_atomic(path: Path, write: Callable[[Path], None]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    write(tmp)
    os.replace(tmp, path)


def write_json(path: Path, obj: Any) -> None:
    _write_atomic(path, lambda tmp: tmp.write_text(json.dumps(obj, indent=2, default=_json_default, allow_nan=True)))


def _json_default(obj: Any) -> Any:
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    return str(obj)


def case_dir(out_dir: Path, case_id: str) -> Path:
    return Path(out_dir) / "cases" / case_id


def run_case(task: CaseTask) -> dict[str, Any]:
    """Run one case and store it; never raises for a failing case (the status says what happened)."""
    import controllers
    from harness.engines import UnsupportedFeatureError
    from harness.loop import simulate
    from harness.metrics import case_metrics
    from harness.provenance import provenance

    case, plant = task.case, task.plant
    spec = case.spec
    scenario, controller_spec = spec["scenario"], spec["controller"]
    folder = case_dir(Path(task.out_dir), case.case_id)
    started = time.perf_counter()
    record: dict[str, Any] = {"case_id": case.case_id, "group_id": case.group_id, "spec": spec, "metrics": {}}
    import warnings

    try:
        # the parent has already warned once per controller (gamma_warnings); workers stay quiet
        warnings.simplefilter("ignore", controllers.GammaWarning)
        controller = controllers.make_controller(controller_spec["type"], **controller_spec["params"])
        limits = None if scenario["torque_limits"] in (None, "none") else scenario["torque_limits"]  # "plant" or N m
        trajectory = simulate(
            plant,
            spec["engine"],
            controller,
            q_ref=np.array(scenario["target"]),
            duration=scenario["duration"],
            dt=scenario["dt"],
            control_dt=scenario["control_dt"],
            q0=np.array(scenario["q0"]),
            torque_limits=limits,
            noise_std=scenario["noise_std"],
            quantization=scenario["quantization"],
            seed=spec["seed"],
            **scenario.get("engine_settings", {}),
        )
        resolved_limits = trajectory.settings["loop"]["torque_limits"]
        record.update(
            status=trajectory.status,
            status_time=trajectory.status_time,
            message=trajectory.message,
            metrics=case_metrics(trajectory, resolved_limits),
            settings=trajectory.settings,
            provenance=trajectory.provenance,
        )
        frame = trajectory.to_frame()
        _write_atomic(folder / "trajectory.parquet", lambda tmp: frame.to_parquet(tmp, index=False))
    except UnsupportedFeatureError as exc:
        record.update(status=STATUS_UNSUPPORTED, message=str(exc), provenance=provenance())
    except Exception as exc:  # fault isolation: one failing case never stops the sweep
        record.update(status=STATUS_ERROR, message=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc(), provenance=provenance())
    record["wall_time_s"] = time.perf_counter() - started
    write_json(folder / "case.json", record)
    return summary_row(record)


def crashed_case(task: CaseTask, message: str) -> dict[str, Any]:
    """The record of a case whose worker died; stored like any other case."""
    from harness.provenance import provenance

    record = {
        "case_id": task.case.case_id, "group_id": task.case.group_id, "spec": task.case.spec, "metrics": {},
        "status": STATUS_ERROR, "message": message, "provenance": provenance(), "wall_time_s": math.nan,
    }
    write_json(case_dir(Path(task.out_dir), task.case.case_id) / "case.json", record)
    return summary_row(record)


def summary_row(record: dict[str, Any]) -> dict[str, Any]:
    """The ``cases.parquet`` row of a stored case record."""
    spec = record["spec"]
    scenario, controller = spec["scenario"], spec["controller"]
    limits = scenario["torque_limits"]
    row = {
        "case_id": record["case_id"],
        "group_id": record["group_id"],
        "experiment": spec["experiment"],
        "scenario": scenario["name"],
        "plant": scenario["plant"],
        "controller": controller["label"],
        "controller_type": controller["type"],
        "params": json.dumps(controller["params"], sort_keys=True),
        "grid_point": json.dumps(controller.get("grid_point", {}), sort_keys=True),
        "torque_limits": limits if isinstance(limits, str) else json.dumps(limits),
        "noise_std": scenario["noise_std"],
        "quantization": scenario["quantization"],
        "dt": scenario["dt"],
        "control_dt": scenario["control_dt"],
        "seed": spec["seed"],
        "engine": spec["engine"],
        "status": record.get("status", STATUS_ERROR),
        "status_time": record.get("status_time"),
        "message": record.get("message", ""),
    }  # wall time stays in case.json: cases.parquet is a pure function of the specs and seeds
    for key, value in record.get("metrics", {}).items():
        row[key] = value
    return row


def load_case_record(out_dir: Path, case_id: str) -> dict[str, Any] | None:
    path = case_dir(out_dir, case_id) / "case.json"
    if not path.exists():
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None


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


def run_experiment(
    experiment: Experiment,
    out_dir: str | Path,
    *,
    engines: list[str] | None = None,
    executor: str = "process",
    workers: int | None = None,
    address: str | None = None,
    resume: bool = False,
    progress: bool = True,
    report: bool = True,
) -> RunSummary:
    """Run every case of ``experiment`` (narrowed to ``engines``), store it, compare and report."""
    from harness.executors import make_executor

    started = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cases = experiment.cases(engines)
    plants_by_scenario = experiment.plants()
    warnings = gamma_warnings(cases, plants_by_scenario)
    tasks = [CaseTask(case, plants_by_scenario[case.spec["scenario"]["name"]], str(out)) for case in cases]
    rows: dict[str, dict[str, Any]] = {}
    todo = []
    for task in tasks:
        record = load_case_record(out, task.case.case_id) if resume else None
        if record is not None:
            rows[task.case.case_id] = summary_row(record)
        else:
            todo.append(task)
    write_json(out / "experiment.json", {
        "name": experiment.name, "source": experiment.source, "description": experiment.description,
        "engines": engines or experiment.engines, "scenarios": experiment.scenarios, "controllers": experiment.controllers,
        "tolerances": experiment.tolerances, "seeds": experiment.seeds,
        "scenario_tolerances": {s["name"]: experiment.tolerances_for(s).to_dict() for s in experiment.scenarios},
    })
    runner = make_executor(executor, workers, address)
    if todo:
        preload(sorted({c.engine for c in cases}))
    bar = _progress(progress, len(todo))
    try:
        for task, row in runner.run(run_case, todo, crashed_case):
            rows[task.case.case_id] = row
            if bar:
                bar.advance(row)
    finally:
        if bar:
            bar.close()
        # keep whatever finished, even when interrupted: cases whose workers finished while the pool was
        # shutting down are on disk but were never reported back
        for case in cases:
            if case.case_id not in rows:
                record = load_case_record(out, case.case_id)
                if record is not None:
                    rows[case.case_id] = summary_row(record)
        _write_cases_table(out, [rows[c.case_id] for c in cases if c.case_id in rows])
    if experiment.audit:
        write_audit(out, experiment, engines or experiment.engines)
    verdicts = compare_results(out, experiment)
    report_path = None
    if report:
        from harness.report import write_report

        report_path = write_report(out)
    statuses: dict[str, int] = {}
    for row in rows.values():
        statuses[row["status"]] = statuses.get(row["status"], 0) + 1
    failures = [f"{r['scenario']}/{r['controller']}/{r['engine']}: {r['message']}" for r in rows.values() if r["status"] in (STATUS_ERROR,)]
    return RunSummary(
        out_dir=out, cases=len(cases), ran=len(todo), skipped=len(tasks) - len(todo), statuses=statuses,
        groups=len(verdicts), independent=sum(1 for v in verdicts if v["engine_independent"]), report=report_path,
        wall_time_s=time.perf_counter() - started, failures=failures, warnings=warnings,
    )


def gamma_warnings(cases: list[Case], plants_by_scenario: dict[str, Any]) -> list[str]:
    """One line per distinct controller whose gamma exceeds the discrete-time stability bound (the run
    goes ahead: a diverging case is a finding, reported with status 'diverged')."""
    import controllers

    seen, out = set(), []
    for case in cases:
        spec = case.spec
        params = spec["controller"]["params"]
        if "gamma" not in params or case.group_id in seen:
            continue
        seen.add(case.group_id)
        plant = plants_by_scenario[spec["scenario"]["name"]]
        bound = controllers.gamma_bound(plant, spec["scenario"]["control_dt"], spec["scenario"]["q0"])
        gamma = np.max(np.atleast_1d(params["gamma"]))
        if gamma > bound:
            out.append(
                f"{spec['scenario']['name']}/{spec['controller']['label']}: gamma = {gamma:.4g} exceeds the stability bound "
                f"{bound:.4g} (2 / (control_dt lambda_max(M^-1)) at q0); expect divergence"
            )
    return sorted(set(out))


def preload(engines: list[str]) -> None:
    """Import what every case needs before workers are forked, so each worker does not pay for it
    again (python-control alone takes ~1.8 s to import, about twenty 2-second cases' worth)."""
    import control  # noqa: F401  (step_info)
    import pandas  # noqa: F401
    import pyarrow.parquet  # noqa: F401

    from harness.engines import get_engine_class
    from harness.provenance import git_revision, package_versions

    for engine in engines:
        get_engine_class(engine)
    git_revision()
    package_versions()


def _write_cases_table(out: Path, rows: list[dict[str, Any]]) -> None:
    import pandas as pd

    frame = pd.DataFrame(rows)
    if frame.empty:
        return
    frame = frame.sort_values(["scenario", "controller", "grid_point", "torque_limits", "noise_std", "seed", "engine"], kind="stable").reset_index(drop=True)
    _write_atomic(out / "cases.parquet", lambda tmp: frame.to_parquet(tmp, index=False))


def write_audit(out: Path, experiment: Experiment, engines: list[str]) -> None:
    from harness.audit import audit
    from harness.engines import EngineError

    rows = []
    for plant in {p.name: p for p in experiment.plants().values()}.values():
        for engine in engines:
            try:
                rows.append(audit(plant, engine).to_dict())
            except EngineError as exc:
                rows.append({"plant": plant.name, "engine": engine, "error": str(exc)})
    write_json(out / "audit.json", rows)


def load_trajectory(out: Path, case_id: str):
    """The stored trajectory of a case as (t (K,), q (K, n)) arrays, or None."""
    import pandas as pd

    path = case_dir(out, case_id) / "trajectory.parquet"
    if not path.exists():
        return None
    frame = pd.read_parquet(path, columns=["t", "joint", "q"])
    joints = list(dict.fromkeys(frame["joint"]))
    n = len(joints)
    t = frame["t"].to_numpy()[::n]
    q = frame["q"].to_numpy().reshape(-1, n)
    return t, q


class _StoredTrajectory:
    def __init__(self, status: str, t: np.ndarray, q: np.ndarray):
        self.status, self.t, self.q = status, t, q


def compare_results(out: Path, experiment: Experiment | None = None) -> list[dict[str, Any]]:
    """Cross-validate every group of stored cases; writes comparisons.parquet and verdicts.parquet."""
    import pandas as pd

    from harness.metrics import Tolerances, VERDICT_METRICS, compare_group

    out = Path(out)
    cases = pd.read_parquet(out / "cases.parquet")
    info = json.loads((out / "experiment.json").read_text())
    tolerances = info.get("scenario_tolerances", {})
    pair_rows, verdict_rows = [], []
    for group_id, group in cases.groupby("group_id", sort=False):
        first = group.iloc[0]
        tol = Tolerances(**tolerances.get(first["scenario"], {}))
        trajectories, metrics = {}, {}
        for _, row in group.iterrows():
            # a single-engine group has nothing to compare: skip reading its trajectory
            loaded = load_trajectory(out, row["case_id"]) if len(group) > 1 else None
            if loaded is None:
                loaded = (np.zeros(0), np.zeros((0, 1)))
            trajectories[row["engine"]] = _StoredTrajectory(row["status"], *loaded)
            metrics[row["engine"]] = {k: float(row[k]) for k in VERDICT_METRICS if k in row and pd.notna(row[k])}
        comparison = compare_group(str(group_id), trajectories, metrics, tol)
        if len(trajectories) < 2:
            comparison.engine_independent = False
            comparison.reasons.append("fewer than two engines ran this case")
        label = {
            "group_id": group_id, "scenario": first["scenario"], "plant": first["plant"], "controller": first["controller"],
            "grid_point": first["grid_point"], "torque_limits": first["torque_limits"], "noise_std": first["noise_std"], "seed": first["seed"],
        }
        for pair in comparison.pairs:
            pair_rows.append({**label, **pair})
        verdict_rows.append({
            **label,
            "engines": ",".join(comparison.engines),
            "statuses": ",".join(f"{e}={s}" for e, s in comparison.statuses.items()),
            "worst_pair": comparison.worst_pair,
            "worst_q_dev": comparison.worst_q_dev,
            "q_tolerance": tol.q_max_dev,
            "worst_metric_spread": max(comparison.spreads.values(), default=0.0),
            "engine_independent": comparison.engine_independent,
            "reasons": "; ".join(comparison.reasons),
        })
    _write_atomic(out / "comparisons.parquet", lambda tmp: pd.DataFrame(pair_rows).to_parquet(tmp, index=False))
    _write_atomic(out / "verdicts.parquet", lambda tmp: pd.DataFrame(verdict_rows).to_parquet(tmp, index=False))
    return verdict_rows


class _progress:
    """A rich progress bar (or nothing when not asked for / no cases)."""

    def __new__(cls, enabled: bool, total: int):
        if not enabled or total == 0:
            return None
        return super().__new__(cls)

    def __init__(self, enabled: bool, total: int):
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        self._bar = Progress(TextColumn("[bold]cases"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), TextColumn("{task.description}"), transient=False)
        self._bar.start()
        self._task = self._bar.add_task("", total=total)

    def advance(self, row: dict[str, Any]) -> None:
        self._bar.update(self._task, advance=1, description=f"{row['scenario']}/{row['controller']}/{row['engine']}: {row['status']}")

    def close(self) -> None:
        self._bar.stop()
