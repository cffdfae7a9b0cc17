"""Real-time scheduling for a loop paced by the wall clock (the controller against a robot, the simulated robot).

Under Linux's default scheduler (CFS, SCHED_OTHER) a process that sleeps until its next tick and wakes while the
machine's cores are busy waits for a time slice of several milliseconds: measured here, a 1 kHz controller against
the simulated robot on two cores missed 300-450 of 6000 deadlines by up to 12-18 ms, with both processes at nice
-10 and the cores 30-40 % idle on average. Under SCHED_FIFO a waking process preempts every SCHED_OTHER one at
once, which is how robot drivers run (drake-iiwa-driver's FRI thread, ros2_control); the worst miss fell to ~2 ms
(``benchmarks/bench_realtime_lcm.py`` measures it).

:func:`realtime_scheduling` sets SCHED_FIFO at a priority for the calling thread while a run lasts and restores
the thread's policy after. SCHED_FIFO needs the privilege (root, CAP_SYS_NICE, or an ``rtprio`` limit in
/etc/security/limits.conf); without it the error says so, before anything is commanded. Linux bounds what
real-time threads may take (``/proc/sys/kernel/sched_rt_runtime_us``, 95 % of each second by default), so a loop
that falls behind cannot lock the machine up; the loops here stop anyway once a tick is ``max_lateness`` late.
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
