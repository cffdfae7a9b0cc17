"""TaskNullLawSystem: the base of the two Theorem-1 controllers (FuzzyAdaptiveController, OracleController)."""

from __future__ import annotations

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from drake_afc.math.control_law import ControlLaw, LawEvaluation
from drake_afc.math.task_state import (
    CONTACT_WRENCH_SIZE,
    DESIRED_TASK_STATE_SIZE,
)


class TaskNullLawSystem(LeafSystem):
    """What the adaptive and the oracle controller share: the ports, the per-context "law" cache entry that
    both outputs read (the law is evaluated once per context; it depends on all sources: inputs, time,
    state), and the outputs, read from the cache through the law's backend (drake_afc.systems.law_backends).
    ``core``: the law as a plain object (a FuzzyAdaptiveLaw or an OracleLaw: its ``law`` (ControlLaw),
    ``backend`` and ``new_workspace()``, the cache value each context clones); subclasses implement
    ``_calc_law(context, value)`` and ``evaluate_law(context)``.

    The N2 hold target (ControlLaw.yields_hold): ``hold_offset`` (1, rad) in, the target's offset from
    joint2_reference, and ``hold_offset_rate`` (1, rad/s) out, its time derivative
    (adaptive_law.hold_target_rate); the diagram closes the pair through an integrator
    (drake_afc.diagram.add_fuzzy_adaptive_controller). Unconnected, the offset is 0 (a fixed target)."""

    def __init__(self, core):
        super().__init__()
        self._core, self._law = core, core.law
        self._backend = core.backend
        self._kinematics = self.DeclareAbstractInputPort("kinematics", AbstractValue.Make(None))
        self._desired = self.DeclareVectorInputPort("desired_task_state", DESIRED_TASK_STATE_SIZE)
        self._wrench = self.DeclareVectorInputPort("contact_wrench", CONTACT_WRENCH_SIZE)
        self._hold_offset = self.DeclareVectorInputPort("hold_offset", 1)
        self._cache = self.DeclareCacheEntry(
            "law", ValueProducer(allocate=AbstractValue.Make(core.new_workspace()).Clone, calc=self._calc_law),
            prerequisites_of_calc={self.all_sources_ticket()})
        ticket = {self._cache.ticket()}
        self.DeclareVectorOutputPort("task_force", BasicVector(7), self._calc_task_force,
                                     prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort("sliding_vector", BasicVector(7), self._calc_sliding_vector,
                                     prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort("hold_offset_rate", BasicVector(1), self._calc_hold_offset_rate,
                                     prerequisites_of_calc=ticket)

    @property
    def law(self) -> ControlLaw:
        return self._law

    def evaluate_law(self, context) -> LawEvaluation:
        """The evaluation at ``context`` (this system's context) as a LawEvaluation (copies; diagnostics)."""
        raise NotImplementedError

    def hold_offset(self, context) -> float:
        """The N2 hold target's offset (rad) at the ``hold_offset`` input; 0 when it is unconnected."""
        return float(self._hold_offset.Eval(context)[0]) if self._hold_offset.HasValue(context) else 0.0

    @property
    def core(self):
        """The law as a plain object (what the sampled loop runs)."""
        return self._core

    @property
    def config(self):
        return self._core.config

    def _calc_hold_offset_rate(self, context, output):
        cached = self._cache.Eval(context)
        output.SetAtIndex(0, self._law.hold_offset_rate(self._kinematics.Eval(context),
                                                        self._backend.reference_velocity(cached),
                                                        self.hold_offset(context)))

    def _calc_task_force(self, context, output):
        u, finite = self._backend.task_force(self._cache.Eval(context))
        if not finite:
            raise RuntimeError(f"{type(self).__name__}: non-finite task_force {u} at t={context.get_time()}")
        output.SetFromVector(u)

    def _calc_sliding_vector(self, context, output):
        output.SetFromVector(self._backend.sliding_vector(self._cache.Eval(context)))
