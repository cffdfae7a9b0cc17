"""The run's signal logs: one Drake VectorLogSink per logged port, and the record of a sampled loop (one port
carrying many signals, one sink, split by name when read)."""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, VectorLogSink

from drake_afc.nonfinite import leaf_systems

__all__ = ["RecordLogger", "add_signal_loggers", "reserve_logs"]

# The most samples reserve_logs reserves per log (100 s at a 2 ms log period; ~40 MB for a sampled run's logs).
MAX_RESERVED_SAMPLES = 50_000


def add_signal_loggers(builder: DiagramBuilder, ports: dict, period: float, record=None) -> dict:
    """Adds a VectorLogSink sampling every ``period`` s to each output port of ``ports`` (name -> port) and, with
    ``record`` (a port and its layout, name -> slice: e.g. SampledLoop's ``record`` and ``record_layout``), one
    more for all the record's signals. Returns name -> logger (read each with ``logger.FindLog(root_context)``,
    which gives ``data()`` and ``sample_times()``)."""
    loggers = {name: LogVectorOutput(port, builder, period) for name, port in ports.items()}
    if record is not None:
        port, layout = record
        sink = LogVectorOutput(port, builder, period)
        loggers.update({name: RecordLogger(sink, part) for name, part in layout.items()})
    return loggers


def reserve_logs(diagram, root_context, duration: float, period: float) -> int:
    """Gives every VectorLogSink of ``diagram`` (nested ones too) room in ``root_context`` for the samples of
    ``duration`` s at ``period`` s (at most MAX_RESERVED_SAMPLES), so that logging does not reallocate during the run:
    a log that grows copies all it holds (a sampled run's ~50 rows: about a megabyte, a tick's worth of time on this
    machine), a real-time loop's late tick. Returns the samples reserved per log."""
    if not (math.isfinite(duration) and duration >= 0.0 and period > 0.0):
        raise ValueError(f"reserve_logs: duration {duration!r} s must be >= 0 and period {period!r} s > 0")
    samples = min(MAX_RESERVED_SAMPLES, int(math.ceil(duration / period)) + 2)
    for system in leaf_systems(diagram):
        if isinstance(system, VectorLogSink):
            system.GetMutableLog(system.GetMyMutableContextFromRoot(root_context)).Reserve(samples)
    return samples


class RecordLogger:
    """One signal of a logged record vector (:func:`add_signal_loggers`): its rows of the record's log."""

    def __init__(self, sink, rows: slice):
        self._sink, self._rows = sink, rows

    def FindLog(self, root_context) -> "_RecordLog":  # noqa: N802 -- VectorLogSink's name
        return _RecordLog(self._sink.FindLog(root_context), self._rows)


class _RecordLog:
    def __init__(self, log, rows: slice):
        self._log, self._rows = log, rows

    def data(self) -> np.ndarray:
        return self._log.data()[self._rows]

    def sample_times(self) -> np.ndarray:
        return self._log.sample_times()
