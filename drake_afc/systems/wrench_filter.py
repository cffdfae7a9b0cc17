"""WrenchFilter: the first-order low-pass filter of the sampled contact wrench for a controller's -F_ext
feed-forward (math in drake_afc.math.wrench_filter).

Why: the feed-forward puts every sample of the sensor into the joint torque. With sensor noise each sample is a
step of the torque that excites the light wrist's fast modes, and the error-controlled integrator then resolves
each transient with extra steps (benchmarks/bench_noise_steps.py: 2.80x the steps of the noise-free run at
sigma = 0.05 N; 1.26x filtered with tau = 50 ms). Filtered over a few samples the steps shrink by alpha while the
contact force, which changes slowly next to the sample rate, passes with a lag of about tau.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_afc.math.task_state import CONTACT_WRENCH_SIZE
from drake_afc.math.wrench_filter import filter_gain, filtered_sample

__all__ = ["WrenchFilter"]


class WrenchFilter(LeafSystem):
    """y_k = y_{k-1} + alpha (u_k - y_{k-1}) on the sensor's samples, alpha = 1 - exp(-T / tau).

    .. pydrake_system::

        name: WrenchFilter
        input_ports:
        - contact_wrench
        output_ports:
        - filtered_wrench

    * ``contact_wrench`` (6): the sensor's held sample, [force (N); moment (N m)], NaN during a dropout.
    * ``filtered_wrench`` (6): the filter's output for the current sample (a direct feedthrough of the memory
      and the input, so no sample of delay is added); NaN while the input is.

    ``sample_period`` T (s): the sensor's (the memory is advanced by a periodic event at offset 0, i.e. at the
    sensor's own sample times, from the sample the input held until then). ``time_constant`` tau (s, > 0).
    """

    def __init__(self, sample_period: float, time_constant: float):
        super().__init__()
        if not time_constant > 0.0:
            raise ValueError(f"WrenchFilter: the time constant must be > 0 s, got {time_constant!r}")
        self._alpha = filter_gain(sample_period, time_constant)
        self._input = self.DeclareVectorInputPort("contact_wrench", CONTACT_WRENCH_SIZE)
        self._memory = self.DeclareDiscreteState(CONTACT_WRENCH_SIZE)  # the output for the last finite sample
        self.DeclareInitializationDiscreteUpdateEvent(self._start)
        self.DeclarePeriodicDiscreteUpdateEvent(sample_period, 0.0, self._advance)
        # Cached until the sensor's sample or the memory changes (once per sample), not at every derivative step.
        self._output = self.DeclareVectorOutputPort(
            "filtered_wrench", BasicVector(CONTACT_WRENCH_SIZE), self._calc_output,
            prerequisites_of_calc={self._input.ticket(), self.discrete_state_ticket(self._memory)})

    @property
    def alpha(self) -> float:
        return self._alpha

    def _start(self, context, discrete_state):
        sample = self._input.Eval(context)
        start = sample if np.all(np.isfinite(sample)) else np.zeros(CONTACT_WRENCH_SIZE)
        discrete_state.get_mutable_vector(self._memory).SetFromVector(start)

    def _filtered(self, context) -> np.ndarray:
        return filtered_sample(context.get_discrete_state(self._memory).get_value(), self._input.Eval(context),
                               self._alpha)

    def _advance(self, context, discrete_state):
        output = self._output.Eval(context)  # what the tick's consumers read (cached), not a second computation
        if np.all(np.isfinite(output)):
            discrete_state.get_mutable_vector(self._memory).SetFromVector(output)

    def _calc_output(self, context, output):
        output.SetFromVector(self._filtered(context))
