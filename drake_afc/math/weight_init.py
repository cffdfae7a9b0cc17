"""The adaptive state's initial value: Theta(0) by ``initial_weights.kind`` and delta_hat(0)."""

from __future__ import annotations

import numpy as np

from drake_afc.math.adaptive_law import AdaptiveStateLayout
from drake_afc.math.fuzzy import initial_weights
from drake_afc.math.joint_motion import plan_joint_motion, pre_pass_options
from drake_afc.math.task_space_dynamics import combined_model


def initial_adaptive_state(config, layout: AdaptiveStateLayout | None = None,
                           nominal_models=None) -> np.ndarray:
    """Theta(0) (config.initial_weights: kind, seed, per-row scale of each estimator's rows) and delta_hat(0)
    (config.robust.initial_gain).

    ``initial_weights.kind = "nominal_prior"`` needs ``nominal_models``: R CombinedModels (A_t, B_tx, B_tv, G_x,
    G_v), model l evaluated at rule l's centre (:func:`nominal_prior_models`); rule l's consequents are set to it.
    """
    layout = layout or AdaptiveStateLayout(config.premise.num_rules)
    delta0 = np.full(7, float(config.robust.initial_gain))
    weights = config.initial_weights
    if weights.kind == "nominal_prior":
        if nominal_models is None or len(nominal_models) != layout.num_rules:
            raise ValueError(f"initial_weights.kind 'nominal_prior' needs {layout.num_rules} nominal models, one per "
                             "rule (nominal_prior_models(premise, projector, plan, q0, config)); build the controller "
                             "with add_fuzzy_adaptive_controller or pass its initial_state")
        return layout.pack(model_consequents(layout, nominal_models), delta0)
    rng = np.random.default_rng(weights.seed)
    scale = np.asarray(weights.row_scale, dtype=float)
    thetas = [initial_weights(shape, weights.kind, scale[list(spec.rows)], rng)
              for spec, shape in zip(layout.specs, layout.theta_shapes)]
    return layout.pack(thetas, delta0)


def model_consequents(layout: AdaptiveStateLayout, models) -> list[np.ndarray]:
    """The five Theta's (``layout``'s shapes) whose rule l's consequents are ``models[l]``, a CombinedModel (A_t,
    B_tx, B_tv, G_x, G_v): with these, rule l's estimates are that model."""
    return [np.stack([np.asarray(getattr(m, spec.name), dtype=float).reshape(shape[:2]) for m in models], axis=2)
            for spec, shape in zip(layout.specs, layout.theta_shapes)]


def nominal_prior_models(premise, projector, plan=None, q0=None, config=None,
                         joint2_reference: float | None = None):
    """The nominal model (:func:`drake_afc.math.task_space_dynamics.combined_model`) at each rule's centre: the tube
    premise's samples (q_l, qdot_l), or for the time premise the planned joint motion at the rule times
    (the same kinematic pre-pass, from ``q0`` along ``plan``)."""
    if premise.kind == "trajectory_tube":
        q_s, qdot_s = premise.q_samples, premise.qdot_samples
    else:
        q_s, qdot_s = plan_joint_motion(projector, plan, q0, premise.rule_base.centres[:, 0],
                                        **pre_pass_options(config, joint2_reference))
    return [combined_model(projector, q, qdot) for q, qdot in zip(q_s, qdot_s)]
