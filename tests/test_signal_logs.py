"""The run's logs (drake_afc.signal_logs): reserved before the run, so that logging does not reallocate during it."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, VectorLog

from drake_afc.signal_logs import MAX_RESERVED_SAMPLES, reserve_logs


def _log_buffer_moves(reserve: bool, duration: float = 2.0, period: float = 1e-3) -> bool:
    """Whether a 50-row log sampled every ``period`` over ``duration`` (more samples than VectorLog's default
    capacity) moved its buffer between the run's first tenth and its end."""
    builder = DiagramBuilder()
    sub = DiagramBuilder()  # a sink inside a sub-diagram is found too
    source = sub.AddSystem(ConstantVectorSource(np.ones(50)))
    sub.ExportOutput(source.get_output_port(), "signal")
    inner = builder.AddSystem(sub.Build())
    sink = LogVectorOutput(inner.get_output_port(0), builder, period)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    if reserve:
        assert reserve_logs(diagram, context, duration, period) == round(duration / period) + 2
    simulator.AdvanceTo(0.1 * duration)
    before = sink.FindLog(context).data().__array_interface__["data"][0]
    simulator.AdvanceTo(duration)
    log = sink.FindLog(context)
    assert log.num_samples() == round(duration / period) + 1
    return log.data().__array_interface__["data"][0] != before


def test_reserved_logs_do_not_reallocate_during_the_run():
    assert 2.0 / 1e-3 > VectorLog.kDefaultCapacity  # the run below logs more than a log holds by default
    assert _log_buffer_moves(reserve=False)  # which grows it mid-run
    assert not _log_buffer_moves(reserve=True)


def test_the_reservation_is_bounded_and_checked():
    builder = DiagramBuilder()
    LogVectorOutput(builder.AddSystem(ConstantVectorSource(np.ones(2))).get_output_port(), builder, 1e-3)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    assert reserve_logs(diagram, context, 3600.0, 1e-3) == MAX_RESERVED_SAMPLES
    with pytest.raises(ValueError, match="period"):
        reserve_logs(diagram, context, 1.0, 0.0)
    with pytest.raises(ValueError, match="duration"):
        reserve_logs(diagram, context, float("nan"), 1e-3)
