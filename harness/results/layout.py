"""The names of a run folder's files (``--out``), stated once: ``harness.results.store.RunFolder`` reads and writes
them, and every other module takes their names from here (or from ``harness.results.store``, which re-exports them).

::

    OUT/experiment.json                      which experiment this folder holds (its id), and its settings
    OUT/cases/<case_id>/trajectory.parquet   long-format trajectory (Trajectory.to_frame(); written from its arrays)
    OUT/cases/<case_id>/case.json            spec, status, metrics, settings, provenance, and the trajectory's
                                             SHA-256 (written last: a case exists once its case.json does)
    OUT/cases.parquet                        one row per case
    OUT/comparisons.parquet                  one row per engine pair per group (deviations)
    OUT/verdicts.parquet                     one row per group (engine-independent or not, and why)
    OUT/contact.parquet                      one row per scenario, engine and quantity of the joint-limit scenarios
    OUT/audit.json                           the model audit of every (plant, engine) pair used
    OUT/model_check.json                     each engine's M, bias and q'' against Pinocchio, before any case ran
    OUT/report.md, report.html, interactive.html, step_response_*.png, deviation_*.png, constraints_*.png,
                                             sweep_*.png, contact_*.png,
    OUT/tables/*.csv                         the report (harness.report.render.write_report)
    OUT/converge/                            a convergence study of one case (`simxval converge --out`), if any
    OUT/.simxval.lock                        while a run or report works in the folder: the holder's pid

The one list of what a run or a report derives from the cases is :data:`DERIVED`.
"""

from __future__ import annotations

import re

EXPERIMENT_FILE = "experiment.json"
CASES_FOLDER = "cases"
#: Cases of an earlier version of an extended experiment (``RunFolder.retire_cases``).
RETIRED_FOLDER = "retired"
CASE_RECORD = "case.json"
TRAJECTORY = "trajectory.parquet"
CASES_TABLE = "cases.parquet"
COMPARISONS_TABLE = "comparisons.parquet"
VERDICTS_TABLE = "verdicts.parquet"
#: The joint-limit verdicts (harness.verdict.contact), written only for a run with limit scenarios.
CONTACT_TABLE = "contact.parquet"
AUDIT_FILE = "audit.json"
MODEL_CHECK_FILE = "model_check.json"
REPORT_MD = "report.md"
REPORT_HTML = "report.html"
INTERACTIVE_FILE = "interactive.html"
TABLES_FOLDER = "tables"
#: The report's figures, one of each per scenario ("{}" is the scenario's harness.spec.identity.safe_name).
FIGURE_FILES = ("step_response_{}.png", "deviation_{}.png", "constraints_{}.png")
#: The report's contact figure, one per limit scenario (harness.report.contact).
CONTACT_FIGURE = "contact_{}.png"
#: The report's metric-against-swept-parameter figure, one per scenario with a swept parameter (harness.report.sweep).
SWEEP_FIGURE = "sweep_{}.png"
#: A convergence study stored beside the cases (`simxval converge --out OUT/converge`), read by the report.
CONVERGE_FOLDER = "converge"
#: The files of a convergence study (``harness.converge.presentation.write_study``), in its folder.
CONVERGE_FIGURE = "converge.png"
CONVERGE_RECORD = "converge.json"
CONVERGE_TABLE = "converge.csv"
LOCK_FILE = ".simxval.lock"
#: What harness.report.render.write_report writes, as glob patterns relative to the folder (it removes the matches it
#: did not write this time, so no figure or table of an earlier report outlives it).
REPORT_FILES = (
    REPORT_MD,
    REPORT_HTML,
    INTERACTIVE_FILE,
    *(name.format("*") for name in FIGURE_FILES),
    CONTACT_FIGURE.format("*"),
    SWEEP_FIGURE.format("*"),
    f"{TABLES_FOLDER}/*.csv",
)
#: Every file a run or a report derives from the cases, as glob patterns relative to the folder: the one list of
#: what ``RunFolder.clear_derived`` removes (so a report or --force never leaves a stale table or figure).
DERIVED = (CASES_TABLE, COMPARISONS_TABLE, VERDICTS_TABLE, CONTACT_TABLE, AUDIT_FILE, MODEL_CHECK_FILE, *REPORT_FILES)
#: A temporary of write_atomic: ``.<name>.<pid>.tmp`` (group 1 is the writer's pid).
TEMPORARY = re.compile(r"^\..+\.(\d+)\.tmp$")
