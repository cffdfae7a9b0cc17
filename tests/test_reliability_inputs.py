"""Bad input, careless or hostile, is exit status 2 with one line naming the field, before anything runs.

One table: each row writes its files into a fresh folder and runs ``drake-afc`` in this process. No row
simulates: every check comes before the diagram is built.
"""

import contextlib
import os
import re
import time
from pathlib import Path

import numpy as np
import pytest

from drake_afc.cli import main
from drake_afc.run_folder import folder_lock, write_marker

PAPER = str(Path("diagrams/paper_fig3.yaml").resolve())
# A 9^7 = 4.8e6-leaf list in a few hundred bytes (YAML anchors): a message reproducing it would be ~50 MB.
ANCHOR_BOMB = ("[&a [&b [&c [&d [&e [&f [&g [1,1,1,1,1,1,1,1,1], *g,*g,*g,*g,*g,*g,*g,*g], *f,*f,*f,*f,*f,*f,*f,*f],"
               " *e,*e,*e,*e,*e,*e,*e,*e], *d,*d,*d,*d,*d,*d,*d,*d], *c,*c,*c,*c,*c,*c,*c,*c], *b,*b,*b,*b,*b,*b,*b,"
               "*b], *a,*a,*a,*a,*a,*a,*a,*a]")
SWEEP_BASE = f"base: {PAPER}\n"
# Special entries of a row's files (written in order): FIFO as a file's content makes it a named pipe;
# {MARKED: folder} writes the folder's complete.json (listing the files before it); {LOCKED: folder} holds that
# folder's lock while the row runs, as another run would.
FIFO, MARKED, LOCKED = object(), "<marked>", "<locked>"


def _run(*overrides):
    return ["run", PAPER, "--out", "{tmp}/out", *[a for o in overrides for a in ("--set", o)]]


def _scenario_file(text, name="scenario.yaml"):
    """A ``run`` of a scenario file holding ``text`` (bytes or str)."""
    return {name: text}, ["run", "{tmp}/" + name, "--out", "{tmp}/out"]


def _sweep_file(text):
    return {"sweep.yaml": SWEEP_BASE + text}, ["sweep", "{tmp}/sweep.yaml", "--out", "{tmp}/out"]


_GRID = "grid: {surface.stiffness: [300]}\n"

# (id, files to write {name: content}, argv with {tmp}, a regex the one error line must match after "drake-afc: ")
CASES = [
    # files that are not scenarios
    ("binary", *_scenario_file(bytes(range(256)) * 4), r"invalid scenario: scenario file .* is not a text file"),
    ("empty", *_scenario_file(""), r"invalid scenario: .*scenario\.yaml is empty"),
    ("directory", {"folder.yaml/x": "{}"}, ["run", "{tmp}/folder.yaml", "--out", "{tmp}/out"],
     r"invalid scenario: scenario file .*folder\.yaml is a folder"),
    ("tag on a plain field", *_scenario_file("surface: !SurfaceConfig {stiffness: 5}\n"),
     r"invalid scenario: surface takes no !SurfaceConfig tag"),
    ("duplicate key", *_scenario_file("surface:\n  stiffness: -5\nsurface:\n  stiffness: 5\n"),
     r"invalid scenario: .*duplicate key 'surface' .* line 3"),
    ("duplicate nested key", *_scenario_file("surface:\n  stiffness: -5\n  stiffness: 5\n"),
     r"invalid scenario: .*duplicate key 'stiffness'"),
    ("base-60 number", {}, _run("simulation_duration=1:30"), r"invalid scenario: .*'1:30' is a YAML 1\.1 base-60"),
    # values: the field and its range, the value cut to 200 characters
    ("anchor bomb", {}, _run(f"surface.stiffness={ANCHOR_BOMB}"),
     r"invalid scenario: surface\.stiffness must be a number"),
    ("long name", {}, _run("name=" + "x" * 1_000_000), r"invalid scenario: name must be 1 to 100 printable"),
    ("sample period", {}, _run("force_sensor.sample_period=1e-300"), r"force_sensor\.sample_period must be in \[1e-05"),
    ("tiny contact time", {}, _run("trajectory.contact_time=1e-308"), r"trajectory\.contact_time must be in \[0\.001"),
    ("huge contact time", {}, _run("trajectory.contact_time=1e308"), r"trajectory\.contact_time must be in"),
    ("huge descent", {}, _run("trajectory.descent=1e308"), r"trajectory\.descent must be in \[0, 2\] m"),
    ("huge normal", {}, _run("surface.normal=[0, 0, -1e308]"), r"surface\.normal must be 3 finite numbers in"),
    ("subnormal mass", {}, _run("robot.link_mass_scale=[1e-320, 1, 1, 1, 1, 1, 1]"),
     r"robot\.link_mass_scale entries must be in \[0\.001, 1000\]"),
    ("huge payload", {}, _run("robot.payload_mass=1e308"), r"robot\.payload_mass must be in \[0, 100\] kg"),
    ("huge gain", {}, _run("controller=!ReferenceImpedance {position_stiffness: 1e308}"),
     r"controller\.position_stiffness must be in \(0, 1e\+06\]"),
    ("tiny IK step", {}, _run("controller=!JointInverseDynamics {ik_step: 1e-300}"),
     r"controller\.ik_step must be in \[0\.0001, 0\.1\] s"),
    ("IK pre-pass over a long run", {}, _run("controller=!JointInverseDynamics {ik_step: 1e-4}",
                                             "simulation_duration=1000"),
     r"controller\.ik_step gives 1e\+07 pre-pass steps over simulation_duration = 1000 s"),
    # what ran too long or was read as something else
    ("tiny IK step of the fuzzy tube", {}, _run("controller.premise.ik_step=1e-9", "max_wall_time=10"),
     r"controller\.premise\.ik_step must be in \[0\.0001, 0\.1\] s"),
    ("tiny real-time rate", {}, _run("simulator.target_realtime_rate=1e-9", "max_wall_time=5"),
     r"simulator\.target_realtime_rate must be 0 \(as fast as possible\) or at least simulator\.max_step_size / 1 s "
     r"= 0\.002 .*got 1e-09"),
    ("octal 010", {}, _run("robot.payload_mass=010"), r"'010' is a YAML 1\.1 octal number, which is not accepted"),
    ("hexadecimal 0x10", {}, _run("robot.payload_mass=0x10"), r"'0x10' is a YAML 1\.1 hexadecimal number"),
    ("binary 0b11", {}, _run("robot.payload_mass=0b11"), r"'0b11' is a YAML 1\.1 binary number"),
    ("underscores 1_000", {}, _run("simulation_duration=1_000"), r"'1_000' is a YAML 1\.1 number with underscores"),
    ("name 1e5", *_scenario_file('name: "1e5"\n'), r"name must not be a number in exponent form .*got '1e5'"),
    ("FIFO", *_scenario_file(FIFO), r"invalid scenario: scenario file .*scenario\.yaml is not a regular file"),
    ("tag on an optional field", {}, _run("faults.sensor_dropout=!SensorDropout {}"),
     r"faults\.sensor_dropout takes no !SensorDropout tag \(it is a SensorDropout, not a choice of types\)$"),
    ("5000 [", *_scenario_file("[" * 5000), r"invalid scenario: .*scenario\.yaml: not valid YAML: nested too deeply"),
    # sweep files
    ("sweep: binary", {"sweep.yaml": b"\x00\xff" * 50}, ["sweep", "{tmp}/sweep.yaml", "--out", "{tmp}/out"],
     r"invalid sweep: sweep file .* is not a text file"),
    ("sweep: empty", {"sweep.yaml": ""}, ["sweep", "{tmp}/sweep.yaml", "--out", "{tmp}/out"],
     r"invalid sweep: .* must be a YAML mapping"),
    ("sweep: base 5", {"sweep.yaml": "base: 5\n" + _GRID}, ["sweep", "{tmp}/sweep.yaml", "--out", "{tmp}/out"],
     r"invalid sweep: .* base must be the path of a scenario file, got 5"),
    ("sweep: scalar grid value", *_sweep_file("grid: {surface.stiffness: 300}\n"),
     r"grid\.surface\.stiffness must be a non-empty list"),
    ("sweep: random without samples", *_sweep_file("random: {fields: {robot.payload_mass: {uniform: [0, 1]}}}\n"),
     r"random\.samples must be an integer in \[1, 10000\], got None"),
    ("sweep: a billion samples", *_sweep_file("random: {samples: 1000000000, fields: {a: {choice: [1]}}}\n"),
     r"random\.samples must be an integer in \[1, 10000\]"),
    ("sweep: negative loguniform", *_sweep_file("random: {samples: 2, fields: {surface.stiffness: "
                                                "{loguniform: [-1, 10]}}}\n"),
     r"random\.fields\.surface\.stiffness\.loguniform must be \[lo, hi\], finite numbers with 0 < lo"),
    ("sweep: huge grid", *_sweep_file("grid: {a: [" + ",".join(map(str, range(101))) + "], b: ["
                                      + ",".join(map(str, range(101))) + "]}\n"),
     r"grid expands to 10201 cases, more than 10000"),
    ("sweep: duplicate key", *_sweep_file(_GRID + "grid: {surface.stiffness: [1000]}\n"), r"duplicate key 'grid'"),
    ("sweep: 5000 [", {"sweep.yaml": "[" * 5000}, ["sweep", "{tmp}/sweep.yaml", "--out", "{tmp}/out"],
     r"invalid sweep: .*sweep\.yaml: not valid YAML: nested too deeply"),
    ("sweep: the same grid value twice", *_sweep_file("grid: {control_period: [1e-5, 0.00001]}\n"),
     r"grid\.control_period lists the same value twice \(1e-05 and 1e-05\)"),
    ("sweep: octal in a grid", *_sweep_file("grid: {robot.payload_mass: [010]}\n"), r"'010' is a YAML 1\.1 octal"),
    # case names are folder names
    ("case name ../../escaped", *_sweep_file("cases: [{name: ../../escaped}]\n"), r"cases\[0\]\.name must be 1 to 100"),
    ("case name absolute", *_sweep_file("cases: [{name: /tmp/abs}]\n"), r"cases\[0\]\.name must be"),
    ("case name ..", *_sweep_file("cases: [{name: ..}]\n"), r"cases\[0\]\.name must be"),
    ("case name ./soft", *_sweep_file("cases: [{name: soft}, {name: ./soft}]\n"), r"cases\[1\]\.name must be"),
    ("case names Soft, soft", *_sweep_file("cases: [{name: soft}, {name: Soft}]\n"),
     r"duplicate case names \(ignoring case\) \['Soft', 'soft'\]"),
    ("matrix option ..", *_sweep_file("matrix: {controller: {'..': []}}\n"), r"matrix\.controller option name must"),
    # command line
    ("workers 0", *_sweep_file(_GRID), r"invalid sweep: --workers must be an integer in \[1, 64\], got 0",),
    ("scheduler not a url", *_sweep_file(_GRID), r"invalid sweep: --scheduler must be a Dask scheduler address"),
    ("scheduler without a port", *_sweep_file(_GRID), r"--scheduler must be a Dask scheduler address like "
     r"tcp://host:8786, got 'tcp://127\.0\.0\.1'"),
    ("scheduler over udp", *_sweep_file(_GRID), r"--scheduler must be a Dask scheduler address .*got 'udp://"),
    ("workers not a number", *_sweep_file(_GRID), r"invalid arguments: argument --workers: invalid int value"),
    # output folders, checked before anything runs
    ("out empty", {}, ["run", PAPER, "--out", ""], r"invalid output folder: --out must name a folder"),
    ("out is the cwd", {}, ["run", PAPER, "--out", "."], r"invalid output folder: --out \. is the current directory"),
    ("out above the cwd", {}, ["run", PAPER, "--out", ".."], r"--out \.\. is the current directory or holds it"),
    ("out holds the input", {"in/scenario.yaml": "name: mine  # a comment\n"},
     ["run", "{tmp}/in/scenario.yaml", "--out", "{tmp}/in"], r"--out .*in holds the input .*scenario\.yaml"),
    ("sweep out holds the sweep file", {"in/sweep.yaml": SWEEP_BASE + _GRID},
     ["sweep", "{tmp}/in/sweep.yaml", "--out", "{tmp}/in"], r"--out .*in holds the input .*sweep\.yaml"),
    ("out is a file", {"out": "data"}, ["run", PAPER, "--out", "{tmp}/out"], r"--out .*out is a file, not a folder"),
    ("out under a file", {"file": "data"}, ["run", PAPER, "--out", "{tmp}/file/out"],
     r".*file is a file, not a folder"),
    ("out name 300 bytes", {}, ["run", PAPER, "--out", "{tmp}/" + "n" * 300],
     r"the folder name must be at most 200 bytes, got 300"),
    ("out holds foreign files", {"out/notes.txt": "mine", "out/metrics.json": "{}"},
     ["run", PAPER, "--out", "{tmp}/out"], r"--out .*out holds files that are not a drake-afc run's \(notes\.txt\)"),
    ("sweep out is a run folder", {"sweep.yaml": SWEEP_BASE + _GRID, "out/metrics.json": "{}"},
     ["sweep", "{tmp}/sweep.yaml", "--out", "{tmp}/out"],
     r"holds files that are not a drake-afc sweep's \(metrics\.json"),
    # only a verified earlier run is replaced; a folder of a run's file names is someone's
    ("out holds a user's files of a run's names", {"out/metrics.json": "{}", "out/scenario.yaml": "name: mine\n",
                                                   "out/figures/final_plot_v7.png": b"\x89PNG"},
     ["run", PAPER, "--out", "{tmp}/out"], r"--out .*out holds files but no complete\.json that verifies them"),
    ("out is a run with a file added", {"out/metrics.json": "{}", MARKED: "out",
                                        "out/figures/final_plot_v7.png": b"\x89PNG"},
     ["run", PAPER, "--out", "{tmp}/out"],
     r"--out .*out holds files its complete\.json does not list \(figures/final_plot_v7\.png\)"),
    ("sweep out holds a user's results.csv", {"sweep.yaml": SWEEP_BASE + _GRID, "out/results.csv": "mine\n"},
     ["sweep", "{tmp}/sweep.yaml", "--out", "{tmp}/out"], r"--out .*out holds files but no complete\.json"),
    ("out inside another run's folder", {LOCKED: "nest"}, ["run", PAPER, "--out", "{tmp}/nest/inner"],
     r"--out .*nest/inner is inside .*nest, which another drake-afc run is writing into"),
    ("out holds another run's folder", {LOCKED: "nest/inner"}, ["run", PAPER, "--out", "{tmp}/nest"],
     r"--out .*nest holds files that are not a drake-afc run's \(\.inner\.lock\)"),
    ("sweep out holds another run's case folder", {"sweep.yaml": SWEEP_BASE + _GRID, LOCKED: "out/cases/mine"},
     ["sweep", "{tmp}/sweep.yaml", "--out", "{tmp}/out"],
     r"--out .*out holds .*out/cases/mine, which another drake-afc run is writing into"),
    ("a user's .lock beside out", {".out.lock": "my notes\n"}, ["run", PAPER, "--out", "{tmp}/out"],
     r"--out .*out: .*\.out\.lock beside it is not a drake-afc lock file"),
]
# Rows whose argv needs a command-line option added (the sweep-file rows share one argv builder).
EXTRA_ARGS = {"workers 0": ["--workers", "0"], "scheduler not a url": ["--scheduler", "not a url"],
              "workers not a number": ["--workers", "two"], "scheduler without a port": ["--scheduler", "tcp://127.0.0.1"],
              "scheduler over udp": ["--scheduler", "udp://127.0.0.1:8786"]}


def _status(argv) -> int:
    try:
        return main(argv)
    except SystemExit as exit:  # argparse exits on a bad command line
        return exit.code


def _snapshot(folder: Path) -> dict:
    return {p: p.read_bytes() if p.is_file() else None for p in folder.rglob("*")}


@pytest.mark.parametrize("files, argv, message", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_naming_the_field_and_status_2(request, tmp_path, monkeypatch, capsys, files, argv,
                                                              message):
    with contextlib.ExitStack() as stack:
        for name, content in files.items():
            if name == MARKED:
                write_marker(tmp_path / content, "ok")
            elif name == LOCKED:
                (tmp_path / content).parent.mkdir(parents=True, exist_ok=True)
                stack.enter_context(folder_lock(tmp_path / content))
            else:
                path = tmp_path / name
                path.parent.mkdir(parents=True, exist_ok=True)
                if content is FIFO:
                    os.mkfifo(path)
                else:
                    path.write_bytes(content) if isinstance(content, bytes) else path.write_text(content)
        before = _snapshot(tmp_path)
        monkeypatch.chdir(tmp_path)
        argv = [a.replace("{tmp}", str(tmp_path)) for a in argv] + EXTRA_ARGS.get(request.node.callspec.id, [])
        start = time.perf_counter()
        status = _status(argv + ["--quiet"])
        err = capsys.readouterr().err
        lines = err.splitlines()
        assert status == 2 and len(lines) == 1 and "Traceback" not in err, err[:2000]
        assert len(lines[0]) < 700  # the offending value is cut to 200 characters
        assert re.match("drake-afc: .*" + message, lines[0]), lines[0]
        assert time.perf_counter() - start < 20.0  # refused before anything is simulated
        assert _snapshot(tmp_path) == before  # nothing of the user's touched, nothing new left behind


def _swap_scenario(folder: Path) -> None:
    """Another scenario (the surface elsewhere) in place of the run's: the marker's hash no longer matches."""
    (folder / "scenario.yaml").write_text((folder / "scenario.yaml").read_text().replace("descent: 0.1",
                                                                                        "descent: 0.2"))


def _random_bytes_in_the_npz(folder: Path) -> None:
    """Random bytes inside timeseries.npz's compressed data, the marker written again (as a disk that flipped
    them before the run wrote its marker would leave it)."""
    data = bytearray((folder / "timeseries.npz").read_bytes())
    data[100:400] = np.random.default_rng(0).integers(0, 256, 300, dtype=np.uint8).tobytes()
    (folder / "timeseries.npz").write_bytes(bytes(data))
    write_marker(folder, "ok")


# a replay shows only what the run wrote. (id, the edit of a complete synthetic run folder, the message)
REPLAY_CASES = [
    ("scenario swapped", _swap_scenario, r"its files are not those its complete\.json lists"),
    ("no complete.json", lambda folder: (folder / "complete.json").unlink(), r"has no complete\.json"),
    ("a failed case", lambda folder: write_marker(folder, "failed"), r"is a failed run, not a run to replay"),
    ("random bytes in the npz", _random_bytes_in_the_npz, r"timeseries\.npz is damaged or truncated \(error: "),
]


@pytest.mark.parametrize("edit, message", [c[1:] for c in REPLAY_CASES], ids=[c[0] for c in REPLAY_CASES])
def test_a_replay_of_a_folder_that_is_not_the_run_as_written_is_refused(tmp_path, capsys, edit, message):
    from test_replay import write_synthetic_run

    folder = write_synthetic_run(tmp_path / "run")
    edit(folder)
    assert _status(["replay", str(folder), "--html", str(tmp_path / "replay.html"), "--quiet"]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and re.match("drake-afc: cannot replay: .*" + message, lines[0]), lines
    assert not (tmp_path / "replay.html").exists()


def test_sweep_files_read_numbers_nulls_and_list_values_as_a_scenario_does(tmp_path):
    """1e-4 is a number (as in a scenario file), null a null, and list values name their cases by every entry."""
    from drake_afc.sweep import load_sweep

    path = tmp_path / "sweep.yaml"
    path.write_text(SWEEP_BASE + "overrides: [output.record_replay=false]\n"
                    "grid:\n  control_period: [null, 1e-3]\n  surface.position: [[0.6, 0.0, 0.3], [0.6, 0.03, 0.0]]\n"
                    "random: {samples: 1, fields: {robot.payload_mass: {loguniform: [1e-4, 1e-3]}}}\n")
    sweep = load_sweep(path)
    assert [case.name for case in sweep.cases] == [
        "control_period=null__position=0.6_0.0_0.3", "control_period=null__position=0.6_0.03_0.0",
        "control_period=0.001__position=0.6_0.0_0.3", "control_period=0.001__position=0.6_0.03_0.0", "random_000"]
    assert sweep.cases[0].overrides == ("control_period=null", "surface.position=[0.6, 0.0, 0.3]")
    assert 1e-4 <= float(dict(sweep.cases[-1].fields)["robot.payload_mass"]) <= 1e-3
