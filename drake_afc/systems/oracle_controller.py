"""OracleController: the Theorem-1 law with the exact nominal model and no adaptation (a baseline)."""

from __future__ import annotations

import numpy as np

from drake_afc.math.adaptive_law import control_force, model_feedforward
from drake_afc.math.control_law import ControlLaw, LawEvaluation
from drake_afc.math.task_space_dynamics import combined_model
from drake_afc.systems.fuzzy_adaptive_controller_config import Oracle
from drake_afc.systems.null_space_rates import NullSpaceRates
from drake_afc.systems.task_null_law_system import TaskNullLawSystem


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

    Ports as for :class:`FuzzyAdaptiveController`. ``model(projector, q, qdot, decomposition)`` returns the
    combined model (A_t, B_tx, B_tv, G_x, G_v) of the nominal plant at the measured state; by default
    :func:`drake_afc.math.task_space_dynamics.combined_model` (exact closed forms, Christoffel C by polarisation).
    """

    def __init__(self, config: Oracle, projector, null_rates: NullSpaceRates | None, q_ref: np.ndarray,
                 model=None, joint2_reference: float | None = None, govern_throughout: bool = False,
                 correction: tuple[float, float] | None = None, sample_period: float | None = None):
        super().__init__()
        config.validate()
        self._config = config
        self._projector = projector
        self._model = combined_model if model is None else model
        # sample_period (s): the tick its output is held for (the damping capped at 1 / h, ControlLaw), or None
        self._law = ControlLaw(config, q_ref, null_rates, joint2_reference, govern_throughout, correction,
                               sample_period)

    @property
    def config(self) -> Oracle:
        return self._config

    def _calc_law(self, context, value):
        d, task, null, nu_r, nudot_r, s = self._references(context)
        m = self._model(self._projector, d.q, d.qdot, d)
        u = control_force(model_feedforward(m.A_t, m.B_tx, m.B_tv, m.G_x, m.G_v, nu_r, nudot_r), s,
                          self._law.damping, self._measured_wrench(context),
                          task_damping_matrix=self._law.task_damping_matrix(d))
        value.set_value(LawEvaluation(task, null, nu_r, nudot_r, s, u, estimates=m))
