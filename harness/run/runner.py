"""The runner's names where code written before issue 20 imports them. The runner is now laid out by its data flow:

- :mod:`harness.run.preflight`: model checks, gain warnings, preload, the audit (before the cases);
- :mod:`harness.run.batching`: which cases run together (``make_batches``, ``batch_key``, the batch sizes);
- :mod:`harness.run.tasks`: what a worker runs and stores (``CaseTask``, ``BatchTask``, ``run_case``, ``run_batch``);
- :mod:`harness.run.executors`: where tasks run (serial, process, dask);
- :mod:`harness.run.experiment`: ``run_experiment``, the steps in order, and ``RunSummary``;
- :mod:`harness.verdict.compare`: ``compare_results``, the verdicts of a stored run.
"""

from __future__ import annotations

from harness.run.batching import (
    AUTO_MIN_BATCH,
    BATCH_LOG_BUDGET,
    BATCH_WORK_BUDGET_S,
    CASE_STEP_S,
    JOINT_STEP_S,
    MAX_BATCH,
    batch_key,
    check_batch_size,
    estimated_case_s,
    make_batches,
)
from harness.run.experiment import RunSummary, run_experiment
from harness.run.preflight import gamma_warnings, model_checks, preload, write_audit
from harness.run.tasks import (
    SINGLE_RUN,
    BatchTask,
    CaseTask,
    crashed_batch,
    crashed_case,
    run_batch,
    run_case,
    simulate_task,
    summary_row,
)
from harness.verdict.compare import StoredRun, compare_results

__all__ = [
    "AUTO_MIN_BATCH",
    "BATCH_LOG_BUDGET",
    "BATCH_WORK_BUDGET_S",
    "CASE_STEP_S",
    "JOINT_STEP_S",
    "MAX_BATCH",
    "SINGLE_RUN",
    "BatchTask",
    "CaseTask",
    "RunSummary",
    "StoredRun",
    "batch_key",
    "check_batch_size",
    "compare_results",
    "crashed_batch",
    "crashed_case",
    "estimated_case_s",
    "gamma_warnings",
    "make_batches",
    "model_checks",
    "preload",
    "run_batch",
    "run_case",
    "run_experiment",
    "simulate_task",
    "summary_row",
    "write_audit",
]
