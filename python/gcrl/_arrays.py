"""Array arguments of the Python face, checked once for every caller."""

import numpy as np


def real_array(what, value):
    """`value` as a float32 NumPy array, refusing what is not real numbers (strings, None,
    bools, complex numbers) with a TypeError naming `what`. Values beyond float32's range
    become inf, for the caller's finiteness check to refuse."""
    if value is None or isinstance(value, (str, bytes)):
        raise TypeError(f"{what} must be an array of numbers, got {value!r}")
    arr = np.asarray(value)
    if arr.dtype.kind not in "fiu":
        raise TypeError(f"{what} must be real numbers, got an array of dtype {arr.dtype}")
    with np.errstate(over="ignore"):
        return arr.astype(np.float32)
