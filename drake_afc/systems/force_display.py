"""ForceDisplaySystem: draws the contact force in Meshcat while a diagram simulates."""

from __future__ import annotations

from pydrake.systems.framework import LeafSystem

from drake_afc.math.task_state import CONTACT_WRENCH_SIZE, TASK_POSE_SIZE


class ForceDisplaySystem(LeafSystem):
    """Draws ``display`` (a :class:`drake_afc.task_view.ForceDisplay`) every ``period`` s (and at initialisation) while a diagram simulates.

    Input ports: ``contact_wrench`` (6: force (N) the environment applies to the tool, then moment, W) and
    ``task_pose`` (the tool point's position (m, W) first, then anything). The drawing is stamped with the
    context's time, so a Meshcat recording holds it."""

    def __init__(self, display, period: float):
        super().__init__()
        self._display = display
        self._wrench = self.DeclareVectorInputPort("contact_wrench", CONTACT_WRENCH_SIZE)
        self._pose = self.DeclareVectorInputPort("task_pose", TASK_POSE_SIZE)
        self.DeclarePeriodicPublishEvent(period, 0.0, self._publish)
        self.DeclareInitializationPublishEvent(self._publish)

    def _publish(self, context):
        wrench = self._wrench.Eval(context)
        pose = self._pose.Eval(context)
        self._display.draw(wrench[:3], pose[:3], context.get_time())
