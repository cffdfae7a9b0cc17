"""Scenario fields of the paper's adaptive fuzzy controller (Theorem 1) and of its oracle variant.

Read by ``yaml_load_typed`` (no ``from __future__ import annotations``: the field types are read at run time).
Gains follow equations.md §6.7 (the paper's numbers) and §6.8 (the deviations a working set needs).
"""

import math
from dataclasses import dataclass, field


def _check(condition: bool, path: str, message: str) -> None:
    if not condition:
        raise ValueError(f"{path} {message}")


@dataclass
class AdaptiveFuzzy:
    """Regressor-free adaptive fuzzy task/null-space controller (equations.md §5–6)."""

    sliding_slope: list[float] = field(default_factory=lambda: [25.0, 25.0, 45.0, 30.0, 140.0, 40.0])  # Lambda (1/s)
    task_damping: list[float] = field(default_factory=lambda: [80.0, 80.0, 80.0, 0.1, 0.1, 0.1])  # k_d
    null_damping: float = 25.0  # k_n (1/s with the mass-normalised Z)

    def validate(self, path: str = "controller") -> None:
        _check(len(self.sliding_slope) == 6 and all(math.isfinite(v) and v > 0 for v in self.sliding_slope),
               f"{path}.sliding_slope", f"must be 6 positive numbers, got {self.sliding_slope}")
        _check(len(self.task_damping) == 6 and all(math.isfinite(v) and v > 0 for v in self.task_damping),
               f"{path}.task_damping", f"must be 6 positive numbers, got {self.task_damping}")
        _check(math.isfinite(self.null_damping) and self.null_damping > 0, f"{path}.null_damping",
               f"must be > 0, got {self.null_damping}")


@dataclass
class Oracle:
    """The same control law with the exact nominal model in place of the fuzzy estimates (no adaptation)."""

    sliding_slope: list[float] = field(default_factory=lambda: [25.0, 25.0, 45.0, 30.0, 140.0, 40.0])
    task_damping: list[float] = field(default_factory=lambda: [80.0, 80.0, 80.0, 0.1, 0.1, 0.1])
    null_damping: float = 25.0

    def validate(self, path: str = "controller") -> None:
        AdaptiveFuzzy.validate(self, path)
