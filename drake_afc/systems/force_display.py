"""ForceDisplaySystem: draws the contact force in Meshcat while a diagram simulates."""

from __future__ import annotations

import math

from pydrake.systems.framework import LeafSystem

from drake_afc.math.task_state import CONTACT_WRENCH_SIZE, TASK_POSE_SIZE


class ForceDisplaySystem(LeafSystem):
    """Draws ``display`` (a :class:`drake_afc.task_view.ForceDisplay`) every ``period`` s (and at initialisation) while a diagram simulates.

    Input ports: ``contact_wrench`` (6: force (N) the environment applies to the tool, then moment, W) and
    ``task_pose`` (the tool point's position (m, W) first, then anything). The drawing is stamped with the
    context's time, so a Meshcat recording holds it.

    ``tick`` (s): in a sampled loop (the inputs computed once per tick) the drawing is made at the first tick at
    or after each frame time instead, by a publish event at the tick, so that the inputs are never evaluated
    between ticks and no event falls between them."""

    def __init__(self, display, period: float, tick: float | None = None):
        super().__init__()
        self._display = display
        self._period = float(period)
        self._tick = tick
        self._wrench = self.DeclareVectorInputPort("contact_wrench", CONTACT_WRENCH_SIZE)
        self._pose = self.DeclareVectorInputPort("task_pose", TASK_POSE_SIZE)
        if tick is None:
            self.DeclarePeriodicPublishEvent(period, 0.0, self._publish)
        else:
            self.DeclarePeriodicPublishEvent(tick, 0.0, self._publish_at_tick)
        self.DeclareInitializationPublishEvent(self._publish)

    def _publish_at_tick(self, context):
        """Draws at the tick that reaches a new frame (frame k at k * period)."""
        t = context.get_time()
        slack = 1e-9 * max(1.0, t)  # k * tick is not exact in floating point
        if math.floor((t + slack) / self._period) != math.floor((t + slack - self._tick) / self._period):
            self._publish(context)

    def _publish(self, context):
        wrench = self._wrench.Eval(context)
        pose = self._pose.Eval(context)
        self._display.draw(wrench[:3], pose[:3], context.get_time())
