"""`drake-afc sweep --scheduler` against a real Dask cluster: a `dask scheduler` and a `dask worker` started as
separate processes on the loopback address, as a user starts them on cluster hosts."""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

SWEEP = """
base: {base}
# 0.05 s cases: what runs where is tested (the paper's controller: the suite's only sweep on it in a Dask worker)
overrides: ["output.record_replay=false", "simulation_duration=0.05"]
cases:
  - name: soft
    set: ["surface.stiffness=300"]
  - name: stiff
    set: ["surface.stiffness=1000"]
"""


def _dask(*args) -> list[str]:
    """The `dask` command of this environment (the console script next to this Python, else the module)."""
    script = Path(sys.executable).with_name("dask")
    if script.is_file():
        return [str(script), *args]
    module = {"scheduler": "distributed.cli.dask_scheduler", "worker": "distributed.cli.dask_worker"}[args[0]]
    return [sys.executable, "-m", module, *args[1:]]


def _stop(process: subprocess.Popen) -> None:
    """Ends ``process`` and its children (it leads its own process group): SIGTERM, then SIGKILL after 10 s."""
    if process.poll() is None:
        try:
            os.killpg(process.pid, signal.SIGTERM)
            process.wait(timeout=10)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            pass
    try:
        os.killpg(process.pid, signal.SIGKILL)  # the worker's nanny child, if it outlived its parent
    except ProcessLookupError:
        pass
    process.wait(timeout=10)


@pytest.fixture()
def dask_cluster(tmp_path):
    """(scheduler address, log dir): a scheduler and one single-threaded worker on 127.0.0.1, stopped after the
    test whatever its outcome. The worker imports drake_afc from this checkout (PYTHONPATH)."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))
    scheduler_file = tmp_path / "scheduler.json"
    processes = []
    logs = []

    def start(name, args):
        log = (tmp_path / f"{name}.log").open("w")
        logs.append(log)
        # port 0: the scheduler takes a free port and writes its address into the scheduler file
        processes.append(subprocess.Popen(_dask(*args), cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT,
                                          stdin=subprocess.DEVNULL, start_new_session=True))

    try:
        start("scheduler", ["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                            "--scheduler-file", str(scheduler_file)])
        deadline = time.monotonic() + 60
        address = None
        while address is None:
            assert processes[0].poll() is None, (tmp_path / "scheduler.log").read_text()
            assert time.monotonic() < deadline, "the scheduler did not start in 60 s"
            try:
                address = json.loads(scheduler_file.read_text())["address"]
            except (FileNotFoundError, ValueError, KeyError):  # not written yet, or half written
                time.sleep(0.2)
        assert address.startswith("tcp://127.0.0.1:")
        start("worker", ["worker", address, "--nworkers", "1", "--nthreads", "1", "--no-dashboard",
                         "--host", "127.0.0.1", "--name", "loopback-worker"])
        yield address, tmp_path
    finally:
        for process in reversed(processes):
            _stop(process)
        for log in logs:
            log.close()


def _wait_for_worker(address: str, timeout: float = 120) -> None:
    from dask.distributed import Client

    with Client(address, timeout=30) as client:
        client.wait_for_workers(1, timeout=timeout)


def test_sweep_through_a_scheduler_on_separate_processes(dask_cluster, tmp_path):
    address, logs = dask_cluster
    _wait_for_worker(address)
    sweep = tmp_path / "sweep.yaml"
    sweep.write_text(SWEEP.format(base=ROOT / "diagrams" / "paper_fig3.yaml"))
    out = tmp_path / "out"
    done = subprocess.run([sys.executable, "-m", "drake_afc.cli", "sweep", str(sweep), "--out", str(out),
                           "--scheduler", address, "--quiet"], cwd=ROOT, capture_output=True, text=True, timeout=300,
                          env=dict(os.environ, PYTHONPATH=os.pathsep.join(
                              filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))))
    assert done.returncode == 0, done.stderr + (logs / "worker.log").read_text()[-3000:]
    with (out / "results.csv").open() as stream:
        rows = list(csv.DictReader(stream))
    assert [r["case"] for r in rows] == ["soft", "stiff"]
    assert [r["status"] for r in rows] == ["ok", "ok"], [r["error"] for r in rows]
    assert all(float(r["simulation_duration_s"]) == 0.05 for r in rows)
    for name in ("soft", "stiff"):
        assert (out / "cases" / name / "metrics.json").is_file()

    # The cases ran on the external worker, through the scheduler: it holds both tasks' transitions.
    from dask.distributed import Client

    with Client(address, timeout=30) as client:
        workers = [w["name"] for w in client.scheduler_info()["workers"].values()]
        keys = client.run_on_scheduler(lambda dask_scheduler: sorted(
            {str(entry[0]) for entry in dask_scheduler.transition_log if "case-" in str(entry[0])}))
    assert workers == ["loopback-worker"]
    assert keys == ["case-soft", "case-stiff"]
