"""FuzzyAdaptiveController: the paper's Theorem-1 controller as a LeafSystem (on drake_afc.systems.task_null_law_system).

Both implement the same task/null-space law (docs/method.md (References and sliding vector), drake_afc.math.adaptive_law):

    [F_x; F_n] = A nudot_r + B_tx xdot_r + B_tv v_r + [G_x; G_v] - K s - [F_ext; 0] + robust,

``FuzzyAdaptiveController`` with the fuzzy estimates (docs/method.md (Control law)) whose consequents Theta and robust gains delta_hat are
its continuous state (integrated with the plant by the error-controlled integrator; the update laws (paper 19)–(paper 20)
are its time derivatives); ``OracleController`` with the exact nominal model of
:func:`drake_afc.math.task_space_dynamics.combined_model` and no adaptation (and no robust term).

The null reference's rates along qdot come from :class:`drake_afc.systems.null_space_rates.NullSpaceRates`.
``FuzzyAdaptiveController`` evaluates its law through a backend chosen once at construction
(drake_afc.systems.law_backends): by default the fused numba kernels of :mod:`drake_afc.math.compiled_law`
(``backend="compiled"``); ``backend="numpy"`` runs the reference functions of drake_afc.math; a premise other than
the two built-in ones runs them too. The two agree to rounding (tests/test_compiled_law.py). The kernels compile
on the first controller of a process (~5-10 s in a fresh environment, then loaded from numba's cache in
__pycache__ in ~0.3 s).
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import BasicVector

from drake_afc.math.adaptive_law import (
    AdaptiveStateLayout,
    UpdateLaw,
    activation_ramp,
)
from drake_afc.math.control_law import ControlLaw, LawEvaluation
from drake_afc.math.smoothstep import singular_blend
from drake_afc.math.weight_init import initial_adaptive_state
from drake_afc.systems.fuzzy_adaptive_controller_config import AdaptiveFuzzy
from drake_afc.systems.law_backends import check_backend, make_law_backend, tick_normalisation_at
from drake_afc.systems.null_space_rates import NullSpaceRates
from drake_afc.systems.task_null_law_system import TaskNullLawSystem


class FuzzyAdaptiveController(TaskNullLawSystem):
    """Theorem 1: fuzzy estimates of the task/null-space model, robust terms and their update laws.

    .. pydrake_system::

        name: FuzzyAdaptiveController
        input_ports:
        - kinematics
        - desired_task_state
        - contact_wrench
        - hold_offset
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

    Continuous state (:class:`drake_afc.math.adaptive_law.AdaptiveStateLayout`): Theta of A_t, B_tx, B_tv, G_x,
    G_v (945 with R = 9) then delta_hat (7). Its time derivatives are (paper 20) (element form, optional
    sigma-modification) and (paper 19) (dead zone); zero when ``config.adapt`` is false. With ``sample_period``
    h the same state is discrete, advanced once per tick by h times those rates with the consequents' rows mixed by
    the tick normalisation P (drake_afc.math.adaptive_law.tick_normalisation), which keeps the step stable at the
    tick whatever the gains.

    One cache entry ("law") computes the references, firing strengths, estimates and the force once per
    context; the output and the derivatives both read it.

    ``backend``: "compiled" (default) evaluates the law with the fused numba kernels of
    drake_afc.math.compiled_law (~10x faster; a premise other than TimePremise/TrajectoryTubePremise runs the
    numpy path); "numpy" with the reference functions of drake_afc.math.adaptive_law. Both give the same numbers
    (tests/test_compiled_law.py).

    ``govern_throughout``: the reference speed governor acts at every manipulability (for a start inside the
    singular region, drake_afc.math.control_law.governs_throughout); fixed at construction, like every option.

    ``override_band`` (w_enter, w_leave), dimensionless manipulabilities: where a fallback after this controller
    (drake_afc.systems.singularity_guard with those thresholds) replaces a share beta(w) of its torque, the update
    laws are scaled by 1 - beta(w), so the weights learn only in proportion to the torque they command. Without it
    the weights went on integrating the errors of the fallback's motion: held at w just above w_enter (beta ~ 1),
    the task force grew to 2.5e4 N in 0.1 s, and once blended back in it spun the arm past 50x its velocity limits
    (docs/faults.md, "Windup behind the guard"). None: no fallback, the weights are held only where the
    projector's inverse is damped.
    """

    def __init__(self, config: AdaptiveFuzzy, premise, null_rates: NullSpaceRates | None, q_ref: np.ndarray,
                 initial_state: np.ndarray | None = None, joint2_reference: float | None = None,
                 sample_period: float | None = None, backend: str = "compiled", govern_throughout: bool = False,
                 correction: tuple[float, float] | None = None, override_band: tuple[float, float] | None = None):
        if sample_period is not None and not (math.isfinite(sample_period) and sample_period > 0):
            raise ValueError(f"sample_period must be > 0 s or None, got {sample_period}")
        if override_band is not None and not (0.0 <= override_band[0] < override_band[1]):
            raise ValueError(f"override_band must be (w_enter, w_leave) with 0 <= w_enter < w_leave, got "
                             f"{override_band}")
        check_backend(backend)
        config.validate()
        law = ControlLaw(config, q_ref, null_rates, joint2_reference, govern_throughout, correction, sample_period)
        layout = AdaptiveStateLayout(config.num_rules)
        update = UpdateLaw(
            layout, [config.gain_A_t, config.gain_B_tx, config.gain_B_tv, config.gain_G_x, config.gain_G_v],
            config.adaptation_row_scale, config.sigma_modification, config.robust_gain_rate, config.dead_zone,
            config.robust_leakage)
        self._update = update
        self._backend = make_law_backend(backend, config, law, premise, update, layout)
        if sample_period is not None:
            self._backend.prepare_for_ticks()
        super().__init__(self._backend.new_workspace())
        self._override_band = override_band
        self._config = config
        self._premise = premise
        self._law = law
        self._layout = layout
        x0 = initial_adaptive_state(config, self._layout) if initial_state is None else np.array(
            initial_state, dtype=float)
        if x0.shape != (self._layout.size,):
            raise ValueError(f"initial_state must have {self._layout.size} entries, got {x0.shape}")
        self._x0 = x0
        self._rates = np.zeros(self._layout.size)  # reused derivative buffer
        self._sample_period = sample_period
        # The continuous state is x / scale, so that the integrator's absolute error control allows scale x its
        # accuracy on the weights (AdaptiveFuzzy.weight_state_scale); the discrete state is x itself.
        self._state_scale = float(config.weight_state_scale) if sample_period is None else 1.0
        self._scaled_state = np.empty(x0.size)  # x = scale * (continuous state), reused
        if sample_period is None:
            self.DeclareContinuousState(BasicVector(x0 / self._state_scale))
        else:
            # A sampled controller (a real robot's 1 kHz loop): the weights are discrete state, advanced by one
            # normalised forward-Euler step of the same update laws at each tick (_advance_weights); nothing is
            # integrated between ticks.
            self._state_index = self.DeclareDiscreteState(x0)
            self.DeclarePeriodicDiscreteUpdateEvent(sample_period, 0.0, self._advance_weights)

    # --- accessors ---------------------------------------------------------------------------------------
    @property
    def config(self) -> AdaptiveFuzzy:
        return self._config

    @property
    def layout(self) -> AdaptiveStateLayout:
        return self._layout

    @property
    def premise(self):
        return self._premise

    @property
    def update_law(self) -> UpdateLaw:
        """The update laws (paper 19)-(paper 20) with this controller's gains."""
        return self._update

    @property
    def sample_period(self) -> float | None:
        """None for the continuous-time law; else the tick (s) of the sampled law's discrete weights."""
        return self._sample_period

    @property
    def backend(self) -> str:
        """"compiled" when the numba kernels evaluate the law, else "numpy"."""
        return self._backend.name

    def initial_state(self) -> np.ndarray:
        return self._x0.copy()

    @property
    def state_scale(self) -> float:
        """The continuous state is [Theta; delta_hat] / state_scale (1 when sampled); see weight_state_scale."""
        return self._state_scale

    def adaptive_state(self, context) -> np.ndarray:
        """[Theta; delta_hat] in ``context`` (continuous state times state_scale or, when sampled, discrete)."""
        if self._sample_period is None:
            return self._state_scale * context.get_continuous_state_vector().CopyToVector()
        return context.get_discrete_state(self._state_index).CopyToVector()

    def set_adaptive_state(self, context, x) -> None:
        """Sets [Theta; delta_hat] = ``x`` in this system's ``context`` (the inverse of adaptive_state)."""
        x = np.asarray(x, dtype=float)
        if x.shape != (self._layout.size,):
            raise ValueError(f"x must have {self._layout.size} entries, got {x.shape}")
        if self._sample_period is None:
            context.SetContinuousState(x / self._state_scale)
        else:
            context.SetDiscreteState(self._state_index, x)

    def evaluate_law(self, context) -> LawEvaluation:
        return self._backend.law_evaluation(self._cache.Eval(context), self.adaptive_state(context))

    # --- calculations ------------------------------------------------------------------------------------
    def _state_view(self, context) -> np.ndarray:
        """[Theta; delta_hat] in ``context``, read only: a view of the state, or of a reused buffer when scaled."""
        if self._sample_period is None:
            stored = context.get_continuous_state_vector().get_value()
            if self._state_scale == 1.0:
                return stored
            return np.multiply(stored, self._state_scale, out=self._scaled_state)
        return context.get_discrete_state(self._state_index).get_value()

    def _calc_law(self, context, value):
        self._backend.evaluate(self._kinematics.Eval(context), self._desired.Eval(context),
                               self._measured_wrench(context), context.get_time(), self._state_view(context), value,
                               self.hold_offset(context))

    def _reference_velocity(self, cached) -> np.ndarray:
        return self._backend.reference_velocity(cached)

    def _calc_task_force(self, context, output):
        u, finite = self._backend.task_force(self._cache.Eval(context))
        if not finite:
            raise RuntimeError(f"{type(self).__name__}: non-finite task_force {u} at t={context.get_time()}")
        output.SetFromVector(u)

    def _calc_sliding_vector(self, context, output):
        output.SetFromVector(self._backend.sliding_vector(self._cache.Eval(context)))

    def _adaptation_ramp(self, context, cached) -> float:
        """The factor on every adaptation gain at ``context``: the adaptation ramp, 0 when not adapting."""
        ramp = activation_ramp(context.get_time(), *self._config.adaptation_ramp)[0] if self._config.adapt else 0.0
        if ramp > 0.0 and cached.damped:
            # Near a singularity the projector's inverse is damped: the task coordinates of Theorem 1 (J of full
            # rank) do not exist, and adapting on that data diverges (q = 0: torques ~1e6 N m within 0.7 s).
            # The weights are held until the decomposition is exact again.
            ramp = 0.0
        if ramp > 0.0 and self._override_band is not None:
            # anti-windup: the fallback downstream commands the share beta of the torque
            ramp *= 1.0 - singular_blend(self._kinematics.Eval(context).manipulability, *self._override_band)
        return ramp

    def _weight_rates(self, context, out: np.ndarray) -> np.ndarray:
        """d/dt [Theta; delta_hat] at ``context`` into ``out``: the update laws, scaled by the adaptation ramp."""
        cached = self._cache.Eval(context)
        self._backend.rates(cached, self._state_view(context), self._adaptation_ramp(context, cached), out)
        return out

    def DoCalcTimeDerivatives(self, context, derivatives):
        if self._sample_period is not None:
            return  # no continuous state
        out = derivatives.get_mutable_vector().get_mutable_value()  # written in place
        self._weight_rates(context, out)
        if self._state_scale != 1.0:
            out /= self._state_scale

    def tick_normalisation(self, context) -> np.ndarray:
        """P (7x7) of this tick (adaptive_law.tick_normalisation, the numpy reference; the discrete update applies
        the backend's): the laws' gains on s at ``context`` (with the adaptation ramp) against the damping at the
        measured state."""
        cached = self._cache.Eval(context)
        return tick_normalisation_at(self._law, self._update, self._backend.regressors(cached),
                                     self._kinematics.Eval(context), self._adaptation_ramp(context, cached),
                                     self._sample_period)

    def _advance_weights(self, context, discrete_state):
        # One forward-Euler step of the update laws, normalised so that the step is stable at this tick whatever
        # the gains (adaptive_law.tick_normalisation; the identity where the continuous law's step is).
        cached = self._cache.Eval(context)
        ramp = self._adaptation_ramp(context, cached)
        rates = self._rates
        self._backend.rates(cached, self._state_view(context), ramp, rates)
        self._backend.normalise_for_tick(cached, self._kinematics.Eval(context), ramp, self._sample_period, rates)
        x = context.get_discrete_state(self._state_index).get_value()
        discrete_state.get_mutable_vector(self._state_index).SetFromVector(x + self._sample_period * rates)
