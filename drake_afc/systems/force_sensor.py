"""The wrench sensor at the tool tip, computed from the plant's contact results."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.plant import ContactResults
from pydrake.systems.framework import LeafSystem

from drake_afc.math.faults import SensorDropout, dropout_sample
from drake_afc.math.task_state import CONTACT_WRENCH_SIZE
from drake_afc.validation import validated


def tip_wrench_from_contacts(contacts, tip_body_index, p_WE) -> np.ndarray:
    """Sum of point-contact forces on the tip body, as [force (N); moment about E (N m)] in the world frame.

    ``contacts`` is an iterable of (bodyA_index, bodyB_index, force_on_B_W, contact_point_W); a pair whose
    body A is the tip contributes the opposite force. In Python floats (a 3-vector's numpy operations cost ~1 us
    each, ~10 a contact): the same operations as the sums and np.cross on arrays, so the same bits.
    """
    f0 = f1 = f2 = m0 = m1 = m2 = 0.0
    e0, e1, e2 = np.asarray(p_WE, dtype=float).tolist()
    for body_a, body_b, force_on_b, point in contacts:
        if body_b == tip_body_index:
            a0, a1, a2 = np.asarray(force_on_b, dtype=float).tolist()
        elif body_a == tip_body_index:
            a0, a1, a2 = (-x for x in np.asarray(force_on_b, dtype=float).tolist())
        else:
            continue
        p0, p1, p2 = np.asarray(point, dtype=float).tolist()
        d0, d1, d2 = p0 - e0, p1 - e1, p2 - e2
        f0, f1, f2 = f0 + a0, f1 + a1, f2 + a2
        m0, m1, m2 = m0 + (d1 * a2 - d2 * a1), m1 + (d2 * a0 - d0 * a2), m2 + (d0 * a1 - d1 * a0)
    return np.array([f0, f1, f2, m0, m1, m2])


def sensor_noise_sample(seed: int, sample_index: int, force_std: float) -> np.ndarray:
    """Deterministic Gaussian noise of one sample: the same (seed, index) always gives the same draw, so
    the noise is a pure function of the context (re-running or re-integrating a step reproduces it).
    Moments get force_std times a 1 cm lever."""
    rng = np.random.default_rng([int(seed), int(sample_index)])
    return rng.standard_normal(CONTACT_WRENCH_SIZE) * np.repeat([force_std, 0.01 * force_std], 3)


class ForceSensor(LeafSystem):
    """Measured contact wrench on the tool tip, world frame, sampled like a wrist force/torque sensor.

    .. pydrake_system::

        name: ForceSensor
        input_ports:
        - contact_results
        - body_poses
        output_ports:
        - contact_wrench

    ``contact_results`` (abstract): the plant's ContactResults; ``body_poses`` (abstract): the plant's body
    poses in W (to place the tool point E on the tip body).
    ``contact_wrench`` (6): [force (N); moment about E (N m)] that the environment applies to the robot,
    plus a constant bias and, when ``noise_std`` > 0, Gaussian noise, sampled and held every
    ``sample_period`` seconds (and at initialisation).

    ``dropout`` (a :class:`drake_afc.math.faults.SensorDropout` or None): for the samples taken in its window the
    output is NaN (``mode="nan"``) or the last sample before the window, repeated (``mode="freeze"``).

    Why sampled: the plant reports its contact results as depending on the actuation input, so a
    continuous sensor would close an algebraic loop through the controller; a real sensor is sampled too
    (1 kHz by default, one sample of delay).
    """

    def __init__(self, tip_body_index, p_BE: np.ndarray, noise_std: float = 0.0, bias=None, seed: int = 0,
                 sample_period: float = 1e-3, dropout: SensorDropout | None = None):
        super().__init__()
        if dropout is not None:
            validated(dropout, "dropout")
        if noise_std < 0 or not np.isfinite(noise_std):
            raise ValueError(f"noise_std must be >= 0, got {noise_std}")
        if not sample_period > 0:
            raise ValueError(f"sample_period must be > 0, got {sample_period}")
        self._tip = tip_body_index
        self._p_BE1 = np.append(np.asarray(p_BE, dtype=float), 1.0)  # p_BE (m), homogeneous
        self._bias = np.zeros(CONTACT_WRENCH_SIZE) if bias is None else np.asarray(bias, dtype=float)
        self._noise_std = float(noise_std)
        self._seed = int(seed)
        self._dropout = dropout
        self._contact_results = self.DeclareAbstractInputPort(
            "contact_results", AbstractValue.Make(ContactResults()))
        self._body_poses = self.DeclareAbstractInputPort(
            "body_poses", AbstractValue.Make([RigidTransform()]))
        # The sample index (the noise's draw; counted only by a sensor with noise, bias or a dropout) and the held
        # wrench, two groups: the wrench is a state output (read in C++).
        self._index = self.DeclareDiscreteState(1)
        self._sample = self.DeclareDiscreteState(CONTACT_WRENCH_SIZE)
        self.DeclareInitializationDiscreteUpdateEvent(self._take_sample)
        # Offset 0, like every periodic event of the project's diagram: Drake times a periodic event at
        # offset + k * period, and offset = period put the samples an ulp away from the 1 kHz activation checks
        # at k * period in 1770 of 6000 ticks. Each such pair cost an extra integrator step of ~1e-18 s
        # (3 derivative evaluations; 21 % of the paper run's steps). The sample at t = 0 repeats the initial one.
        self.DeclarePeriodicDiscreteUpdateEvent(sample_period, 0.0, self._take_sample)
        self.DeclareStateOutputPort("contact_wrench", self._sample)
        self._clean = not np.any(self._bias) and self._noise_std == 0.0 and dropout is None
        self._tip_index = int(tip_body_index)
        self._no_wrench = np.zeros(CONTACT_WRENCH_SIZE)

    def measure(self, context, results=None) -> np.ndarray:
        """The noiseless, unbiased contact wrench at the current inputs (``results``: the contact_results input's
        value, when the caller has it)."""
        if results is None:
            results = self._contact_results.Eval(context)
        X_WB = self._body_poses.Eval(context)[self._tip_index]
        p_WE = X_WB.GetAsMatrix34() @ self._p_BE1  # X_WB.multiply(p_BE) costs ~2x this (overload resolution)
        contacts = ((info.bodyA_index(), info.bodyB_index(), info.contact_force(), info.contact_point())
                    for info in map(results.point_pair_contact_info, range(results.num_point_pair_contacts())))
        return tip_wrench_from_contacts(contacts, self._tip, p_WE)

    def _take_sample(self, context, discrete_state):
        if self._clean:
            results = self._contact_results.Eval(context)
            # no noise, bias or dropout: the sample is the measurement (zero without a contact), nothing to index
            wrench = self.measure(context, results) if results.num_point_pair_contacts() else self._no_wrench
            discrete_state.set_value(self._sample, wrench)
            return
        t = context.get_time()
        index = context.get_discrete_state(self._index).get_value()[0] + 1.0 if t > 0.0 else 0.0
        wrench = self.measure(context) + self._bias
        if self._noise_std > 0:
            wrench = wrench + sensor_noise_sample(self._seed, int(index), self._noise_std)
        wrench = dropout_sample(wrench, context.get_discrete_state(self._sample).get_value(), t, self._dropout)
        discrete_state.get_mutable_vector(self._index).SetAtIndex(0, index)
        discrete_state.get_mutable_vector(self._sample).SetFromVector(wrench)
