"""The reference impedance controller's config (drake_afc.systems.reference_controller)."""

# No `from __future__ import annotations`: yaml_load_typed reads the field types at run time.
from dataclasses import dataclass

from drake_afc.validation import (
    MAX_GAIN,
    require_choice,
    require_non_negative,
    require_range,
)


@dataclass
class ReferenceImpedance:
    """Operational-space impedance control with the exact nominal model (Khatib 1987): the baseline.

    Gains are accelerations per unit error (the task inertia Lambda_x multiplies them), so they are the
    squared natural frequencies of the decoupled channels. In ``force_mode: feedforward`` the normal
    direction is switched, smoothly over ``blend_time`` from the contact time on, to a pure force
    feed-forward F_d along the normal plus damping (hybrid force/motion control). In ``force_mode: track``
    the controller tracks the whole desired task state (e.g. the force loop's) and cancels the measured
    contact wrench.
    """

    # Gains are bounded (MAX_GAIN) so that the loop's modes leave the integrator a step: at 1e308 an
    # error-controlled run shrinks its step without end.
    position_stiffness: float = 100.0  # 1/s^2, in (0, MAX_GAIN]
    orientation_stiffness: float = 100.0  # 1/s^2, in (0, MAX_GAIN]
    damping_ratio: float = 1.0  # in (0, 100]
    # 1/s^2 (in [0, MAX_GAIN]), joint posture toward the initial configuration, null space only
    null_stiffness: float = 20.0
    null_damping: float = 10.0  # 1/s, in [0, MAX_GAIN]
    force_mode: str = "feedforward"  # "feedforward" or "track"
    contact_normal_damping: float = 20.0  # 1/s (in [0, MAX_GAIN]), along the normal while pressing in feedforward mode
    blend_time: float = 0.1  # s, >= 0

    def validate(self, path: str = "controller") -> None:
        for name in ("position_stiffness", "orientation_stiffness"):
            require_range(getattr(self, name), f"{path}.{name}", 0.0, MAX_GAIN, open_low=True)
        require_range(self.damping_ratio, f"{path}.damping_ratio", 0.0, 100.0, open_low=True)
        for name in ("null_stiffness", "null_damping", "contact_normal_damping"):
            require_range(getattr(self, name), f"{path}.{name}", 0.0, MAX_GAIN)
        require_non_negative(self.blend_time, f"{path}.blend_time")
        require_choice(self.force_mode, ("feedforward", "track"), f"{path}.force_mode")
