"""The one joint-vector check behind every public entry point (plant specs, the closed loop, experiment files,
convergence cases, engines): a value with one number per joint, or a one-line error saying what is wrong."""

from __future__ import annotations

from typing import Any

import numpy as np


def joint_vector(
    values: Any,
    n: int,
    what: str,
    *,
    error: type[Exception] = ValueError,
    where: str = "",
    broadcast: bool = False,
    positive: bool = False,
    allow_inf: bool = False,
) -> np.ndarray:
    """``values`` as a float (n,) array, or ``error("<where>: <what> ...")`` naming what is wrong.

    Args:
        values: a sequence of n numbers (booleans are refused: a TOML ``true`` is no angle), or one number when
            ``broadcast``.
        n: the number of joints; what: the quantity's name for the message (``"q0"``, ``"torque_limits"``);
            error: the exception class to raise; where: a prefix naming the owner (``"plant 'arm4'"``).
        positive: every value must be > 0; allow_inf: +inf passes (an unlimited torque), NaN never does.
    """
    head = f"{where}: " if where else ""
    flat = values if isinstance(values, (list, tuple)) else None
    if flat is not None and any(isinstance(v, (bool, np.bool_)) for v in flat):
        raise error(f"{head}{what} = {values!r} must be numbers, not booleans")
    try:
        arr = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise error(f"{head}{what} = {values!r} must be {n} numbers") from None
    if arr.ndim == 0 and broadcast:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise error(
            f"{head}{what} = {values!r} has {arr.size} values in shape {arr.shape}; expected {n} finite "
            "numbers, one per joint" + (" (or one number)" if broadcast else "")
        )
    finite = np.isfinite(arr) | (allow_inf & (arr == np.inf))
    if not np.all(finite):
        raise error(f"{head}{what} = {arr.tolist()} contains NaN or infinite values")
    if positive and np.any(arr <= 0):
        raise error(f"{head}{what} = {arr.tolist()} must be > 0")
    return arr
