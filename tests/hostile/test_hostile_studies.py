"""Hostile input to ``softroll sweep``: cached rows of another schema, study files of the wrong shape, grids too
large to build, options that exclude each other, a scheduler that does not answer, and Ctrl-C on a LocalCluster.

Each case asserts the exit code (2 bad input; 130 Ctrl-C), the one line on stderr that says why and that no
traceback is printed. The cases are short (``--stop-time 0.05``, reference engine) and use a cache of each
test's own (the ``softroll_env`` fixture of tests/conftest.py); most run the CLI in this process (``main``), the
scheduler and Ctrl-C cases in a child process, as a user runs them.
"""
from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from softroll.cli import main

SHORT = ["--stop-time", "0.05", "--quiet"]
TIMEOUT_S = 120


def _lines(stderr: str) -> list[str]:
    """The lines of stderr, without the progress bar's redrawn lines (``sweep <name>: ...``)."""
    return [line.strip() for line in re.split(r"[\r\n]", stderr) if line.strip() and not line.startswith("sweep ")]


def sweep(capsys, *argv: str) -> tuple[int, str, list[str]]:
    """``softroll sweep *argv`` in this process: (exit code, stdout, the lines of stderr)."""
    try:
        code = main(["sweep", *argv])
    except SystemExit as exc:                     # a usage error, from argparse
        code = exc.code
    out, err = capsys.readouterr()
    assert "Traceback" not in err, err
    return code, out, _lines(err)


# ------------------------------------------------------------------------------------------ the row cache
def test_a_cached_row_of_another_schema_or_truncated_is_recomputed_with_one_line(softroll_env, tmp_path, capsys,
                                                                                  monkeypatch):
    monkeypatch.setattr("softroll.study._code_version", lambda: "test")      # the same key, whatever is edited
    argv = ["--vary", "mass=2", *SHORT, "--serial", "--out", str(tmp_path / "out"), "--json", str(tmp_path / "s.json")]
    assert sweep(capsys, *argv)[0] == 0
    [row_file] = (softroll_env / "study").glob("*.json")
    good = row_file.read_bytes()
    for damage, why in (("schema", "is not a study row of schema"), ("truncated", "is damaged"),
                        ("other case", "is of another case"), ("no measure", "lacks the measure")):
        if damage == "schema":
            row_file.write_text('{"error": null}')
        elif damage == "truncated":
            row_file.write_bytes(good[: len(good) // 2])
        else:
            document = json.loads(good)
            if damage == "other case":
                document["row"]["mass"] = 3.0
            else:
                del document["row"]["final_x"]
            row_file.write_text(json.dumps(document))
        code, out, lines = sweep(capsys, *argv)
        assert code == 0 and "1 cases (1 run, 0 cached, 0 failed)" in out, (damage, out)
        assert len(lines) == 1 and lines[0].startswith(f"softroll: study cache row {row_file} {why}"), (damage, lines)
        assert lines[0].endswith("; recomputing the case"), lines
        rows = json.loads((tmp_path / "s.json").read_text())["rows"]
        assert rows[0]["final_x"] is not None and rows[0]["mean_sinkage"] is not None
    code, out, lines = sweep(capsys, *argv)                                       # repaired: reused
    assert code == 0 and "1 cases (0 run, 1 cached, 0 failed)" in out and lines == []


# ------------------------------------------------------------------------------------------ study files
BAD_FILES = {
    "case-not-a-table": ({"name": "x", "cases": [{"mass": 5.0}, 7]}, r"cases\[1\] must be a table .*got 7"),
    "cases-not-a-list": ({"name": "x", "cases": {"mass": 5.0}}, r"cases must be a list of tables"),
    "vary-not-a-list": ({"name": "x", "vary": {"mass": 5.0}}, r"vary\.mass must be a list of values, got 5\.0"),
    "vary-not-a-table": ({"name": "x", "vary": [1, 2]}, r"vary must be a table"),
    "fixed-not-a-table": ({"name": "x", "vary": {"mass": [2]}, "fixed": 3}, r"fixed must be a table"),
    "value-a-list": ({"name": "x", "cases": [{"mass": [1, 2]}]}, r"cases\[0\]\.mass must be a number, text or "
                                                                    r"true/false, got \[1, 2\]"),
    "not-a-table": ([1, 2], r"must be a table \(name, vary or cases, fixed\)"),
}


@pytest.mark.parametrize("name", BAD_FILES)
def test_a_study_file_of_the_wrong_shape_exits_2_naming_the_file_and_the_entry(name, softroll_env, tmp_path, capsys):
    data, pattern = BAD_FILES[name]
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    code, out, lines = sweep(capsys, "--study", str(path), *SHORT, "--serial", "--out", str(tmp_path / "out"))
    assert code == 2 and len(lines) == 1, lines
    assert lines[0].startswith(f"softroll sweep: error: study file {path}: ") and re.search(pattern, lines[0]), lines
    assert "Error" not in lines[0] and not (tmp_path / "out").exists()


# ------------------------------------------------------------------------------------------ the size of a study
def test_the_cases_are_counted_first_and_a_count_above_the_limit_is_refused(softroll_env, tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["sweep", "--help"])
    assert re.search(r"--max-cases N .*\(default 10,000\)", " ".join(capsys.readouterr().out.split()))
    grid = ["--vary", "mass=" + ",".join(f"{1 + k * 1e-3:g}" for k in range(1000)),
            "--vary", "duration=" + ",".join(f"{0.5 + k * 1e-4:g}" for k in range(1000))]
    start = time.perf_counter()
    code, out, lines = sweep(capsys, *grid, *SHORT, "--serial", "--out", str(tmp_path / "out"))
    assert time.perf_counter() - start < 5, "the grid was built before it was counted"
    assert code == 2 and len(lines) == 1, lines
    assert re.search(r"error: --vary: 1,000,000 cases, more than the limit of 10,000 \(--max-cases N raises it\)",
                     lines[0]), lines
    two = ["--vary", "mass=2,3", *SHORT, "--serial", "--out", str(tmp_path / "out")]
    code, out, lines = sweep(capsys, *two, "--max-cases", "1")
    assert code == 2 and re.search(r"--vary: 2 cases, more than the limit of 1 \(--max-cases N raises it\)", lines[0])
    code, out, lines = sweep(capsys, *two, "--max-cases", "2")
    assert code == 0 and out.splitlines()[0] == "sweep study: 2 cases" and lines == [], (out, lines)
    path = tmp_path / "big.json"
    path.write_text(json.dumps({"name": "big", "vary": {"mass": [2, 3, 4], "duration": [0.5, 1.0]}}))
    code, out, lines = sweep(capsys, "--study", str(path), *SHORT, "--serial", "--max-cases", "5")
    assert code == 2 and re.search(rf"--study {re.escape(str(path))}: 6 cases, more than the limit of 5 ", lines[0])
    for bad in ("0", "-3", "2.5", "abc"):
        code, out, lines = sweep(capsys, "--vary", "mass=2", "--max-cases", bad)
        assert code == 2 and re.search(rf"argument --max-cases: expected an integer >= 1, got '{bad}'", lines[0]), lines


# ------------------------------------------------------------------------------------------ where it runs
def test_serial_and_scheduler_together_are_refused(softroll_env, tmp_path, capsys):
    code, out, lines = sweep(capsys, "--vary", "mass=2", *SHORT, "--serial", "--scheduler", "tcp://127.0.0.1:1",
                             "--out", str(tmp_path / "out"))
    assert code == 2 and lines == ["softroll sweep: error: --serial and --scheduler exclude each other: run here "
                                   "(--serial) or on the cluster at ADDRESS (--scheduler)"], lines
    assert not (tmp_path / "out").exists() and not (softroll_env / "study").exists()


@pytest.mark.parametrize("where", [["--serial"], ["--scheduler", "tcp://127.0.0.1:1"]])
def test_workers_without_a_local_cluster_are_refused(softroll_env, tmp_path, capsys, where):
    code, out, lines = sweep(capsys, "--vary", "mass=2", *SHORT, "--workers", "2", *where,
                             "--out", str(tmp_path / "out"))
    assert code == 2 and lines == [f"softroll sweep: error: --workers sizes the local cluster; it has none with "
                                   f"{where[0]}"], lines
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("bad", ["0", "-1", "two"])
def test_workers_must_be_a_positive_integer(softroll_env, tmp_path, capsys, bad):
    code, out, lines = sweep(capsys, "--vary", "mass=2", *SHORT, "--workers", bad, "--out", str(tmp_path / "out"))
    assert code == 2 and re.search(rf"argument --workers: expected an integer >= 1, got '{bad}'", lines[0]), lines


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_an_unreachable_scheduler_is_refused_within_seconds_naming_the_address(softroll_env, tmp_path, capsys):
    address = f"tcp://127.0.0.1:{_free_port()}"                # nothing listens there
    start = time.perf_counter()
    run = subprocess.run([sys.executable, "-m", "softroll.cli", "sweep", "--vary", "mass=2", *SHORT, "--scheduler",
                          address, "--out", str(tmp_path / "out")], capture_output=True, text=True, timeout=TIMEOUT_S)
    wall = time.perf_counter() - start
    lines = _lines(run.stderr)
    assert run.returncode == 2 and "Traceback" not in run.stderr and len(lines) == 1, run.stderr[-3000:]
    assert lines[0] == (f"softroll sweep: error: --scheduler {address}: no Dask scheduler answered within 5 s "
                        f"(--connect-timeout S waits longer)"), lines
    assert wall < 10, f"refused after {wall:.1f} s"
    for bad in ("0", "-1", "nan", "inf", "1e300", "abc"):
        code, out, lines = sweep(capsys, "--vary", "mass=2", "--scheduler", address, "--connect-timeout", bad)
        assert code == 2 and re.search(rf"argument --connect-timeout: expected seconds > 0 and <= 3600, got '{bad}'",
                                       lines[0]), lines


def test_a_server_that_is_not_a_dask_scheduler_is_refused_naming_the_address(softroll_env, tmp_path):
    """Something answers at the address, but with bytes that are not Dask's handshake (here: a length of
    exabytes): one line naming the address, not 'out of memory'."""
    import socket
    import threading

    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(4)
    address = f"tcp://127.0.0.1:{server.getsockname()[1]}"

    def answer():
        while True:
            try:
                connection, _ = server.accept()
            except OSError:
                return
            connection.sendall(b"\xff" * 64)
            connection.close()

    threading.Thread(target=answer, daemon=True).start()
    try:
        run = subprocess.run([sys.executable, "-m", "softroll.cli", "sweep", "--vary", "mass=2", *SHORT, "--scheduler",
                              address, "--out", str(tmp_path / "out")], capture_output=True, text=True,
                             timeout=TIMEOUT_S)
    finally:
        server.close()
    lines = _lines(run.stderr)
    assert run.returncode == 2 and "Traceback" not in run.stderr and len(lines) == 1, run.stderr[-3000:]
    assert lines[0] == (f"softroll sweep: error: --scheduler {address}: what answered there is not a Dask scheduler "
                        f"(its reply did not read as Dask's handshake)"), lines


# ------------------------------------------------------------------------------------------ Ctrl-C
@pytest.mark.slow
def test_ctrl_c_during_a_sweep_on_a_local_cluster_prints_one_line(softroll_env, tmp_path):
    """Three tries (the workers' tracebacks came in some tries only): SIGINT once a case has finished on a
    LocalCluster of two workers; exit 130 and one line, nothing from Dask."""
    for attempt in range(3):
        env = {**os.environ, "SOFTROLL_CACHE": str(tmp_path / f"cache{attempt}")}       # every case runs
        child = subprocess.Popen([sys.executable, "-m", "softroll.cli", "sweep", "--vary",
                                  "mass=2,2.5,3,3.5,4,4.5,5,5.5", "--stop-time", "1.5", "--workers", "2",
                                  "--out", str(tmp_path / "out")], cwd=tmp_path, env=env, stderr=subprocess.PIPE,
                                 stdout=subprocess.DEVNULL, restore_signals=True,
                                 preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        stderr, started = bytearray(), threading.Event()

        def read() -> None:
            while chunk := os.read(child.stderr.fileno(), 4096):
                stderr.extend(chunk)
                if re.search(rb"\| *[1-9]\d*/8 \[", stderr):           # a case done: the workers are up
                    started.set()

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        try:
            assert started.wait(TIMEOUT_S), stderr.decode()[-2000:]
            child.send_signal(signal.SIGINT)
            assert child.wait(TIMEOUT_S) == 130, stderr.decode()[-3000:]
        finally:
            if child.poll() is None:
                child.kill()
        reader.join(10)
        text = stderr.decode()
        assert not re.search(r"Traceback|Error|KeyboardInterrupt", text), (attempt, text[-3000:])
        assert _lines(text) == ["softroll sweep: interrupted"], (attempt, text[-3000:])
