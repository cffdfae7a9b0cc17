"""Shared fixtures (the paper scenario run once per session with the reference controller) and the layout of the
suite on pytest-xdist workers (``-n auto --dist loadgroup`` in pyproject.toml).

xdist sends work in units ("groups"): a worker runs a whole group, so that what its tests share is built once.
By default a group is a test module (its module- and session-scoped fixtures, its lru_caches of simulation
runs). The long closed-loop tests below are groups of their own (or share one with the tests that read the same
cached run), and the groups are handed out longest first, so that the two workers finish together. The seconds
are measured wall times (``pytest --durations``); a renamed test falls back to its module's group.

The suite pins OpenBLAS's kernel to its AVX2 one (Haswell) on x86-64 machines that have AVX2: OpenBLAS picks its
kernels by CPU, and kernels differ in the order they sum in, so the last bits of a 7x7 product differ between, e.g.,
an AVX2 and an AVX-512 machine. The closed loop amplifies such bits (the null-space rates are finite differences:
1e-16 in J becomes 1e-10 in its rate), and the stored-reference comparisons (tests/test_sampled_loop_reference.py,
1e-9) would then measure the machine, not the code: on an AVX-512 machine the Oracle case's torque differed by
1.4e-9 with the native kernel and by < 1e-9 with this one. Set before numpy is imported here, and inherited by the
xdist workers, which import it after.
"""

import os
import platform
from pathlib import Path


def _has_avx2() -> bool:
    try:
        return "avx2" in Path("/proc/cpuinfo").read_text().split()
    except OSError:
        return False


if platform.machine() in ("x86_64", "AMD64") and _has_avx2():
    os.environ.setdefault("OPENBLAS_CORETYPE", "Haswell")

import pytest  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

from drake_afc.scenario import load_scenario  # noqa: E402
from drake_afc.simulation import simulate  # noqa: E402

# One BLAS thread in every test process, for the whole session: simulate() limits the pools itself, and the tests
# that drive a Simulator directly get the same (multithreaded BLAS only spins on the controllers' 7x7 matrices).
threadpool_limits(limits=1, user_api="blas")

PAPER_FIG3 = "diagrams/paper_fig3.yaml"
REFERENCE_OVERRIDES = ["controller=!ReferenceImpedance {}", "force_loop.enabled=false",
                       "output.record_replay=false"]


@pytest.fixture(scope="session")
def reference_paper_run():
    """The 6 s paper scenario with the reference controller pressing by force feed-forward."""
    scenario = load_scenario(PAPER_FIG3, REFERENCE_OVERRIDES)
    return simulate(scenario)


_FORCE_LOOP = "tests/test_force_loop_closed_loop.py::"
_GUARD = "tests/test_singularity_guard.py::"
# (node id or its prefix, group, seconds): the tests of one group share cached runs (test_force_loop_closed_loop's
# lru_cache ``run``); the seconds order the groups (a group's are the sum of its tests'). Measured one module at a
# time (``-n 0 --durations``) on the shared 2-core machine.
_GROUPS = [
    ("tests/test_sweep.py::test_four_cases_on_two_workers", "sweep_resume", 28),
    (_FORCE_LOOP + "test_force_and_stiffness_converge[300.0-5.0]", "force_loop_eta", 6),
    (_FORCE_LOOP + "test_e2_", "force_loop_eta", 5),
    (_FORCE_LOOP + "test_e3_settling", "force_loop_eta", 17),
    (_FORCE_LOOP + "test_e3_strict", "force_loop_eta", 4),
    (_FORCE_LOOP + "test_e4_", "force_loop_eta", 0),
    (_FORCE_LOOP + "test_normalized_update", "force_loop_soft_surface", 9),
    (_FORCE_LOOP + "test_force_and_stiffness_converge[1000.0-8.0]", "force_loop_stiff", 6),
    (_FORCE_LOOP + "test_force_control_along_a_tilted", "force_loop_tilted", 7),
    (_FORCE_LOOP + "test_a_fixed_stiffness_guess", "force_loop_fixed_guess", 6),
    (_FORCE_LOOP + "test_a_second_material", "force_loop_second_material", 9),
    (_GUARD + "test_adaptive_controller_from_q_zero", "guard_adaptive", 18),
    (_GUARD + "test_reference_controller_from_q_zero_with_the_paper_error", "guard_reference", 11),
    (_GUARD + "test_theorem1_law_with_the_exact_model", "guard_oracle", 13),
    (_GUARD + "test_reference_controller_from_q_zero_without", "guard_reference_rest", 5),
    (_GUARD + "test_the_weights_are_held_in_proportion", "guard_windup", 9),
    ("tests/test_fuzzy_adaptive_controller.py::test_joint_limit_null_task", "joint_limit_null_task", 13),
    ("tests/test_fuzzy_adaptive_controller.py::test_d1_", "oracle_lyapunov", 6),
    ("tests/test_fuzzy_adaptive_controller.py::test_d3_", "oracle_zoh", 3),
    ("tests/test_sampled_control.py::test_the_model_free_defaults_converge_at_1khz", "sampled_1khz", 10),
    ("tests/test_faults.py::test_contact_loss", "faults_contact_loss", 16),
    ("tests/test_faults.py::test_frozen_sensor", "faults_frozen_sensor", 12),
    ("tests/test_faults.py::test_nan_dropout_in_contact", "faults_nan_dropout", 12),
    # the interrupted sweeps (CLI subprocesses, a Dask worker each) do not use the module's earlier_run fixture
    ("tests/test_reliability_interrupt.py::test_an_interrupted_sweep", "interrupted_sweeps", 48),
    # slow (CI's second step, `pytest -m slow tests/test_paper_scenario.py`): the Figure 4 sweep, the strict-policy
    # run and the 1 kHz run beside the module's 6 s paper run (its fixture, the module's group)
    ("tests/test_paper_scenario.py::test_fig4_sweep", "paper_fig4_sweep", 90),
    ("tests/test_paper_scenario.py::test_the_1khz_sampled", "paper_sampled_1khz", 20),
    ("tests/test_paper_scenario.py::test_the_model_free_defaults_meet_f1_to_f6_at_other_ticks[0.0005]",
     "paper_sampled_2khz", 25),
    ("tests/test_paper_scenario.py::test_the_model_free_defaults_meet_f1_to_f6_at_other_ticks[0.002]",
     "paper_sampled_500hz", 15),
    ("tests/test_paper_scenario.py::test_strict_policy", "paper_strict_policy", 8),
    # the LCM loop (tests/test_lcm_loop.py): the 6 s lockstep beside the direct run (slow), and the two-process
    # runs, each with a robot process of its own on its own udpm port
    ("tests/test_lcm_loop.py::test_the_lcm_loop_reproduces_the_whole_paper", "lcm_paper_run", 31),
    ("tests/test_lcm_loop.py::test_an_interrupted_controller", "lcm_interrupted_controller", 19),
    # slow: the delay-aware 1 kHz loop in lockstep with 1 and 2 FRI steps of delay, and the undelayed law's run
    ("tests/test_delayed_tick.py::test_the_delay_aware_1khz_loop_tracks_paper_fig3[1]", "delay_aware_1", 17),
    ("tests/test_delayed_tick.py::test_the_delay_aware_1khz_loop_tracks_paper_fig3[2]", "delay_aware_2", 16),
]
# Modules (their own group) with a long shared fixture or long tests, seconds as above (without the tests of
# their own groups above).
_MODULE_SECONDS = {
    "tests/test_reliability_outputs.py": 56, "tests/test_reliability_interrupt.py": 33,
    "tests/test_dask_cluster.py": 21, "tests/test_damping_rate_limit.py": 20, "tests/test_reference_controller.py": 14,
    "tests/test_replay.py": 13, "tests/test_compose.py": 13, "tests/test_sampled_control.py": 9,
    "tests/test_faults.py": 8, "tests/test_compiled_law.py": 8, "tests/test_null_hold.py": 7,
    "tests/test_fuzzy_adaptive_controller.py": 7, "tests/test_cli.py": 6, "tests/test_force_sensor.py": 6,
    "tests/test_sampled_ticks.py": 6, "tests/test_scenario.py": 5, "tests/test_scenario_property.py": 4,
    "tests/test_projector.py": 4, "tests/test_paper_scenario.py": 30, "tests/test_limit_aware_reference.py": 30,
    "tests/test_lcm_loop.py": 13, "tests/test_hardware_station.py": 6, "tests/test_delayed_tick.py": 4,
}


def _group(nodeid: str) -> tuple[str, float]:
    for prefix, group, _ in _GROUPS:
        if nodeid.startswith(prefix):
            return group, sum(seconds for _, g, seconds in _GROUPS if g == group)
    module = nodeid.split("::")[0]
    return module, _MODULE_SECONDS.get(module, 0.0)


def pytest_collection_modifyitems(config, items):
    """Marks every test with its xdist group and orders the groups longest first (stable: a group's tests keep
    their order). Every worker collects in the same order, as xdist requires."""
    groups = {}
    for item in items:
        group, seconds = _group(item.nodeid)
        item.add_marker(pytest.mark.xdist_group(group))
        groups[item.nodeid] = (group, seconds)
    first_index = {}
    for index, item in enumerate(items):
        first_index.setdefault(groups[item.nodeid][0], index)
    items.sort(key=lambda item: (-groups[item.nodeid][1], first_index[groups[item.nodeid][0]]))
