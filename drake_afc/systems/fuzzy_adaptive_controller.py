"""FuzzyAdaptiveController: the paper's Theorem-1 controller as a LeafSystem (on drake_afc.systems.task_null_law_system).

Both implement the same task/null-space law (docs/method.md (References and sliding vector), drake_afc.math.adaptive_law):

    [F_x; F_n] = A nudot_r + B_tx xdot_r + B_tv v_r + [G_x; G_v] - K s - [F_ext; 0] + robust,

``FuzzyAdaptiveController`` with the fuzzy estimates (docs/method.md (Control law)) whose consequents Theta and robust gains delta_hat are
its continuous state (integrated with the plant by the error-controlled integrator; the update laws (paper 19)–(paper 20)
are its time derivatives); ``OracleController`` with the exact nominal model of
:func:`drake_afc.math.task_space_dynamics.combined_model` and no adaptation (and no robust term), evaluated by the
same backend (the model as its one rule's consequents).

The null reference's rates along qdot come from :class:`drake_afc.systems.null_space_rates.NullSpaceRates`.
``FuzzyAdaptiveController`` evaluates its law with the fused numba kernels of :mod:`drake_afc.math.compiled_law`
(drake_afc.systems.law_backends); ``backend="numpy"`` builds it on the reference functions of drake_afc.math
instead, the oracle tests/test_compiled_law.py compares the kernels with. The kernels compile once after an install
(numba's on-disk cache keeps them; benchmarks/results/compile.md has what each costs).
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import BasicVector

from drake_afc.math.adaptive_law import (
    AdaptiveStateLayout,
    UpdateLaw,
    normalisation_period,
)
from drake_afc.math.control_law import ControlLaw, LawEvaluation
from drake_afc.math.weight_init import initial_adaptive_state
from drake_afc.systems.fuzzy_adaptive_controller_config import AdaptiveFuzzy
from drake_afc.systems.law_backends import RobustLayer, check_backend, make_law_backend, tick_normalisation_at
from drake_afc.systems.null_space_rates import NullSpaceRates
from drake_afc.systems.task_null_law_system import TaskNullLawSystem
from drake_afc.validation import validated


class LawValue:
    """Holds a backend's law evaluation outside a Drake cache (the interface of the AbstractValue a backend's
    ``evaluate`` writes into): the sampled loop's per-tick workspace."""

    __slots__ = ("_value",)

    def __init__(self, value=None):
        self._value = value

    def get_value(self):
        return self._value

    def get_mutable_value(self):
        return self._value

    def set_value(self, value) -> None:
        self._value = value


class FuzzyAdaptiveLaw:
    """Theorem 1 with the fuzzy estimates as a plain object (no Drake context): the law, its update laws and the
    backend that evaluates them (drake_afc.systems.law_backends), built once. :class:`FuzzyAdaptiveController` is
    its continuous LeafSystem; the sampled loop (drake_afc.systems.sampled_loop) runs :meth:`advance` once per
    tick. Arguments as FuzzyAdaptiveController's; ``control_period`` (s) makes the law the sampled one (the tick's
    damping caps, per-row boundary layer and N2 damping, docs/method.md "Sampled law") and enables :meth:`advance`;
    ``control_delay`` (s) designs it for that loop delay (ControlLaw.tick_design).
    """

    def __init__(self, config: AdaptiveFuzzy, premise, null_rates: NullSpaceRates | None, q_ref: np.ndarray,
                 initial_state: np.ndarray | None = None, joint2_reference: float | None = None,
                 control_period: float | None = None, backend: str = "compiled", govern_throughout: bool = False,
                 correction: tuple[float, float] | None = None, control_delay: float = 0.0):
        if control_period is not None and not (math.isfinite(control_period) and control_period > 0):
            raise ValueError(f"control_period must be > 0 s or None, got {control_period}")
        check_backend(backend)
        validated(config)
        self.config = config
        self.premise = premise
        self.control_period = control_period
        self.law = ControlLaw(config, q_ref, null_rates, joint2_reference, govern_throughout, correction,
                              control_period, control_delay)
        # the period the backend normalises the weight step with (its period / TICK_GAIN_MARGIN): h, or for a loop
        # delay the one that gives the delayed design's margin (adaptive_law.normalisation_period)
        self._normalisation_period = None if control_period is None else normalisation_period(
            control_period, self.law.adaptation_tick_margin)
        self.layout = AdaptiveStateLayout(config.premise.num_rules)
        gains, robust = config.adaptation, config.robust
        self.update_law = UpdateLaw(
            self.layout, [gains.gain_A_t, gains.gain_B_tx, gains.gain_B_tv, gains.gain_G_x, gains.gain_G_v],
            gains.row_scale, gains.sigma_modification, robust.gain_rate, robust.dead_zone, robust.leakage)
        self.backend = make_law_backend(backend, self.law, premise, self.update_law, self.layout,
                                        RobustLayer(robust.boundary_layer, robust.shape))
        if control_period is not None:
            self.backend.prepare_for_ticks()
        x0 = initial_adaptive_state(config, self.layout) if initial_state is None else np.array(
            initial_state, dtype=float)
        if x0.shape != (self.layout.size,):
            raise ValueError(f"initial_state must have {self.layout.size} entries, got {x0.shape}")
        self.x0 = x0
        self._rates = np.zeros(self.layout.size)  # the tick's rates, reused

    def evaluate(self, value, d, desired, wrench, t: float, x, hold_offset: float = 0.0) -> None:
        """The law at the Decomposition ``d``, the desired 19-vector, the wrench for the -F_ext feed-forward (6, or
        None), time t (s), the adaptive state x and N2's hold offset (rad), into ``value`` (an AbstractValue or a
        :class:`LawValue` holding :meth:`new_workspace`)."""
        if not self.law.compensate_contact_wrench:
            wrench = None
        self.backend.evaluate(d, desired, wrench, t, x, value, hold_offset)

    def new_workspace(self):
        return self.backend.new_workspace()

    def adaptation_factor(self, cached, guard_share: float = 0.0) -> float:
        """The factor on every adaptation gain at an evaluation: 1, 0 when not adapting or while the projector's
        inverse is damped, times 1 - ``guard_share`` (the share beta in [0, 1] of the torque that a fallback
        downstream commands: the singularity guard's ``singular_blend``; 0 without one)."""
        ramp = 1.0 if self.config.adaptation.enabled else 0.0
        if ramp > 0.0 and cached.damped:
            # Near a singularity the projector's inverse is damped: the task coordinates of Theorem 1 (J of full
            # rank) do not exist, and adapting on that data diverges (q = 0: torques ~1e6 N m within 0.7 s).
            # The weights are held until the decomposition is exact again.
            ramp = 0.0
        if ramp > 0.0 and guard_share > 0.0:
            # anti-windup: the fallback downstream commands the share beta of the torque
            ramp *= 1.0 - guard_share
        return ramp

    def tick_normalisation(self, cached, d, guard_share: float = 0.0) -> np.ndarray:
        """P (7x7) of the tick at an evaluation (adaptive_law.tick_normalisation, the numpy reference; the tick
        applies the backend's): the laws' gains on s (times :meth:`adaptation_factor`) against the damping at
        ``d``."""
        ramp = self.adaptation_factor(cached, guard_share)
        return tick_normalisation_at(self.law, self.update_law, self.backend.regressors(cached), d, ramp,
                                     self._normalisation_period)

    def advance(self, cached, d, x, out: np.ndarray, guard_share: float = 0.0) -> np.ndarray:
        """[Theta; delta_hat] one tick after ``x`` into ``out``: one forward-Euler step of the update laws at the
        evaluation ``cached`` (at ``d``), normalised so that the step is stable at this tick whatever the
        gains (adaptive_law.tick_normalisation; the identity where the continuous law's step is); ``guard_share``
        as for :meth:`adaptation_factor`."""
        ramp = self.adaptation_factor(cached, guard_share)
        rates = self._rates
        self.backend.rates(cached, x, ramp, rates)
        self.backend.normalise_for_tick(cached, d, ramp, self._normalisation_period, rates)
        np.add(x, self.control_period * rates, out=out)
        return out


class FuzzyAdaptiveController(TaskNullLawSystem):
    """Theorem 1: fuzzy estimates of the task/null-space model, robust terms and their update laws.

    .. pydrake_system::

        name: FuzzyAdaptiveController
        input_ports:
        - kinematics
        - desired_task_state
        - contact_wrench
        - hold_offset
        - singular_blend
        output_ports:
        - task_force
        - sliding_vector
        - hold_offset_rate

    * ``kinematics`` (abstract): the projector's Decomposition (nominal model at the measured state).
    * ``desired_task_state`` (19): pose, twist and acceleration of E in the world frame W
      (m, quaternion wxyz, m/s, rad/s, m/s^2, rad/s^2; layout in drake_afc.math.task_state).
    * ``contact_wrench`` (6): the environment's wrench on the robot at E, W, [force (N); moment (N m)].
    * ``task_force`` (7): [F_x; F_n] of (paper 16)–(paper 17): F_x = [force (N); moment (N m)] at E in W and the
      null-space force F_n, for the projector's ``task_force`` input.
    * ``sliding_vector`` (7): s = nu - nu_r = [v - v_r (m/s); w - w_r (rad/s); null velocity error]
      (diagnostics).
    * ``hold_offset`` (1, rad) in and ``hold_offset_rate`` (1, rad/s) out: N2's moving hold target
      (:class:`drake_afc.systems.task_null_law_system.TaskNullLawSystem`).
    * ``singular_blend`` (1, optional): the share beta in [0, 1] of this controller's torque that a fallback after
      it replaces (the singularity guard's output of that name); unconnected: 0 (no fallback).

    Continuous state (:class:`drake_afc.math.adaptive_law.AdaptiveStateLayout`): Theta of A_t, B_tx, B_tv, G_x,
    G_v (945 with R = 9) then delta_hat (7). Its time derivatives are (paper 20) (element form, optional
    sigma-modification) and (paper 19) (dead zone); zero when ``config.adaptation.enabled`` is false. A sampled loop
    (drake_afc.systems.sampled_loop) advances the same laws once per tick (:meth:`FuzzyAdaptiveLaw.advance`).

    One cache entry ("law") computes the references, firing strengths, estimates and the force once per
    context; the output and the derivatives both read it.

    ``backend``: "compiled" (default) evaluates the law with the fused numba kernels of
    drake_afc.math.compiled_law (benchmarks/bench_controller.py times both; a premise other than TimePremise/TrajectoryTubePremise runs the
    numpy path); "numpy" with the reference functions of drake_afc.math.adaptive_law. Both give the same numbers
    (tests/test_compiled_law.py).

    ``govern_throughout``: the reference speed governor acts at every manipulability (for a start inside the
    singular region, drake_afc.math.control_law.governs_throughout); fixed at construction, like every option.

    Behind a fallback (``singular_blend`` connected to drake_afc.systems.singularity_guard's) the update laws are
    scaled by 1 - beta, so the weights learn only in proportion to the torque they command. Without it the weights
    went on integrating the errors of the fallback's motion: held just above the guard's w_enter (beta ~ 1), the
    task force grew to 2.5e4 N in 0.1 s, and once blended back in it spun the arm past 50x its velocity limits
    (docs/faults.md, "Windup behind the guard"). Unconnected: the weights are held only where the projector's
    inverse is damped.
    """

    def __init__(self, core: FuzzyAdaptiveLaw):
        if not isinstance(core, FuzzyAdaptiveLaw) or core.control_period is not None:
            raise TypeError("FuzzyAdaptiveController wraps a continuous FuzzyAdaptiveLaw (control_period None; a "
                            "sampled law runs in drake_afc.systems.sampled_loop.SampledLoop)")
        super().__init__(core)
        # The continuous state is x / scale, so that the integrator's absolute error control allows scale x its
        # accuracy on the weights (AdaptiveFuzzy.adaptation.state_scale).
        self._state_scale = float(core.config.adaptation.state_scale)
        self._scaled_state = np.empty(core.x0.size)  # x = scale * (continuous state), reused
        self.DeclareContinuousState(BasicVector(core.x0 / self._state_scale))
        self._guard_share = self.DeclareVectorInputPort("singular_blend", 1)

    # --- accessors ---------------------------------------------------------------------------------------
    @property
    def layout(self) -> AdaptiveStateLayout:
        return self._core.layout

    @property
    def premise(self):
        return self._core.premise

    @property
    def update_law(self) -> UpdateLaw:
        """The update laws (paper 19)-(paper 20) with this controller's gains."""
        return self._core.update_law

    @property
    def control_period(self) -> None:
        """None: this system is the continuous-time law (a sampled loop runs FuzzyAdaptiveLaw.advance)."""
        return None

    @property
    def backend(self) -> str:
        """"compiled" when the numba kernels evaluate the law, else "numpy"."""
        return self._core.backend.name

    def initial_state(self) -> np.ndarray:
        return self._core.x0.copy()

    @property
    def state_scale(self) -> float:
        """The continuous state is [Theta; delta_hat] / state_scale; see AdaptiveFuzzy.adaptation.state_scale."""
        return self._state_scale

    def adaptive_state(self, context) -> np.ndarray:
        """[Theta; delta_hat] in ``context`` (the continuous state times state_scale)."""
        return self._state_scale * context.get_continuous_state_vector().CopyToVector()

    def set_adaptive_state(self, context, x) -> None:
        """Sets [Theta; delta_hat] = ``x`` in this system's ``context`` (the inverse of adaptive_state)."""
        x = np.asarray(x, dtype=float)
        if x.shape != (self.layout.size,):
            raise ValueError(f"x must have {self.layout.size} entries, got {x.shape}")
        context.SetContinuousState(x / self._state_scale)

    def evaluate_law(self, context) -> LawEvaluation:
        return self._core.backend.law_evaluation(self._cache.Eval(context), self.adaptive_state(context))

    # --- calculations ------------------------------------------------------------------------------------
    def _state_view(self, context) -> np.ndarray:
        """[Theta; delta_hat] in ``context``, read only: a view of the state, or of a reused buffer when scaled."""
        stored = context.get_continuous_state_vector().get_value()
        if self._state_scale == 1.0:
            return stored
        return np.multiply(stored, self._state_scale, out=self._scaled_state)

    def _calc_law(self, context, value):
        self._core.evaluate(value, self._kinematics.Eval(context), self._desired.Eval(context),
                            self._wrench.Eval(context), context.get_time(), self._state_view(context),
                            self.hold_offset(context))

    def DoCalcTimeDerivatives(self, context, derivatives):
        # d/dt [Theta; delta_hat]: the update laws, scaled by adaptation_factor, written in place
        out = derivatives.get_mutable_vector().get_mutable_value()
        cached = self._cache.Eval(context)
        share = self._guard_share.Eval(context)[0] if self._guard_share.HasValue(context) else 0.0
        ramp = self._core.adaptation_factor(cached, share)
        self._core.backend.rates(cached, self._state_view(context), ramp, out)
        if self._state_scale != 1.0:
            out /= self._state_scale
