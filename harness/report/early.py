"""Figures drawn while the cases still run: a worker process draws each scenario's trajectory figures as soon as
its last case is stored, so the report finds them drawn.

``simxval run`` with one worker leaves the machine's other core idle while the cases run; the report that follows
drew every figure at the end (on the paper experiment, its two fig1 figures are about two thirds of the report's
time). :class:`EarlyFigures` starts one ``python -m harness.report.worker --serve`` when the case phase starts (its
interpreter, pandas and matplotlib load while the first cases run) and hands it each scenario whose cases are all
stored: its rows, as cases.parquet will hold them. The worker builds that scenario's part of the table, stamps its
figures as the report does (:func:`harness.report.jobs.figure_jobs`) and draws those whose PNG does not already
hold the stamp (:meth:`_Served.scenario`); after the last scenario it writes interactive.html, and then draws what
the report hands it (the sweep figure, which needs the verdicts).

Nothing depends on it being right or quick. The report stamps every figure from the stored files, as always, and
reuses a PNG (or the interactive view) only if the stamps match; it draws anything else itself. What the worker is
still drawing when the report starts is waited for after the report's tables, and a worker that failed or died
leaves its figures to the report.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pickle
import queue
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any, Iterable, Sequence

from harness.report.jobs import worker_env

#: Bytes of trajectory arrays handed to the worker to store and not yet confirmed, past which ``store`` waits for it
#: (what the parent keeps in case the worker fails to write them)
MAX_UNCONFIRMED_BYTES = 256e6
#: The estimated case work (s, ``harness.run.batching.estimated_case_s`` summed) from which a run draws figures
#: early: the worker's interpreter with numpy, pandas, pyarrow and matplotlib costs about 1.2 s of CPU, so a
#: shorter run would only pay for it (the paper experiment's estimate is 8 s, the bench's 200-case sweep 14 s).
EARLY_MIN_WORK_S = 3.0


class EarlyFigures:
    """The parent's side: a serving worker, the scenarios still waiting for cases and those handed over.

    ``out``: the run folder. ``scenario_cases``: scenario name -> the ids of its cases (those cases.parquet will
    hold). ``duplicates``: case id -> the seeds of the noise-free cases it stands for (cases.parquet's
    ``duplicate_seeds``)."""

    #: the worker's command line
    COMMAND = (sys.executable, "-m", "harness.report.worker", "--serve")

    def __init__(
        self, out: Path, scenario_cases: dict[str, Sequence[str]], duplicates: dict[str, list[int]] | None = None
    ) -> None:
        self.out = Path(out)
        self.cases = {name: list(ids) for name, ids in scenario_cases.items()}
        self.missing = {name: set(ids) for name, ids in self.cases.items()}
        self.duplicates = duplicates or {}
        self.sent: list[str] = []  # the scenarios handed over
        #: key of each request handed over -> its answer (None until it comes): ("scenario", name), ("view",),
        #: ("jobs", k)
        self.answers: dict[tuple, dict[str, Any] | None] = {}
        self._answers: queue.Queue = queue.Queue()
        self._ended = False
        #: cases handed over to store and not yet confirmed: case id -> (out dir, record, trajectory table, bytes)
        self.unconfirmed: dict[str, tuple[str, dict[str, Any], Any, int]] = {}
        self._unconfirmed_bytes = 0
        self.process = subprocess.Popen(
            list(self.COMMAND),
            env=worker_env(),
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
        )
        self._requests: queue.Queue = queue.Queue()
        # a request is written by a thread of its own: a scenario's rows can exceed the pipe's buffer while the
        # worker is still drawing the one before, and the cases must not wait for that
        self._writer = threading.Thread(target=self._write_requests, name="simxval-early-requests", daemon=True)
        self._reader = threading.Thread(target=self._read_answers, name="simxval-early-answers", daemon=True)
        self._writer.start()
        self._reader.start()

    def _write_requests(self) -> None:
        """Each request queued, pickled to the worker's stdin; None closes it (the worker then exits)."""
        stdin = self.process.stdin
        while (request := self._requests.get()) is not None:
            try:
                pickle.dump(request, stdin)
                stdin.flush()
            except (OSError, ValueError):  # the worker is gone: the reader sees it end, the report draws the rest
                break
        try:
            stdin.close()
        except OSError:
            pass

    def _read_answers(self) -> None:
        """One JSON line per scenario the worker finished; None once it has exited (or died)."""
        for line in self.process.stdout:
            try:
                self._answers.put(json.loads(line))
            except ValueError:
                continue
        self._answers.put(None)

    def stored(self, case_ids: Iterable[str], rows: dict[str, dict[str, Any]]) -> None:
        """Cases ``case_ids`` are stored (``rows``: case id -> its cases.parquet row, every case stored so far):
        hand the worker each scenario that now has all its rows, and the interactive view after the last one."""
        done = set(case_ids)
        for name, missing in self.missing.items():
            missing.difference_update(done)
            if name in self.sent or missing or not all(case_id in rows for case_id in self.cases[name]):
                continue
            self._hand(("scenario", name), str(self.out), *self._rows(name, rows))
            self.sent.append(name)
        if ("view",) not in self.answers and len(self.sent) == len(self.cases):
            self._hand(("view",), str(self.out), list(self.cases))

    def store(self, out_dir: str, record: dict[str, Any], table: Any) -> bool:
        """Hand the worker a case's files to write (``RunFolder.save_case(record, table)``, ``table`` its trajectory's
        LongTable), before any scenario that needs them (requests are served in order); False if the worker is gone
        (store it here). Kept until the worker confirms it (:meth:`unstored` gives back the rest); past
        MAX_UNCONFIRMED_BYTES waits for confirmations."""
        if self._ended or self.process.poll() is not None:
            return False
        size = sum(getattr(value, "nbytes", 0) for value in table.columns.values())
        self.unconfirmed[record["case_id"]] = (out_dir, record, table, size)
        self._unconfirmed_bytes += size
        self._hand(("store", record["case_id"]), str(out_dir), record, table)
        while self._take(block=self._unconfirmed_bytes > MAX_UNCONFIRMED_BYTES):
            pass
        return True

    def unstored(self) -> list[tuple[str, dict[str, Any], Any]]:
        """Wait until the worker has confirmed or refused every case handed over to store (or has exited); the
        (out dir, record, table) of those it did not store, to be stored here. Nothing stays handed over."""
        while not self._ended and any(self.answers.get(("store", case_id)) is None for case_id in self.unconfirmed):
            self._take(block=True)
        left = [(out_dir, record, table) for out_dir, record, table, _ in self.unconfirmed.values()]
        self.unconfirmed.clear()
        self._unconfirmed_bytes = 0
        return left

    def start(self, rows: dict[str, dict[str, Any]]) -> None:
        """Hand over the scenarios complete before anything runs (every case resumed or not run)."""
        self.stored(rows, rows)

    def draw(self, jobs: list[Any]) -> tuple | None:
        """Hand the worker ``jobs`` (harness.report.jobs.FigureJob) to draw; the key of :meth:`figures`, or None if
        the worker is gone (draw them here)."""
        if self._ended or self.process.poll() is not None:
            return None
        key = ("jobs", len(self.answers))
        self._hand(key, str(self.out), [dataclasses.replace(job, made=None) for job in jobs])
        return key

    def figures(self, key: tuple) -> list[Any] | None:
        """After :meth:`wait`: the FigureOut (or None) of each job handed over as ``key``, or None if the worker
        did not draw them (it failed or died: draw them here)."""
        from harness.report.figures import FigureOut

        answer = self.answers.get(key)
        if not answer or "figures" not in answer:
            return None
        return [None if made is None else FigureOut(made[0], Path(made[1]), made[2]) for made in answer["figures"]]

    def _hand(self, key: tuple, *request: Any) -> None:
        self.answers[key] = None
        self._requests.put((key, *request))

    def _rows(self, name: str, rows: dict[str, dict[str, Any]]) -> tuple[list[dict[str, Any]], dict[str, list[int]]]:
        """The rows of scenario ``name``'s cases and the duplicate seeds of those cases."""
        ids = self.cases[name]
        return [rows[case_id] for case_id in ids], {c: self.duplicates[c] for c in ids if c in self.duplicates}

    def _take(self, block: bool) -> bool:
        """Read one answer (waiting for it with ``block``); False when there is none (not yet, or no more)."""
        if self._ended:
            return False
        try:
            answer = self._answers.get(block=block)
        except queue.Empty:
            return False
        if answer is None:
            self._ended = True
            return False
        key = tuple(answer["key"])
        self.answers[key] = answer
        if key[0] == "store" and "error" not in answer and key[1] in self.unconfirmed:
            self._unconfirmed_bytes -= self.unconfirmed.pop(key[1])[3]
        return True

    def _unanswered(self) -> list[tuple]:
        while self._take(block=False):
            pass
        return [] if self._ended else [key for key, answer in self.answers.items() if answer is None]

    def pending(self) -> set[str]:
        """The scenarios handed over and not yet finished (answers read without waiting)."""
        return {key[1] for key in self._unanswered() if key[0] == "scenario"}

    def view_pending(self) -> bool:
        """Whether the worker holds the interactive view and has not answered yet (answers read without waiting)."""
        return ("view",) in self._unanswered()

    def wait(self) -> None:
        """Wait until the worker has answered everything handed over (or exited)."""
        while self._unanswered():
            self._take(block=True)

    def close(self, kill: bool = False) -> None:
        """End the worker: at once with ``kill`` (the run failed or was interrupted), else once it has answered
        what it holds; its two threads end with it."""
        if kill and self.process.poll() is None:
            self.process.kill()
        self._requests.put(None)
        self._writer.join()
        self.process.wait()
        self._reader.join()
        self.process.stdout.close()


class _Served:
    """The worker's side: what it drew of each scenario, for the interactive view at the end."""

    def __init__(self) -> None:
        self.jobs: dict[str, list[Any]] = {}  # scenario -> the FigureJobs of its trajectory figures
        self.views: dict[str, list[tuple[str, str]]] = {}  # scenario -> its interactive figures, encoded

    def scenario(self, out: str, name: str, rows: list[dict[str, Any]], duplicates: dict[str, list[int]]) -> list[str]:
        """Draw scenario ``name``'s trajectory figures from its cases' ``rows`` (as the run stores them) unless a PNG
        already holds the stamp, and make its interactive figures; the kinds drawn."""
        from harness.report.interactive import encoded, interactive_cases, interactive_figures
        from harness.report.jobs import draw, figure_jobs, needed_runs, reuse
        from harness.report.scenario import _scenario, labelled, load_runs, scenario_tolerances
        from harness.results.cases_table import as_stored, cases_frame
        from harness.results.store import RunFolder

        folder = RunFolder(out)
        cases = labelled(as_stored(cases_frame(rows, duplicates)))
        scenario = _scenario(cases, name, scenario_tolerances(folder.experiment_info() or {}))
        records = {case_id: folder.load_record(case_id) for case_id in scenario.cases["case_id"]}
        jobs = [job for job in figure_jobs(Path(out), [scenario], None, records) if job.needs_runs]
        stale = [job for job in jobs if not reuse(job)]
        sub = scenario.cases
        wanted = set(interactive_cases(scenario)).union(*(needed_runs(job) for job in stale))
        runs = load_runs(folder, sub[sub["case_id"].isin(wanted)])
        for job in stale:
            draw(job, Path(out), runs)
        self.jobs[name] = jobs
        self.views[name] = encoded(interactive_figures(scenario, runs))  # now: the view at the end only joins them
        return [job.kind for job in stale]

    def view(self, out: str, names: list[str]) -> bool:
        """Write interactive.html (unless it holds the stamp already) from scenarios ``names``, in the report's
        order (cases.parquet's, sorted by scenario); False if one of them was not drawn here."""
        from harness.report.interactive import reused_interactive, write_interactive
        from harness.report.jobs import jobs_stamp
        from harness.results.store import RunFolder

        order = sorted(names)
        if any(name not in self.views for name in order):
            return False
        stamp = jobs_stamp([job for name in order for job in self.jobs[name]])
        if reused_interactive(Path(out), stamp) is None:
            title = (RunFolder(out).experiment_info() or {}).get("name", Path(out).name)
            figures = [pair for name in order for pair in self.views[name]]
            write_interactive(Path(out), f"simxval report: {title}", figures, stamp)
        return True

    @staticmethod
    def store(out: str, record: dict[str, Any], table: Any) -> None:
        """Write a case's trajectory and case.json, as the run would (``RunFolder.save_case``)."""
        from harness.results.store import RunFolder

        RunFolder(out).save_case(record, table)

    def draw(self, out: str, jobs: list[Any]) -> list[list[str] | None]:
        """Draw ``jobs`` (harness.report.jobs.FigureJob); each one's [title, path, caption], or None if the scenario
        has no such figure."""
        from harness.report.jobs import draw_each

        return [None if made is None else [made.title, str(made.path), made.caption] for made in draw_each(out, jobs)]


def _warm_up() -> None:
    """Load, while the cases run, what the first scenario would otherwise wait for: pandas and pyarrow, matplotlib
    with its Agg canvas and fonts (one small figure drawn), plotly for the interactive view (0.6-1.0 s on a 2-core
    machine)."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import pandas  # noqa: F401
    import plotly.io  # noqa: F401
    import pyarrow.parquet  # noqa: F401
    from matplotlib import style
    from matplotlib.figure import Figure

    import harness.report.interactive  # noqa: F401
    import harness.report.jobs  # noqa: F401
    from harness.report.style import _drawable

    with style.context("default"):
        figure = Figure(figsize=(2, 1))
        axes = figure.subplots()
        axes.semilogy([0.0, 1.0], [1e-3, 1.0])
        axes.set_title(_drawable("warm-up"))
        figure.savefig(io.BytesIO(), dpi=20, format="png")


def serve(answers) -> None:
    """The worker's loop: a pickled request at a time from stdin, a JSON line on ``answers`` after each; ends the
    process at the end of stdin (without the interpreter's teardown of matplotlib and pandas, 0.6 s).

    Requests (key, out, ...): (("store", case id), out, record, table), a case's files to write;
    (("scenario", name), out, rows, duplicates), answered with "drawn" (the kinds drawn); (("view",), out, names);
    (("jobs", k), out, jobs), answered with "figures". Each answer holds its "key", and "error" instead if it
    raised."""
    _warm_up()
    served = _Served()
    while True:
        try:
            key, out, *request = pickle.load(sys.stdin.buffer)
        except EOFError:  # every figure is written and closed, every answer flushed: nothing is left to tear down
            os._exit(0)
        answer: dict[str, Any] = {"key": list(key)}
        try:
            if key[0] == "store":
                served.store(out, *request)
            elif key[0] == "scenario":
                answer["drawn"] = served.scenario(out, key[1], *request)
            elif key[0] == "view":
                if not served.view(out, *request):
                    answer["error"] = "a scenario was not drawn here"
            else:
                answer["figures"] = served.draw(out, *request)
        except Exception as exc:  # the report draws what is left, and raises its own errors
            answer["error"] = f"{type(exc).__name__}: {exc}"
        answers.write(json.dumps(answer) + "\n")
        answers.flush()
