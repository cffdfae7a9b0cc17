"""The premises of the fuzzy estimators (docs/method.md (Control law)): which input each rule base reads.

* :class:`TimePremise`, option (C): one rule base on u = t shared by all five estimators;
* :class:`TrajectoryTubePremise`, option (A): rules centred on samples of the planned joint motion
  (drake_afc.math.joint_motion.plan_joint_motion).

A premise's ``strengths(t, q, qdot)`` returns the five estimators' normalised firing strengths
(A_t, B_tx, B_tv, G_x, G_v).
"""

from __future__ import annotations

import numpy as np

from drake_afc.math.fuzzy import (
    GaussianRuleBase,
    time_basis_rule_base,
    trajectory_tube_rule_base,
)
from drake_afc.math.joint_motion import plan_joint_motion, pre_pass_options


def _scaled(rule_base: GaussianRuleBase, width_scale: float) -> GaussianRuleBase:
    if width_scale == 1.0:
        return rule_base
    return GaussianRuleBase(rule_base.centres, width_scale * rule_base.widths)


class TimePremise:
    """Option (C): one rule base on u = t shared by all five estimators (centres (j-1) T/(R-1), width
    ``width_scale`` T/(R-1))."""

    kind = "time"

    def __init__(self, horizon: float, num_rules: int = 9, width_scale: float = 1.0):
        self.rule_base = _scaled(time_basis_rule_base(horizon, num_rules), width_scale)

    @classmethod
    def single_rule(cls) -> "TimePremise":
        """One rule, which fires at strength 1 at every t (the normalised strength of a single rule): the five
        estimates are its consequents themselves (the oracle's exact model, drake_afc.systems.oracle_controller)."""
        premise = cls.__new__(cls)
        premise.rule_base = GaussianRuleBase(np.zeros((1, 1)), np.ones(1))
        return premise

    def strengths(self, t: float, q: np.ndarray, qdot: np.ndarray) -> tuple[np.ndarray, ...]:
        phi = self.rule_base.firing_strengths(np.array([t]))
        return (phi, phi, phi, phi, phi)


class TrajectoryTubePremise:
    """Option (A): u = q for A_t, G_x, G_v and u = [q; qdot] for B_tx, B_tv, with the rules centred on samples
    of the planned joint motion (:func:`plan_joint_motion`); widths of docs/method.md (Control law) times ``width_scale``."""

    kind = "trajectory_tube"

    def __init__(self, q_samples: np.ndarray, qdot_samples: np.ndarray, min_width_position: float = 0.05,
                 min_width_velocity: float = 0.1, width_scale: float = 1.0):
        q_samples = np.asarray(q_samples, dtype=float)
        qdot_samples = np.asarray(qdot_samples, dtype=float)
        n = q_samples.shape[1]
        self.q_samples, self.qdot_samples = q_samples, qdot_samples
        self.position_rules = _scaled(trajectory_tube_rule_base(q_samples, min_width_position), width_scale)
        self.state_rules = _scaled(trajectory_tube_rule_base(
            np.hstack([q_samples, qdot_samples]),
            np.concatenate([np.full(n, min_width_position), np.full(n, min_width_velocity)])), width_scale)
        self._u = np.empty(2 * n)
        self._n = n

    def strengths(self, t: float, q: np.ndarray, qdot: np.ndarray) -> tuple[np.ndarray, ...]:
        u = self._u
        u[:self._n] = q
        u[self._n:] = qdot
        phi_q = self.position_rules.firing_strengths(q)
        phi_x = self.state_rules.firing_strengths(u)
        return (phi_q, phi_x, phi_x, phi_q, phi_q)


def make_premise(config, projector=None, plan=None, q0=None, contact_time: float | None = None,
                 horizon: float | None = None, joint2_reference: float | None = None):
    """The premise of ``config``: the time basis over ``horizon`` (s: the scenario's simulation_duration), or the
    trajectory tube from a pre-pass over ``plan`` on [0, contact_time] (R samples; the widths' floors are
    TrajectoryTubePremise's, 0.05 rad and 0.1 rad/s)."""
    premise = config.premise
    if premise.kind == "time":
        if horizon is None:
            raise ValueError("the time premise needs a horizon (the scenario's simulation_duration)")
        return TimePremise(horizon, premise.num_rules, premise.width_scale)
    if premise.kind == "trajectory_tube":
        if projector is None or plan is None or q0 is None or contact_time is None:
            raise ValueError("the trajectory-tube premise needs the projector, the plan, q(0) and the contact time")
        times = np.linspace(0.0, contact_time, premise.num_rules)
        q_s, qdot_s = plan_joint_motion(projector, plan, q0, times, **pre_pass_options(config, joint2_reference))
        return TrajectoryTubePremise(q_s, qdot_s, width_scale=premise.width_scale)
    raise ValueError(f"controller.premise.kind must be 'trajectory_tube' or 'time', got {premise.kind!r}")
