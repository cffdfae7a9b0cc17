"""NullSpaceRates: the time derivatives of the null-space objects Z, Zbar (and Jbar) along qdot.

The null reference N1 (and N2) needs the time derivative of Zbar (and Jbar, Z) along qdot. It is a finite
difference of the nominal model along qdot, step h with h |qdot| = ``null_task.rate_step`` (1e-6 rad): by default
"forward", [f(q + h qdot) - f(q)] / h reusing the projector's f(q) (one extra Jacobian + mass-matrix + cofactor
evaluation of the nominal plant); "central", [f(q + h qdot) - f(q - h qdot)] / 2h, costs two.
Truncation error O(h |qdot|) relative (forward, ~1e-6) or O((h |qdot|)^2) (central), rounding ~1e-10: both far
below the model error the controller tolerates.
"""

from __future__ import annotations

import math

import numpy as np

from drake_afc.math.decomposition import null_space, permute_drake_jacobian
from drake_afc.systems.projector import JacobianAndMass


class NullSpaceRates:
    """Z, Zbar (and Jbar) of the nominal model at displaced configurations, and their rates along qdot.

    Uses its own scratch context of ``plant`` (the controllers' nominal plant) and the same formulas and
    options as drake_afc.math.decomposition (cofactor null vector, ``null_scaling``, damped task inertia), so its
    values at q equal the projector's Decomposition.
    """

    def __init__(self, plant, frame_name: str = "tool_tip", null_scaling: str = "mass",
                 singular_threshold: float = 1e-3, max_damping: float = 1e-4, step: float = 1e-6,
                 scheme: str = "forward"):
        if scheme not in ("central", "forward"):
            raise ValueError(f"scheme must be 'central' or 'forward', got {scheme!r}")
        if null_scaling not in ("mass", "unit"):
            raise ValueError(f"null_scaling must be 'mass' or 'unit', got {null_scaling!r}")
        if not (step > 0.0 and math.isfinite(step)):
            raise ValueError(f"step must be > 0, got {step!r}")
        self._plant = plant
        self._jacobian_and_mass = JacobianAndMass(plant, frame_name)
        self._null_scaling = null_scaling
        self._singular_threshold = singular_threshold
        self._max_damping = max_damping
        self.step = float(step)
        self.scheme = scheme

    @property
    def chain(self):
        """The nominal plant as a drake_afc.systems.serial_chain.SerialChain (its J and M compiled), or None."""
        return self._jacobian_and_mass.chain

    def velocity_limits(self) -> np.ndarray:
        """The nominal plant's joint velocity limits (rad/s), for the reference speed governor."""
        return np.asarray(self._plant.GetVelocityUpperLimits(), dtype=float)

    def position_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """(q_min, q_max) of the nominal plant (rad), for the joint-limit null reference."""
        return self._plant.GetPositionLowerLimits(), self._plant.GetPositionUpperLimits()

    @property
    def null_scaling(self) -> str:
        return self._null_scaling

    @property
    def singular_threshold(self) -> float:
        return self._singular_threshold

    @property
    def max_damping(self) -> float:
        return self._max_damping

    def drake_jacobian_and_mass(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(J in Drake's row order [w; v], 6x7; M, 7x7) of the nominal plant at q: E in W, scratch context."""
        return self._jacobian_and_mass(q)

    def evaluate(self, q: np.ndarray, with_jbar: bool = False):
        """(Z, Zbar, Jbar or None) at q (flat 7-vectors; Jbar 7x6)."""
        J_drake, M = self.drake_jacobian_and_mass(q)
        # decompose's formulas, so that the forward difference against the projector's values at q is consistent
        split = null_space(permute_drake_jacobian(J_drake), M, self._null_scaling, self._singular_threshold,
                           self._max_damping, with_task_inverse=with_jbar)
        return split.Z, split.Z_bar, split.J_bar

    def rates(self, q: np.ndarray, qdot: np.ndarray, with_jbar: bool = False, at_q=None):
        """(Zdot, Zbar_dot, Jbar_dot or None): time derivatives along qdot by finite differences.

        ``at_q`` = (Z, Zbar, Jbar) at q (e.g. from the projector's Decomposition) is needed by the forward
        scheme and ignored by the central one.
        """
        speed = float(np.linalg.norm(qdot))
        if speed < 1e-12:
            return np.zeros(7), np.zeros(7), (np.zeros((7, 6)) if with_jbar else None)
        h = self.step / speed
        plus = self.evaluate(q + h * qdot, with_jbar)
        if self.scheme == "central":
            minus = self.evaluate(q - h * qdot, with_jbar)
            scale = 0.5 / h
        else:
            if at_q is None:
                raise ValueError("the forward scheme needs the values at q (at_q)")
            minus = at_q
            scale = 1.0 / h
        Z_dot = (plus[0] - minus[0]) * scale
        Z_bar_dot = (plus[1] - minus[1]) * scale
        J_bar_dot = (plus[2] - minus[2]) * scale if with_jbar else None
        return Z_dot, Z_bar_dot, J_bar_dot


def null_space_rates_for(config, projector) -> NullSpaceRates:
    """The NullSpaceRates matching ``projector``'s frame and options and a controller config's rate settings
    (``null_task.rate_step``, ``null_task.rate_scheme``)."""
    return NullSpaceRates(projector.nominal_plant, projector.frame_name, projector.null_scaling,
                          projector.singular_threshold, projector.max_damping, config.null_task.rate_step,
                          config.null_task.rate_scheme)
