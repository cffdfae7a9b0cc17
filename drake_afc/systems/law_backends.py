"""How the Theorem-1 controllers evaluate their law: a backend, chosen once when the law is built (the adaptive
controller's, and the oracle's with the model as its one rule: drake_afc.systems.oracle_controller).

Both backends have one interface (:class:`LawBackend`): ``evaluate`` the law at the inputs into the cache value,
read its ``task_force`` and ``sliding_vector``, write the update-law ``rates`` and give a ``law_evaluation``.

* :class:`CompiledLaw`: the law that runs, the fused numba kernels of drake_afc.math.compiled_law, for the built-in
  premises and NullSpaceRates: the controller's constants are packed once, the kernels write the law into a
  per-context workspace and the update-law rates straight into Drake's derivative buffer.
* :class:`NumpyLaw`: the reference, the readable functions of drake_afc.math (control_law, adaptive_law, premises),
  which tests/test_compiled_law.py compares the kernels with (they agree to rounding) and
  benchmarks/bench_controller.py times them against; ``backend="numpy"`` builds it.

:func:`make_law_backend` builds one; a premise or null-rate model the kernels do not cover is a TypeError, not a
silent switch to the reference.
"""

from __future__ import annotations

import logging
import math
from typing import NamedTuple, Protocol

import numpy as np

from drake_afc.math.adaptive_law import (
    JOINT2,
    TICK_GAIN_MARGIN,
    AdaptiveStateLayout,
    NullMode,
    NullReference,
    RobustShape,
    TaskReference,
    UpdateLaw,
    activation_ramp,
    adaptation_row_gains,
    control_force,
    fuzzy_estimates,
    joint2_slope_factor,
    model_feedforward,
    robust_layer_factor,
    robust_layer_weights,
    robust_term,
    tick_boundary_layer,
    tick_normalisation,
)
from drake_afc.math.control_law import ControlLaw, LawEvaluation
from drake_afc.math.fuzzy import GaussianRuleBase
from drake_afc.math.premises import TimePremise, TrajectoryTubePremise
from drake_afc.math.task_state import DesiredTaskState
from drake_afc.systems.null_space_rates import NullSpaceRates

_log = logging.getLogger(__name__)
_N0, _N2 = int(NullMode.N0), int(NullMode.N2)  # the compiled glue compares plain ints on the hot path

BACKENDS = ("compiled", "numpy")


class RobustLayer(NamedTuple):
    """The robust term's boundary layer phi (> 0, in the units of the sliding vector s) and shape ("tanh", "sat"
    or "sign"; adaptive_law.robust_term): the adaptive config's; any valid pair for a law whose robust gains are
    zero (the oracle)."""

    boundary_layer: float
    shape: str


class LawBackend(Protocol):
    """What the controller asks of a backend. ``cached`` is the controller's per-context "law" cache value (what
    ``new_workspace`` returned, filled by ``evaluate``)."""

    name: str

    def new_workspace(self):
        """The cache value each context clones (None: ``evaluate`` sets a new value each time)."""

    def evaluate(self, d, desired, wrench, t: float, x, value, hold_offset: float = 0.0) -> None:
        """The law at the Decomposition ``d``, the desired 19-vector, the wrench (6, or None: not compensated),
        time t (s), the adaptive state x (read only) and the N2 hold target's offset (rad), into the
        AbstractValue ``value``."""

    def reference_velocity(self, cached) -> np.ndarray:
        """nu_r (7): the final task and null reference velocity."""

    def task_force(self, cached) -> tuple[np.ndarray, bool]:
        """[F_x; F_n] (7) and whether it is finite."""

    def sliding_vector(self, cached) -> np.ndarray:
        """s (7)."""

    def rates(self, cached, x, ramp: float, out: np.ndarray) -> None:
        """d/dt of the adaptive state x times the adaptation ``ramp`` (0: the weights are held) into ``out``."""

    def prepare_for_ticks(self) -> None:
        """Readies what normalise_for_tick needs (the compiled backend: its kernel), at construction."""

    def normalise_for_tick(self, cached, d, ramp: float, period: float, rates: np.ndarray) -> None:
        """The sampled law's step: the consequents' rows of ``rates`` mixed in place by the tick normalisation P
        (adaptive_law.tick_normalisation with the damping at the Decomposition ``d`` and the laws' gains on s at
        this evaluation times ``ramp``; ``period`` h, s)."""

    def regressors(self, cached) -> tuple[tuple[np.ndarray, ...], np.ndarray, np.ndarray]:
        """The five estimators' firing strengths (ESTIMATOR_SPECS order), nu_r (7) and nudot_r (7) of the
        evaluation: what the update laws multiply s by (adaptive_law.adaptation_row_gains)."""

    def law_evaluation(self, cached, x) -> LawEvaluation:
        """The evaluation as a LawEvaluation (diagnostics)."""


def check_backend(name: str) -> None:
    """Raises ValueError unless ``name`` is one of BACKENDS."""
    if name not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(map(repr, BACKENDS))}, got {name!r}")


def make_law_backend(name: str, law: ControlLaw, premise, update: UpdateLaw, layout: AdaptiveStateLayout,
                     robust: RobustLayer) -> LawBackend:
    """The backend ``name``: "compiled" (the law that runs; TypeError for a premise or null-rate model the kernels do
    not cover, :func:`compiled_path_supports`) or "numpy" (the reference the tests compare it with)."""
    check_backend(name)
    if name == "numpy":
        return NumpyLaw(law, premise, update, layout, robust)
    if not compiled_path_supports(premise, law.null_rates):
        raise TypeError(f"the adaptive law's kernels cover a TimePremise or a TrajectoryTubePremise on 7 joints "
                        f"(7 and 14 inputs) with a NullSpaceRates or none, not a {type(premise).__name__} with a "
                        f"{type(law.null_rates).__name__}")
    return CompiledLaw(law, premise, update, layout, robust)


def tick_normalisation_at(law: ControlLaw, update: UpdateLaw, regressors, d, ramp: float,
                          period: float) -> np.ndarray:
    """P (7x7) of adaptive_law.tick_normalisation at an evaluation: the laws' gains on s (``regressors`` as
    LawBackend.regressors, times ``ramp``) against the damping at the Decomposition ``d``; ``period`` h (s)."""
    c = ramp * adaptation_row_gains(update.gain_table, *regressors)
    return tick_normalisation(c, law.damping_matrix(d), period)


def normalise_for_tick(law: ControlLaw, update: UpdateLaw, regressors, d, ramp: float, period: float,
                       rates: np.ndarray) -> None:
    """The reference of LawBackend.normalise_for_tick (numpy): :func:`tick_normalisation_at`, then
    UpdateLaw.normalise."""
    update.normalise(tick_normalisation_at(law, update, regressors, d, ramp, period), rates)


def boundary_layer_at(law: ControlLaw, boundary_layer: float, d, delta_hat: np.ndarray):
    """The robust term's boundary layer at the Decomposition ``d``: phi for the continuous law; for a sampled one
    (``law.control_period``) per row, widened where the slope delta_hat / phi would exceed the tick's share
    (adaptive_law.tick_boundary_layer, robust_layer_weights; the compiled backend: compiled_law.set_layer_weights)."""
    if law.control_period is None:
        return boundary_layer
    return tick_boundary_layer(boundary_layer, delta_hat,
                               robust_layer_weights(d.J, d.M_inv, d.damping, d.Lambda_v, law.control_period,
                                                    law.tick_design.robust))


class NumpyLaw:
    """The law from the numpy reference functions (the cache value is a LawEvaluation)."""

    name = "numpy"

    def __init__(self, law: ControlLaw, premise, update: UpdateLaw, layout: AdaptiveStateLayout,
                 robust: RobustLayer):
        self._law, self._premise, self._update, self._layout = law, premise, update, layout
        self._boundary_layer, self._robust_shape = robust.boundary_layer, robust.shape

    def new_workspace(self):
        return None

    def evaluate(self, d, desired, wrench, t: float, x, value, hold_offset: float = 0.0) -> None:
        law, layout = self._law, self._layout
        task, null, nu_r, nudot_r, s = law.references(d, DesiredTaskState.unpack(desired), t, hold_offset)
        x = np.array(x, dtype=float)  # the evaluation keeps it: a copy of the state
        thetas, delta_hat = layout.thetas(x), x[layout.robust_slice]
        phis = self._premise.strengths(t, d.q, d.qdot)
        estimates = fuzzy_estimates(thetas, phis)
        u = control_force(model_feedforward(*estimates, nu_r, nudot_r), s, law.damping, wrench,
                          robust_term(delta_hat, s, boundary_layer_at(law, self._boundary_layer, d, delta_hat),
                                      self._robust_shape),
                          law.task_damping_matrix(d))
        value.set_value(LawEvaluation(task, null, nu_r, nudot_r, s, u, phis, x, delta_hat, estimates, d.is_damped))

    def task_force(self, cached: LawEvaluation) -> tuple[np.ndarray, bool]:
        u = cached.task_force
        return u, bool(np.isfinite(u).all())

    def sliding_vector(self, cached: LawEvaluation) -> np.ndarray:
        return cached.s

    def reference_velocity(self, cached: LawEvaluation) -> np.ndarray:
        return cached.nu_r

    def rates(self, cached: LawEvaluation, x, ramp: float, out: np.ndarray) -> None:
        if ramp > 0.0:
            self._update.rates(cached.state, cached.phis, cached.s, cached.nudot_r, cached.nu_r, out)
            if ramp < 1.0:
                out *= ramp
        else:
            out[:] = 0.0

    def regressors(self, cached: LawEvaluation):
        return cached.phis, cached.nu_r, cached.nudot_r

    def prepare_for_ticks(self) -> None:
        pass

    def normalise_for_tick(self, cached: LawEvaluation, d, ramp: float, period: float, rates: np.ndarray) -> None:
        normalise_for_tick(self._law, self._update, self.regressors(cached), d, ramp, period, rates)

    def law_evaluation(self, cached: LawEvaluation, x) -> LawEvaluation:
        return cached


def _compiled_kernels():
    """drake_afc.math.compiled_law, its kernels compiled (or loaded from numba's on-disk cache) once per process."""
    from drake_afc.math import compiled_law

    seconds = compiled_law.ensure_compiled()
    _log.debug("controller kernels ready (first compile/load %.2f s)", seconds)
    return compiled_law


def compiled_path_supports(premise, null_rates) -> bool:
    """Whether the compiled kernels cover this premise and null-rate model (the built-in premises of
    docs/method.md (Control law) and NullSpaceRates)."""
    premise_ok = type(premise) in (TimePremise, TrajectoryTubePremise)
    if premise_ok and type(premise) is TrajectoryTubePremise:
        premise_ok = premise.position_rules.num_inputs == 7 and premise.state_rules.num_inputs == 14
    return premise_ok and (null_rates is None or type(null_rates) is NullSpaceRates)


def _full_inverse_widths(rule_base: GaussianRuleBase) -> np.ndarray:
    """1/sigma as an (R, p) array (the same division GaussianRuleBase does, so the same bits)."""
    return np.ascontiguousarray(np.broadcast_to(1.0 / rule_base.widths, rule_base.centres.shape))


class _LawWorkspace:
    """Per-context buffers of the compiled law (the controller's cache value): the law's output and
    intermediates (drake_afc.math.compiled_law.OUT_* layout), the firing strengths, the null-space values at the
    displaced configurations, whether the inverse was damped."""

    def __init__(self, num_rules: int, out_size: int):
        from drake_afc.math.compiled_law import OUT_NU_R, OUT_NUDOT_R, OUT_S, OUT_U

        self.out = np.zeros(out_size)
        # views (made once: slicing costs ~0.2 us a call)
        self.u, self.s = self.out[OUT_U:OUT_U + 7], self.out[OUT_S:OUT_S + 7]
        self.nu_r, self.nudot_r = self.out[OUT_NU_R:OUT_NU_R + 7], self.out[OUT_NUDOT_R:OUT_NUDOT_R + 7]
        self.phis = np.zeros((2, num_rules))
        self.Z_hi, self.Z_bar_hi, self.J_bar_hi = np.zeros(7), np.zeros(7), np.zeros((7, 6))
        self.Z_lo, self.Z_bar_lo, self.J_bar_lo = np.zeros(7), np.zeros(7), np.zeros((7, 6))
        self.Z_xi, self.Z_bar_xi, self.J_bar_xi = np.zeros(7), np.zeros(7), np.zeros((7, 6))  # along Z
        self.Z_xi_lo, self.Z_bar_xi_lo, self.J_bar_xi_lo = np.zeros(7), np.zeros(7), np.zeros((7, 6))
        self.status = 0  # compiled_law.STATUS_*
        self.damped = False  # whether the projector's inverse was damped at the evaluation (LawEvaluation.damped)

    def __deepcopy__(self, memo):  # Drake clones the cache value per context: fresh buffers, same sizes
        return _LawWorkspace(self.phis.shape[1], self.out.size)


class CompiledLaw:
    """The law from the compiled kernels (the cache value is a _LawWorkspace)."""

    name = "compiled"

    def __init__(self, law: ControlLaw, premise, update: UpdateLaw, layout: AdaptiveStateLayout,
                 robust: RobustLayer):
        k = _compiled_kernels()
        self._k = k
        self._law = law
        self._premise = premise
        self._update = update
        self._tick_P = np.zeros((7, 7))  # tick_normalise's P (written, not read)
        self._layout = layout
        self._null_mode = int(law.null_mode)
        rates = law.null_rates
        self._rates = rates
        self._chain = None
        self._sampled, self._yields_hold = law.control_period is not None, law.yields_hold
        self._activation = tuple(law.joint2_activation) if self._null_mode == _N2 else None
        if rates is not None:
            self._jacobian_and_mass = rates.drake_jacobian_and_mass
            self._chain = rates.chain  # the displaced evaluations in one kernel call where it is a serial chain
            self._step, self._central = rates.step, rates.scheme == "central"
            self._unit = rates.null_scaling == "unit"
            self._threshold, self._max_damping = rates.singular_threshold, rates.max_damping
        q_min = law.q_min if law.q_min is not None else np.zeros(7)  # read by the joint-limit reference only
        q_max = law.q_max if law.q_max is not None else np.ones(7)
        # the sampled law's boundary-layer weights are this factor times each row's inverse inertia (per tick)
        self._layer_factor = (robust_layer_factor(law.control_period, law.tick_design.robust)
                              if law.control_period is not None else 0.0)
        # ... and N2's damping of its division by Z_2 this factor times |dZ_2/dxi| (adaptive_law.tick_joint2_min_abs_z)
        self._joint2_slope_factor = (joint2_slope_factor(law.control_period, law.tick_design.joint2)
                                     if law.control_period is not None else 0.0)
        if isinstance(premise, TimePremise):
            premise_kind = k.PremiseKind.TIME
            rules_a = rules_b = premise.rule_base
        else:
            premise_kind = k.PremiseKind.TUBE
            rules_a, rules_b = premise.position_rules, premise.state_rules
        governed = law.speed_limits is not None
        self._params = k.pack_parameters(
            sliding_slope=law.sliding_slope, damping=law.damping, posture_gain=law.posture_gain, q_ref=law.q_ref,
            q_min=q_min, q_max=q_max, joint2_reference=law.joint2_reference, joint2_gain=law.joint2_gain,
            joint2_min_abs_z=law.joint2_min_abs_z, joint_limit_gain=law.joint_limit_gain,
            boundary_layer=robust.boundary_layer, damping_rate_limit=law.damping_rate_limit,
            speed_weights=law.speed_weights, damping_rate_floor=law.damping_rate_floor,
            speed_limits=law.speed_limits if governed else 1.0, speed_band=law.speed_band, governed=governed,
            null_mode=self._null_mode, robust_shape=int(RobustShape[robust.shape.upper()]),
            premise_kind=int(premise_kind))
        self._rules = k.RuleBases(np.ascontiguousarray(rules_a.centres), _full_inverse_widths(rules_a),
                                  np.ascontiguousarray(rules_b.centres), _full_inverse_widths(rules_b))
        self._gains = update.gain_table  # gamma_k rho_i per estimator row, (5, 7)
        self._sigma, self._robust_rates = update.sigma, update.robust_rates
        self._dead_zone, self._leakage = update.dead_zone, update.robust_leakage
        self._compensate = law.compensate_contact_wrench
        self._no_wrench = np.zeros(6)

    def new_workspace(self) -> _LawWorkspace:
        return _LawWorkspace(self._layout.num_rules, self._k.OUT_SIZE)

    def _null_space_at(self, q, with_jbar, Z, Z_bar, J_bar):
        """Z, Zbar (, Jbar) of the nominal model at q into the buffers (NullSpaceRates.evaluate)."""
        J_drake, M = self._jacobian_and_mass(q)
        w = self._k.null_space_values(J_drake, M, self._unit, self._threshold, self._max_damping, with_jbar,
                                      Z, Z_bar, J_bar)
        if w < 1e-12:  # singular J (SVD null vector) or a matrix that is not positive definite: the reference
            self._reference_null_space(q, with_jbar, Z, Z_bar, J_bar)

    def _reference_null_space(self, q, with_jbar, Z, Z_bar, J_bar):
        values = self._rates.evaluate(q, with_jbar)  # raises numpy.linalg.LinAlgError for a matrix not SPD
        Z[:], Z_bar[:] = values[0], values[1]
        if with_jbar:
            J_bar[:] = values[2]

    def _displaced(self, q, direction, h, central, with_jbar, hi, lo):
        """(Z, Zbar, Jbar) of the nominal model at q + h ``direction`` into the buffers ``hi`` and, with
        ``central``, at q - h ``direction`` into ``lo``: one kernel call where the model is a serial chain."""
        chain = self._chain
        if chain is None:
            self._null_space_at(q + h * direction, with_jbar, *hi)
            if central:
                self._null_space_at(q - h * direction, with_jbar, *lo)
            return
        w_hi, w_lo = self._k.displaced_null_spaces(
            q, direction, h, central, chain.frames, chain.axes, chain.tool, chain.inertias, chain.reflected,
            self._unit, self._threshold, self._max_damping, with_jbar, *hi, *lo)
        if w_hi < 1e-12:
            self._reference_null_space(q + h * direction, with_jbar, *hi)
        if central and w_lo < 1e-12:
            self._reference_null_space(q - h * direction, with_jbar, *lo)

    def _joint2_slope(self, d, ws: _LawWorkspace) -> float:
        """dZ_2/dxi (ControlLaw.joint2_slope_along_self_motion): the null rates' difference of Z_2 along Z (forward,
        or central with the central scheme)."""
        length = math.sqrt(d.Z.dot(d.Z))
        if length < 1e-12:
            return 0.0
        h = self._step / length
        self._displaced(d.q, d.Z, h, self._central, False, (ws.Z_xi, ws.Z_bar_xi, ws.J_bar_xi),
                        (ws.Z_xi_lo, ws.Z_bar_xi_lo, ws.J_bar_xi_lo))
        plus = ws.Z_xi[JOINT2]
        if self._central:
            return (plus - ws.Z_xi_lo[JOINT2]) * (0.5 / h)
        return (plus - d.Z[JOINT2]) * (1.0 / h)

    def evaluate(self, d, desired, wrench, t: float, x, value, hold_offset: float = 0.0) -> None:
        ws = value.get_mutable_value()
        law, mode, params = self._law, self._null_mode, self._params
        if self._sampled:  # the robust term's per-row boundary layer (boundary_layer_at)
            self._k.set_layer_weights(d.J, d.M_inv, d.damping, d.Lambda_v, self._layer_factor, params)
        if self._yields_hold:
            self._k.set_joint2_reference(params, law.joint2_reference + hold_offset)
        beta = beta_dot = 0.0
        if mode == _N2:  # blended in from N1 over the activation window
            beta, beta_dot = activation_ramp(t, *self._activation)
        q, qdot, Z, Z_bar, J_bar = d.q, d.qdot, d.Z, d.Z_bar, d.J_bar
        if beta > 0.0 and self._sampled:
            self._k.set_joint2_slope(params, self._joint2_slope_factor * abs(self._joint2_slope(d, ws)))
        Z_hi, Z_bar_hi, J_bar_hi = Z_lo, Z_bar_lo, J_bar_lo = Z, Z_bar, J_bar
        scale = 0.0
        if mode != _N0:
            # |qdot| as np.linalg.norm computes it (sqrt of the dot product): the same h as NullSpaceRates.rates
            speed = math.sqrt(qdot.dot(qdot))
            if speed >= 1e-12:
                with_jbar = mode == _N2 and (beta > 0.0 or law.speed_weights is not None)
                h = self._step / speed
                Z_hi, Z_bar_hi, J_bar_hi = ws.Z_hi, ws.Z_bar_hi, ws.J_bar_hi
                lo = ws.Z_lo, ws.Z_bar_lo, ws.J_bar_lo
                self._displaced(q, qdot, h, self._central, with_jbar, (Z_hi, Z_bar_hi, J_bar_hi), lo)
                if self._central:
                    Z_lo, Z_bar_lo, J_bar_lo = lo
                    scale = 0.5 / h
                else:
                    scale = 1.0 / h
        use_wrench = self._compensate and wrench is not None
        k = self._k
        ws.status = k.law_step(
            t, k.LawKinematics(q, qdot, d.position, d.rotation, d.task_velocity, d.null_velocity, Z, Z_bar, J_bar,
                               d.Lambda_v, np.ascontiguousarray(d.Lambda_x), d.manipulability),
            k.NullSpaceDifferences(Z_hi, Z_bar_hi, J_bar_hi, Z_lo, Z_bar_lo, J_bar_lo, scale), desired,
            wrench if use_wrench else self._no_wrench, use_wrench, x, beta, beta_dot, params, self._rules, ws.phis,
            ws.out)
        ws.damped = d.damping > 0.0
        if ws.status == self._k.STATUS_PREMISE_NOT_FINITE:
            self._premise.strengths(t, d.q, d.qdot)  # raises the reference's ValueError naming the input
            raise ValueError(f"premise input not finite at t={t}")

    def task_force(self, ws: _LawWorkspace) -> tuple[np.ndarray, bool]:
        return ws.u, ws.status == self._k.STATUS_OK

    def sliding_vector(self, ws: _LawWorkspace) -> np.ndarray:
        return ws.s

    def reference_velocity(self, ws: _LawWorkspace) -> np.ndarray:
        return ws.nu_r

    def rates(self, ws: _LawWorkspace, x, ramp: float, out) -> None:
        self._k.weight_rates(x, ws.phis, ws.s, ws.nu_r, ws.nudot_r, self._gains, self._sigma, self._robust_rates,
                             self._dead_zone, self._leakage, ramp, out)

    def regressors(self, ws: _LawWorkspace):
        phi_a, phi_b = ws.phis[0], ws.phis[1]
        return (phi_a, phi_b, phi_b, phi_a, phi_a), ws.nu_r, ws.nudot_r

    def prepare_for_ticks(self) -> None:
        self._k.ensure_compiled_for_ticks()

    def normalise_for_tick(self, ws: _LawWorkspace, d, ramp: float, period: float, rates: np.ndarray) -> None:
        law = self._law
        if not self._k.tick_normalise(law.damping, law.damping_rate_limit, law.damping_rate_floor,
                                      np.ascontiguousarray(d.Lambda_x), self._gains, ws.phis, ws.nu_r,
                                      ws.nudot_r, ramp, period / TICK_GAIN_MARGIN, rates, self._tick_P):
            # a matrix that is not positive definite: the reference raises numpy.linalg.LinAlgError naming it
            normalise_for_tick(law, self._update, self.regressors(ws), d, ramp, period, rates)

    def law_evaluation(self, ws: _LawWorkspace, x) -> LawEvaluation:
        """The workspace as a LawEvaluation (copies; not the hot path)."""
        k, o = self._k, ws.out.copy()
        nu_r, nudot_r, s = o[k.OUT_NU_R:k.OUT_NU_R + 7], o[k.OUT_NUDOT_R:k.OUT_NUDOT_R + 7], o[k.OUT_S:k.OUT_S + 7]
        task = TaskReference(e=o[k.OUT_E:k.OUT_E + 6], e_dot=o[k.OUT_E_DOT:k.OUT_E_DOT + 6], eta=float(o[k.OUT_ETA]),
                             R_e=o[k.OUT_R_E:k.OUT_R_E + 9].reshape(3, 3), xdot_r=nu_r[:6], xddot_r=nudot_r[:6],
                             s_x=s[:6])
        phi_a, phi_b = ws.phis[0].copy(), ws.phis[1].copy()
        phis = (phi_a, phi_b, phi_b, phi_a, phi_a)
        x = np.array(x)
        return LawEvaluation(task, NullReference(float(nu_r[6]), float(nudot_r[6])), nu_r, nudot_r, s,
                             o[k.OUT_U:k.OUT_U + 7], phis, x, x[self._layout.robust_slice],
                             fuzzy_estimates(self._layout.thetas(x), phis), ws.damped)
