"""The first-order low-pass filter of the sampled contact wrench that the controllers' -F_ext feed-forward reads
(drake_afc.systems.wrench_filter.WrenchFilter). Plain numpy functions.

The filter runs at the sensor's sample period T: y_k = y_{k-1} + alpha (u_k - y_{k-1}), alpha = 1 - exp(-T / tau),
the exact discretisation of dy/dt = (u - y) / tau for a signal held over each sample. A non-finite sample (a
sensor dropout) is passed on as it is (the law then drops the feed-forward for that sample) and leaves the
filter's memory untouched, so the filter resumes from its last finite value.
"""

from __future__ import annotations

import math

import numpy as np

from drake_afc.math.finite import all_finite

__all__ = ["filter_gain", "filtered_sample"]


def filter_gain(sample_period: float, time_constant: float) -> float:
    """alpha = 1 - exp(-T / tau) for the sample period T (s) and the time constant tau (s); 1 (no filtering) for
    tau = 0. Raises ValueError for T <= 0, tau < 0 or a non-finite value."""
    if not (math.isfinite(sample_period) and sample_period > 0.0):
        raise ValueError(f"the sample period must be a finite number > 0 s, got {sample_period!r}")
    if not (math.isfinite(time_constant) and time_constant >= 0.0):
        raise ValueError(f"the filter time constant must be a finite number >= 0 s, got {time_constant!r}")
    return 1.0 if time_constant == 0.0 else -math.expm1(-sample_period / time_constant)


def filtered_sample(memory: np.ndarray, sample: np.ndarray, alpha: float) -> np.ndarray:
    """The filter's output for the new ``sample`` (6) given its ``memory`` (6, the output for the last finite
    sample): memory + alpha (sample - memory); the sample itself where it is not finite (all six entries: a
    dropout makes the whole wrench unknown)."""
    sample = np.asarray(sample, dtype=float)
    if not all_finite(sample):
        return sample.copy()
    memory = np.asarray(memory, dtype=float)
    return memory + alpha * (sample - memory)
