"""servelib's exceptions and the input checks every stage shares.

All of servelib's errors derive from :class:`ServelibError`, itself a :class:`ValueError`, so that
``except ValueError`` catches bad input from any stage. Every message names the offending input and
the allowed range.
"""

from __future__ import annotations


class ServelibError(ValueError):
    """Base class of servelib's errors (a ``ValueError``)."""


class InputError(ServelibError):
    """An argument is malformed: wrong shape, non-finite, or outside its allowed range."""


class DataFileError(ServelibError):
    """A file in ``data/`` is missing, malformed, or has a wrong unit or out-of-range value."""


class SolverError(ServelibError):
    """A solver did not converge or reported a status other than success."""


def as_finite_array(name: str, value, shape: tuple | None = None, *, last: tuple | None = None) -> "np.ndarray":
    """Return ``value`` as a float array, or raise :class:`InputError` naming ``name``.

    Parameters
    ----------
    name : str
        The argument's name, used in the message.
    value : array_like
        The input.
    shape : tuple, optional
        Exact shape required.
    last : tuple, optional
        Required trailing dimensions (leading batch axes are free).
    """
    import numpy as np  # here, not at the top: the command line's --help needs no numpy

    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be numeric, got {value!r}") from exc
    if shape is not None and arr.shape != tuple(shape):
        raise InputError(f"{name} must have shape {tuple(shape)}, got {arr.shape}")
    if last is not None and arr.shape[arr.ndim - len(last):] != tuple(last):
        raise InputError(f"{name} must have trailing shape {tuple(last)}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must be finite, got non-finite values")
    return arr


def check_range(name: str, value: float, lo: float | None = None, hi: float | None = None,
                unit: str = "", *, lo_open: bool = False) -> float:
    """Return ``value`` as float if ``lo <= value <= hi`` (``lo < value`` with ``lo_open``).

    Raises :class:`InputError` naming the input, its value and the allowed range otherwise.
    """
    v = float(as_finite_array(name, value, shape=()))
    below = lo is not None and (v <= lo if lo_open else v < lo)
    above = hi is not None and v > hi
    if below or above:
        lb = "(" if lo_open else "["
        rng = f"{lb}{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}]"
        raise InputError(f"{name} = {v:g} {unit} is outside the allowed range {rng} {unit}".rstrip())
    return v
