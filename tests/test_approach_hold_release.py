"""The force loop's approach speed bound where holding joint 2 costs the press its speed (force_loop.
approach_speed_bound_at, ``force_loop.approach_held_joint_speed``), closed loop on two tasks of the former test
sample (diagrams/generalisation_test_52052.yaml): without the cap on joint 2's motion each misses a criterion, with
the defaults neither does.

- task_14: Z_2 = 0 at the contact, so no self-motion moves joint 2 and the dive's own speed sets joint 2's; tracked a
  few per cent ahead of its reference, the uncapped dive (0.4 m/s) moved joint 2 0.06 rad/s faster than the plan.
- task_41: Z_2 passes 0 during the press, holding joint 2 takes ever more self-motion per unit of pressing, and the
  hold's bound alone fell to 0.018 m/s: the force reached its band 0.66 s after the contact.
"""

from pathlib import Path

import pytest

from drake_afc.scenario import load_scenario
from drake_afc.simulation import simulate
from drake_afc.sweep import load_sweep

SAMPLE = Path(__file__).resolve().parents[1] / "diagrams" / "generalisation_test_52052.yaml"
UNCAPPED = "force_loop.approach_held_joint_speed=null"  # the hold's bound alone
F3_S, F5_RAD_PER_S = 0.5, 0.02  # the study's F3 and F5 tolerances (tools/generalisation_report.py)
EXCESS = "joint2_velocity_excess_over_plan_max_after_1s_rad_per_s"


def _metrics(task: str, *overrides: str) -> dict:
    sweep = load_sweep(SAMPLE, case_patterns=[f"*{task}"])
    (case,) = sweep.cases
    scenario = load_scenario(sweep.base, [*sweep.overrides, *case.overrides, *overrides])
    return simulate(scenario, quiet=True).metrics


@pytest.mark.slow
def test_where_no_self_motion_moves_joint_2_the_cap_keeps_it_near_its_plan():
    capped, uncapped = _metrics("task_14"), _metrics("task_14", UNCAPPED)
    assert uncapped[EXCESS] > F5_RAD_PER_S  # measured 0.062 rad/s
    assert capped[EXCESS] <= F5_RAD_PER_S
    assert capped["force_settling_time_s"] <= F3_S
    # joint 2 moves no faster than the cap, with the few per cent the dive is tracked ahead of its reference
    assert capped["joint2_velocity_max_after_1s_rad_per_s"] <= 1.1 * 0.2 < uncapped["joint2_velocity_max_after_1s_rad_per_s"]


@pytest.mark.slow
def test_where_the_hold_would_stall_the_press_the_approach_gives_it_up():
    released, held = _metrics("task_41"), _metrics("task_41", UNCAPPED)
    assert held["force_settling_time_s"] > F3_S  # measured 0.66 s
    assert released["force_settling_time_s"] <= F3_S
    assert released[EXCESS] <= F5_RAD_PER_S  # judged against the plan its bound makes
