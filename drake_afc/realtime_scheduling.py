"""Real-time scheduling for a loop paced by the wall clock (the controller against a robot, the simulated robot).

Under Linux's default scheduler (CFS, SCHED_OTHER) a loop that sleeps until its next tick and wakes while the cores
are busy can wait for a time slice of several milliseconds; under SCHED_FIFO a waking thread preempts every
SCHED_OTHER one at once, which is how robot drivers run (drake-iiwa-driver's FRI thread, ros2_control's loops).
The other side of it: a FIFO loop that has fallen behind runs back to back (Drake's Simulator catches up without
sleeping) and starves the SCHED_OTHER work of its core, the kernel's network processing included, unless the
kernel throttles real-time threads (``/proc/sys/kernel/sched_rt_runtime_us`` below its period). It is for a
controller with a core of its own; docs/hardware.md, "Real time, measured", has what it did on this machine, where
the simulated robot shares the two cores (``benchmarks/bench_realtime_lcm.py --realtime-priority``).

:func:`realtime_scheduling` sets SCHED_FIFO at a priority for the calling thread while a run lasts and restores
the thread's policy after. SCHED_FIFO needs the privilege (root, CAP_SYS_NICE, or an ``rtprio`` limit in
/etc/security/limits.conf); without it the error says so, before anything is commanded.
"""

from __future__ import annotations

import contextlib
import os

from drake_afc.validation import require

__all__ = ["MAX_REALTIME_PRIORITY", "realtime_scheduling", "require_realtime_priority"]

MAX_REALTIME_PRIORITY = 99  # SCHED_FIFO's priorities on Linux: 1 (lowest) .. 99


def require_realtime_priority(priority, path: str) -> None:
    """Checks a config's ``realtime_priority``: None (the OS default scheduling) or an int in 1..99."""
    require(priority is None or (isinstance(priority, int) and not isinstance(priority, bool)
                                 and 1 <= priority <= MAX_REALTIME_PRIORITY), path,
            f"must be null (the OS default scheduling) or a SCHED_FIFO priority 1..{MAX_REALTIME_PRIORITY}, "
            f"got {priority!r}")


@contextlib.contextmanager
def realtime_scheduling(priority: int | None, what: str = "the loop"):
    """The calling thread under SCHED_FIFO at ``priority`` (1..99) inside the block, its previous policy after.
    None: nothing changes. OSError with the reason where the OS refuses (no privilege, no SCHED_FIFO)."""
    if priority is None:
        yield
        return
    require_realtime_priority(priority, "realtime_priority")
    if not hasattr(os, "sched_setscheduler"):
        raise OSError(f"{what}: real-time scheduling (SCHED_FIFO) is not available on this OS; set "
                      "realtime_priority to null")
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError as error:
        raise PermissionError(
            f"{what}: SCHED_FIFO at priority {priority} needs the privilege (root, CAP_SYS_NICE or an rtprio limit "
            "in /etc/security/limits.conf); set realtime_priority to null to run under the default scheduler "
            f"({error.strerror})") from None
    try:
        yield
    finally:
        os.sched_setscheduler(0, policy, param)
