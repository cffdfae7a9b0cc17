"""Faults injected during a run: a force-sensor dropout and a retraction of the surface (loss of contact).

The configuration is plain dataclasses read by ``yaml_load_typed`` (``Scenario.faults``); the small pure
functions here are what the consumers of the measured wrench use to treat a dropout as "no measurement".

- ``sensor_dropout``: from ``start_time`` for ``duration`` seconds the force sensor outputs NaN
  (``mode: nan``, a lost packet) or repeats its last sample before the window (``mode: freeze``, a stuck
  sensor). Consumers must never turn a non-finite wrench into a torque (see :func:`finite_wrench`).
- ``surface_retraction``: at ``start_time`` the surface moves ``distance`` metres along its outward normal
  (away from the tool), stays away for ``duration`` seconds and comes back to where it was. The surface is
  then a body on a prismatic joint held by a stiff critically damped spring (plant_builder), so it really
  moves; without a retraction it stays welded (no extra state).
"""

# No `from __future__ import annotations`: yaml_load_typed reads the field types at run time.
import typing
from dataclasses import dataclass

import numpy as np

from drake_afc.math.finite import all_finite
from drake_afc.validation import require_choice, require_positive, require_range, validated

DROPOUT_MODES = ("nan", "freeze")


@dataclass
class SensorDropout:
    """A window [start_time, start_time + duration) in which the force sensor has no valid measurement."""

    start_time: float = 1.0  # s, > 0 (the first sample at t = 0 is always valid)
    duration: float = 0.1  # s, > 0
    mode: str = "nan"  # "nan": the sensor outputs NaN; "freeze": it repeats the last sample before the window

    def validate(self, path: str = "faults.sensor_dropout") -> None:
        require_positive(self.start_time, f"{path}.start_time", "s")
        require_positive(self.duration, f"{path}.duration", "s")
        require_choice(self.mode, DROPOUT_MODES, f"{path}.mode")


@dataclass
class SurfaceRetraction:
    """The surface moves away from the tool at ``start_time`` and returns ``duration`` seconds later."""

    start_time: float = 1.0  # s, > 0
    distance: float = 0.05  # m along the outward normal (away from the tool), in (0, 1]
    duration: float = 0.3  # s the surface's rest position stays retracted, > 0

    def validate(self, path: str = "faults.surface_retraction") -> None:
        require_positive(self.start_time, f"{path}.start_time", "s")
        require_range(self.distance, f"{path}.distance", 0.0, 1.0, open_low=True, unit="m")
        require_positive(self.duration, f"{path}.duration", "s")

    def return_time(self) -> float:
        return self.start_time + self.duration


@dataclass
class FaultsConfig:
    """Faults of one run; None (the default) means the fault does not happen."""

    sensor_dropout: typing.Optional[SensorDropout] = None
    surface_retraction: typing.Optional[SurfaceRetraction] = None

    def validate(self, path: str = "faults") -> None:
        """Raises ScenarioError naming the offending field as ``<path>.<field>.<sub-field>``."""
        if self.sensor_dropout is not None:
            validated(self.sensor_dropout, f"{path}.sensor_dropout")
        if self.surface_retraction is not None:
            validated(self.surface_retraction, f"{path}.surface_retraction")


# ---------------------------------------------------------------------------------------------------------
# Pure helpers


def in_window(t: float, start: float, duration: float) -> bool:
    """True for start <= t < start + duration (s)."""
    return start <= t < start + duration


def dropout_sample(measured: np.ndarray, previous: np.ndarray, t: float,
                   dropout: typing.Optional[SensorDropout]) -> np.ndarray:
    """The sensor's sample at time t (s): ``measured``, or inside the dropout window NaN ("nan") or
    ``previous`` (the last held sample, "freeze")."""
    if dropout is None or not in_window(t, dropout.start_time, dropout.duration):
        return np.asarray(measured, dtype=float)
    if dropout.mode == "nan":
        return np.full(np.shape(measured), np.nan)
    return np.array(previous, dtype=float)


def finite_wrench(wrench) -> typing.Optional[np.ndarray]:
    """The wrench as an array if every entry is finite, else None ("no measurement").

    Why None rather than zeros or a held value: a controller drops a measurement-based term it cannot
    evaluate (e.g. the -F_ext feed-forward), which leaves the motion loop it wraps intact.
    """
    w = np.asarray(wrench, dtype=float)
    return w if all_finite(w) else None
