"""A worker process of the report.

``python -m harness.report.worker JOBS FIGURES``: reads the pickled list of
(run folder, harness.report.jobs.FigureJob) from JOBS, loads the trajectories those figures draw (each file
checked against its case.json, as in the report), draws them with matplotlib's Agg canvas and writes
("figures", [FigureOut or None, ...]) to FIGURES, or ("error", exception) if drawing raised. The parent
(harness.report.jobs.draw_all) draws anything a worker did not.

``python -m harness.report.worker --serve``: draws each scenario handed over on stdin while the cases still run
(:mod:`harness.report.early`), a JSON line on stdout after each; anything else the worker's libraries print goes to
stderr."""

from __future__ import annotations

import pickle
import sys
from pathlib import Path


def main(request: str, answer: str) -> int:
    import matplotlib

    matplotlib.use("Agg")
    from harness.report.jobs import draw_each

    jobs = pickle.loads(Path(request).read_bytes())
    try:
        result: tuple = ("figures", [made for out, job in jobs for made in draw_each(out, [job])])
    except Exception as exc:  # handed to the parent, which raises it
        result = ("error", exc)
    Path(answer).write_bytes(pickle.dumps(result))
    return 0


def serve_main() -> int:
    import os
    import signal

    from harness.report.early import serve

    # Ctrl-C reaches the whole process group: the run decides what this worker still does (it waits for the cases
    # handed over to store, then ends it), so the worker neither dies half-way nor prints a traceback
    signal.signal(signal.SIGINT, signal.SIG_IGN)

    answers = os.fdopen(os.dup(1), "w")  # the answers' own descriptor: a library's print goes to stderr instead
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    serve(answers)
    return 0


if __name__ == "__main__":
    sys.exit(serve_main() if sys.argv[1:2] == ["--serve"] else main(*sys.argv[1:3]))
