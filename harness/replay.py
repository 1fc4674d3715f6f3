"""Rerun a stored case and say whether it reproduces: ``simxval replay OUT/cases/<id>``.

A case folder holds everything its run needs (``case.json``: the resolved spec the run used, the declared values,
the plant's source with its URDF digest, package_dirs, locked joints and policies, the engine settings). A replay
rebuilds the plant from it (refusing if the URDF or its options no longer give the model the case ran), runs the
case exactly as the runner did (``harness.run.tasks.simulate_task``) and compares every column of the new trajectory
with the stored one, bit for bit.

>>> result = replay("reports/paper/cases/0123456789abcdef")    # doctest: +SKIP
>>> result.identical, result.max_abs_difference                 # doctest: +SKIP
(True, 0.0)
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from harness.results.store import CASE_RECORD, CASES_FOLDER, WITH_TRAJECTORY, RunFolder, StoreError


class ReplayError(ValueError):
    """A case folder that cannot be replayed (not a stored case, no trajectory, a plant that changed)."""


@dataclass(frozen=True)
class ReplayResult:
    """What a replay found.

    Attributes:
        case_id: the stored case's id; label: ``scenario/controller variant/engine``.
        identical: every column of the new trajectory equals the stored one bit for bit (NaN where NaN), with
            the same status.
        status, stored_status: the new run's status and the stored one's.
        rows: rows compared (ticks x joints); max_abs_difference: the largest |new - stored| over the numeric
            columns (0.0 when identical; inf when the shapes differ); column: where it is.
    """

    case_id: str
    label: str
    identical: bool
    status: str
    stored_status: str
    rows: int
    max_abs_difference: float
    column: str | None

    def describe(self) -> str:
        if self.identical:
            return f"{self.label} ({self.case_id}): bit-identical to the stored run ({self.rows} rows, {self.status})"
        where = f" in column {self.column!r}" if self.column else ""
        return (
            f"{self.label} ({self.case_id}): NOT identical to the stored run: max |difference| "
            f"{self.max_abs_difference:.3g}{where}; status {self.status} (stored {self.stored_status})"
        )


def _locate(path: str | Path) -> tuple[RunFolder, str]:
    """(run folder, case id) of ``OUT/cases/<id>`` or its ``case.json``."""
    path = Path(path)
    if path.name == CASE_RECORD:
        path = path.parent
    if path.parent.name != CASES_FOLDER or not (path / CASE_RECORD).is_file():
        raise ReplayError(f"{path}: not a stored case; give a case folder OUT/{CASES_FOLDER}/<case_id>")
    return RunFolder(path.parent.parent), path.name


def replay(path: str | Path, imports: Sequence[str] = ()) -> ReplayResult:
    """Rerun the case stored at ``path`` (``OUT/cases/<id>`` or its case.json) and compare it with the stored
    trajectory; ``imports``: user modules that register its plant or controller. ReplayError (one line) for a folder
    that is not a replayable case."""
    from harness.run.tasks import CaseTask, simulate_task
    from harness.spec.cases import CaseSpec

    folder, case_id = _locate(path)
    record = folder.load_record(case_id)
    if record is None or not isinstance(record.get("spec"), dict):
        raise ReplayError(f"{folder.case_dir(case_id) / CASE_RECORD}: not a readable case record")
    try:
        case = CaseSpec.from_dict(record["spec"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ReplayError(f"{folder.case_dir(case_id) / CASE_RECORD}: not a case spec ({exc})") from None
    label = f"{case.label}/{case.engine}"
    stored_status = str(record.get("status"))
    if stored_status not in WITH_TRAJECTORY:
        raise ReplayError(f"{label} ({case_id}): status {stored_status!r} stored no trajectory to compare with")
    try:
        stored = folder.load_trajectory(case_id, columns=_columns(folder, case_id))
    except StoreError as exc:
        raise ReplayError(str(exc)) from None
    try:
        plant = case.scenario.build_plant(tuple(imports))
    except ValueError as exc:
        raise ReplayError(f"{label} ({case_id}): {exc}") from None
    trajectory = simulate_task(CaseTask(case, plant, str(folder.root), tuple(imports)))
    new = trajectory.to_frame()
    difference, column = _difference(stored, new)
    same_status = trajectory.status == stored_status
    return ReplayResult(
        case_id=case_id,
        label=label,
        identical=difference == 0.0 and same_status,
        status=trajectory.status,
        stored_status=stored_status,
        rows=len(new),
        max_abs_difference=difference,
        column=column,
    )


def _columns(folder: RunFolder, case_id: str) -> list[str]:
    import pyarrow.parquet as pq

    from harness.results.store import TRAJECTORY

    return list(pq.read_schema(folder.case_dir(case_id) / TRAJECTORY).names)


def _difference(stored, new) -> tuple[float, str | None]:
    """The largest |new - stored| over the columns (0.0 when every column is equal bit for bit, NaN at NaN)."""
    if list(stored.columns) != list(new.columns) or len(stored) != len(new):
        return float("inf"), None
    worst, where = 0.0, None
    for name in stored.columns:
        a, b = stored[name].to_numpy(), new[name].to_numpy()
        if a.dtype.kind not in "fiu" or b.dtype.kind not in "fiu":
            if not np.array_equal(a.astype(str), b.astype(str)):
                return float("inf"), name
            continue
        a, b = a.astype(float), b.astype(float)
        same = (a == b) | (np.isnan(a) & np.isnan(b))
        if same.all():
            continue
        gap = np.abs(a - b)[~same]
        gap = np.where(np.isnan(gap), np.inf, gap)
        if gap.max() > worst or where is None:
            worst, where = float(gap.max()), name
    return worst, where
