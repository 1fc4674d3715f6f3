"""The frame ``cases.parquet`` holds: one row per case, in a fixed order.

Written once by the run (:func:`cases_frame`), and rebuilt for part of the cases by the report's early figures
(:mod:`harness.report.early`), which read it back through the same parquet writer (:func:`as_stored`) so its columns
have the types the stored table gives.
"""

from __future__ import annotations

import io
import json
from typing import TYPE_CHECKING, Any, Iterable, Sequence

if TYPE_CHECKING:
    import pandas as pd

#: The columns ``cases.parquet`` is sorted by (stable): an experiment's cases in a fixed order, engines last.
CASES_ORDER = ["scenario", "controller", "grid_point", "torque_limits", "noise_std", "seed", "engine"]


def cases_frame(rows: Sequence[dict[str, Any]], duplicates: dict[str, Iterable[int]] | None = None):
    """The cases table of ``rows`` (each case's summary row) sorted by ``CASES_ORDER``, or None without rows.

    ``duplicates``: case id -> the seeds of the noise-free cases it stands for (the same run, not run); with any, a
    ``duplicate_seeds`` column holds their JSON list on each case (``"[]"`` for none), else there is no such column.
    """
    import pandas as pd

    frame = pd.DataFrame(list(rows))
    if frame.empty:
        return None
    if duplicates:
        seeds = {case_id: list(same) for case_id, same in duplicates.items()}
        frame["duplicate_seeds"] = [json.dumps(seeds.get(case_id, [])) for case_id in frame["case_id"]]
    return frame.sort_values(CASES_ORDER, kind="stable").reset_index(drop=True)


def as_stored(frame: "pd.DataFrame") -> "pd.DataFrame":
    """``frame`` as reading it back from the parquet file ``RunFolder.write_table`` writes would give it."""
    import pandas as pd

    buffer = io.BytesIO()
    frame.to_parquet(buffer, index=False)
    buffer.seek(0)
    return pd.read_parquet(buffer)
