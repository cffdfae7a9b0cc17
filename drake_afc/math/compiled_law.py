"""Compiled (numba) kernels of the adaptive controller's hot path: Theorem 1 fused into a few calls.

The numpy functions of drake_afc.math.adaptive_law, drake_afc.math.fuzzy and drake_afc.math.decomposition are the
reference (tested one by one against independent formulas); the kernels compute the same numbers with the same
formulas, fused into a few calls per controller step instead of hundreds of numpy calls on 7-vectors
(benchmarks/results/controller_step.md times both). ``tests/test_compiled_law.py`` compares both paths. This module
is their entry point (the names the controller uses) and their compilation; the kernels live in:

* drake_afc.math.compiled_layout — the flat buffers' and the parameter vector's offsets, and the writers of the
  per-tick parameters (:func:`set_layer_weights`, :func:`set_joint2_slope`, :func:`set_joint2_reference`);
* drake_afc.math.compiled_linalg — small linear algebra and :func:`null_space_values` (Z, Zbar and Jbar of the
  nominal model from Drake's J, rows [w; v], and M at one configuration), :func:`decomposition_values` (the
  projector's decomposition, drake_afc.math.decomposition.decompose, at one state) and
  :func:`barrier_leaves_torque` and :func:`barrier_keeps_acceleration` (the speed barrier's checks);
* drake_afc.math.compiled_chain — :func:`chain_jacobian_and_mass` (J, M and the tool pose of a serial chain of
  revolute joints), :func:`displaced_null_spaces` (Z, Zbar and Jbar at the null-space rates' displaced
  configurations) and :func:`chain_bias_and_gravity` (C(q, qdot) qdot and g(q) by recursive Newton-Euler);
* drake_afc.math.compiled_law_step — :func:`law_step`: task reference and quaternion error (docs/method.md
  (References and sliding vector)), the null reference (N0, N1, N2 with its activation blend, joint limits) from
  finite-difference rates, s, the firing strengths of the premise (paper 15), the fuzzy estimates, feed-forward,
  damping, -F_ext and the robust term: [F_x; F_n] of (paper 16)-(paper 18);
* drake_afc.math.compiled_update — :func:`weight_rates`, the update laws (paper 19)-(paper 20) (sigma-modification,
  dead zone, leakage, ramp), and :func:`tick_normalise`, the sampled law's normalised step;
* drake_afc.math.compiled_force_loop — :func:`force_loop_tick`, a sampled loop's trajectory adaptation at one tick,
  and :func:`normal_motion_rates`, the continuous adapter's values at one state
  (drake_afc.systems.trajectory_adapter.TrajectoryAdaptation, whatever the controller).

All write into caller-owned buffers. Frames and units as in drake_afc.math.adaptive_law: world frame W, tool point
E, task rows [lin; rot], 7-vectors [F_x (6); F_n (1)]. The controller's state layout is
:class:`drake_afc.math.adaptive_law.AdaptiveStateLayout`: Theta of A_t (7, 7, R), B_tx (7, 6, R), B_tv (7, 1, R),
G_x (6, 1, R), G_v (1, 1, R), each C order, then delta_hat (7).

Compiled on first use with ``cache=True`` (machine code in ``__pycache__``; a fresh environment compiles once,
:func:`compile_kernels`, over two processes). Kernels only other kernels call have no Python wrapper (less to
compile). The cache's plumbing is drake_afc.kernel_cache: each kernel compiles under a file lock, and the cached
versions are dropped when any source file of drake_afc.math differs from the one they were compiled from (numba
itself only checks a function's own file, and these kernels span several).
"""

from __future__ import annotations

import atexit
import contextlib
import time

import numpy as np

from drake_afc.kernel_cache import cache_directory, is_cached, locked, start_helper, stop_helper
from drake_afc.math import (
    compiled_chain,
    compiled_force_loop,
    compiled_law_step,
    compiled_layout,
    compiled_linalg,
    compiled_update,
)
from drake_afc.math.compiled_layout import (
    _CONSEQUENTS_PER_RULE,
    OUT_E,
    OUT_E_DOT,
    OUT_ETA,
    OUT_NU_R,
    OUT_NUDOT_R,
    OUT_R_E,
    OUT_S,
    OUT_SIZE,
    OUT_U,
    PARAM_SIZE,
    STATUS_FORCE_NOT_FINITE,
    STATUS_OK,
    STATUS_PREMISE_NOT_FINITE,
    PremiseKind,
    pack_parameters,
    set_joint2_reference,
    set_joint2_slope,
    set_layer_weights,
)
from drake_afc.math.compiled_chain import (
    chain_bias_and_gravity,
    chain_jacobian_and_mass,
    displaced_null_spaces,
)
from drake_afc.math.compiled_law_step import LawKinematics, NullSpaceDifferences, RuleBases, law_step
from drake_afc.math.compiled_linalg import (
    DECOMPOSITION_NOT_SPD,
    DECOMPOSITION_OK,
    DECOMPOSITION_SINGULAR,
    barrier_keeps_acceleration,
    barrier_leaves_torque,
    decomposition_values,
    null_space_values,
)
from drake_afc.math.compiled_force_loop import force_loop_tick, normal_motion_rates
from drake_afc.math.compiled_update import tick_normalise, weight_rates

__all__ = [
    "OUT_SIZE", "OUT_U", "OUT_S", "OUT_NU_R", "OUT_NUDOT_R", "OUT_E", "OUT_E_DOT", "OUT_R_E", "OUT_ETA",
    "PARAM_SIZE", "PremiseKind",
    "STATUS_OK", "STATUS_PREMISE_NOT_FINITE", "STATUS_FORCE_NOT_FINITE",
    "DECOMPOSITION_OK", "DECOMPOSITION_SINGULAR", "DECOMPOSITION_NOT_SPD",
    "pack_parameters", "set_joint2_reference", "set_joint2_slope", "set_layer_weights", "null_space_values",
    "decomposition_values", "barrier_leaves_torque", "barrier_keeps_acceleration", "law_step", "LawKinematics",
    "NullSpaceDifferences", "RuleBases", "weight_rates",
    "tick_normalise", "chain_jacobian_and_mass", "displaced_null_spaces", "chain_bias_and_gravity",
    "force_loop_tick", "normal_motion_rates", "compile_kernels", "ensure_adapter_compiled", "ensure_compiled",
    "ensure_compiled_for_ticks", "ensure_force_loop_compiled", "start_compiling",
]

_KERNEL_MODULES = (compiled_layout, compiled_linalg, compiled_chain, compiled_law_step, compiled_update,
                   compiled_force_loop)
_CACHE_DIRECTORY = cache_directory(law_step)  # where the kernels' locks are (beside numba's cache)
# the cache's plumbing, named here so that a test can replace it
_is_cached = is_cached
_stop_compile_helper = stop_helper


def _kernel(name: str):
    """The @njit dispatcher ``name`` of the kernel modules."""
    for module in _KERNEL_MODULES:
        if hasattr(module, name):
            return getattr(module, name)
    raise KeyError(f"no kernel named {name!r}")


def _start_compile_helper(names: tuple):
    """A process that compiles ``names`` into numba's cache (drake_afc.kernel_cache.start_helper)."""
    return start_helper(f"from drake_afc.math import compiled_law; compiled_law._compile_named({names!r})")



# ---------------------------------------------------------------------------------------------------------
# Compilation
# ---------------------------------------------------------------------------------------------------------
def compile_kernels(parallel: bool = True, ticks: bool = False) -> float:
    """Compiles (or loads from the on-disk cache) every kernel for the argument types the controller uses, and
    returns the wall time (s). Raises RuntimeError naming the kernel on a compile failure (no silent fallback).

    numba compiles one machine-code version per argument type, and a read-only array (a Drake output's view, the
    premise's rule centres) is another type than a writable one: the arrays below are read-only where the
    controller of the default scenario passes read-only ones, so that its run loads this version rather than
    compiling law_step (the largest kernel, ~60 % of the compile time) a second time.

    With ``parallel`` and no cached law_step (the first run after an install), a helper process compiles
    law_step into the cache while this one compiles the other kernels, then this one loads law_step: numba's
    compiler holds a process-wide lock, so a second process is the only way to use a second core. The per-kernel
    file locks make either order safe; if the helper fails, this process compiles law_step itself. Without
    ``ticks`` (a continuous run) this side compiles the continuous force loop's kernel too
    (ensure_adapter_compiled); with ``ticks`` (a sampled adaptive law will run, which never calls it) and the helper
    still at work when this side is done, it compiles the sampled law's kernels (ensure_compiled_for_ticks) in the
    time it would wait.
    """
    global _tick_kernels_ready, _early_helper
    start = time.perf_counter()
    helper, _early_helper = _early_helper, None  # start_compiling's, if it started one
    if helper is None and parallel and not _is_cached(law_step):
        helper = _start_compile_helper(_HELPER_KERNELS)
    try:
        if helper is None:
            _compile_named(tuple(_KERNEL_CALLS))
            if not ticks:
                ensure_adapter_compiled()
        else:  # law_step's last callees from this side, while the helper types its first ones
            _compile_law_step_callees()
            _compile_named(tuple(name for name in _KERNEL_CALLS if name not in _HELPER_KERNELS))
            if not ticks:
                ensure_adapter_compiled()
            elif helper.poll() is None:  # this side would wait for the helper: the sampled law's meanwhile
                _compile_named(_TICK_KERNEL_CALLS)
                _tick_kernels_ready = True
            _compile_named(_HELPER_KERNELS)  # law_step last: by then the helper has it in the cache
    finally:
        if helper is not None:
            _stop_compile_helper(helper)
    return time.perf_counter() - start


def _kernel_calls() -> dict:
    """One call per kernel with the argument types the controller passes, law_step last."""
    R = 2
    J = np.asfortranarray(np.eye(6, 7))
    M = np.asfortranarray(np.eye(7))
    Z, Z_bar, J_bar = np.zeros(7), np.zeros(7), np.zeros((7, 6))
    rotation = np.asfortranarray(np.eye(3))
    desired = np.zeros(19)
    desired[3] = 1.0
    x = np.zeros(_CONSEQUENTS_PER_RULE * R + 7)
    centres, inv_widths = np.zeros((R, 7)), np.ones((R, 7))
    phis, out = np.zeros((2, R)), np.zeros(OUT_SIZE)
    params = pack_parameters(sliding_slope=np.ones(6), damping=np.ones(7), posture_gain=np.ones(7), q_ref=np.zeros(7),
                             q_min=-np.ones(7), q_max=np.ones(7), joint2_reference=0.0, joint2_gain=1.0,
                             joint2_min_abs_z=0.1, joint_limit_gain=1.0, boundary_layer=0.05,
                             damping_rate_limit=1000.0, null_mode=0, robust_shape=0,
                             premise_kind=int(PremiseKind.TUBE))
    zeros7 = np.zeros(7)
    position, centres_b = _read_only(np.zeros(3)), _read_only(np.zeros((R, 14)))
    centres = _read_only(centres)
    frames = np.zeros((7, 2, 3, 4))
    frames[:, :, :, :3] = np.eye(3)
    axes = np.zeros((7, 3))
    axes[:, 2] = 1.0
    tool = np.ascontiguousarray(np.eye(3, 4))
    chain = (frames, axes, tool, np.zeros((7, 6, 6)), np.ones(7))  # a SerialChain's arrays (M = I here)
    return {
        "weight_rates": lambda: weight_rates(x, phis, np.zeros(7), zeros7, zeros7, np.ones((5, 7)), 0.0, zeros7,
                                             0.0, 0.0, 1.0, np.zeros(x.size)),
        "decomposition_values": lambda: decomposition_values(
            J, M, False, 1e-3, 1e-4, np.zeros((6, 7)), np.zeros((7, 7)), np.zeros((6, 6)), np.zeros((7, 6)),
            np.zeros(7), np.zeros(7), np.zeros(7)),
        "null_space_values": lambda: null_space_values(J, M, False, 1e-3, 1e-4, True, Z, Z_bar, J_bar),
        "barrier_leaves_torque": lambda: barrier_leaves_torque(np.eye(7), zeros7, zeros7, zeros7 + 1.0, 1.0,
                                                               np.ones((7, 7)), 0.0, zeros7, zeros7, np.ones((7, 7))),
        "barrier_keeps_acceleration": lambda: barrier_keeps_acceleration(np.eye(7), zeros7, zeros7, zeros7, zeros7,
                                                                         zeros7 + 1.0, 1.0),
        "set_layer_weights": lambda: set_layer_weights(np.zeros((6, 7)), np.eye(7), 0.0, 1.0, 1.0,
                                                       np.zeros(PARAM_SIZE)),
        "tick_normalise": lambda: tick_normalise(zeros7 + 1.0, 1000.0, 100.0, np.eye(6), np.zeros((5, 7)), phis,
                                                 zeros7, zeros7, 1.0, 1e-3, np.zeros(x.size), np.zeros((7, 7))),
        "chain_jacobian_and_mass": lambda: chain_jacobian_and_mass(
            zeros7, *chain, np.empty((6, 7), order="F"), np.empty((7, 7), order="F"), np.empty((3, 4), order="F")),
        "displaced_null_spaces": lambda: displaced_null_spaces(
            zeros7, zeros7, 1e-6, True, *chain, False, 1e-3, 1e-4, True, Z, Z_bar, J_bar, np.zeros(7), np.zeros(7),
            np.zeros((7, 6))),
        "chain_bias_and_gravity": lambda: chain_bias_and_gravity(zeros7, zeros7, *chain[:4],
                                                                 np.array([0.0, 0.0, -9.81]), np.zeros(7),
                                                                 np.zeros(7)),
        "normal_motion_rates": lambda: normal_motion_rates(
            0.0, np.zeros(4), _read_only(np.zeros(3)), 1.0, np.zeros(6), desired.copy(), np.zeros(3),
            np.zeros((7, 6)), np.zeros(7), np.zeros(1, dtype=compiled_force_loop.FORCE_LOOP_PARAMETERS), np.zeros(19),
            np.zeros(5), np.zeros(4)),
        "force_loop_tick": lambda: force_loop_tick(
            0.0, _read_only(np.zeros(4)), _read_only(np.zeros(3)), 1.0, np.zeros(6), desired.copy(), np.zeros(3),
            np.zeros((7, 6)), np.zeros(7), np.zeros(1, dtype=compiled_force_loop.FORCE_LOOP_PARAMETERS), np.zeros(19),
            np.zeros(5), np.zeros(4), np.zeros(3)),
        "law_step": lambda: law_step(
            0.0, LawKinematics(zeros7, zeros7, position, rotation, np.zeros(6), 0.0, Z, Z_bar, J_bar, 1.0, np.eye(6),
                               1.0),
            NullSpaceDifferences(Z, Z_bar, J_bar, Z, Z_bar, J_bar, 0.0), desired, np.zeros(6), True, x, 0.0, 0.0,
            params, RuleBases(centres, inv_widths, centres_b, np.ones((R, 14))), phis, out),
    }


# The law's and the projector's kernels, which continuous and sampled runs both call
_KERNEL_CALLS = ("weight_rates", "decomposition_values", "null_space_values", "barrier_leaves_torque",
                 "barrier_keeps_acceleration", "chain_bias_and_gravity", "chain_jacobian_and_mass",
                 "displaced_null_spaces", "law_step")
# What the compile helper compiles, in this order, while this process compiles the others: the chain's kernels, then
# law_step (the largest). Both sides take about as long on a cold cache whichever kind of run follows (the
# continuous adapter's or the sampled law's kernels are this side's; benchmarks/bench_compile.py has each one's
# cost). This process loads the helper's at the end of compile_kernels, which ends the helper.
_HELPER_KERNELS = ("chain_jacobian_and_mass", "displaced_null_spaces", "law_step")
# The continuous force loop's kernel (TrajectoryAdapter), compiled by ensure_adapter_compiled: a sampled run never
# calls it (its force loop is force_loop_tick)
_ADAPTER_KERNEL_CALLS = ("normal_motion_rates",)
# Kernels only a sampled controller calls, compiled by ensure_compiled_for_ticks (not on the continuous path: a cold
# compile of tick_normalise costs ~2 s); a sampled force loop's kernel (ensure_force_loop_compiled) among them
_TICK_KERNEL_CALLS = ("tick_normalise", "set_layer_weights", "force_loop_tick")


def _law_step_callee_signatures() -> dict:
    """The argument types law_step passes to its last three callees (a test checks them against a cold compile
    of law_step: a wrong type here costs only one superfluous compile)."""
    from numba import types

    c1, c2 = types.float64[::1], types.float64[:, ::1]
    c2_read_only = types.Array(types.float64, 2, "C", readonly=True)
    f8 = types.float64
    return {
        "_rate_limited_damping_force": (c1, f8, f8, c2, c1, c1),
        "_firing_strengths": (c1, c2_read_only, c2, c1, c1),
        "_limit_null_reference": (f8, f8, c1, c1, c2, c2, c2, f8, c1, f8, c1),
    }


def _compile_law_step_callees() -> None:
    for name, signature in _law_step_callee_signatures().items():
        with _naming_failures(name):
            _kernel(name).compile(signature)


def _compile_named(names: tuple) -> None:
    calls = _kernel_calls()
    for name in names:
        with _naming_failures(name):
            calls[name]()



@contextlib.contextmanager
def _naming_failures(name: str):
    """numba's TypingError/LoweringError (or any other) as a RuntimeError that names the kernel."""
    try:
        yield
    except Exception as error:  # (the numpy reference is the tests' oracle, not a way to run the controller)
        raise RuntimeError(f"drake_afc.math.compiled_law: compiling the controller kernel {name} failed "
                           f"({type(error).__name__}: {error}); the controller has no other implementation at run "
                           f"time: check the numba version against pyproject.toml") from error




def _read_only(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array



for _module in _KERNEL_MODULES:  # every @njit dispatcher's compile under its file lock
    for _value in list(vars(_module).values()):
        if hasattr(_value, "py_func") and hasattr(_value, "compile"):
            locked(_value, _CACHE_DIRECTORY)


_compile_seconds = None  # wall time of this process's compile_kernels(), once it ran
_early_helper = None  # the helper start_compiling started, until compile_kernels takes it over


def start_compiling() -> None:
    """Starts compile_kernels' helper process now if the cache is cold (the first run after an install), so that it
    compiles while this process imports pydrake and builds its diagram; compile_kernels then takes it over. A no-op
    on a warm cache, after compile_kernels ran or once started. A process that ends without compile_kernels ends the
    helper at exit."""
    global _early_helper
    if _early_helper is not None or _compile_seconds is not None or _is_cached(law_step):
        return
    _early_helper = _start_compile_helper(_HELPER_KERNELS)
    if _early_helper is not None:
        atexit.register(_stop_early_helper)


def _stop_early_helper() -> None:
    global _early_helper
    if _early_helper is not None:
        _stop_compile_helper(_early_helper)
        _early_helper = None


_tick_kernels_ready = False


def ensure_compiled(ticks: bool = False) -> float:
    """compile_kernels() once per process (the controller and the projector share the kernels), with ``ticks`` the
    sampled law's kernels too (ensure_compiled_for_ticks); returns the time that first call took (s)."""
    global _compile_seconds
    if _compile_seconds is None:
        _compile_seconds = compile_kernels(ticks=ticks)
    if ticks:
        ensure_compiled_for_ticks()
    return _compile_seconds


def ensure_force_loop_compiled() -> None:
    """The sampled force loop's kernel (force_loop_tick) compiled or loaded from the cache, once per process (a
    sampled loop with any controller); a compile failure raises the RuntimeError of compile_kernels."""
    global _force_loop_ready
    if not (_force_loop_ready or _tick_kernels_ready):
        _compile_named(("force_loop_tick",))
        _force_loop_ready = True


_force_loop_ready = False


def ensure_adapter_compiled() -> None:
    """The continuous force loop's kernel (normal_motion_rates, TrajectoryAdapter's) compiled or loaded from the
    cache, once per process; compile_kernels does it for a continuous run, a TrajectoryAdapter's construction in any
    other process. A compile failure raises the RuntimeError of compile_kernels."""
    global _adapter_ready
    if not _adapter_ready:
        _compile_named(_ADAPTER_KERNEL_CALLS)
        _adapter_ready = True


_adapter_ready = False


def ensure_compiled_for_ticks() -> None:
    """The sampled law's kernels (tick_normalise, set_layer_weights, force_loop_tick) compiled or loaded from the
    cache, once per process; a compile failure raises the RuntimeError of compile_kernels."""
    global _tick_kernels_ready
    if not _tick_kernels_ready:
        _compile_named(_TICK_KERNEL_CALLS)
        _tick_kernels_ready = True
