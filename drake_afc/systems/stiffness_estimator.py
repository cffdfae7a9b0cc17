"""Discrete gradient-descent estimate of the environment stiffness (Theorem 2).

The method: docs/method.md, "Stiffness estimation and trajectory adaptation".
"""

from __future__ import annotations

import logging

import numpy as np
from pydrake.systems.framework import Context, DiscreteValues, LeafSystem

from drake_afc.math.faults import finite_wrench
from drake_afc.math.finite import all_finite
from drake_afc.math.force_loop import (
    ForceLoopConfig,
    clamp_stiffness,
    penetration,
    rollback_length,
    stability_bound,
    stiffness_update,
    supervise_contact,
    update_parameter,
    validate_surface,
)
from drake_afc.math.task_state import (
    CONTACT_WRENCH_SIZE,
    TASK_POSE_SIZE,
    normal_force,
)
from drake_afc.validation import validated

logger = logging.getLogger(__name__)


ESTIMATOR_GROUPS = ("stiffness_estimate", "stability_bound", "estimator_status", "measurement_status", "contact")
"""The estimator's state groups, in order (:meth:`StiffnessEstimation.initial_groups`)."""


class StiffnessEstimation:
    """The estimator's update as a plain object (no Drake context): what :class:`StiffnessEstimator` runs at each
    update event and the sampled loop (drake_afc.systems.sampled_loop) at its ticks. The state is five arrays,
    :data:`ESTIMATOR_GROUPS` (the StiffnessEstimator's docstring gives their layout)."""

    def __init__(self, config: ForceLoopConfig, surface_normal, surface_point):
        validated(config)
        self.config = config
        self.normal, self.surface_point = validate_surface(surface_normal, surface_point)
        self.rollback = rollback_length(config)

    @property
    def updates(self) -> bool:
        """Whether the estimate is updated at all (force loop on and estimate_stiffness)."""
        return self.config.enabled and self.config.estimate_stiffness

    def initial_groups(self) -> list[np.ndarray]:
        cfg = self.config
        return [np.array([cfg.initial_stiffness]), np.array([np.inf]), np.zeros(3), np.zeros(2),
                np.concatenate([[0.0, 0.0, np.inf], np.full(self.rollback, cfg.initial_stiffness)])]

    def update(self, groups, wrench: np.ndarray, position: np.ndarray, t: float) -> list[np.ndarray]:
        """The five groups after one update at time t (s) from ``groups`` (read only), the measured ``wrench``
        (6, W, on the robot at E) and the tool ``position`` p (3, m, W; the first three entries of a ``task_pose``).
        Raises RuntimeError on a non-finite position or (strict bound policy) a Theorem-2 violation."""
        out = [np.array(g, dtype=float) for g in groups]
        self.update_in_place(out, wrench, position, t)
        return out

    def update_in_place(self, groups, wrench: np.ndarray, position: np.ndarray, t: float) -> None:
        """:meth:`update` into ``groups`` (the five float arrays, written in place: the sampled loop passes views of
        its next state, which starts as a copy of the state before the update)."""
        cfg = self.config
        k_group, bound_group, status_group, measurement_group, contact_group = groups
        holding, num_skipped = measurement_group.tolist()
        if finite_wrench(wrench) is None:
            # Sensor dropout: no measurement, so no gradient step; K_hat_e holds its last value.
            measurement_group[:] = [1.0, num_skipped + 1]
            return
        if holding:
            measurement_group[:] = [0.0, num_skipped]
        p = np.asarray(position, dtype=float)[:3]
        if not all_finite(p):
            raise RuntimeError(f"StiffnessEstimator: non-finite task_pose position {p} at t = {t} s")

        f = normal_force(wrench, self.normal)
        K_hat = float(k_group[0])
        history = contact_group[3:]
        sup = supervise_contact(f, t, cfg.contact_threshold, bool(contact_group[0]), bool(contact_group[1]),
                                contact_group[2], cfg.recontact_delay)
        if sup.rollback and self.rollback > 0:
            K_hat = float(history[0])
            k_group[0] = K_hat
        if self.rollback > 0:  # the estimate before this update joins the history (held ones too): shifted in place
            history[:-1] = history[1:].copy()
            history[-1] = K_hat
        contact_group[:3] = (sup.in_contact, sup.lost, sup.contact_since)
        if not sup.update:
            return  # E5: no update without contact (or before a re-contact has settled); K_hat is held.

        delta = penetration(p, self.surface_point, self.normal)
        if not delta > 0.0:
            return  # the tool is not below the surface plane: the measured force is noise or bias, not contact
        num_updates, num_violations, num_clamped = status_group
        if cfg.normalized_step is not None and not delta >= cfg.min_penetration:
            return  # the normalised step divides by Delta^2
        eta = update_parameter(cfg, delta)
        bound = stability_bound(delta)
        if not eta < bound:
            message = (
                f"StiffnessEstimator: Theorem-2 bound violated at t = {t:.6g} s: "
                f"eta = {eta:.6g} m^-2 >= 2/Delta^2 = {bound:.6g} m^-2 "
                f"(Delta = {delta:.6g} m, eta*Delta^2 = {eta * delta * delta:.4g} >= 2)")
            if cfg.bound_policy == "strict":
                raise RuntimeError(message + "; bound_policy is 'strict'")
            if num_violations == 0:
                logger.warning("%s; bound_policy is 'warn', the estimate may diverge "
                               "(further violations are only counted)", message)
            num_violations += 1

        K_step = stiffness_update(K_hat, f, delta, eta)
        K_new = clamp_stiffness(K_step, cfg.stiffness_min, cfg.stiffness_max)
        if not np.isfinite(K_new):  # Cannot happen with finite inputs; never emit a NaN.
            raise RuntimeError(f"StiffnessEstimator: non-finite estimate at t = {t} s")
        if K_new != K_step:
            if num_clamped == 0:
                logger.warning(
                    "StiffnessEstimator: at t = %.6g s the update gave K_hat = %.6g N/m, clamped to %.6g N/m "
                    "(force_loop.stiffness_min/stiffness_max = [%g, %g] N/m): the surface's stiffness is outside "
                    "that range or the estimate diverges, and the force will not settle at F_d (further clamped "
                    "updates are only counted)", t, K_step, K_new, cfg.stiffness_min, cfg.stiffness_max)
            num_clamped += 1
        k_group[0] = K_new
        bound_group[0] = bound
        status_group[:] = [num_updates + 1, num_violations, num_clamped]


class StiffnessEstimator(LeafSystem):
    r"""Periodic estimate K_hat_e of the environment stiffness from the measured contact force.

    .. pydrake_system::

        name: StiffnessEstimator
        input_ports:
        - contact_wrench
        - task_pose
        output_ports:
        - stiffness_estimate
        - stability_bound
        - estimator_status
        - measurement_status

    Every ``config.update_period`` seconds (T_u, first update at t = 0) it reads

    - ``contact_wrench`` (6): wrench the environment applies to the robot at E, world frame,
      [force (N); moment (N m)]; only f = -n^T force is used (:func:`normal_force`);
    - ``task_pose`` (7): [p (m); quaternion (w, x, y, z)] of E in W; only p is used,

    and, only if f > f_on (``config.contact_threshold``), applies (paper 37)
    ``K_hat <- clamp(K_hat + eta (f - K_hat Delta) Delta, [K_min, K_max])`` with the penetration
    Delta = n^T (p - p_e). An update that the clamp cuts is counted and the first one logs a warning: the
    surface lies outside [K_min, K_max] (or the estimate is diverging) and the loop will not settle at F_d.
    At each such update it also checks Theorem 2, eta < 2/Delta^2 (paper 38):
    ``bound_policy == "strict"`` raises RuntimeError (which stops a Simulator with the message);
    ``"warn"`` counts the violation and logs one warning (at the first violation of a run,
    decided from the state, so there is no hidden member state).

    A non-finite ``contact_wrench`` (a sensor dropout) is "no measurement": the update is skipped, K_hat_e
    holds its last value and ``measurement_status`` says so. A non-finite ``task_pose`` position (a
    diverged plant state, not a sensor fault) raises RuntimeError instead of producing a NaN estimate.

    Loss of contact (the surface moves away, :func:`drake_afc.math.force_loop.supervise_contact`): at the first
    update with f <= f_on after one in contact, K_hat_e is restored to its value ``contact_loss_rollback``
    seconds earlier (the last updates saw the force collapse at an unchanged penetration from the fixed
    p_e, which a gradient step reads as a softer surface), then held; after such a loss the updates resume
    once f > f_on has held for ``recontact_delay`` seconds (while the surface comes back the penetration
    from p_e overstates the real one). The first contact of a run is not delayed.

    Discrete state (five groups): [K_hat_e] (N/m); [2/Delta^2 at the last update] (m^-2,
    inf before any); [number of updates, number of bound violations, number of clamped updates]; [holding,
    number of updates skipped for a non-finite wrench]; [in contact, lost, start of the current contact (s, inf
    if none), the last R estimates (N/m, oldest first; R = :func:`rollback_length`)].

    Outputs (all state outputs, so no direct feedthrough):

    - ``stiffness_estimate`` (1): K_hat_e (N/m);
    - ``stability_bound`` (1): 2/Delta^2 at the last update (m^-2), inf before any update;
    - ``estimator_status`` (3): [num_updates, num_violations, num_clamped] (num_clamped: updates whose result the
      clamp to [K_min, K_max] changed);
    - ``measurement_status`` (2): [holding (1 while the last update found no finite wrench, else 0),
      number of such skipped updates].

    With ``config.enabled == False`` or ``config.estimate_stiffness == False`` no update event is
    declared and the estimate stays at ``config.initial_stiffness`` (a fixed stiffness guess).

    Args:
        config: the force-loop parameters (validated here).
        surface_normal: unit normal n of the contact plane, pointing INTO the environment (W).
        surface_point: a point p_e (m, W) of the plane on which E lies at first touch (i.e.
            already offset by the tip radius).
    """

    def __init__(self, config: ForceLoopConfig, surface_normal, surface_point):
        super().__init__()
        self._estimation = StiffnessEstimation(config, surface_normal, surface_point)
        self._config = config

        self._wrench_port = self.DeclareVectorInputPort("contact_wrench", CONTACT_WRENCH_SIZE)
        self._pose_port = self.DeclareVectorInputPort("task_pose", TASK_POSE_SIZE)

        self._groups = [self.DeclareDiscreteState(value) for value in self._estimation.initial_groups()]
        if self._estimation.updates:
            self.DeclarePeriodicDiscreteUpdateEvent(
                period_sec=config.update_period, offset_sec=0.0, update=self._update)
            # The same handler as a forced event, so tests and tools can trigger one update.
            self.DeclareForcedDiscreteUpdateEvent(self._update)

        for name, index in zip(ESTIMATOR_GROUPS[:4], self._groups):
            self.DeclareStateOutputPort(name, index)

    @property
    def config(self) -> ForceLoopConfig:
        return self._config

    @property
    def estimation(self) -> StiffnessEstimation:
        """The update as a plain object (what the sampled loop runs)."""
        return self._estimation

    # Event handler ------------------------------------------------------------------------
    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        groups = self._estimation.update([context.get_discrete_state(i).get_value() for i in self._groups],
                                         self._wrench_port.Eval(context), self._pose_port.Eval(context)[:3],
                                         context.get_time())
        for index, values in zip(self._groups, groups):
            discrete_state.get_mutable_vector(index).SetFromVector(values)
