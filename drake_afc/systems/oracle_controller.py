"""OracleController: the Theorem-1 law with the exact nominal model and no adaptation (a baseline)."""

from __future__ import annotations

import numpy as np

from drake_afc.math.adaptive_law import AdaptiveStateLayout, UpdateLaw
from drake_afc.math.control_law import ControlLaw, LawEvaluation
from drake_afc.math.premises import TimePremise
from drake_afc.math.task_space_dynamics import combined_model
from drake_afc.math.weight_init import model_consequents
from drake_afc.systems.fuzzy_adaptive_controller_config import Oracle
from drake_afc.systems.law_backends import RobustLayer, check_backend, make_law_backend
from drake_afc.systems.null_space_rates import NullSpaceRates
from drake_afc.systems.task_null_law_system import TaskNullLawSystem
from drake_afc.validation import validated

# The oracle has no robust term (its robust gains are 0), so the layer is any valid one.
_NO_ROBUST_TERM = RobustLayer(boundary_layer=1.0, shape="tanh")


class OracleLaw:
    """The Theorem-1 law with the exact nominal model as a plain object (no Drake context): what
    :class:`OracleController` evaluates and the sampled loop (drake_afc.systems.sampled_loop) runs at each tick.

    It is the adaptive law's own evaluation (drake_afc.systems.law_backends) with one rule that fires at strength 1
    everywhere (:meth:`TimePremise.single_rule`) and whose consequents are the nominal model at the measured state,
    its robust gains 0: the estimates are the model, so both controllers run one implementation of the law.
    Arguments as OracleController's; ``control_period`` (s): the tick the law's output is held for (the damping
    capped at 1 / h, ControlLaw), None: continuous; ``control_delay`` (s): the loop delay it is designed for
    (ControlLaw.tick_design); ``backend``: "compiled" (the kernels that run) or "numpy" (the tests' reference).
    """

    def __init__(self, config: Oracle, projector, null_rates: NullSpaceRates | None, q_ref: np.ndarray,
                 model=None, joint2_reference: float | None = None, govern_throughout: bool = False,
                 correction: tuple[float, float] | None = None, control_period: float | None = None,
                 control_delay: float = 0.0, backend: str = "compiled"):
        check_backend(backend)
        validated(config)
        self.config = config
        self.control_period = control_period
        self._projector = projector
        self._model = combined_model if model is None else model
        self.law = ControlLaw(config, q_ref, null_rates, joint2_reference, govern_throughout, correction,
                              control_period, control_delay)
        self.layout = AdaptiveStateLayout(1)
        no_adaptation = UpdateLaw(self.layout, [0.0] * 5, np.ones(7))
        self.backend = make_law_backend(backend, self.law, TimePremise.single_rule(), no_adaptation, self.layout,
                                        _NO_ROBUST_TERM)

    def consequents(self, d) -> np.ndarray:
        """[Theta; delta_hat] of the one rule at the Decomposition ``d``: the nominal model (A_t, B_tx, B_tv, G_x,
        G_v) at d's state, delta_hat = 0."""
        model = self._model(self._projector, d.q, d.qdot, d)
        return self.layout.pack(model_consequents(self.layout, [model]), np.zeros(7))

    def new_workspace(self):
        return self.backend.new_workspace()

    def evaluate(self, value, d, desired, wrench, t: float, hold_offset: float = 0.0) -> None:
        """The law at the Decomposition ``d``, the desired 19-vector, the wrench for the -F_ext feed-forward (6, or
        None), time t (s) and N2's hold offset (rad), into ``value`` (an AbstractValue or a LawValue holding
        :meth:`new_workspace`)."""
        if not self.law.compensate_contact_wrench:
            wrench = None
        self.backend.evaluate(d, desired, wrench, t, self.consequents(d), value, hold_offset)

    def law_evaluation(self, cached, d) -> LawEvaluation:
        """The evaluation ``cached`` (at the Decomposition ``d``) as a LawEvaluation: its ``estimates`` are the
        model (copies; diagnostics)."""
        return self.backend.law_evaluation(cached, self.consequents(d))


class OracleController(TaskNullLawSystem):
    """The Theorem-1 law with the exact nominal model in place of the fuzzy estimates (no adaptation, no
    robust term): a baseline and a test instrument.

    .. pydrake_system::

        name: OracleController
        input_ports:
        - kinematics
        - desired_task_state
        - contact_wrench
        - hold_offset
        output_ports:
        - task_force
        - sliding_vector
        - hold_offset_rate

    Ports as for :class:`FuzzyAdaptiveController`; the law is ``core``, an :class:`OracleLaw`, whose
    ``model(projector, q, qdot, decomposition)`` returns the combined model (A_t, B_tx, B_tv, G_x, G_v) of the nominal
    plant at the measured state; by default :func:`drake_afc.math.task_space_dynamics.combined_model` (exact closed
    forms, Christoffel C by polarisation).
    """

    def __init__(self, core: OracleLaw):
        if not isinstance(core, OracleLaw) or core.control_period is not None:
            raise TypeError("OracleController wraps a continuous OracleLaw (control_period None; a sampled law runs "
                            "in drake_afc.systems.sampled_loop.SampledLoop)")
        super().__init__(core)

    def evaluate_law(self, context) -> LawEvaluation:
        return self._core.law_evaluation(self._cache.Eval(context), self._kinematics.Eval(context))

    def _calc_law(self, context, value):
        self._core.evaluate(value, self._kinematics.Eval(context), self._desired.Eval(context),
                            self._wrench.Eval(context), context.get_time(), self.hold_offset(context))
