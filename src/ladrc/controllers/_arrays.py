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


def measurement(q: object, n: int, name: str = "q") -> np.ndarray:
    """A controller's measured input as a float vector of exactly ``n`` finite values.

    No broadcasting: a scalar, a vector of another length or ``None`` is an error.

    Raises
    ------
    ValueError
        Naming ``name``, the expected length and what was given.
    """
    if q is None:
        raise ValueError(f"{name}: expected {n} measured values, got None")
    arr = np.asarray(q, dtype=float)
    if arr.shape != (n,):
        raise ValueError(f"{name}: expected shape ({n},), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: measurements must be finite, got {arr.tolist()}")
    return arr


def sample_inputs(q: object, q_ref: object, v_ref: object, a_ref: object,
                  n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One sample's inputs of a controller's ``update``: the measurement ``q`` checked by
    :func:`measurement`, and the reference ``q_ref, v_ref, a_ref`` (rad, rad/s, rad/s²) as ``n``
    floats each (``None``: zeros; a scalar applies to every joint)."""
    y = measurement(q, n, "q")
    refs = tuple(np.zeros(n) if x is None else np.broadcast_to(np.asarray(x, dtype=float), (n,))
                 for x in (q_ref, v_ref, a_ref))
    return (y,) + refs


def named_vector(value: object, n: int, name: str, *, positive: bool = False,
                 nonnegative: bool = False) -> np.ndarray:
    """``value`` as ``n`` finite floats (a scalar applies to every joint); errors name ``name`` (e.g.
    ``controllers.LADRC.wc``)."""
    return joint_vector(value, n, name, positive=positive, nonnegative=nonnegative)
