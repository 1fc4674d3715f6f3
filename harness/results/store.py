"""The only code that reads or writes a run folder (``--out``): :class:`RunFolder`. The folder's file names are in
``harness.results.layout`` (re-exported here), the whole-file writes and safe reads in ``harness.results.fileio``.

Every file is written to a hidden temporary name (``.<name>.<pid>.tmp``) and renamed (a failed write removes its
temporary; ``remove_temporaries`` removes those of killed writers), so an interrupted or crashed run leaves only
whole files. Nothing is written through a symbolic link: a link anywhere between the folder and a file it writes
is refused. Reads open regular files only (a FIFO or a device in place of a file reads as missing, never hangs).
A case folder counts as done only when its case.json parses, holds the same spec as the case, and its trajectory
(if it has one) is there with the recorded hash.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import stat
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterable, Iterator

import numpy as np

from harness.results.fileio import (
    NotARegularFile,
    create_exclusive,
    is_regular_file,
    json_default,
    one_line,
    open_regular,
    pid_alive,
    read_bytes,
    read_json,
    sha256_file,
    write_atomic,
    write_json,
)
from harness.results.layout import (
    AUDIT_FILE,
    CASE_RECORD,
    CASES_FOLDER,
    CASES_TABLE,
    COMPARISONS_TABLE,
    CONVERGE_FIGURE,
    CONVERGE_FOLDER,
    CONVERGE_RECORD,
    CONVERGE_TABLE,
    DERIVED,
    EXPERIMENT_FILE,
    FIGURE_FILES,
    INTERACTIVE_FILE,
    LOCK_FILE,
    MODEL_CHECK_FILE,
    REPORT_FILES,
    REPORT_HTML,
    REPORT_MD,
    RETIRED_FOLDER,
    TABLES_FOLDER,
    TEMPORARY,
    TRAJECTORY,
    VERDICTS_TABLE,
)
from harness.results.long_table import LongTable, parquet_bytes, read_frame, read_positions
from harness.results.status import FINAL_STATUSES, WITH_TRAJECTORY

if TYPE_CHECKING:
    import pandas as pd

    from harness.spec.cases import CaseSpec

#: The names other modules import from here (the layout's, the file helpers', and the store's own).
__all__ = [
    "AUDIT_FILE",
    "CASE_RECORD",
    "CASES_COLUMNS",
    "CASES_FOLDER",
    "CASES_TABLE",
    "COMPARISONS_TABLE",
    "CONVERGE_FIGURE",
    "CONVERGE_FOLDER",
    "CONVERGE_RECORD",
    "CONVERGE_TABLE",
    "DERIVED",
    "EXPERIMENT_FILE",
    "FIGURE_FILES",
    "FINAL_STATUSES",
    "INTERACTIVE_FILE",
    "LOCK_FILE",
    "MODEL_CHECK_FILE",
    "REPORT_FILES",
    "REPORT_HTML",
    "REPORT_MD",
    "RETIRED_FOLDER",
    "TABLES_FOLDER",
    "TRAJECTORY",
    "VERDICTS_TABLE",
    "WITH_TRAJECTORY",
    "NotARegularFile",
    "RunFolder",
    "StoreError",
    "holds_case",
    "is_regular_file",
    "open_regular",
    "pid_alive",
    "read_bytes",
    "read_json",
    "write_atomic",
    "write_json",
]


class StoreError(ValueError):
    """An output folder that cannot be used (not a folder, not writable, holding another experiment)."""


#: Columns of cases.parquet that the comparison and the report read.
CASES_COLUMNS = (
    "case_id",
    "group_id",
    "scenario",
    "plant",
    "controller",
    "params",
    "grid_point",
    "torque_limits",
    "seed",
    "engine",
    "status",
    "status_time",
    "message",
)


def holds_case(record: dict[str, Any], case: "CaseSpec") -> bool:
    """Whether a stored record is of ``case``: its spec declares the same case (``CaseSpec.identity_dict``; the
    resolved values may differ in their last bits when another machine ran it, the declared ones never do)."""
    from harness.spec.cases import CaseSpec

    try:
        return CaseSpec.from_dict(record["spec"]).identity_dict() == case.identity_dict()
    except (KeyError, TypeError, ValueError, AttributeError):
        return False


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
            probe = self.root / f".simxval-write-test.{os.getpid()}.tmp"  # remove_temporaries' pattern
            probe.write_text("")
            probe.unlink()
        except OSError as exc:
            raise StoreError(
                f"--out {self.root}: cannot write there ({exc.strerror or exc}); give a writable folder"
            ) from None

    def experiment_info(self) -> dict[str, Any] | None:
        """The experiment.json record, or None if it is missing, damaged or not a JSON object."""
        info = read_json(self.root / EXPERIMENT_FILE)
        return info if isinstance(info, dict) else None

    def read_experiment(self) -> dict[str, Any]:
        """The experiment.json record; StoreError (one line) if it is missing, not a regular file, not JSON or not
        a JSON object."""
        path = self.root / EXPERIMENT_FILE
        if not path.exists() and not path.is_symlink():
            raise StoreError(f"{self.root}: no {EXPERIMENT_FILE} here; give a folder written by `simxval run`")
        info = read_json(path)
        if not isinstance(info, dict):
            what = "not a regular file" if not is_regular_file(path) else "not a JSON object (an experiment record)"
            raise StoreError(f"{path}: {what}; give a folder written by `simxval run`, or rerun it there")
        return info

    def rerun_hint(self) -> str:
        """The command that reruns the missing or damaged cases of this folder."""
        info = self.experiment_info() or {}
        source = str(info.get("source") or "")
        name = str(info.get("name") or "EXPERIMENT")
        experiment = name if not source or source.startswith("experiment ") else source
        return f"`simxval run {experiment} --out {self.root} --resume` reruns it"

    # -- ownership of the folder
    def lock(self) -> contextlib.AbstractContextManager[Path]:
        """A context manager holding ``OUT/.simxval.lock`` while its block runs, so that only one simxval works
        in the folder at a time; it yields the lock's path.

        The lock file holds the holder's pid, host and command; it is created exclusively (written whole to a
        temporary, then hard-linked to its name, which fails if it exists; O_EXCL where hard links are not
        supported). A second holder, in this process or another, gets a one-line StoreError naming the folder and
        the pid. A lock whose pid is no longer alive on this host (a killed run) is taken over; one from another
        host, or one that is not a lock simxval wrote, is refused with the way out. The lock is released when the
        block ends, whether by return, error or KeyboardInterrupt. StoreError (one line) if it cannot be written.
        """
        return self._locked()

    @contextlib.contextmanager
    def _locked(self) -> Iterator[Path]:
        path = self._refuse_links(Path(LOCK_FILE))
        held, owner = self._acquire(path), os.getpid()
        try:
            yield path
        finally:
            try:
                now = os.stat(path, follow_symlinks=False)
                # still ours (not replaced meanwhile), and not a forked child unwinding its parent's block
                if (now.st_dev, now.st_ino) == held and os.getpid() == owner:
                    path.unlink()
            except OSError:
                pass

    def _acquire(self, path: Path) -> tuple[int, int]:
        """Create the lock file (taking over one of a dead pid); (st_dev, st_ino) of the lock created."""
        text = json.dumps({"pid": os.getpid(), "host": os.uname().nodename, "command": " ".join(sys.argv)[:300]})
        for _ in range(8):  # each round either creates the lock, refuses, or removes a dead holder's lock
            try:
                return create_exclusive(path, text.encode())
            except FileExistsError:
                pass
            except OSError as exc:
                raise StoreError(
                    f"--out {self.root}: cannot write there ({one_line(exc)}); give a writable folder"
                ) from None
            try:
                before = os.stat(path, follow_symlinks=False)
            except FileNotFoundError:  # released meanwhile: try again
                continue
            except OSError as exc:
                raise StoreError(f"{path}: unreadable lock ({one_line(exc)})") from None
            holder = read_json(path) if stat.S_ISREG(before.st_mode) else None
            pid = holder.get("pid") if isinstance(holder, dict) else None
            if not isinstance(pid, int) or isinstance(pid, bool):
                raise StoreError(
                    f"--out {self.root}: {path} is not a lock simxval wrote; if no simxval is using the folder, "
                    "remove it"
                )
            host = holder.get("host")
            if host not in (None, os.uname().nodename) or pid_alive(pid):
                where = f" on {host}" if host not in (None, os.uname().nodename) else ""
                command = f" ({holder['command']})" if holder.get("command") else ""
                raise StoreError(
                    f"--out {self.root} is in use by simxval pid {pid}{where}{command}; wait for it or choose "
                    "another --out"
                )
            self._take_over(path, before)
        raise StoreError(f"--out {self.root}: could not take its lock {path} (other processes keep replacing it)")

    def _take_over(self, path: Path, dead: os.stat_result) -> None:
        """Remove the lock file of a dead holder, unless another process replaced it meanwhile."""
        aside = path.with_name(f"{path.name}.stale.{os.getpid()}.tmp")
        try:
            os.rename(path, aside)
        except FileNotFoundError:  # another process took it over first
            return
        except OSError as exc:
            raise StoreError(f"--out {self.root}: cannot replace the stale lock {path} ({one_line(exc)})") from None
        moved = os.stat(aside, follow_symlinks=False)
        if (moved.st_dev, moved.st_ino) != (dead.st_dev, dead.st_ino):  # a live lock taken meanwhile: put it back
            try:
                os.link(aside, path)
            except OSError:
                pass
        aside.unlink(missing_ok=True)

    def remove_temporaries(self) -> list[Path]:
        """Remove the temporaries (``.<name>.<pid>.tmp``) that writers killed before their rename left anywhere in
        the folder (symbolic links are not followed); those of a pid still alive are kept. Returns the removed
        paths."""
        removed = []
        for folder, subfolders, files in os.walk(self.root):
            for name in files + [d for d in subfolders if os.path.islink(os.path.join(folder, d))]:
                match = TEMPORARY.match(name)
                if match and not pid_alive(int(match.group(1))):
                    path = Path(folder) / name
                    try:
                        path.unlink()
                        removed.append(path)
                    except OSError:
                        pass
        return removed

    def clear_derived(self) -> list[Path]:
        """Remove every file a run or a report derives from the cases (``DERIVED``: the tables, the audit and
        model check, the report, its figures and CSVs), leaving experiment.json, the case folders and a
        convergence study. A symbolic link in their place is removed, never followed. Returns the removed paths;
        StoreError (one line) if one cannot be removed."""
        removed = []
        tables = self.root / TABLES_FOLDER
        if tables.is_symlink():
            self._remove(tables)
            removed.append(tables)
        removed += self.remove_unlisted(DERIVED, ())
        if tables.is_dir() and not tables.is_symlink() and not any(tables.iterdir()):
            tables.rmdir()
        return removed

    def clear_results(self) -> list[Path]:
        """Remove the case folders, a convergence study and every derived file (``clear_derived``): what --force
        does before it runs another experiment into the folder. experiment.json and the lock stay. Returns the
        removed paths; StoreError (one line) if one cannot be removed."""
        removed = self.clear_derived()
        for name in (CASES_FOLDER, CONVERGE_FOLDER):
            path = self.root / name
            if path.exists() or path.is_symlink():
                self._remove(path)
                removed.append(path)
        return removed

    def remove_unlisted(self, patterns: Iterable[str], keep: Iterable[Path]) -> list[Path]:
        """Remove the files matching ``patterns`` (globs relative to the folder) that are not in ``keep``: what
        a writer of those files wrote earlier and not this time. A symbolic link is removed itself; nothing is
        removed through a linked folder. Returns the removed paths."""
        kept = {Path(path) for path in keep}
        removed = []
        for pattern in patterns:
            for path in sorted(self.root.glob(pattern)):
                inside = path.relative_to(self.root).parts[:-1]
                if any((self.root.joinpath(*inside[: i + 1])).is_symlink() for i in range(len(inside))):
                    continue
                if path not in kept and (path.is_symlink() or not path.is_dir()):
                    self._remove(path)
                    removed.append(path)
        return removed

    def refuse_links(self, patterns: Iterable[str]) -> None:
        """StoreError (one line) if a file matching one of ``patterns`` (globs relative to the folder), or a folder
        on the way to it, is a symbolic link: a writer checks before it writes anything."""
        for pattern in patterns:
            parts = Path(pattern).parts
            for i in range(1, len(parts)):
                if not any(ch in parts[i - 1] for ch in "*?["):
                    self._refuse_links(Path(*parts[:i]))
            for path in self.root.glob(pattern):
                self._refuse_links(path.relative_to(self.root))

    def _remove(self, path: Path) -> None:
        try:
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path)
            else:
                path.unlink(missing_ok=True)
        except OSError as exc:
            raise StoreError(f"cannot remove {path}: {one_line(exc)}") from None

    # -- writing
    def _refuse_links(self, name: Path) -> Path:
        """root / name; StoreError if it, or a folder between the root and it, is a symbolic link."""
        if name.is_absolute() or ".." in name.parts:
            raise StoreError(f"{name}: not a name inside --out {self.root}")
        path = self.root
        for part in name.parts:
            path = path / part
            if path.is_symlink():
                raise StoreError(f"{path} is a symbolic link; simxval writes only real files inside --out")
        return path

    def write_file(self, name: str | os.PathLike, write: Callable[[Path], None]) -> Path:
        """``write(tmp)`` then rename to ``OUT/name`` (``name`` relative to the folder; its folders are created);
        returns the path. StoreError (one line) if the path or a folder between OUT and it is a symbolic link, or
        if the write fails (a full disk, a read-only folder, a folder in the file's place)."""
        path = self._refuse_links(Path(name))
        try:
            write_atomic(path, write)
        except OSError as exc:
            raise StoreError(f"cannot write {path}: {one_line(exc)}") from None
        return path

    def write_text(self, name: str | os.PathLike, text: str) -> Path:
        """``text`` (UTF-8) as ``OUT/name``, like write_file."""
        return self.write_file(name, lambda tmp: tmp.write_text(text, encoding="utf-8"))

    def claim(
        self, experiment_id: str, name: str, *, force: bool = False, extend: bool = False, legacy_id: str | None = None
    ) -> str:
        """Make sure this folder holds experiment ``experiment_id`` (or nothing yet); returns how it does:

        - ``"same"``: it holds this experiment, or nothing;
        - ``"replaced"``: ``force`` removed whatever results it held first (``clear_results``), so two experiments
          (or two versions of one) never mix;
        - ``"legacy"``: it holds this experiment under the id scheme of 0.1 (``legacy_id``): the caller adopts the
          stored cases (``adopt_cases``);
        - ``"extended"``: with ``extend`` (``--resume``), it holds an edited version of the experiment (same name,
          other cases): the caller keeps the cases whose ids are unchanged and retires the rest (``retire_cases``).

        Any other folder holding results is refused with a one-line StoreError."""
        info = self.experiment_info()
        if info is not None and not isinstance(info, dict):
            raise StoreError(f"{self.root / EXPERIMENT_FILE}: not an experiment record; choose another --out")
        held = None if info is None else info.get("experiment_id")
        cases = self.root / CASES_FOLDER
        has_cases = cases.is_dir() and any(cases.iterdir())
        if force and (info is not None or has_cases):
            self.clear_results()
            return "replaced"
        if held == experiment_id or (held is None and not has_cases):
            return "same"
        if legacy_id is not None and held == legacy_id:
            return "legacy"
        if extend and info is not None and info.get("name") == name:
            return "extended"
        if info is not None and info.get("name") == name:
            raise StoreError(
                f"--out {self.root} holds another version of experiment {name!r} (id {held}, now {experiment_id}); "
                "pass --resume to keep its unchanged cases and run the new ones, or --force to replace those results"
            )
        what = f"experiment {info.get('name')!r} (id {held})" if info else "results of an unknown experiment"
        raise StoreError(
            f"--out {self.root} holds {what}, not {name!r} (id {experiment_id}); choose another --out, or pass "
            "--force to replace those results"
        )

    def stored_case_ids(self) -> list[str]:
        """The ids of the case folders stored here (whole or not), sorted."""
        folder = self.root / CASES_FOLDER
        return sorted(p.name for p in folder.iterdir() if p.is_dir() and not p.is_symlink()) if folder.is_dir() else []

    def adopt_cases(self, renames: dict[str, dict[str, Any]]) -> int:
        """Rename stored cases: old id -> the record fields that replace theirs (``case_id``, ``group_id``,
        ``spec``). For folders written under an older id scheme whose cases are the same runs. Returns how many."""
        adopted = 0
        for old, fields in renames.items():
            record = self.load_record(old)
            target = self.case_dir(fields["case_id"])
            if record is None or target.exists():
                continue
            os.replace(self.case_dir(old), target)
            self.write_json(f"{CASES_FOLDER}/{fields['case_id']}/{CASE_RECORD}", {**record, **fields})
            adopted += 1
        return adopted

    def retire_cases(self, keep: set[str]) -> list[str]:
        """Move every stored case whose id is not in ``keep`` to ``OUT/retired/<id>`` (out of every table and
        figure, still on disk); returns their ids."""
        retired = [case_id for case_id in self.stored_case_ids() if case_id not in keep]
        for case_id in retired:
            target = self.root / RETIRED_FOLDER / case_id
            shutil.rmtree(target, ignore_errors=True)
            target.parent.mkdir(parents=True, exist_ok=True)
            os.replace(self.case_dir(case_id), target)
        return retired

    def write_experiment(self, info: dict[str, Any]) -> None:
        self.write_json(EXPERIMENT_FILE, info)

    def write_json(self, name: str, obj: Any) -> None:
        self.write_text(name, json.dumps(obj, indent=2, default=json_default, allow_nan=True))

    # -- cases
    def case_dir(self, case_id: str) -> Path:
        return self.root / CASES_FOLDER / case_id

    def save_case(self, record: dict[str, Any], frame: "pd.DataFrame | LongTable | None" = None) -> None:
        """Store a case: its trajectory first (if any: a long-format frame, or ``Trajectory.to_table()``, written
        to the same bytes), then case.json with the trajectory's hash."""
        name = Path(CASES_FOLDER) / record["case_id"]
        folder = self._refuse_links(name / TRAJECTORY).parent  # refused before anything is written or removed
        files: dict[str, Any] = {}
        if frame is not None:
            data = parquet_bytes(frame)
            self.write_file(name / TRAJECTORY, lambda tmp: tmp.write_bytes(data))
            files[TRAJECTORY] = {"sha256": hashlib.sha256(data).hexdigest(), "rows": int(len(frame))}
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
        if record is None or not holds_case(record, case) or record.get("status") not in FINAL_STATUSES:
            return None
        if record["status"] in WITH_TRAJECTORY and self._trajectory_problem(record) is not None:
            return None
        return record

    def _trajectory_problem(self, record: dict[str, Any] | None, case_id: str = "") -> str | None:
        """None if the case's trajectory file is there (a regular file) with the sha256 its case.json records,
        else what is wrong with it."""
        if record is None:
            return f"its {CASE_RECORD} is missing or damaged"
        expected = (record.get("files") or {}).get(TRAJECTORY)
        path = self.case_dir(record.get("case_id", case_id)) / TRAJECTORY
        if not is_regular_file(path):
            return f"its {TRAJECTORY} is missing" + ("" if not os.path.lexists(path) else " (not a regular file)")
        if not isinstance(expected, dict) or not expected.get("sha256"):
            return f"its {CASE_RECORD} records no sha256 for {TRAJECTORY}"
        try:
            same = sha256_file(path) == expected.get("sha256")
        except OSError as exc:
            return f"its {TRAJECTORY} is unreadable ({one_line(exc)})"
        return None if same else f"its {TRAJECTORY} does not match the sha256 in its {CASE_RECORD}"

    def damaged_cases(self) -> list[tuple[dict[str, Any], str]]:
        """The rows of cases.parquet whose status has a trajectory (WITH_TRAJECTORY) but whose stored trajectory
        is missing, unreadable or does not match the sha256 in its case.json, each with what is wrong: a report
        drawn from this folder would show verdicts its data does not support. StoreError if cases.parquet is
        unusable."""
        cases = self.read_cases()
        damaged = []
        for row in cases[cases["status"].isin(WITH_TRAJECTORY)].to_dict("records"):
            problem = self._trajectory_problem(self.load_record(str(row["case_id"])), str(row["case_id"]))
            if problem is not None:
                damaged.append((row, problem))
        return damaged

    def check_trajectories(self) -> None:
        """StoreError (one line) naming the first case of ``damaged_cases`` (scenario/controller/engine and id),
        how many there are and the command that reruns them; nothing if every stored trajectory is whole."""
        damaged = self.damaged_cases()
        if not damaged:
            return
        row, problem = damaged[0]
        more = f" (and {len(damaged) - 1} more case(s))" if len(damaged) > 1 else ""
        raise StoreError(
            f"case {row['scenario']}/{row['controller']}/{row['engine']} ({row['case_id']}): {problem}{more}; "
            f"{self.rerun_hint()}"
        )

    def load_trajectory(self, case_id: str, columns: Iterable[str] = ("t", "joint", "q")) -> "pd.DataFrame":
        """The stored long-format trajectory; StoreError if it is missing, altered or unreadable."""
        return self._read_trajectory(case_id, lambda data: read_frame(data, list(columns)))

    def load_positions(self, case_id: str) -> tuple[np.ndarray, np.ndarray, list[str]]:
        """(t (K,) s, q (K, n) rad, joint names) of a stored trajectory; StoreError if unavailable."""
        return self._read_trajectory(case_id, read_positions)

    def _read_trajectory(self, case_id: str, read: Callable[[bytes], Any]) -> Any:
        """``read(content)`` of the stored trajectory file, read once and checked against the sha256 in its
        case.json (the bytes parsed are the bytes checked); StoreError if it is missing, altered or unreadable."""
        record = self.load_record(case_id)
        path = self.case_dir(case_id) / TRAJECTORY
        if record is None or not is_regular_file(path):
            missing = "case.json" if record is None else TRAJECTORY
            raise StoreError(f"case {case_id}: no trajectory stored ({missing} missing); {self.rerun_hint()}")
        expected = (record.get("files") or {}).get(TRAJECTORY)
        try:
            data = read_bytes(path)
        except OSError as exc:
            raise StoreError(f"case {case_id}: {TRAJECTORY} is unreadable ({one_line(exc)})") from None
        if not isinstance(expected, dict) or hashlib.sha256(data).hexdigest() != expected.get("sha256"):
            raise StoreError(
                f"case {case_id}: {TRAJECTORY} does not match the hash in its case.json (altered or truncated)"
            )
        try:
            return read(data)
        except Exception as exc:  # pyarrow raises several types for a damaged file
            message = str(exc).splitlines()[0] if str(exc) else ""
            raise StoreError(f"case {case_id}: {TRAJECTORY} is unreadable ({type(exc).__name__}: {message})") from None

    # -- tables
    def write_table(self, name: str, frame: "pd.DataFrame") -> None:
        self.write_file(name, lambda tmp: frame.to_parquet(tmp, index=False))

    def read_table(self, name: str) -> "pd.DataFrame":
        """A parquet table of the folder; StoreError (one line) if it is missing, not a regular file or
        unreadable."""
        import pandas as pd

        path = self.root / name
        if not is_regular_file(path):
            raise StoreError(f"{self.root}: no {name} here; give a folder written by `simxval run`")
        try:
            with open_regular(path) as handle:
                return pd.read_parquet(handle)
        except Exception as exc:
            message = str(exc).splitlines()[0] if str(exc) else ""
            raise StoreError(
                f"{path}: unreadable ({type(exc).__name__}: {message}); rerun `simxval run ... --resume`"
            ) from None

    def read_cases(self) -> "pd.DataFrame":
        """cases.parquet, checked to hold the columns the comparison and the report read (CASES_COLUMNS);
        StoreError (one line) naming the missing ones otherwise."""
        cases = self.read_table(CASES_TABLE)
        missing = [column for column in CASES_COLUMNS if column not in cases.columns]
        if missing:
            raise StoreError(
                f"{self.root / CASES_TABLE}: no column {', '.join(missing)} (not written by this simxval); "
                f"{self.rerun_hint().replace(' reruns it', ' rewrites it')}"
            )
        return cases
