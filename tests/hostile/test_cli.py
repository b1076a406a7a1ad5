"""Hostile input to the ``softroll`` command line, run as a user runs it: in a child process.

Each case asserts the exit code (2 bad input, paths included; 1 a failed or diverged run; 130 Ctrl-C), the
one line on stderr that says why, that no traceback is printed, and that nothing was written or changed
where it should not be. The runs are short (``--stop-time 0.05``) and use the session's FMUs and a cache of
each test's own (the ``softroll_env`` fixture of tests/conftest.py).
"""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.slow       # each case runs the CLI in a child process

SHORT = ["--stop-time", "0.05", "--no-animation", "--quiet"]
TIMEOUT_S = 120


def softroll(*args: str, cwd: Path, env: dict | None = None) -> subprocess.CompletedProcess:
    """``python -m softroll.cli *args`` in a child process, in the environment of ``softroll_env``."""
    return subprocess.run([sys.executable, "-m", "softroll.cli", *args], capture_output=True, text=True,
                          timeout=TIMEOUT_S, cwd=cwd, env={**os.environ, **(env or {})})


def _lines(stderr: str) -> list[str]:
    """The lines of stderr, without the progress bars' redrawn lines."""
    return [line.strip() for line in re.split(r"[\r\n]", stderr) if line.strip() and " s sim [" not in line]


def one_line(run: subprocess.CompletedProcess, code: int, pattern: str) -> str:
    """Assert exit ``code``, one line on stderr matching ``pattern`` and no traceback; returns the line."""
    lines = _lines(run.stderr)
    assert run.returncode == code, (run.returncode, run.stderr[-3000:])
    assert "Traceback" not in run.stderr, run.stderr[-3000:]
    assert len(lines) == 1, lines
    assert re.search(pattern, lines[0]), lines[0]
    return lines[0]


def tree(folder: Path) -> dict[str, tuple[int, int]]:
    """Every file under ``folder``: relative path -> (size, mtime_ns)."""
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns)
            for p in sorted(folder.rglob("*")) if p.is_file()}


def make_work(folder: Path) -> Path:
    """A working folder with an old file and an old folder in it, for the paths to collide with."""
    (folder / "adir").mkdir(parents=True)
    (folder / "afile").write_text("keep me\n")
    return folder


@pytest.fixture
def work(softroll_env, tmp_path) -> Path:
    return make_work(tmp_path / "work")


#: bad input: (command line, what the one line on stderr says); each runs in ``work`` with ``--out new``
#: and ``--json s.json`` appended unless it names them (roll: also a short run)
BAD_INPUT = {
    "out-is-a-file": (["roll", "--engine", "reference", "--out", "afile"], r"--out afile: exists and is not a folder"),
    "out-under-a-file": (["roll", "--out", "afile/sub"], r"--out afile/sub: afile is not a folder"),
    "json-is-a-folder": (["roll", "--json", "adir"], r"--json adir: is a folder"),
    "json-under-a-file": (["roll", "--json", "afile/s.json"], r"--json afile/s.json: afile is not a folder"),
    "convergence-out-is-a-file": (["convergence", "--out", "afile"], r"--out afile: exists and is not a folder"),
    "demo-out-is-a-file": (["demo", "--out", "afile"], r"--out afile: exists and is not a folder"),
    "radius-overflow": (["roll", "--radius", "1e308"], r"error: .*(radius|overflow|out of range)"),
    "stop-time-overflow": (["roll", "--stop-time", "1e308"], r"error: .*(stop_time|overflow|out of range)"),
    "radius-inf": (["roll", "--radius", "1e999"], r"argument --radius: must be > 0 m, got '1e999'"),
    "tolerance-nan": (["roll", "--tolerance", "nan", "--algorithm", "energy"],
                      r"argument --tolerance: expected a finite number, got 'nan'"),
    "set-bool": (["table1", "--set", "lumped_mass=maybe"],
                 r"--set lumped_mass: lumped_mass must be true or false, got 'maybe'"),
    "set-int": (["table1", "--set", "nx=abc"], r"--set nx: nx must be an integer >= 1, got 'abc'"),
    "mesh-too-coarse": (["roll", "--engine", "reference", "--set", "nx=2"],
                        r"the mesh is too coarse for the disc: .*nx > 2\.5 \(got nx = 2\)"),
    "build-set-nx-0": (["build", "--set", "nx=0"], r"nx must be an integer >= 1, got 0"),
    "set-float-inf": (["table1", "--set", "youngs_modulus=inf"],
                      r"--set youngs_modulus: youngs_modulus must be > 0 Pa, got inf"),
    "convergence-stop-time-0": (["convergence", "--stop-time", "0"], r"stop_time must be .*> 0 s, got 0"),
    "convergence-steps": (["convergence", "--steps", "1e-3,abc"], r"--steps: expected a number, got 'abc'"),
    "convergence-no-steps": (["convergence", "--steps", ","], r"--steps: expected comma-separated numbers"),
    "unknown-option": (["roll", "--no-such-option"], r"unrecognized arguments: --no-such-option"),
}


def _command_line(argv: list[str]) -> list[str]:
    extra = [] if "--out" in argv else ["--out", "new"]
    extra += [] if "--json" in argv else ["--json", "s.json"]
    if argv[0] == "roll":
        extra += ["--no-animation", "--quiet"] + ([] if "--stop-time" in argv else ["--stop-time", "0.05"])
    return argv + extra


@pytest.fixture(scope="module")
def bad_input_runs(fmu_dir, tmp_path_factory) -> tuple[dict, Path]:
    """Every case of BAD_INPUT, run at once (child processes side by side): name -> (work folder, its files
    before, CompletedProcess); and the reference cache they were given."""
    root = tmp_path_factory.mktemp("bad_input")
    cache = root / "cache"
    env = {**os.environ, "SOFTROLL_FMU_DIR": str(fmu_dir), "SOFTROLL_CACHE": str(cache)}
    started = {}
    for name, (argv, _) in BAD_INPUT.items():
        work = make_work(root / name)
        args = [sys.executable, "-m", "softroll.cli", *_command_line(argv)]
        started[name] = (work, tree(work), args, subprocess.Popen(args, cwd=work, env=env, text=True,
                                                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE))
    runs = {}
    for name, (work, before, args, child) in started.items():
        out, err = child.communicate(timeout=TIMEOUT_S)
        runs[name] = (work, before, subprocess.CompletedProcess(args, child.returncode, out, err))
    return runs, cache


@pytest.mark.parametrize("name", BAD_INPUT)
def test_bad_input_exits_2_in_one_line_before_anything_is_computed(name, bad_input_runs):
    runs, cache = bad_input_runs
    work, before, run = runs[name]
    argv, pattern = BAD_INPUT[name]
    line = one_line(run, 2, pattern)
    assert line.startswith(f"softroll {argv[0]}: error: ")                 # an unknown option too: its subcommand
    assert tree(work) == before and not (work / "new").exists() and not (work / "s.json").exists()
    assert not cache.exists()                                        # no reference ran


def test_debug_shows_the_traceback(work):
    run = softroll("--debug", "table1", "--set", "nx=abc", cwd=work)
    assert run.returncode == 2 and "Traceback" in run.stderr
    assert run.stderr.strip().splitlines()[-1] == "softroll table1: error: --set nx: nx must be an integer >= 1, got 'abc'"


def test_a_diverged_run_exits_1_in_one_line_and_writes_no_summary(work):
    # Jacobi at 4 ms is unstable (README): the co-simulation is stopped (DivergenceError) or the layer FMU
    # refuses the step (FmuCallError wrapping softlayer's ExcessiveIndentationError)
    (work / "out").mkdir()
    (work / "out" / "s.json").write_text("{}\n")                 # an old summary: kept, the run did not finish
    run = softroll("roll", "--algorithm", "jacobi", "--step", "4e-3", "--stop-time", "0.3", "--no-animation",
                   "--quiet", "--out", "out", "--json", "out/s.json", cwd=work)
    one_line(run, 1, r"^softroll roll: failed: (DivergenceError|FmuCallError): .*(diverged|IndentationError)")
    assert sorted(p.name for p in (work / "out").iterdir()) == ["s.json"]


def _strict_json(text: str):
    def reject(constant):
        raise AssertionError(f"{constant} is not JSON")
    return json.loads(text, parse_constant=reject)


def test_convergence_json_is_strict_where_runs_fail(work):
    run = softroll("convergence", "--algorithms", "jacobi", "--steps", "4e-3,3e-3", "--stop-time", "0.3",
                   "--out", "study", "--json", "study.json", "--quiet", cwd=work)
    one_line(run, 1, r"no observed order for jacobi")
    for path in (work / "study.json", work / "study" / "convergence.json"):
        study = _strict_json(path.read_text())
        assert study["order"]["jacobi"] is None


def test_at_rest_the_relative_measures_give_way_to_absolute_ones(work):
    run = softroll("roll", "--travel", "0", *SHORT, "--out", "out", "--json", "s.json", cwd=work)
    assert run.returncode == 0 and _lines(run.stderr) == [], run.stderr
    assert "residual" in run.stdout and "(no input work: absolute)" in run.stdout
    assert re.search(r"theta \S+ rad \(reference at rest: absolute\)", run.stdout), run.stdout
    summary = _strict_json((work / "s.json").read_text())
    assert summary["energy"]["residual_rel"] is None and abs(summary["energy"]["residual_J"]) < 1e-9
    errors = summary["vs_reference"]
    assert errors["theta_rel"] is None and errors["Lz_rel"] is None and errors["theta_abs"] < 1e-9
    assert errors["x_rel"] is not None and errors["x_rel"] < 1e-6          # |x| is no round-off: relative


def test_a_truncated_cache_file_is_recomputed_with_one_line(work, softroll_env):
    from softroll.cache import cached_reference
    from softroll.cli import _roll_config, build_parser

    config = _roll_config(build_parser().parse_args(["roll", *SHORT]))
    entry = Path(cached_reference(config, softroll_env).cache_file)
    entry.write_bytes(entry.read_bytes()[: entry.stat().st_size // 2])
    run = softroll("roll", *SHORT, "--out", "out", "--json", "s.json", cwd=work)
    assert run.returncode == 0, run.stderr
    one_line(run, 0, rf"^softroll: cache file {re.escape(str(entry))} is damaged \(.+\); recomputing the reference$")
    assert not re.search(r"\b(BadZipFile|EOFError|ValueError|KeyError|OSError|error):", run.stderr), run.stderr
    assert _strict_json((work / "s.json").read_text())["reference"]["cached"] is False
    assert cached_reference(config, softroll_env).cached                  # repaired: loads again


def test_a_child_of_the_tests_gets_sigint_at_its_default():
    # however pytest was started (in the background, SIGINT is inherited ignored): the Ctrl-C test needs it
    probe = "import signal; print(signal.getsignal(signal.SIGINT) is signal.default_int_handler)"
    assert subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          timeout=TIMEOUT_S).stdout.strip() == "True"


def test_ctrl_c_during_a_co_simulation_exits_130_and_frees_the_fmus(work, softroll_env, tmp_path):
    temp = tmp_path / "child_tmp"                  # the FMUs are extracted below $TMPDIR, and removed when freed
    temp.mkdir()
    (work / "out").mkdir()
    (work / "out" / "s.json").write_text("{}\n")                   # the old summary: removed, not left claiming
    child = subprocess.Popen([sys.executable, "-m", "softroll.cli", "roll", "--stop-time", "0.5", "--no-animation",
                              "--out", "out", "--json", "out/s.json"], cwd=work, stderr=subprocess.PIPE,
                             stdout=subprocess.DEVNULL, env={**os.environ, "TMPDIR": str(temp)})
    stderr, started = bytearray(), threading.Event()

    def read() -> None:
        while chunk := os.read(child.stderr.fileno(), 4096):
            stderr.extend(chunk)
            if re.search(rb"co-simulation \(gauss-seidel\):\s+[1-9]\d*%", stderr):
                started.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    assert started.wait(TIMEOUT_S), stderr.decode()[-2000:]
    child.send_signal(signal.SIGINT)
    assert child.wait(TIMEOUT_S) == 130, stderr.decode()[-3000:]
    reader.join(10)
    text = stderr.decode()
    assert "Traceback" not in text and "fmi2" not in text, text[-3000:]
    lines = _lines(text)
    assert lines[-1] == "softroll roll: interrupted" and sum("interrupted" in line for line in lines) == 1, lines
    assert not (work / "out" / "s.json").exists() or (work / "out" / "s.json").read_text() == "{}\n"
    assert not list((work / "out").glob("*.part*"))
    assert not list(temp.glob("cosim_*")), list(temp.iterdir())


@pytest.mark.parametrize("when", ["frames", "encoding"])
def test_an_interrupt_while_writing_leaves_no_summary_and_no_partial_file(when, work, softroll_env, monkeypatch):
    # in-process, as a Ctrl-C while writing would: the GIF's frames are interrupted after 2 ("frames"), or Pillow
    # is interrupted once it has written the start of the GIF file ("encoding")
    from PIL import Image

    import softroll.figures
    from softroll.cli import main

    out = work / "out"
    out.mkdir()
    (out / "s.json").write_text('{"old": true}\n')
    (out / "roll_reference.gif").write_bytes(b"GIF89a old")
    frames, grab, save = [], softroll.figures._grab_frame, Image.Image.save

    def grab_frame(canvas):
        frames.append(1)
        if when == "frames" and len(frames) > 2:
            raise KeyboardInterrupt
        return grab(canvas)

    def save_image(self, fp, *args, **kwargs):
        if kwargs.get("format") != "GIF":                   # the PNG figures
            return save(self, fp, *args, **kwargs)
        Path(fp).write_bytes(b"GIF89a partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(softroll.figures, "_grab_frame", grab_frame)
    monkeypatch.setattr(Image.Image, "save", save_image)
    assert main(["roll", "--engine", "reference", "--stop-time", "0.2", "--quiet", "--out", str(out),
                 "--json", str(out / "s.json")]) == 130
    assert not (out / "s.json").exists()                            # the old summary does not claim the new files
    assert (out / "roll_reference.gif").read_bytes() == b"GIF89a old"  # the old GIF, not part of a new one
    assert not [p.name for p in out.iterdir() if ".part" in p.name]
    assert len(frames) == (3 if when == "frames" else 6)            # interrupted while drawing, or after all 6
    assert np.loadtxt(out / "roll_reference_series.csv", delimiter=",", skiprows=1).shape[0] == 161
