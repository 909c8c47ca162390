"""Array arguments of the Python face, checked once for every caller."""

import numpy as np


def real_array(what, value):
    """`value` as a float32 NumPy array, refusing what is not real numbers (strings, None,
    bools, complex numbers) with a TypeError naming `what`. Values beyond float32's range
    become inf, for the caller's finiteness check to refuse."""
    if value is None or isinstance(value, (str, bytes)):
        raise TypeError(f"{what} must be an array of numbers, got {value!r}")
    try:
        arr = np.asarray(value)
    except ValueError as e:  # ragged nesting (NumPy >= 1.24): rows of different lengths
        raise ValueError(f"{what} must be a rectangular array: {e}") from None
    if arr.dtype.kind not in "fiu":
        raise TypeError(f"{what} must be real numbers, got an array of dtype {arr.dtype}")
    with np.errstate(over="ignore"):
        return arr.astype(np.float32)


def integer(what, value, low=0, high=None):
    """`value` as an int, refusing what is not an integer (bools, floats, strings) with a
    TypeError and what lies outside [low, high) with a ValueError, both naming `what`."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{what} must be an integer, got {value!r}")
    value = int(value)
    if value < low or (high is not None and value >= high):
        bound = f"from {low} to {high - 1}" if high is not None else f"at least {low}"
        raise ValueError(f"{what} must be an integer {bound}, got {value}")
    return value
