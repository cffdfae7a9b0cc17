"""The compiled law's flat buffers and parameter vector (offsets, so that a kernel call passes a few arrays, not
dozens), the constants the kernels compare, and the writers of the per-tick parameters.

Part of the compiled law (drake_afc.math.compiled_law: the kernels' entry points and their compilation)."""

from __future__ import annotations

import math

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

import enum
from pathlib import Path

# ---------------------------------------------------------------------------------------------------------
# Buffer layouts (offsets into flat float64 arrays, so that a call passes a few arrays, not dozens)
# ---------------------------------------------------------------------------------------------------------
# law_step's output buffer: [u (7); s (7); nu_r (7); nudot_r (7); e (6); e_dot (6); R_e (9, row-major); eta]
OUT_U, OUT_S, OUT_NU_R, OUT_NUDOT_R, OUT_E, OUT_E_DOT, OUT_R_E, OUT_ETA = 0, 7, 14, 21, 28, 34, 40, 49
OUT_SIZE = 50

# the law's constant parameters: [Lambda (6); K (7); lambda_q (7); q_ref (7); q_min (7); q_max (7);
#  q_2,ref; lambda_2; min |Z_2|; k_jl; boundary layer phi; damping rate limit d_max (0: off);
#  speed weights (7); damping rate floor d_min (0: off); the limit clamp's margin; the boundary layer's weights
#  w (7; phi_i = max(phi, w_i delta_hat_i), adaptive_law.tick_boundary_layer; all 0: phi, the continuous law)]
_P_SLOPE, _P_DAMPING, _P_POSTURE, _P_QREF, _P_QMIN, _P_QMAX = 0, 6, 13, 20, 27, 34
_P_J2REF, _P_J2GAIN, _P_MINZ, _P_JLGAIN, _P_PHI, _P_RATE_LIMIT = 41, 42, 43, 44, 45, 46
_P_SPEED_WEIGHTS = 47  # 7 weights 1 / L^2 of the speed-weighted self-motion before N2; all 0: N1 before N2
_P_RATE_FLOOR = 54
_P_LIMIT_MARGIN = 55  # null_clamp.LIMIT_MARGIN (a parameter: numba's cache does not see other modules' constants)
_P_LAYER_WEIGHTS = 56  # 7, written per tick by set_layer_weights
# h |dZ_2/dxi| / margin, written per tick by set_joint2_slope (adaptive_law.tick_joint2_min_abs_z; 0: the
# continuous law's z)
_P_MINZ_SLOPE = 63
PARAM_SIZE = 64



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


def pack_parameters(sliding_slope, damping, posture_gain, q_ref, q_min, q_max, joint2_reference: float,
                    joint2_gain: float, joint2_min_abs_z: float, joint_limit_gain: float,
                    boundary_layer: float, damping_rate_limit: float, speed_weights=None,
                    damping_rate_floor: float = 0.0, limit_margin: float = LIMIT_MARGIN) -> np.ndarray:
    """The law's constants as law_step's parameter vector (units as in drake_afc.systems.fuzzy_adaptive_controller_config)."""
    p = np.zeros(PARAM_SIZE)
    p[_P_SLOPE:_P_SLOPE + 6] = sliding_slope
    p[_P_DAMPING:_P_DAMPING + 7] = damping
    p[_P_POSTURE:_P_POSTURE + 7] = posture_gain
    p[_P_QREF:_P_QREF + 7] = q_ref
    p[_P_QMIN:_P_QMIN + 7] = q_min
    p[_P_QMAX:_P_QMAX + 7] = q_max
    p[_P_J2REF], p[_P_J2GAIN], p[_P_MINZ] = joint2_reference, joint2_gain, joint2_min_abs_z
    p[_P_JLGAIN], p[_P_PHI], p[_P_RATE_LIMIT] = joint_limit_gain, boundary_layer, damping_rate_limit
    if speed_weights is not None:
        p[_P_SPEED_WEIGHTS:_P_SPEED_WEIGHTS + 7] = speed_weights
    p[_P_RATE_FLOOR] = damping_rate_floor
    p[_P_LIMIT_MARGIN] = limit_margin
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
KERNEL_SOURCES = ("compiled_layout", "compiled_linalg", "compiled_law_step", "compiled_update", "adaptive_law",
                  "null_clamp", "task_state")
drop_stale_caches(set_layer_weights, [Path(__file__).with_name(f"{name}.py") for name in KERNEL_SOURCES], "compiled_")
