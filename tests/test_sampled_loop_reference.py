"""The sampled loop as one system (drake_afc.systems.sampled_loop) computes what the separate sampled systems
computed: every metric and every logged array of 1 kHz runs equal, to 1e-9 relative (the paper case; the others
1e-8, CASE_TOLERANCE), the reference outputs in tests/data, written by `drake-afc run` on the code before the loop
was fused (the separate LeafSystems, each with its own sampled mode, and a zero-order hold on the torque).

The references (all `diagrams/paper_fig3_sampled_1khz.yaml`, `output.record_replay=false`):
- paper_fig3_sampled_1khz_*: the file as it is (AdaptiveFuzzy, 6 s, logged every 2 ms);
- sampled_1khz_oracle_*: `controller=!Oracle {}`, logged every 10 ms;
- sampled_1khz_impedance_*: `controller=!ReferenceImpedance {force_mode: track}`,
  `force_loop.estimate_stiffness=false`, logged every 10 ms;
- sampled_1khz_noise_*: `force_sensor.noise_std=0.1`, `force_loop.contact_threshold=0.55`,
  `controller.initial_weights.kind=nominal_prior`, `robot.payload_mass=1`, logged every 10 ms.
"""

import json
import os
from pathlib import Path

import numpy as np
import pytest
from threadpoolctl import threadpool_info

from drake_afc.scenario import load_scenario
from drake_afc.simulation import simulate

DATA = Path(__file__).resolve().parent / "data"
SAMPLED = "diagrams/paper_fig3_sampled_1khz.yaml"
TOLERANCE = 1e-9  # relative to each array's largest magnitude
# The other cases amplify round-off more, and their metrics include tiny orientation errors: OpenBLAS's AVX-512
# kernel instead of the AVX2 one moves the noisy case's timeseries by 1.8e-9, and J, M and the tool pose from the
# compiled chain (drake_afc.math.compiled_chain) instead of pydrake, equal to 1e-15, move the Oracle's and the noisy
# case's by 1.9e-9 and 2.8e-9 (the paper case's by 3.0e-10). A metric's absolute tolerance there is 1e-8 in its unit:
# the final orientation error (2e-7 rad in the impedance case) is an arccos near 1, whose resolution is ~1e-16 / theta
# (5e-10 rad at 2e-7 rad; the chain moved it by 1.1e-9 rad while the poses moved by 1e-12).
CASE_TOLERANCE = {name: 1e-8 for name in ("sampled_1khz_oracle", "sampled_1khz_impedance", "sampled_1khz_noise")}
_COARSE = ["output.log_period=0.01"]
CASES = {
    "paper_fig3_sampled_1khz": [],
    "sampled_1khz_oracle": [*_COARSE, "controller=!Oracle {}"],
    "sampled_1khz_impedance": [*_COARSE, "controller=!ReferenceImpedance {force_mode: track}",
                               "force_loop.estimate_stiffness=false"],
    # the reference predates the measured depth bound (force_loop.measured_depth_margin), which the sensor's noise
    # (0.1 N at F_d = 5 N) triggers now and then: off, so that the case still compares the loop with the reference
    "sampled_1khz_noise": [*_COARSE, "force_sensor.noise_std=0.1", "force_loop.contact_threshold=0.55",
                           "controller.initial_weights.kind=nominal_prior", "robot.payload_mass=1",
                           "force_loop.measured_depth_margin=null"],
}
# What the run measures about itself, not about the loop.
_NOT_COMPARED = {"wall_time_s", "realtime_factor"}


def _relative_difference(reference: np.ndarray, value: np.ndarray) -> float:
    """max |value - reference| / max |reference| over the finite entries (NaN and inf must sit in the same places)."""
    finite = np.isfinite(reference)
    np.testing.assert_array_equal(np.isfinite(value), finite)
    np.testing.assert_array_equal(value[~finite], reference[~finite])
    if not finite.any():
        return 0.0
    scale = max(float(np.max(np.abs(reference[finite]))), 1e-300)
    return float(np.max(np.abs(value[finite] - reference[finite]))) / scale


def _assert_metrics_equal(reference, value, tolerance, path="metrics"):
    if isinstance(reference, dict):
        # every metric the reference has (a metric added since is not part of the loop's result)
        assert set(value) >= set(reference), path
        for key in reference:
            if key not in _NOT_COMPARED:
                _assert_metrics_equal(reference[key], value[key], tolerance, f"{path}.{key}")
    elif isinstance(reference, float) and isinstance(value, float) and np.isfinite(reference):
        absolute = tolerance * 1e-3 if tolerance == TOLERANCE else tolerance
        assert value == pytest.approx(reference, rel=tolerance, abs=absolute), path
    else:
        assert value == reference, path


def _blas_kernel() -> str:
    return next((pool.get("architecture", "") for pool in threadpool_info() if pool["user_api"] == "blas"), "")


@pytest.fixture(autouse=True)
def _the_kernel_of_the_references():
    """The references were written with OpenBLAS's AVX2 kernel, which tests/conftest.py pins where the CPU has
    AVX2 (another kernel sums in another order, and the loop amplifies the last bits beyond 1e-9)."""
    if os.environ.get("OPENBLAS_CORETYPE") != "Haswell":
        pytest.skip("OpenBLAS's AVX2 kernel is not available here (no AVX2): the references' bits are not comparable")
    assert _blas_kernel() == "Haswell", (f"OpenBLAS runs its {_blas_kernel()!r} kernel although OPENBLAS_CORETYPE "
                                         "is Haswell: numpy was loaded before tests/conftest.py set it")


@pytest.mark.parametrize("name", CASES)
def test_the_fused_loop_reproduces_the_separate_sampled_systems(name):
    result = simulate(load_scenario(SAMPLED, ["output.record_replay=false", *CASES[name]]))
    reference = np.load(DATA / f"{name}_timeseries.npz")
    assert set(result.timeseries) == set(reference.files)
    worst = {key: _relative_difference(reference[key], np.asarray(result.timeseries[key])) for key in reference.files}
    tolerance = CASE_TOLERANCE.get(name, TOLERANCE)
    assert max(worst.values()) <= tolerance, {key: value for key, value in worst.items() if value > tolerance}
    _assert_metrics_equal(json.loads((DATA / f"{name}_metrics.json").read_text()), result.metrics, tolerance)
