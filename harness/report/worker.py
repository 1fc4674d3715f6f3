"""A worker process of the report (``python -m harness.report.worker JOBS FIGURES``): reads the pickled list of
(run folder, harness.report.jobs.FigureJob) from JOBS, loads the trajectories those figures draw (each file
checked against its case.json, as in the report), draws them with matplotlib's Agg canvas and writes
("figures", [FigureOut or None, ...]) to FIGURES, or ("error", exception) if drawing raised. The parent
(harness.report.jobs.draw_all) draws anything a worker did not."""

from __future__ import annotations

import pickle
import sys
from pathlib import Path


def main(request: str, answer: str) -> int:
    import matplotlib

    matplotlib.use("Agg")
    from harness.report.jobs import draw, needed_runs
    from harness.report.scenario import load_runs
    from harness.results.store import RunFolder

    jobs = pickle.loads(Path(request).read_bytes())
    try:
        made = []
        for out, job in jobs:
            cases = job.scenario.cases
            runs = load_runs(RunFolder(out), cases[cases["case_id"].isin(needed_runs(job))])
            made.append(draw(job, out, runs))
        result: tuple = ("figures", made)
    except Exception as exc:  # handed to the parent, which raises it
        result = ("error", exc)
    Path(answer).write_bytes(pickle.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:3]))
