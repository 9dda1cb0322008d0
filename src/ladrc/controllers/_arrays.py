"""Small helpers shared by the controllers: per-joint parameter vectors."""

from __future__ import annotations

import numpy as np

from ..errors import InputError


def joint_vector(value: object, n: int | None, name: str, *, positive: bool = False,
                 nonnegative: bool = False, allow_inf: bool = False) -> np.ndarray:
    """Return ``value`` as a float vector of ``n`` joints (a scalar applies to every joint).

    Parameters
    ----------
    value : float or sequence of float
    n : int or None
        Expected length; ``None`` accepts any length >= 1 (a scalar then gives length 1).
    allow_inf : bool
        Accept ``+inf`` (e.g. "no limit").
    name : str
        Field name used in error messages.

    Raises
    ------
    InputError
        Wrong length, non-finite values, or values of the wrong sign.
    """
    arr = np.array(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(1 if n is None else n, float(arr))
    arr = arr.reshape(-1) if arr.ndim == 1 else arr
    if arr.ndim != 1 or arr.size == 0:
        raise InputError(f"{name}: expected a number or a list of numbers, got {value!r}")
    if n is not None and arr.size != n:
        raise InputError(f"{name}: expected {n} values, got {arr.size}")
    if not np.all(np.isfinite(arr) | (allow_inf & (arr == np.inf))):
        raise InputError(f"{name}: values must be finite, got {arr.tolist()}")
    if positive and np.any(arr <= 0):
        raise InputError(f"{name}: values must be > 0, got {arr.tolist()}")
    if nonnegative and np.any(arr < 0):
        raise InputError(f"{name}: values must be >= 0, got {arr.tolist()}")
    arr.setflags(write=False)
    return arr
