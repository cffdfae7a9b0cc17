"""A standard Drake baseline: the C++ ``InverseDynamicsController`` on an IK-resolved joint trajectory.

The nominal task plan is resolved to joint positions once, before the simulation, by closed-loop inverse
kinematics on the nominal model (the same decomposition the other controllers use):

    qdot = Jbar (xdot_d + K_ik(t) e) + Z^T v_0,   v_0 = Zbar (-K_ik (q - q0)),

with e = [p_d - p; -2 e_o] and K_ik(t) rising smoothly from 0 over the first second. After the contact time the resolved plan continues along the normal to
``press_depth`` beyond the surface plane (a fixed stiffness guess: F ~ K_e * press_depth), since this
controller has no force loop. The resolved samples become a C2 cubic spline that a TrajectorySource plays;
the controller itself (joint PID + inverse dynamics of the nominal model) is all C++.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.controllers import InverseDynamicsController
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from drake_afc.plant_builder import build_nominal_plant
from drake_afc.pose_error import orientation_error
from drake_afc.trajectory import NominalPlan, rest_to_rest_profile


def pressing_offset(t: float, contact_time: float, press_depth: float, ramp: float = 0.5) -> tuple[float, float]:
    """Extra travel (m) along the normal after the contact time, and its rate, rising smoothly over ``ramp``."""
    sigma, sigma_dot, _ = rest_to_rest_profile(t - contact_time, ramp)
    return press_depth * sigma, press_depth * sigma_dot


def resolve_joint_trajectory(projector, plan: NominalPlan, q0: np.ndarray, duration: float, press_depth: float,
                             gain: float, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Closed-loop IK of the plan (plus the pressing offset). Returns (times (N,), q (N, 7))."""
    times = np.arange(0.0, duration + 0.5 * step, step)
    q = np.array(q0, dtype=float)
    samples = np.empty((len(times), 7))
    for k, t in enumerate(times):
        samples[k] = q
        desired = plan.evaluate(t)
        offset, offset_rate = pressing_offset(t, plan.contact_time, press_depth)
        p_d = desired.position + offset * plan.direction
        v_d = desired.linear_velocity + offset_rate * plan.direction
        d = projector.compute(q, np.zeros(7))
        e_o, _, _ = orientation_error(d.rotation, desired.rotation)
        # The IK gain rises smoothly over the first second, so the resolved plan starts at rest at q(0)
        # and absorbs the initial error without a velocity jump.
        k_ik = gain * rest_to_rest_profile(t, 1.0)[0]
        task_rate = np.concatenate([v_d + k_ik * (p_d - d.position), desired.angular_velocity - 2.0 * k_ik * e_o])
        null_rate = d.Z_bar @ (-gain * (q - q0))
        q = q + step * (d.J_bar @ task_rate + d.Z * null_rate)
    return times, samples


def add_joint_inverse_dynamics(builder, config, duration: float, projector, plan: NominalPlan, q0: np.ndarray, sim):
    """Adds the resolved trajectory and Drake's InverseDynamicsController driving ``sim`` (a SimulationPlant).

    ``projector`` is used only here, at construction, for the IK pre-pass; it need not be in the diagram,
    so plant + trajectory sources + controller form a C++-only closed loop. Returns
    (controller, joint-torque port, None)."""
    times, samples = resolve_joint_trajectory(projector, plan, q0, duration, config.press_depth, config.ik_gain,
                                              config.ik_step)
    zero = np.zeros((7, 1))
    spline = PiecewisePolynomial.CubicWithContinuousSecondDerivatives(times, samples.T, zero, zero)
    state_source = builder.AddNamedSystem("joint_plan", TrajectorySource(spline, output_derivative_order=1))
    acceleration_source = builder.AddNamedSystem("joint_plan_acceleration", TrajectorySource(spline.derivative(2)))
    gains = [np.full(7, value) for value in (config.kp, config.ki, config.kd)]
    controller = builder.AddNamedSystem("controller", InverseDynamicsController(
        build_nominal_plant(sim.model), *gains, has_reference_acceleration=True))
    builder.Connect(sim.plant.get_state_output_port(sim.arm), controller.get_input_port_estimated_state())
    builder.Connect(state_source.get_output_port(), controller.get_input_port_desired_state())
    builder.Connect(acceleration_source.get_output_port(), controller.get_input_port_desired_acceleration())
    return controller, controller.get_output_port_control(), None
