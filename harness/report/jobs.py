"""The report's figures as jobs: each figure's inputs hashed into a stamp stored in its PNG, a figure whose stamp
matches never redrawn (``simxval report`` on an unchanged folder draws nothing), and the figures that must be drawn
shared with a worker process when there are enough of them to pay for starting one.

The stamp of a figure is the SHA-256 of: the report's own source (every module of harness.report, so a changed
figure code redraws) and matplotlib's version, the figure's kind and scenario, the scenario's tolerance, every
column of its labelled cases (ids, statuses, metrics, labels), the verdicts of its case groups and the SHA-256
of each trajectory its case.json records. It is written as PNG text (:data:`harness.report.figures.STAMP_KEY`),
with the figure's title and caption, so a figure that is reused still has its caption.

The worker: one ``python -m harness.report.worker`` (:func:`start_worker` says why not a multiprocessing pool)
drawing with matplotlib's Agg canvas under matplotlib's default style, as this process does (:func:`draw`): the
same code on the same inputs writes the same bytes, and the report lists the figures in the jobs' order, not the
order they finish. A worker's exception is raised here as it was (a StoreError stays one line); a worker that
cannot start or dies leaves its figures to this process, so no figure is lost.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import pickle
import shutil
from pathlib import Path
from typing import Any, Callable

from harness.report.figures import STAMP_KEY, FigureOut, figure_constraints, figure_deviation, figure_step_responses
from harness.report.scenario import MAX_JOINT_PANELS, _Run, _Scenario, load_runs
from harness.report.sweep import SWEEP_FIGURE, figure_sweep, sweep_metrics, swept_parameters
from harness.results.store import FIGURE_FILES, WITH_TRAJECTORY, is_regular_file
from harness.spec.identity import safe_name

#: A worker process draws part of the figures by default only when the figures to draw cost at least this much
#: (:func:`cost` units, about 0.1 s each) and the machine has two cores or more. Measured on this 2-core machine
#: (shared, load 2.5-3.8): the paper's five figures (51 units) took 7.2-8.9 s wall with a worker against
#: 4.1-5.4 s without; the worker's interpreter alone (numpy, pandas, pyarrow, matplotlib) is about 1.2 s of CPU.
#: So the paper draws here, and a worker starts for about three times its figures.
MIN_COST_FOR_WORKER = 150.0

#: kind -> (file pattern, needs trajectories)
KINDS = {
    "step": (FIGURE_FILES[0], True),
    "deviation": (FIGURE_FILES[1], True),
    "constraints": (FIGURE_FILES[2], True),
    "sweep": (SWEEP_FIGURE, False),
}


@dataclasses.dataclass
class FigureJob:
    """One figure of one scenario: its kind (a key of KINDS), where it goes, the stamp of its inputs and, once
    known, the figure written (drawn now or reused)."""

    kind: str
    scenario: _Scenario
    path: Path
    stamp: str
    verdicts: Any = None  # the verdicts table, for the sweep figure
    made: FigureOut | None = None

    @property
    def needs_runs(self) -> bool:
        return KINDS[self.kind][1]


def code_version() -> str:
    """SHA-256 of the report's sources and matplotlib's version (from its installed metadata: a report whose
    figures are all reused never imports matplotlib): a stamp changes when the drawing code does."""
    from importlib.metadata import version

    digest = hashlib.sha256(version("matplotlib").encode())
    for path in sorted(Path(__file__).parent.glob("*.py")):
        digest.update(path.name.encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


def figure_jobs(out: Path, scenarios: list[_Scenario], verdicts, records: dict[str, Any]) -> list[FigureJob]:
    """The jobs of the figures each scenario has (decided from its cases alone: :func:`kinds_of`), stamped
    (``records``: case_id -> case.json)."""
    version = code_version()
    jobs = []
    for scenario in scenarios:
        for kind in kinds_of(scenario):
            pattern = KINDS[kind][0]
            inputs = _inputs(kind, scenario, verdicts, records)
            stamp = hashlib.sha256(json.dumps([version, kind, inputs], default=str).encode()).hexdigest()
            path = out / pattern.format(safe_name(scenario.name))
            jobs.append(FigureJob(kind, scenario, path, stamp, verdicts if kind == "sweep" else None))
    return jobs


def jobs_stamp(jobs: list[FigureJob]) -> str:
    """One stamp for the trajectory figures of ``jobs`` (the interactive view draws their inputs)."""
    return hashlib.sha256("".join(job.stamp for job in jobs if job.needs_runs).encode()).hexdigest()


def kinds_of(scenario: _Scenario) -> list[str]:
    """The figures a scenario has, in the report's order: step responses when a case has a trajectory, the
    deviation with two engines or more of those, the constraint violation of a constrained plant, the sweep
    figure when a parameter is swept (harness.report.sweep)."""
    sub = scenario.cases
    with_runs = sub[sub["status"].isin(WITH_TRAJECTORY)]
    kinds = ["step"] if len(with_runs) else []
    if with_runs["engine"].nunique() >= 2:
        kinds.append("deviation")
    if "max_constraint_violation" in sub and sub["max_constraint_violation"].notna().any():
        kinds.append("constraints")
    if swept_parameters(sub) and sweep_metrics(sub):
        kinds.append("sweep")
    return kinds


def needed_runs(job: FigureJob) -> set[str]:
    """The case ids whose trajectories ``job`` draws (the step figure: its drawn variants only)."""
    sub = job.scenario.cases
    if not job.needs_runs:
        return set()
    if job.kind == "step":
        sub = sub[sub["variant"].isin(job.scenario.drawn)]
    return set(sub.loc[sub["status"].isin(WITH_TRAJECTORY), "case_id"])


#: The columns of the cases table a trajectory figure reads (its labels, colours, panels and the ids of what it
#: draws); the sweep figure reads every column, and the verdicts.
_TRAJECTORY_FIGURE_COLUMNS = [
    "case_id",
    "group_id",
    "scenario",
    "controller",
    "engine",
    "status",
    "seed",
    "variant",
    "setting",
    "case_label",
    "grid_point",
    "max_constraint_violation",
]


def _inputs(kind: str, scenario: _Scenario, verdicts, records: dict[str, Any]) -> list[Any]:
    """What a figure of ``kind`` draws of ``scenario``, JSON-friendly: the cases' columns it reads, the verdicts
    of its groups (the sweep figure) and the recorded SHA-256 of each trajectory (the others)."""
    sub = scenario.cases
    if kind == "sweep":
        groups = set(sub["group_id"])
        shown = [] if verdicts is None else verdicts[verdicts["group_id"].isin(groups)].to_json(orient="records")
        return [scenario.name, sub.to_json(orient="records"), shown]
    # a column with no value in this scenario is left out: it is there only when another scenario has values, and
    # the same figure is drawn (harness.report.early stamps a scenario's cases alone)
    columns = [c for c in _TRAJECTORY_FIGURE_COLUMNS if c in sub and sub[c].notna().any()]
    hashes = [((records.get(c) or {}).get("files") or {}).get("trajectory.parquet") for c in sub["case_id"]]
    return [scenario.name, scenario.q_max_dev, sub[columns].to_json(orient="records"), hashes]


def reuse(job: FigureJob) -> bool:
    """Whether ``job``'s PNG is there with the job's stamp; if so its FigureOut (title and caption from the PNG)
    is set."""
    job.made = reused_figure(job.path, job.stamp)
    return job.made is not None


def reused_figure(path: Path, stamp: str) -> FigureOut | None:
    """The FigureOut of the PNG at ``path`` (title and caption from its text) if it holds ``stamp``, else None (no
    such file, an unreadable or foreign PNG, another stamp: draw it again)."""
    if not is_regular_file(path):
        return None
    try:
        from PIL import Image

        with Image.open(path) as image:  # the text chunks matplotlib writes precede the pixels: read without them
            text = {key: value for key, value in image.info.items() if isinstance(value, str)}
    except Exception:  # an unreadable or foreign PNG: draw it again
        return None
    if text.get(STAMP_KEY) != stamp or not text.get("Title"):
        return None
    return FigureOut(text["Title"], path, text.get("Description", ""))


def draw(job: FigureJob, out: Path, runs: dict[str, _Run]) -> FigureOut | None:
    """Draw ``job`` in this process; the FigureOut without its Figure (written, let matplotlib free it), or None
    when the scenario has no such figure."""
    scenario, stamp = job.scenario, job.stamp
    makers: dict[str, Callable[[], FigureOut | None]] = {
        "step": lambda: figure_step_responses(out, scenario, runs, stamp),
        "deviation": lambda: figure_deviation(out, scenario, runs, stamp),
        "constraints": lambda: figure_constraints(out, scenario, runs, stamp),
        "sweep": lambda: figure_sweep(out, scenario, job.verdicts, stamp),
    }
    from matplotlib import style

    with style.context("default"):  # the same pixels here and in a worker, whatever the caller's rcParams
        made = makers[job.kind]()
    return None if made is None else dataclasses.replace(made, figure=None)


def draw_each(out: Path, jobs: list[FigureJob]) -> list[FigureOut | None]:
    """Draw ``jobs`` one after the other, each with the trajectories it needs read from ``out``: a worker's loop
    (:mod:`harness.report.worker`, :mod:`harness.report.early`)."""
    from harness.results.store import RunFolder

    made = []
    for job in jobs:
        cases = job.scenario.cases
        made.append(draw(job, Path(out), load_runs(RunFolder(out), cases[cases["case_id"].isin(needed_runs(job))])))
    return made


@dataclasses.dataclass
class Drawing:
    """The figures being drawn: ``ours`` here, ``theirs`` by a worker process (``worker``, None if none runs);
    ``load(case_ids)`` reads the trajectories of the given cases (harness.report.scenario.load_runs)."""

    ours: list[FigureJob]
    theirs: list[FigureJob]
    worker: Any
    load: Callable[[set[str]], dict[str, _Run]]

    def draw_ours(self, out: Path, also_needed: set[str] = frozenset()) -> dict[str, _Run]:
        """Draw this process's share; return the runs read (those figures' and ``also_needed``), for the
        interactive view."""
        runs = self.load(set().union(also_needed, *(needed_runs(job) for job in self.ours)))
        for job in self.ours:
            job.made = draw(job, out, runs)
        return runs

    def abandon(self) -> None:
        """Stop the worker (this process failed: its error is the one to report) and remove its files."""
        if self.worker is not None:
            process, folder = self.worker[0], self.worker[1]
            process.kill()
            process.wait()
            shutil.rmtree(folder, ignore_errors=True)
            self.worker = None

    def finish(self, out: Path) -> None:
        """Wait for the worker; draw here whatever it did not (it could not start or died): no figure is lost."""
        if self.worker is not None:
            for job, made in zip(self.theirs, finish_worker(self.worker)):
                job.made = made
        left = [job for job in self.theirs if job.made is None]
        if left:
            runs = self.load(set().union(*(needed_runs(job) for job in left)))
            for job in left:
                job.made = draw(job, out, runs)


def start_drawing(jobs: list[FigureJob], out: Path, load, workers: int | None = None) -> Drawing:
    """Share the jobs not reused between this process and, with ``workers`` >= 1 (default: one when the figures
    to draw cost at least MIN_COST_FOR_WORKER and the machine has two cores, else none), a worker process
    (:mod:`harness.report.worker`, started here) that draws about half of them by :func:`cost`."""
    todo = [job for job in jobs if job.made is None]
    if workers is None:
        enough = sum(cost(job) for job in todo) >= MIN_COST_FOR_WORKER
        workers = 1 if enough and (os.cpu_count() or 1) >= 2 else 0
    theirs = _share(todo) if workers >= 1 and len(todo) >= 2 else []
    worker = start_worker(out, theirs) if theirs else None
    ours = [job for job in todo if worker is None or job not in theirs]
    return Drawing(ours, theirs if worker is not None else [], worker, load)


def _share(todo: list[FigureJob]) -> list[FigureJob]:
    """The jobs a worker draws: the costliest first (:func:`cost`), each to the side that has less so far. This
    process starts :data:`OWN_WORK` ahead, for the interactive view and the tables it writes afterwards; the
    worker as far ahead, for starting its interpreter."""
    costs = {id(job): cost(job) for job in todo}
    ours = theirs_cost = OWN_WORK
    theirs = []
    for job in sorted(todo, key=lambda j: -costs[id(j)]):
        if theirs_cost < ours:
            theirs.append(job)
            theirs_cost += costs[id(job)]
        else:
            ours += costs[id(job)]
    return [job for job in todo if job in theirs]  # in the jobs' order


#: What this process does besides the figures, and what starting a worker costs, in :func:`cost` units (each
#: about 0.1 s on the machine measured: the paper's five figures, 51 units, took 5.2 s under load).
OWN_WORK = 8.0


def cost(job: FigureJob) -> float:
    """A figure's drawing cost: its panels plus a tenth of its lines (on the paper experiment, the five figures'
    measured times are 0.09 to 0.14 s per unit)."""
    sub = job.scenario.cases
    settings = len(job.scenario.settings)
    joints = min(MAX_JOINT_PANELS, max(1, int(sub.filter(like="iae_joint").iloc[:1].notna().sum(axis=1).max() or 1)))
    runs = len(needed_runs(job))
    engines = max(1, sub["engine"].nunique())
    if job.kind == "step":
        return joints * settings + runs * joints / 10
    if job.kind == "deviation":
        pairs = engines * (engines - 1) // 2
        return pairs * settings + runs / engines * pairs / 10
    if job.kind == "constraints":
        return len(set(zip(sub["case_label"], sub["setting"]))) + runs / 10
    return len(sub) / 50 + 4  # the sweep figure: points, a few panels


def worker_env() -> dict[str, str]:
    """The environment of a report worker: this one, with the folder holding the harness package on PYTHONPATH
    (the worker imports it as this process does) and matplotlib's Agg backend."""
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[2])  # the folder that holds the harness package
    env["PYTHONPATH"] = os.pathsep.join([root, *filter(None, [env.get("PYTHONPATH")])])
    env["MPLBACKEND"] = "Agg"
    return env


def start_worker(out: Path, jobs: list[FigureJob]):
    """Start ``python -m harness.report.worker IN OUT`` on ``jobs`` (pickled to a temporary file); None if it
    cannot start. A separate interpreter, not a multiprocessing pool: spawn and forkserver re-run the caller's
    ``__main__`` file, which breaks a user's script without a ``__main__`` guard."""
    import subprocess
    import sys
    import tempfile

    folder = Path(tempfile.mkdtemp(prefix="simxval-report-"))
    request, answer = folder / "jobs.pickle", folder / "figures.pickle"
    request.write_bytes(pickle.dumps([(out, dataclasses.replace(job, made=None)) for job in jobs]))
    try:
        process = subprocess.Popen(
            [sys.executable, "-m", "harness.report.worker", str(request), str(answer)],
            env=worker_env(),
            stdin=subprocess.DEVNULL,
        )
    except OSError:
        shutil.rmtree(folder, ignore_errors=True)
        return None
    return process, folder, answer, len(jobs)


def finish_worker(worker) -> list[FigureOut | None]:
    """The worker's figures, in its jobs' order (None for each it did not draw: they are drawn here). An
    exception a worker raised while drawing (a StoreError naming a case) is raised here as it was."""
    process, folder, answer, count = worker
    try:
        process.wait()
        result = pickle.loads(answer.read_bytes()) if process.returncode == 0 and answer.exists() else None
    except (OSError, pickle.UnpicklingError, EOFError):
        result = None
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    if result is None:
        return [None] * count
    kind, payload = result
    if kind == "error":
        raise payload
    return list(payload)
