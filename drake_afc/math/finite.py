"""Whether every entry of a small vector is finite, at a cost a 1 kHz tick can pay."""

from __future__ import annotations

import math

import numpy as np


def all_finite(values: np.ndarray) -> bool:
    """``np.isfinite(values).all()`` of a 1-D float array: the same answer, on Python floats (~0.2 us for 6-14
    entries, a fifth of the numpy call's cost)."""
    return all(map(math.isfinite, values.tolist()))
