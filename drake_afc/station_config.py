"""The station's configs (drake_afc.station): the simulated arm and the surface it presses on."""

# No `from __future__ import annotations`: yaml_load_typed reads the field types at run time.
import typing
from dataclasses import dataclass, field

import numpy as np

from drake_afc.validation import (
    require,
    require_choice,
    require_finite_vector,
    require_non_negative,
    require_positive,
    require_range,
    shown,
)

PAPER_INITIAL_JOINT_POSITIONS_DEG = [10.0, 20.0, 30.0, 10.0, 50.0, 60.0, 70.0]


@dataclass
class RobotConfig:
    """The simulated arm. Mass errors and the payload apply to the simulated plant only, never to the
    nominal model the controllers know."""

    # The arm model: one of plant_builder.ROBOT_MODELS ("iiwa14": models/iiwa14.sdf).
    model: str = "iiwa14"
    # q(0) (deg), 7 finite numbers.
    initial_joint_positions_deg: list[float] = field(
        default_factory=lambda: list(PAPER_INITIAL_JOINT_POSITIONS_DEG))
    # Factors on the mass and rotational inertia of iiwa_link_1 .. iiwa_link_7: 7 numbers in [1e-3, 1e3].
    link_mass_scale: list[float] = field(default_factory=lambda: [1.0] * 7)
    # An extra point-like mass (kg, in [0, 100]) rigidly attached at the tool point.
    payload_mass: float = 0.0
    # Flange face to the probe's tip centre (m), in [0.02, 1.0]; known to the controllers (their kinematics).
    tool_length: float = 0.05

    def validate(self, path: str = "robot") -> None:
        from drake_afc.plant_builder import (
            ROBOT_MODELS,
            joint_position_limits_deg,
            model_files,
        )

        require_choice(self.model, tuple(ROBOT_MODELS), f"{path}.model")
        for model_file in model_files(self.model):
            require(model_file.is_file(), f"{path}.model", f"{self.model!r}: model file {model_file} does not exist")
        q0 = require_finite_vector(self.initial_joint_positions_deg, 7, f"{path}.initial_joint_positions_deg")
        # The continuous plant does not enforce joint limits: a start outside them would silently run an arm the
        # real robot cannot be.
        lower, upper = joint_position_limits_deg(self.model)
        outside = np.flatnonzero((q0 < lower) | (q0 > upper))
        require(outside.size == 0, f"{path}.initial_joint_positions_deg",
                "must lie within the joint limits of " + self.model + ": " + ", ".join(
                     f"joint {i + 1} in [{lower[i]:.1f}, {upper[i]:.1f}] deg, got {q0[i]:g}" for i in outside))
        # Bounded so that the SDF parser and the plant accept every link (a factor of 1e-320 is a subnormal mass).
        scale = require_finite_vector(self.link_mass_scale, 7, f"{path}.link_mass_scale")
        require(bool(np.all((scale >= 1e-3) & (scale <= 1e3))), f"{path}.link_mass_scale",
                f"entries must be in [0.001, 1000], got {shown(self.link_mass_scale)}")
        require_range(self.payload_mass, f"{path}.payload_mass", 0.0, 100.0, unit="kg")
        require_range(self.tool_length, f"{path}.tool_length", 0.02, 1.0, unit="m")


@dataclass
class SurfaceConfig:
    """The flat compliant environment and its contact parameters (unknown to the controllers except the
    geometry)."""

    # Normal pointing into the environment (the direction the robot presses), world frame: 3 numbers in
    # [-1000, 1000] of nonzero length (normalised on use).
    normal: list[float] = field(default_factory=lambda: [0.0, 0.0, -1.0])
    # A point of the top face, world frame (m, 3 numbers in [-100, 100]). None: placed where the nominal plan
    # ends, so that the tool tip touches it exactly at trajectory.contact_time.
    position: typing.Optional[list[float]] = None
    # Point-contact stiffness K_e (N/m, > 0): the environment stiffness the force loop estimates.
    stiffness: float = 300.0
    # Hunt-Crossley dissipation d (s/m, >= 0): force = K_e * depth * (1 + d * depth_rate). Small, to damp impacts.
    hunt_crossley_dissipation: float = 0.1
    # Coulomb friction of the tip-surface pair (>= 0, static >= dynamic). Near zero, as in the paper's
    # frictionless model.
    static_friction: float = 0.05
    dynamic_friction: float = 0.05
    # A step change of the material during the run (a second surface material): from
    # ``stiffness_step_time`` (s, > 0) on, the point stiffness is ``stiffness_after_step`` (N/m, > 0). None: no step.
    stiffness_step_time: typing.Optional[float] = None
    stiffness_after_step: typing.Optional[float] = None

    def validate(self, path: str = "surface") -> None:
        n = require_finite_vector(self.normal, 3, f"{path}.normal", 1e3)  # bounded: its squared length is finite
        require(np.linalg.norm(n) > 1e-9, f"{path}.normal", f"must have a nonzero length, got {self.normal}")
        if self.position is not None:
            require_finite_vector(self.position, 3, f"{path}.position", 100.0, "m")
        require_positive(self.stiffness, f"{path}.stiffness", "N/m")
        require_non_negative(self.hunt_crossley_dissipation, f"{path}.hunt_crossley_dissipation", "s/m")
        require_non_negative(self.dynamic_friction, f"{path}.dynamic_friction")
        require_range(self.static_friction, f"{path}.static_friction", self.dynamic_friction,
                      unit=f"(dynamic_friction = {self.dynamic_friction})")
        require((self.stiffness_step_time is None) == (self.stiffness_after_step is None), f"{path}.stiffness_step_time",
                "and stiffness_after_step must be given together")
        if self.stiffness_step_time is not None:
            require_positive(self.stiffness_step_time, f"{path}.stiffness_step_time", "s")
            require_positive(self.stiffness_after_step, f"{path}.stiffness_after_step", "N/m")

    def unit_normal(self) -> np.ndarray:
        n = np.asarray(self.normal, dtype=float)
        return n / np.linalg.norm(n)
