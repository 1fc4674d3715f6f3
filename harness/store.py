"""The on-disk layout of a run, and the only code that reads or writes it.

::

    OUT/experiment.json                      which experiment this folder holds (its id), and its settings
    OUT/cases/<case_id>/trajectory.parquet   long-format trajectory (Trajectory.to_frame())
    OUT/cases/<case_id>/case.json            spec, status, metrics, settings, provenance, and the trajectory's
                                             SHA-256 (written last: a case exists once its case.json does)
    OUT/cases.parquet                        one row per case
    OUT/comparisons.parquet                  one row per engine pair per group (deviations)
    OUT/verdicts.parquet                     one row per group (engine-independent or not, and why)
    OUT/audit.json                           the model audit of every (plant, engine) pair used
    OUT/report.md, report.html, *.png, tables/*.csv

Every file is written to a hidden temporary name and renamed (a failed write removes its temporary), so an
interrupted or crashed run leaves only whole files. A case folder counts as done only when its case.json parses,
holds the same spec as the case, and its trajectory (if it has one) is there with the recorded hash.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterable

import numpy as np

if TYPE_CHECKING:
    import pandas as pd

    from harness.cases import CaseSpec

EXPERIMENT_FILE = "experiment.json"
CASES_FOLDER = "cases"
CASE_RECORD = "case.json"
TRAJECTORY = "trajectory.parquet"
CASES_TABLE = "cases.parquet"
COMPARISONS_TABLE = "comparisons.parquet"
VERDICTS_TABLE = "verdicts.parquet"
AUDIT_FILE = "audit.json"
#: Files derived from the cases (rewritten by every run and report; removed with --force).
DERIVED = (CASES_TABLE, COMPARISONS_TABLE, VERDICTS_TABLE, AUDIT_FILE, "report.md", "report.html")

#: Statuses a finished case can have that --resume keeps (a case with any other status is run again).
FINAL_STATUSES = ("ok", "diverged", "model_mismatch")
#: Statuses whose case folder holds a trajectory.
WITH_TRAJECTORY = ("ok", "diverged")


class StoreError(ValueError):
    """An output folder that cannot be used (not a folder, not writable, holding another experiment)."""


def write_atomic(path: Path, write: Callable[[Path], None]) -> None:
    """``write(tmp)`` to a hidden temporary beside ``path``, then rename it to ``path``; on any failure the
    temporary is removed and the error raised (so a full disk leaves nothing behind)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _json_default(obj: Any) -> Any:
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return str(obj)


def write_json(path: Path, obj: Any) -> None:
    write_atomic(path, lambda tmp: tmp.write_text(json.dumps(obj, indent=2, default=_json_default, allow_nan=True)))


def read_json(path: Path) -> Any | None:
    """The parsed file, or None if it is missing or not whole JSON."""
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError, UnicodeDecodeError):
        return None


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _writing(path: Path, write: Callable[[Path], None]) -> None:
    """write_atomic, with an OSError (a full disk, a vanished or read-only folder) as a one-line StoreError."""
    try:
        write_atomic(path, write)
    except OSError as exc:
        raise StoreError(f"cannot write {path}: {exc.strerror or exc}") from None


class RunFolder:
    """One output folder (``--out``): its layout, whole-file writes and validated reads. Write failures raise
    StoreError (one line) and leave no temporary file behind."""

    def __init__(self, root: str | os.PathLike) -> None:
        self.root = Path(root)

    # -- the folder
    def check_usable(self) -> None:
        """Create the folder if needed; StoreError (one line) if it is a file or cannot be written."""
        if self.root.exists() and not self.root.is_dir():
            raise StoreError(f"--out {self.root}: is a file, not a folder; give a folder for the results")
        try:
            self.root.mkdir(parents=True, exist_ok=True)
            probe = self.root / f".simxval-write-test.{os.getpid()}"
            probe.write_text("")
            probe.unlink()
        except OSError as exc:
            raise StoreError(
                f"--out {self.root}: cannot write there ({exc.strerror or exc}); give a writable folder"
            ) from None

    def experiment_info(self) -> dict[str, Any] | None:
        return read_json(self.root / EXPERIMENT_FILE)

    def claim(self, experiment_id: str, name: str, *, force: bool = False) -> None:
        """Make sure this folder holds experiment ``experiment_id`` (or nothing yet).

        A folder holding a different experiment is refused unless ``force``; with ``force`` its earlier
        results (case folders and derived tables) are removed first, so two experiments never mix.
        """
        info = self.experiment_info()
        held = None if info is None else info.get("experiment_id")
        has_cases = (self.root / CASES_FOLDER).is_dir() and any((self.root / CASES_FOLDER).iterdir())
        if held == experiment_id or (held is None and not has_cases):
            return
        if not force:
            what = f"experiment {info.get('name')!r} (id {held})" if info else "results of an unknown experiment"
            raise StoreError(
                f"--out {self.root} holds {what}, not {name!r} (id {experiment_id}); choose another --out, or pass "
                "--force to replace those results"
            )
        shutil.rmtree(self.root / CASES_FOLDER, ignore_errors=True)
        for name_ in DERIVED:
            (self.root / name_).unlink(missing_ok=True)

    def write_experiment(self, info: dict[str, Any]) -> None:
        self.write_json(EXPERIMENT_FILE, info)

    def write_json(self, name: str, obj: Any) -> None:
        text = json.dumps(obj, indent=2, default=_json_default, allow_nan=True)
        _writing(self.root / name, lambda tmp: tmp.write_text(text))

    # -- cases
    def case_dir(self, case_id: str) -> Path:
        return self.root / CASES_FOLDER / case_id

    def save_case(self, record: dict[str, Any], frame: "pd.DataFrame | None" = None) -> None:
        """Store a case: its trajectory first (if any), then case.json with the trajectory's hash."""
        folder = self.case_dir(record["case_id"])
        files: dict[str, Any] = {}
        if frame is not None:
            path = folder / TRAJECTORY
            _writing(path, lambda tmp: frame.to_parquet(tmp, index=False))
            files[TRAJECTORY] = {"sha256": _sha256(path), "rows": int(len(frame))}
        else:
            (folder / TRAJECTORY).unlink(missing_ok=True)  # a stale trajectory of an earlier attempt
        self.write_json(f"{CASES_FOLDER}/{record['case_id']}/{CASE_RECORD}", {**record, "files": files})

    def load_record(self, case_id: str) -> dict[str, Any] | None:
        """The case.json of ``case_id`` if it is whole JSON for that case, else None."""
        record = read_json(self.case_dir(case_id) / CASE_RECORD)
        if not isinstance(record, dict) or record.get("case_id") != case_id:
            return None
        return record

    def finished_record(self, case: "CaseSpec") -> dict[str, Any] | None:
        """The stored record of ``case`` if it is done and whole (what --resume keeps), else None: its
        case.json parses and holds the case's spec, its status is final, and its trajectory file is there with
        the recorded hash."""
        record = self.load_record(case.case_id)
        if record is None or record.get("spec") != case.to_dict() or record.get("status") not in FINAL_STATUSES:
            return None
        if record["status"] in WITH_TRAJECTORY and not self._trajectory_intact(record):
            return None
        return record

    def _trajectory_intact(self, record: dict[str, Any]) -> bool:
        expected = (record.get("files") or {}).get(TRAJECTORY)
        path = self.case_dir(record["case_id"]) / TRAJECTORY
        if not expected or not path.is_file():
            return False
        try:
            return _sha256(path) == expected.get("sha256")
        except OSError:
            return False

    def load_trajectory(self, case_id: str, columns: Iterable[str] = ("t", "joint", "q")) -> "pd.DataFrame":
        """The stored long-format trajectory; StoreError if it is missing, altered or unreadable."""
        import pandas as pd

        record = self.load_record(case_id)
        path = self.case_dir(case_id) / TRAJECTORY
        if record is None or not path.is_file():
            raise StoreError(f"case {case_id}: no trajectory stored")
        if not self._trajectory_intact(record):
            raise StoreError(
                f"case {case_id}: {TRAJECTORY} does not match the hash in its case.json (altered or truncated)"
            )
        try:
            return pd.read_parquet(path, columns=list(columns))
        except Exception as exc:  # pyarrow raises several types for a damaged file
            raise StoreError(f"case {case_id}: {TRAJECTORY} is unreadable ({type(exc).__name__}: {exc})") from None

    def load_positions(self, case_id: str) -> tuple[np.ndarray, np.ndarray, list[str]]:
        """(t (K,) s, q (K, n) rad, joint names) of a stored trajectory; StoreError if unavailable."""
        frame = self.load_trajectory(case_id)
        t = frame["t"].to_numpy()
        n = int(np.count_nonzero(t == t[0])) if len(t) else 0  # rows of the first tick: one per joint
        joints = frame["joint"].iloc[:n].tolist()  # (iterating the whole string column costs ~50 ms a case)
        return t[::n] if n else t, frame["q"].to_numpy().reshape(-1, max(n, 1)), joints

    # -- tables
    def write_table(self, name: str, frame: "pd.DataFrame") -> None:
        _writing(self.root / name, lambda tmp: frame.to_parquet(tmp, index=False))

    def read_table(self, name: str) -> "pd.DataFrame":
        import pandas as pd

        path = self.root / name
        if not path.is_file():
            raise StoreError(f"{self.root}: no {name} here; give a folder written by `simxval run`")
        try:
            return pd.read_parquet(path)
        except Exception as exc:
            raise StoreError(
                f"{path}: unreadable ({type(exc).__name__}: {exc}); rerun `simxval run ... --resume`"
            ) from None
