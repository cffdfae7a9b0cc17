"""drake_afc.realtime_scheduling: SCHED_FIFO for a real-time loop while it runs, a clear error where the OS refuses,
and the configs' checks of the priority."""

import os

import pytest

from drake_afc.hardware_station_config import HardwareStationConfig
from drake_afc.realtime_scheduling import realtime_scheduling
from drake_afc.sim_iiwa_lcm_config import SimIiwaConfig
from drake_afc.validation import ScenarioError

linux_only = pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="no sched_setscheduler on this OS")


def fifo_allowed() -> bool:
    """Whether this process may take SCHED_FIFO (root, CAP_SYS_NICE or an rtprio limit)."""
    if not hasattr(os, "sched_setscheduler"):
        return False
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except PermissionError:
        return False
    os.sched_setscheduler(0, policy, param)
    return True


def test_none_changes_nothing():
    before = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) if hasattr(os, "sched_getscheduler") \
        else None
    with realtime_scheduling(None):
        if before is not None:
            assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before


@linux_only
def test_fifo_inside_and_the_previous_policy_after():
    if not fifo_allowed():
        pytest.skip("this process may not take SCHED_FIFO")
    before = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    with realtime_scheduling(7):
        assert os.sched_getscheduler(0) == os.SCHED_FIFO and os.sched_getparam(0).sched_priority == 7
    assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before
    with pytest.raises(RuntimeError, match="inside"), realtime_scheduling(3):
        raise RuntimeError("inside")  # restored on an error too
    assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before


@linux_only
def test_a_refusal_is_a_clear_error(monkeypatch):
    def refuse(pid, policy, param):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    with pytest.raises(PermissionError, match="SCHED_FIFO at priority 50 needs the privilege.*realtime_priority"):
        with realtime_scheduling(50, "drake-afc robot run"):
            pytest.fail("the block ran without the scheduling it asked for")


@pytest.mark.parametrize("config", [HardwareStationConfig, SimIiwaConfig])
@pytest.mark.parametrize("priority", [0, 100, -1, True, 50.0, "50"])
def test_the_configs_refuse_a_priority_outside_1_to_99(config, priority):
    with pytest.raises(ScenarioError, match="realtime_priority must be null .* or a SCHED_FIFO priority 1..99"):
        config(realtime_priority=priority).validate()
    config(realtime_priority=99).validate()
    config(realtime_priority=None).validate()
