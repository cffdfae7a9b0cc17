"""The compiled law's flat buffers and parameter vector (offsets, so that a kernel call passes a few arrays, not
dozens), the constants the kernels compare, and the writers of the per-tick parameters.

Part of the compiled law (drake_afc.math.compiled_law: the kernels' entry points and their compilation)."""

from __future__ import annotations

import enum
import math
from pathlib import Path

import numpy as np
from numba import njit

from drake_afc.kernel_cache import drop_stale_caches
from drake_afc.math.adaptive_law import AdaptiveStateLayout, NullMode, RobustShape
from drake_afc.math.null_clamp import LIMIT_MARGIN
from drake_afc.math.task_state import (
    DESIRED_ANGULAR_ACCELERATION,
    DESIRED_ANGULAR_VELOCITY,
    DESIRED_LINEAR_ACCELERATION,
    DESIRED_LINEAR_VELOCITY,
    DESIRED_QUATERNION,
)


class FlatLayout:
    """The named parts of a flat float64 buffer, in the order given as (name, size): the kernels read a part at its
    offset (module constants taken from here, never written by hand), Python packs and reads it by name."""

    def __init__(self, parts):
        self._parts, start = {}, 0
        for name, size in parts:
            self._parts[name] = slice(start, start + int(size))
            start += int(size)
        self.size = start

    def offset(self, name: str) -> int:
        return self._parts[name].start

    def part(self, name: str) -> slice:
        return self._parts[name]

    @property
    def names(self) -> tuple:
        return tuple(self._parts)


# ---------------------------------------------------------------------------------------------------------
# Buffer layouts (offsets into flat float64 arrays, so that a call passes a few arrays, not dozens)
# ---------------------------------------------------------------------------------------------------------
OUTPUT = FlatLayout([("u", 7), ("s", 7), ("nu_r", 7), ("nudot_r", 7), ("e", 6), ("e_dot", 6),
                     ("R_e", 9),  # row-major
                     ("eta", 1)])
"""law_step's output buffer: [F_x; F_n], s, nu_r, nudot_r, the pose error e and its rate, R_e and the quaternion's
scalar part."""
OUT_U, OUT_S, OUT_NU_R, OUT_NUDOT_R, OUT_E, OUT_E_DOT, OUT_R_E, OUT_ETA = (OUTPUT.offset(name) for name in OUTPUT.names)
OUT_SIZE = OUTPUT.size

PARAMETERS = FlatLayout([
    ("sliding_slope", 6), ("damping", 7), ("posture_gain", 7), ("q_ref", 7), ("q_min", 7), ("q_max", 7),
    ("joint2_reference", 1), ("joint2_gain", 1), ("joint2_min_abs_z", 1), ("joint_limit_gain", 1),
    ("boundary_layer", 1), ("damping_rate_limit", 1),  # d_max, 0: off
    ("speed_weights", 7),  # 1 / L^2 of the speed-weighted self-motion before N2; all 0: N1 before N2
    ("damping_rate_floor", 1),  # d_min, 0: off
    ("limit_margin", 1),  # null_clamp.LIMIT_MARGIN (a parameter: a kernel freezes the constants it reads)
    ("layer_weights", 7),  # w, written per tick by set_layer_weights (phi_i = max(phi, w_i delta_hat_i); 0: phi)
    ("joint2_slope", 1),  # h |dZ_2/dxi| / margin, written per tick by set_joint2_slope (0: the continuous law's z)
    ("speed_limits", 7),  # the reference speed governor's joint speed limits (rad/s, the fraction applied)
    ("speed_band", 2),  # the governor applies fully below the first manipulability, blended out up to the second
    ("governed", 1),  # 1: the governor and the limit-aware clamp are on
    ("null_mode", 1),  # adaptive_law.NullMode
    ("robust_shape", 1),  # adaptive_law.RobustShape
    ("premise_kind", 1),  # PremiseKind
])
"""law_step's parameter vector: the law's constants (units as in drake_afc.systems.fuzzy_adaptive_controller_config)
and the two per-tick parameters of the sampled law."""
_P_SLOPE, _P_DAMPING, _P_POSTURE, _P_QREF, _P_QMIN, _P_QMAX = (
    PARAMETERS.offset(name) for name in ("sliding_slope", "damping", "posture_gain", "q_ref", "q_min", "q_max"))
_P_J2REF, _P_J2GAIN, _P_MINZ, _P_JLGAIN, _P_PHI, _P_RATE_LIMIT = (
    PARAMETERS.offset(name) for name in ("joint2_reference", "joint2_gain", "joint2_min_abs_z", "joint_limit_gain",
                                         "boundary_layer", "damping_rate_limit"))
_P_SPEED_WEIGHTS, _P_RATE_FLOOR, _P_LIMIT_MARGIN, _P_LAYER_WEIGHTS, _P_MINZ_SLOPE = (
    PARAMETERS.offset(name) for name in ("speed_weights", "damping_rate_floor", "limit_margin", "layer_weights",
                                         "joint2_slope"))
_P_SPEED_LIMITS, _P_SPEED_BAND, _P_GOVERNED, _P_NULL_MODE, _P_ROBUST_SHAPE, _P_PREMISE_KIND = (
    PARAMETERS.offset(name) for name in ("speed_limits", "speed_band", "governed", "null_mode", "robust_shape",
                                         "premise_kind"))
PARAM_SIZE = PARAMETERS.size


class PremiseKind(enum.IntEnum):
    """The premise law_step evaluates: TIME, rule base a on u = t (b = a); TUBE, a on q and b on [q; qdot]."""

    TIME = 0
    TUBE = 1


# The kernels compare plain ints (numba constants): the enums' values, named.
_N0, _JOINT_LIMITS, _N2 = int(NullMode.N0), int(NullMode.JOINT_LIMITS), int(NullMode.N2)
_TANH, _SAT = int(RobustShape.TANH), int(RobustShape.SAT)
_PREMISE_TIME = int(PremiseKind.TIME)
# The adaptive state's layout (adaptive_law.AdaptiveStateLayout): estimator k's consequents start at R times
# their start with one rule (each block is (p, q, R) in C order), delta_hat after 105 R.
_RULE1 = AdaptiveStateLayout(1)
_O_A, _O_BTX, _O_BTV, _O_GX, _O_GV = (int(sl.start) for sl in _RULE1.theta_slices)
_CONSEQUENTS_PER_RULE = int(_RULE1.num_consequents)
# desired_task_state offsets (drake_afc.math.task_state)
_D_QUAT, _D_V, _D_W, _D_A, _D_ALPHA = (DESIRED_QUATERNION, DESIRED_LINEAR_VELOCITY, DESIRED_ANGULAR_VELOCITY,
                                      DESIRED_LINEAR_ACCELERATION, DESIRED_ANGULAR_ACCELERATION)
STATUS_OK, STATUS_PREMISE_NOT_FINITE, STATUS_FORCE_NOT_FINITE = 0, 1, 2
_TASK_ROWS_FROM_DRAKE = (3, 4, 5, 0, 1, 2)  # Drake's spatial rows are [w; v], task rows [v; w]


_PER_TICK = ("layer_weights", "joint2_slope")  # written by the writers below, not packed
_OPTIONAL = {"speed_weights": 0.0, "damping_rate_floor": 0.0, "limit_margin": LIMIT_MARGIN, "speed_limits": 1.0,
             "speed_band": math.inf, "governed": 0.0}


def pack_parameters(**values) -> np.ndarray:
    """The law's constants as law_step's parameter vector, by the names of :data:`PARAMETERS` (booleans and the
    enums as numbers); the per-tick parameters start at 0. ValueError for a name that is missing or unknown."""
    unknown = sorted(set(values) - set(PARAMETERS.names))
    missing = sorted(set(PARAMETERS.names) - set(values) - set(_OPTIONAL) - set(_PER_TICK))
    if unknown or missing:
        raise ValueError(f"pack_parameters: unknown {unknown}, missing {missing}")
    p = np.zeros(PARAM_SIZE)
    for name, value in {**_OPTIONAL, **values}.items():
        p[PARAMETERS.part(name)] = 0.0 if value is None else value
    return p


@njit(cache=True, error_model="numpy")
def set_layer_weights(J, M_inv, damping, lambda_v, factor, params):
    """Writes the sampled law's boundary-layer weights into law_step's parameter vector (adaptive_law.
    robust_layer_weights, the numpy reference): w_i = ``factor`` (Lambda^-1)_ii with (Lambda_x^-1)_ii =
    (J M^-1 J^T)_ii + ``damping`` for the task rows and 1 / ``lambda_v`` for the null row; ``factor`` = 7 h / margin.
    law_step then uses phi_i = max(phi, w_i delta_hat_i)."""
    for i in range(6):
        v = 0.0
        for j in range(7):
            row = 0.0
            for k in range(7):
                row += M_inv[j, k] * J[i, k]
            v += J[i, j] * row
        params[_P_LAYER_WEIGHTS + i] = factor * (v + damping)
    params[_P_LAYER_WEIGHTS + 6] = factor / lambda_v


def set_joint2_slope(params: np.ndarray, scaled_slope: float) -> None:
    """Writes h |dZ_2/dxi| / margin (adaptive_law.tick_joint2_min_abs_z) into law_step's parameter vector: N2 then
    damps its division by Z_2 with z = max(min |Z_2|, sqrt(that |n|)), n its numerator."""
    params[_P_MINZ_SLOPE] = scaled_slope


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True)
def _n2_min_abs_z(numerator, params):
    """adaptive_law.tick_joint2_min_abs_z with the slope factor from ``params`` (0: min |Z_2| itself)."""
    return max(params[_P_MINZ], math.sqrt(params[_P_MINZ_SLOPE] * abs(numerator)))


def set_joint2_reference(params: np.ndarray, joint2_reference: float) -> None:
    """Writes the joint-2 position N2 holds (rad) into law_step's parameter vector (the hold target moves:
    adaptive_law.hold_target_rate)."""
    params[_P_J2REF] = joint2_reference


# The kernels' sources: their modules and the ones they read constants from (tests/test_compiled_law.py checks the
# list against their imports). numba checks only a function's own file, so the cached versions of every kernel are
# dropped when any of these differs from the one they were compiled from; this module is imported before any kernel
# is first called (every kernel module imports it).
KERNEL_SOURCES = ("compiled_layout", "compiled_linalg", "compiled_chain", "compiled_law_step", "compiled_update",
                  "compiled_force_loop", "adaptive_law", "force_loop", "null_clamp", "task_state")
drop_stale_caches(set_layer_weights, [Path(__file__).with_name(f"{name}.py") for name in KERNEL_SOURCES], "compiled_")
