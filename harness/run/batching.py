"""Grouping cases into batches: the cases that share a plant, an engine and ``simulate_batch``'s shared arguments
(:func:`batch_key`) run in lock-step, as many at a time as ``--batch`` says (``"auto"``: sized by the constants
below).
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from harness.engines.table import auto_batch_limit
from harness.run.tasks import BatchTask, CaseTask, batch_arguments
from harness.sim.inputs import control_ticks
from harness.spec.cases import CaseSpec

#: The largest batch the runner makes by itself (``--batch auto``): past it the per-tick Python cost is already
#: below a tenth of an engine step, while the engines' memory keeps growing. DART, Drake and PyBullet stop at 16
#: (``harness.engines.table``'s ``max_batch``: past it their own calls slow down, 2-5x at 64 on a 2-core machine).
MAX_BATCH = 64
#: The smallest group of compatible cases ``--batch auto`` runs as a batch. Measured (CPU, median of 3, 2-core
#: machine, the paper's 5 s cases): a batch of 2 takes 0.68-0.95 of the time of its 2 cases alone on pendulum3
#: (computed torque 0.79-0.95, model-free 0.68-0.83; MuJoCo cheapest, Drake dearest), 3 model-free cases
#: 0.49-0.70; a batch of the 2 constrained fourbar cases 0.90 (Drake) to 1.00 (DART), and 8 of them 0.52-0.80,
#: so constrained plants batch too (their Jacobians are per case either way, but the loop's own cost is shared).
AUTO_MIN_BATCH = 2
#: Bytes the logs of one automatic batch may take (``--batch auto`` makes smaller batches of long cases).
BATCH_LOG_BUDGET = 256e6
#: Seconds of work one automatic batch may hold (estimated, ``estimated_case_s``). The cases of a lock-step batch all
#: finish, and are stored, at its end, so an interrupt (Ctrl-C, SIGTERM) loses at most this much work per worker.
#: (Unsized, Ctrl-C 20 s into a sweep of 192 cases kept none of them: all were in running batches, issue 19.)
BATCH_WORK_BUDGET_S = 2.0
#: Estimated wall time (s) of one case's physics step inside a batch: CASE_STEP_S + JOINT_STEP_S x joints.
#: Measured with 16 cases a batch on a 2-core machine (this version): 4-18 us a case-step on pendulum3 (3 joints,
#: MuJoCo fastest, Drake slowest), 7-16 us on pendulum1, 10-42 us on kinova (6 joints, computed torque); the
#: estimate (34, 18 and 58 us) is above each, so a batch rarely holds more than BATCH_WORK_BUDGET_S. Outlier:
#: arm4 on Drake, model-free, 95 us (twice the estimate).
CASE_STEP_S = 10e-6
JOINT_STEP_S = 8e-6
#: settings["loop"]["batch"] of a case run alone, through ``harness.simulate`` (the path before batching).


def batch_key(task: CaseTask) -> str:
    """What the cases of one batch share: the plant (name, digest, URDF), the engine and the shared arguments of
    ``harness.simulate_batch`` (``harness.run.tasks.batch_arguments``: dt, control_dt, engine settings, log_every)."""
    s = task.case.scenario
    return json.dumps(
        [s.plant, s.plant_digest, s.urdf, task.case.engine, batch_arguments(task.case)], sort_keys=True, default=str
    )


def _vectorised(case: CaseSpec) -> bool:
    """Whether the case's controller (and its estimator) have a vectorised form (``controllers.batch``)."""
    import controllers
    from controllers.batch import vectorises

    try:
        cls = controllers.CONTROLLERS[case.controller.type]
        estimator = case.controller.params.get("estimator")
        name = estimator.get("name") if isinstance(estimator, dict) else estimator
        estimator_cls = controllers.ESTIMATORS[name] if isinstance(name, str) else None
    except (KeyError, ImportError, ValueError):
        return False
    return isinstance(cls, type) and vectorises(cls) and (estimator_cls is None or vectorises(estimator_cls))


def estimated_case_s(task: CaseTask) -> float:
    """Estimated wall time (s) of one case inside an automatic batch: its physics steps x the per-step cost."""
    s = task.case.scenario
    steps = s.duration / s.dt
    return steps * (CASE_STEP_S + JOINT_STEP_S * max(1, len(s.q0)))


def _log_bytes(task: CaseTask) -> float:
    """Bytes of one case's logs in a batch, an upper bound: 7 float64 arrays (K, n) over its K logged samples."""
    s = task.case.scenario
    samples = control_ticks(s.duration, s.control_dt) // s.log_every + 2
    return 7 * samples * max(1, len(s.q0)) * 8.0


def make_batches(tasks: list[CaseTask], batch: int | str = "auto", workers: int = 1) -> list[BatchTask]:
    """Group ``tasks`` into batches of compatible cases (``batch_key``).

    ``batch = 1``: one case per batch (today's path: ``harness.simulate``). ``batch = N``: every compatible case
    in batches of at most N (a controller without a vectorised form runs case by case inside its batch).
    ``"auto"``: the cases whose controller and estimator are vectorised, in batches of near-equal size with at most
    min(MAX_BATCH or the engine's own limit (``auto_batch_limit``), ceil(cases / workers)) cases, BATCH_LOG_BUDGET
    bytes of logs and BATCH_WORK_BUDGET_S seconds of estimated work (``estimated_case_s``: an interrupt loses at
    most that per worker); the others alone, and so are
    groups of fewer than AUTO_MIN_BATCH cases.
    """
    if batch == 1:
        return [BatchTask((task,)) for task in tasks]
    auto = batch == "auto"
    limit = min(MAX_BATCH, max(1, math.ceil(len(tasks) / max(1, workers)))) if auto else int(batch)
    groups: dict[str, list[CaseTask]] = {}
    out: list[BatchTask] = []
    for task in tasks:
        if auto and not _vectorised(task.case):
            out.append(BatchTask((task,)))
            continue
        groups.setdefault(batch_key(task), []).append(task)
    for members in groups.values():
        if auto and len(members) < AUTO_MIN_BATCH:
            out += [BatchTask((task,)) for task in members]
            continue
        size = limit
        if auto:
            size = min(size, auto_batch_limit(members[0].case.engine, MAX_BATCH))
            size = max(1, min(size, int(BATCH_LOG_BUDGET // max(_log_bytes(t) for t in members))))
            size = max(1, min(size, int(BATCH_WORK_BUDGET_S // max(estimated_case_s(t) for t in members))))
        count = math.ceil(len(members) / size)
        for i in range(count):  # near-equal parts, in the experiment's order
            part = members[i * len(members) // count : (i + 1) * len(members) // count]
            out.append(BatchTask(tuple(part)))
    # batches start in the order of their first case, so a sweep still runs (and stores) roughly in file order
    order = {id(task): i for i, task in enumerate(tasks)}
    return sorted(out, key=lambda b: order[id(b.tasks[0])])


def check_batch_size(batch: Any) -> int | str:
    """``batch`` as run_experiment takes it; ValueError naming what is valid."""
    if batch == "auto":
        return batch
    if isinstance(batch, bool) or not isinstance(batch, (int, np.integer)) or batch < 1:
        raise ValueError(f'batch = {batch!r}; give a number of cases per batch >= 1, or "auto"')
    return int(batch)
