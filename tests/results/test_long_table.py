"""The trajectory file written from the arrays (``harness.results.long_table``) is byte for byte the file pandas'
``to_parquet(index=False)`` writes from ``Trajectory.to_frame()``: with and without constraint columns, with extras
of every kind, with NaN fields, and through ``RunFolder.save_case``."""

from __future__ import annotations

import hashlib
import io
import json

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from harness.results.long_table import parquet_bytes
from harness.results.store import TRAJECTORY, RunFolder, StoreError
from harness.sim.trajectory import Trajectory


def trajectory(
    ticks: int = 7, joints: tuple[str, ...] = ("shoulder", "elbow", "wrist"), *, constrained=False, extras=None
):
    """A Trajectory of random values, its last row's torques NaN as a run's are."""
    rng = np.random.default_rng(ticks)
    n = len(joints)
    arrays = {name: rng.normal(size=(ticks, n)) for name in ("q", "qd", "q_ref", "tau_cmd", "tau")}
    arrays["tau_cmd"][-1:] = arrays["tau"][-1:] = np.nan
    constraint = {}
    if constrained:
        constraint = {"constraint_violation": rng.random(ticks), "constraint_velocity": rng.random(ticks)}
    return Trajectory(
        plant="fourbar",
        engine="mujoco",
        joints=joints,
        t=np.arange(ticks) * 0.002,
        **arrays,
        **constraint,
        extras=dict(extras or {}),
    )


def pandas_bytes(frame: pd.DataFrame) -> bytes:
    buffer = io.BytesIO()
    frame.to_parquet(buffer, index=False)
    return buffer.getvalue()


def old_frame(tr: Trajectory) -> pd.DataFrame:
    """The long frame as ``Trajectory.to_frame`` built it before the arrays had their own writer."""
    k, n = tr.q.shape
    data = {
        "plant": tr.plant,
        "engine": tr.engine,
        "t": np.repeat(tr.t, n),
        "joint": np.tile(np.array(tr.joints, dtype=object), k),
        "q": tr.q.ravel(),
        "qd": tr.qd.ravel(),
        "q_ref": tr.q_ref.ravel(),
        "error": tr.error.ravel(),
        "tau_cmd": tr.tau_cmd.ravel(),
        "tau": tr.tau.ravel(),
    }
    if tr.constraint_violation is not None:
        data["constraint_violation"] = np.repeat(tr.constraint_violation, n)
        data["constraint_velocity"] = np.repeat(tr.constraint_velocity, n)
    for name, values in tr.extras.items():
        data[name] = np.repeat(values, n) if values.ndim == 1 else values.ravel()
    return pd.DataFrame(data)


EXTRAS = {
    "contact_force": np.array([0.0, np.nan, 1.5, 2.0, np.inf, -1.0, 0.25]),  # per tick, with NaN and inf
    "contact_depth": np.arange(21.0).reshape(7, 3) * 1e-4,  # per tick and joint
    "contact_count": np.array([0, 1, 2, 3, 4, 5, 6], dtype=np.int64),
    "in_contact": np.array([False, True, True, False, True, False, False]),
    "force32": np.linspace(0, 1, 7, dtype=np.float32),
}

CASES = {
    "plain": {},
    "constrained": {"constrained": True},
    "extras": {"extras": EXTRAS},
    "constrained with extras": {"constrained": True, "extras": EXTRAS},
    "one joint": {"joints": ("hinge",)},
    "one tick": {"ticks": 1},
    "unicode joint names": {"joints": ("épaule", "coude")},
}


@pytest.mark.parametrize("case", CASES)
def test_the_array_writer_gives_the_bytes_of_pandas_to_parquet(case):
    tr = trajectory(**CASES[case])
    frame = old_frame(tr)
    pd.testing.assert_frame_equal(tr.to_frame(), frame)  # to_frame itself unchanged
    assert parquet_bytes(tr.to_table()) == pandas_bytes(frame)


def test_nan_fields_are_stored_as_pandas_stores_them():
    tr = trajectory(extras={"contact_force": EXTRAS["contact_force"]})
    tr.q[2, 1] = np.nan
    data = parquet_bytes(tr.to_table())
    assert data == pandas_bytes(old_frame(tr))
    stored = pq.read_table(io.BytesIO(data))
    assert stored.column("tau").null_count == 3 and stored.column("q").null_count == 1  # NaN read back as null
    assert stored.column("contact_force").null_count == 3  # NaN, per tick repeated over 3 joints
    assert np.isinf(stored.column("contact_force").to_numpy(zero_copy_only=False)).sum() == 3  # inf stays inf


def test_a_long_run_splits_into_row_groups_as_pandas_does():
    tr = trajectory(ticks=400_000)  # 1.2 M rows: more than pyarrow's default row group (1,048,576 rows)
    data = parquet_bytes(tr.to_table())
    assert pq.ParquetFile(io.BytesIO(data)).metadata.num_row_groups == 2
    assert data == pandas_bytes(old_frame(tr))


def test_an_empty_trajectory_is_written_by_pandas():
    tr = trajectory(ticks=0)
    assert parquet_bytes(tr.to_table()) == pandas_bytes(old_frame(tr))


def test_a_dataframe_goes_through_pandas():
    frame = pd.DataFrame({"t": [0.0, 1.0], "q": [0.1, np.nan]})
    assert parquet_bytes(frame) == pandas_bytes(frame)


def test_save_case_stores_the_table_as_the_frame_with_its_hash(tmp_path):
    tr = trajectory(constrained=True, extras=EXTRAS)
    by_frame, by_table = RunFolder(tmp_path / "frame"), RunFolder(tmp_path / "table")
    by_frame.save_case({"case_id": "abc", "status": "ok"}, old_frame(tr))
    by_table.save_case({"case_id": "abc", "status": "ok"}, tr.to_table())
    written = (by_table.case_dir("abc") / TRAJECTORY).read_bytes()
    assert written == (by_frame.case_dir("abc") / TRAJECTORY).read_bytes()
    record = json.loads((by_table.case_dir("abc") / "case.json").read_text())
    assert record["files"][TRAJECTORY] == {"sha256": hashlib.sha256(written).hexdigest(), "rows": 21}
    stored = by_table.load_trajectory("abc", columns=("t", "joint", "q", "contact_count"))
    assert (
        stored["joint"].tolist() == list(tr.joints) * 7
        and stored["contact_count"].tolist() == np.repeat(np.arange(7), 3).tolist()
    )
    assert sorted(p.name for p in by_table.case_dir("abc").iterdir()) == ["case.json", TRAJECTORY]  # no temporary


def test_positions_read_by_pyarrow_are_those_pandas_reads(tmp_path):
    """load_positions reads t, q and the joints with pyarrow alone: the values of the pandas reader it replaced."""
    tr = trajectory(ticks=9)
    tr.q[4, 2] = np.nan  # stored as null, read back as NaN by both
    folder = RunFolder(tmp_path)
    folder.save_case({"case_id": "abc", "status": "ok"}, tr.to_table())
    t, q, joints = folder.load_positions("abc")
    frame = pd.read_parquet(folder.case_dir("abc") / TRAJECTORY, columns=["t", "joint", "q"])
    assert joints == list(tr.joints) == frame["joint"].iloc[:3].tolist()
    np.testing.assert_array_equal(t, frame["t"].to_numpy()[::3])
    np.testing.assert_array_equal(q, frame["q"].to_numpy().reshape(-1, 3))
    np.testing.assert_array_equal(q, tr.q)  # NaN where it was NaN


def test_a_trajectory_altered_after_its_record_is_refused(tmp_path):
    folder = RunFolder(tmp_path)
    folder.save_case({"case_id": "abc", "status": "ok"}, trajectory().to_table())
    path = folder.case_dir("abc") / TRAJECTORY
    path.write_bytes(path.read_bytes()[:-1] + b"!")
    for read in (folder.load_positions, folder.load_trajectory):
        with pytest.raises(StoreError, match=r"^case abc: trajectory.parquet does not match the hash in its case.json"):
            read("abc")
