"""Killing a run or a sweep (SIGINT, SIGTERM, SIGKILL) at several points leaves nothing that looks finished:
an earlier run folder stays as it was, partial output stays hidden beside its folder, and the next
run (or the sweep's resume) cleans up and completes.

Each kill runs ``drake-afc`` in a subprocess on a short horizon with the reference controller (~5 s each).
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from drake_afc.run_folder import verified_marker

ROOT = Path(__file__).resolve().parents[1]
PAPER = str(ROOT / "diagrams/paper_fig3.yaml")
SHORT = ["controller=!ReferenceImpedance {}", "simulation_duration=0.2"]
CLI = [sys.executable, "-m", "drake_afc.cli"]


def _sigint_as_in_a_terminal() -> None:
    """In the child before it starts: SIGINT's default action, as a terminal's foreground job has it (a suite run
    as a background job of a non-interactive shell passes SIGINT on ignored, and Python then keeps it ignored)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start(*args) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([*CLI, *args, "--quiet"], stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT,
                            start_new_session=True,  # its own process group, as a terminal's foreground job
                            preexec_fn=_sigint_as_in_a_terminal)


def _run_argv(out: Path) -> list[str]:
    return ["run", PAPER, "--out", str(out), *[a for o in SHORT for a in ("--set", o)]]


def _wait_for(folder: Path, patterns, process, timeout: float = 120.0) -> None:
    """Returns as soon as a file matching one of ``patterns`` (globs below ``folder``) is written after now."""
    start, end = time.time() - 1e-3, time.monotonic() + timeout

    def written():
        return any(p.stat().st_mtime >= start for pattern in patterns for p in folder.glob(pattern))

    while not written():
        assert process.poll() is None and time.monotonic() < end, "the run ended before the kill point"
        time.sleep(0.02)


def _stopped(process, signum) -> str:
    """Sends ``signum`` (SIGINT to the process group, as Ctrl-C does: a sweep's workers get it too); returns stderr
    once the process has ended with the status the CLI promises."""
    if signum == signal.SIGINT:
        os.killpg(process.pid, signum)
    else:
        process.send_signal(signum)
    _, err = process.communicate(timeout=120)
    if signum == signal.SIGKILL:
        assert process.returncode == -signal.SIGKILL
    else:  # one line, 128 + the signal
        assert process.returncode == 128 + signum, err
        assert err.splitlines() == ["drake-afc: interrupted" if signum == signal.SIGINT else
                                    "drake-afc: terminated (SIGTERM)"], err
    return err


def _hidden_leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


# Kill points: while it simulates (its partial folder exists), and while it writes (the timeseries exists, the
# figures not yet). The second pattern is where the code before the fix wrote, so this test fails on it.
RUN_POINTS = {"simulating": [".out.partial-*"],
              "writing": [".out.partial-*/timeseries.npz", "out/timeseries.npz"]}


@pytest.fixture(scope="module")
def earlier_run(tmp_path_factory):
    """A complete run folder that every interrupted run below targets: it must survive each of them."""
    folder = tmp_path_factory.mktemp("interrupted")
    process = _start(*_run_argv(folder / "out"))
    _, err = process.communicate(timeout=300)
    assert process.returncode == 0, err
    return folder, verified_marker(folder / "out")


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL], ids=lambda s: s.name)
@pytest.mark.parametrize("point", list(RUN_POINTS))
def test_an_interrupted_run_leaves_the_earlier_folder_as_it_was(earlier_run, point, signum):
    folder, marker = earlier_run
    process = _start(*_run_argv(folder / "out"), "--set", "output.record_replay=false")
    _wait_for(folder, RUN_POINTS[point], process)
    _stopped(process, signum)
    assert marker is not None and verified_marker(folder / "out") == marker  # untouched, still complete
    leftovers = _hidden_leftovers(folder)
    if signum == signal.SIGKILL:  # no clean-up ran: at most the hidden partial folder and the lock file
        assert all(name.startswith((".out.partial-", ".out.lock")) for name in leftovers), leftovers
    else:
        assert leftovers == []


def test_the_next_run_cleans_up_after_a_killed_one_and_replaces_the_folder_whole(earlier_run):
    folder, marker = earlier_run
    process = _start(*_run_argv(folder / "out"), "--set", "output.record_replay=false")
    _wait_for(folder, RUN_POINTS["writing"], process)
    _stopped(process, signal.SIGKILL)
    assert _hidden_leftovers(folder)
    process = _start(*_run_argv(folder / "out"), "--set", "output.record_replay=false")
    _, err = process.communicate(timeout=300)
    assert process.returncode == 0, err
    assert _hidden_leftovers(folder) == []
    new = verified_marker(folder / "out")
    assert new is not None and new != marker
    # Replaced whole: the earlier run's replay.html is not left beside the new outputs.
    assert "replay.html" in marker["files"] and not (folder / "out/replay.html").exists()


SWEEP = f"""base: {PAPER}
overrides: {SHORT + ["output.record_replay=false", "simulation_duration=0.05"]}
grid:
  surface.stiffness: [300, 1000, 3000]
"""


def _case_folders(out: Path) -> dict:
    return {p.name: verified_marker(p) for p in (out / "cases").iterdir() if not p.name.startswith(".")}


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL], ids=lambda s: s.name)
def test_an_interrupted_sweep_leaves_only_complete_cases_and_resumes(tmp_path, signum):
    sweep = tmp_path / "sweep.yaml"
    sweep.write_text(SWEEP)
    out = tmp_path / "out"
    process = _start("sweep", str(sweep), "--out", str(out), "--workers", "1")
    # Killed once a case is complete (a later one is running), or while the first one runs.
    _wait_for(out, ["cases/*/complete.json" if signum != signal.SIGTERM else "cases/.*.partial-*"], process)
    _stopped(process, signum)
    time.sleep(1.0)  # a worker that outlived the sweep would write within this time
    cases = _case_folders(out)
    assert all(marker is not None and marker["status"] == "ok" for marker in cases.values()), cases
    assert not (out / "results.csv").exists()
    if signum != signal.SIGKILL:
        return
    # Resume: the finished cases are skipped, the interrupted one is run again, the leftovers are removed.
    stamps = {name: (out / "cases" / name / "complete.json").stat().st_mtime_ns for name in cases}
    process = _start("sweep", str(sweep), "--out", str(out), "--workers", "1")
    _, err = process.communicate(timeout=300)
    assert process.returncode == 0, err
    assert {name: (out / "cases" / name / "complete.json").stat().st_mtime_ns for name in cases} == stamps
    assert all(m is not None and m["status"] == "ok" for m in _case_folders(out).values())
    assert len(_case_folders(out)) == 3 and _hidden_leftovers(out / "cases") == []
    assert (out / "results.csv").read_text().count(",ok,") == 3


@pytest.mark.parametrize("delay", [0.5, 1.0])
def test_a_stop_while_the_command_starts_is_one_line(tmp_path, delay):
    """SIGINT 0.2-1.5 s after the launch, while Python imports pydrake and Dask (a traceback, or pydrake's
    CRITICAL line and an ImportError, exit 1): one line, 130, nothing written."""
    process = _start(*_run_argv(tmp_path / "out"))
    time.sleep(delay)
    _stopped(process, signal.SIGINT)
    assert list(tmp_path.iterdir()) == []


def test_a_served_replay_ends_on_sigterm_as_terminated_and_on_ctrl_c_as_done(tmp_path):
    """``drake-afc replay DIR`` serves until stopped: SIGTERM is a termination (one line, 143; exit 0,
    silent), Ctrl-C the way to end it (exit 0)."""
    from test_replay import write_synthetic_run

    folder = write_synthetic_run(tmp_path / "run")
    for signum, status in ((signal.SIGTERM, 143), (signal.SIGINT, 0)):
        process = subprocess.Popen([*CLI, "replay", str(folder), "--fps", "10"], stderr=subprocess.PIPE, text=True,
                                   env={**os.environ, "PYTHONPATH": str(ROOT)}, cwd=ROOT, start_new_session=True,
                                   preexec_fn=_sigint_as_in_a_terminal)
        line = process.stderr.readline()
        while "replaying" not in line:  # serving from here on
            assert line, "the replay ended before serving"
            line = process.stderr.readline()
        os.killpg(process.pid, signum)
        _, err = process.communicate(timeout=60)
        assert process.returncode == status and err.splitlines() == (
            ["drake-afc: terminated (SIGTERM)"] if signum == signal.SIGTERM else []), err
