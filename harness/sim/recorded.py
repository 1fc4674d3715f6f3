"""Recorded logs (a robot's, another tool's) read into the fields of a :class:`harness.Trajectory`:
:func:`trajectory_fields` behind ``Trajectory.from_frame`` and ``Trajectory.from_csv``.

Two forms of table are accepted, one row per sample:

- **wide**: a time column and one column per joint and quantity, named by a template such as ``"{joint}"`` (the
  default for positions: the column is the joint's name), ``"q_{joint}"`` or ``"{joint}_vel"``, or by a list of
  column names in joint order;
- **long**: the form ``Trajectory.to_frame`` writes, recognised by its ``joint`` column: one row per (sample,
  joint) with columns time, ``joint``, ``q`` and optionally ``qd``, ``q_ref``, ``tau_cmd``, ``tau``.

Units: time in s, positions in rad (m for a prismatic joint), velocities in rad/s (m/s), torques in N m (N).
Quantities the log does not have are NaN (compare_trajectories skips non-finite rows).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Sequence, Union

import numpy as np

if TYPE_CHECKING:
    import pandas as pd

#: A column naming: a template with ``{joint}`` (one column per joint) or the column names in joint order.
Columns = Union[str, Sequence[str]]
#: Label of a trajectory read from a log, in place of an engine name.
LOG_ENGINE = "log"
#: Quantities a log may hold, by Trajectory field name, with their unit for messages.
LOG_QUANTITIES = {"q": "rad", "qd": "rad/s", "q_ref": "rad", "tau_cmd": "N m", "tau": "N m"}
#: Column of the long form that names the joint of a row.
JOINT_COLUMN = "joint"


class RecordedLogError(ValueError):
    """A log that cannot be read as a trajectory (one line naming the missing column or the bad value)."""


def trajectory_fields(
    frame: "pd.DataFrame",
    joints: Sequence[str] | None = None,
    *,
    time: str = "t",
    q: Columns | None = None,
    qd: Columns | None = None,
    tau: Columns | None = None,
    q_ref: Columns | None = None,
    tau_cmd: Columns | None = None,
    plant: str = "",
    engine: str = LOG_ENGINE,
    source: str = "frame",
) -> dict[str, Any]:
    """The keyword arguments of :class:`harness.Trajectory` for the log ``frame`` (see the module's forms).

    Args:
        frame: a pandas DataFrame, wide or long (long when it has a ``joint`` column).
        joints: the joint names, in the order of the trajectory's columns (wide: required; long: default the order
            in which they first appear).
        time: the time column, s. Its values must be finite and strictly increasing (per joint in the long form).
        q: positions (rad): wide form, a template with ``{joint}`` (default ``"{joint}"``) or a list of columns;
            long form, the column (default ``"q"``).
        qd, tau, q_ref, tau_cmd: velocities (rad/s), applied torques (N m), reference (rad), commanded torques
            (N m), named as ``q``; None: NaN in the wide form, the column of that name if present in the long form.
        plant, engine: the trajectory's labels (engine default ``"log"``).
        source: the log's name in messages (a file path).

    Raises:
        RecordedLogError: a missing column (named), no joints, a time column that is not increasing.
    """
    columns = {"q": q, "qd": qd, "tau": tau, "q_ref": q_ref, "tau_cmd": tau_cmd}
    if JOINT_COLUMN in frame.columns:
        joints, t, arrays = _long_form(frame, joints, time, columns, source)
    else:
        joints, t, arrays = _wide_form(frame, joints, time, columns, source)
    shape = (len(t), len(joints))
    missing = np.full(shape, np.nan)
    return {
        "plant": plant,
        "engine": engine,
        "joints": tuple(joints),
        "t": t,
        **{name: arrays.get(name, missing.copy()) for name in LOG_QUANTITIES},
        "settings": {"log": {"source": source, "form": "long" if JOINT_COLUMN in frame.columns else "wide"}},
    }


def _column(frame: "pd.DataFrame", name: str, what: str, source: str) -> np.ndarray:
    if name not in frame.columns:
        known = ", ".join(map(str, frame.columns[:12])) + (", ..." if len(frame.columns) > 12 else "")
        raise RecordedLogError(f"{source}: no column {name!r} ({what}); columns: {known}")
    try:
        return frame[name].to_numpy(dtype=float)
    except (TypeError, ValueError):
        values = frame[name].to_numpy()
        at = next(i for i, value in enumerate(values) if not _is_number(value))
        label = frame.index[at]  # a CSV's data row - 1 (also in a long log's per-joint rows)
        row = f"data row {label + 1}" if isinstance(label, (int, np.integer)) else f"row {label!r}"
        raise RecordedLogError(
            f"{source}: column {name!r} ({what}) holds {values[at]!r} in {row}; give numbers"
        ) from None


def _is_number(value: Any) -> bool:
    try:
        float(value)
    except (TypeError, ValueError):
        return False
    return True


def read_csv(path) -> "pd.DataFrame":
    """The CSV file ``path`` (header row, ``,`` separated) as a frame; RecordedLogError (one line naming the file)
    if it is missing, a folder, empty or not CSV."""
    import pandas as pd

    try:
        return pd.read_csv(path)
    except FileNotFoundError:
        raise RecordedLogError(f"{path}: log file not found") from None
    except IsADirectoryError:
        raise RecordedLogError(f"{path}: a folder, not a log file; give a .csv file") from None
    except pd.errors.EmptyDataError:
        raise RecordedLogError(f"{path}: empty file; a log has a header row, then one row per sample") from None
    except (pd.errors.ParserError, UnicodeDecodeError, OSError) as exc:
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RecordedLogError(f"{path}: cannot read the log as CSV ({reason})") from None


def _time(values: np.ndarray, source: str, time: str) -> np.ndarray:
    if len(values) == 0:
        raise RecordedLogError(f"{source}: no rows")
    if not np.all(np.isfinite(values)) or np.any(np.diff(values) <= 0):
        raise RecordedLogError(f"{source}: time column {time!r} (s) must be finite and strictly increasing")
    return values


def _wide_form(frame, joints, time: str, columns: dict[str, Columns | None], source: str):
    if not joints:
        raise RecordedLogError(f"{source}: name the joints (joints=[...]) of a wide log, one column per joint")
    joints = [str(j) for j in joints]
    t = _time(_column(frame, time, "time, s", source), source, time)
    arrays = {}
    for name, naming in columns.items():
        if naming is None and name != "q":
            continue
        names = _column_names("{joint}" if naming is None else naming, joints, name, source)
        arrays[name] = np.column_stack(
            [
                _column(frame, column, f"joint {joint!r} {name}, {LOG_QUANTITIES[name]}", source)
                for column, joint in zip(names, joints)
            ]
        )
    return joints, t, arrays


def _column_names(naming: Columns, joints: list[str], name: str, source: str) -> list[str]:
    if isinstance(naming, str):
        if "{joint}" not in naming:
            raise RecordedLogError(f"{source}: {name} = {naming!r} names one column; give a template with {{joint}}")
        return [naming.format(joint=joint) for joint in joints]
    names = [str(column) for column in naming]
    if len(names) != len(joints):
        raise RecordedLogError(f"{source}: {name} names {len(names)} columns for {len(joints)} joints")
    return names


def _long_form(frame, joints, time: str, columns: dict[str, Columns | None], source: str):
    present = list(dict.fromkeys(map(str, frame[JOINT_COLUMN])))
    joints = [str(j) for j in joints] if joints else present
    for joint in joints:
        if joint not in present:
            raise RecordedLogError(f"{source}: no row of joint {joint!r}; joints: {', '.join(present)}")
    rows = {joint: frame[frame[JOINT_COLUMN].astype(str) == joint] for joint in joints}
    first = rows[joints[0]]
    t = _time(_column(first, time, "time, s", source), source, time)
    for joint in joints[1:]:
        if not np.array_equal(_column(rows[joint], time, "time, s", source), t):
            raise RecordedLogError(f"{source}: joint {joint!r} is sampled at other times than {joints[0]!r}")
    arrays = {}
    for name, naming in columns.items():
        column = name if naming is None else naming
        if not isinstance(column, str):
            raise RecordedLogError(f"{source}: a long log has one column per quantity; {name} = {naming!r}")
        if naming is None and name != "q" and column not in frame.columns:
            continue
        what = f"{name}, {LOG_QUANTITIES[name]}"
        arrays[name] = np.column_stack([_column(rows[joint], column, what, source) for joint in joints])
    return joints, t, arrays
