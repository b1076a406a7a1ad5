"""Messages a new user gets, tried as one would type them (issue 20): each names the option or parameter as
typed, with its values rounded to their meaning, under the subcommand's own prefix, and no Python exception's
class name unless ``--debug`` is given. The long phases show their progress and explain what they print.

Most cases run the CLI in this process (``main``) and stop before anything is computed; the few that run a
simulation are marked slow.
"""
from __future__ import annotations

import logging
import re
import warnings
from pathlib import Path

import pytest

from softroll.cli import main

#: the names of Python's own exceptions and warnings, which no message may print without --debug
BUILTIN_NAMES = r"\b(TypeError|ValueError|KeyError|IndexError|AttributeError|RuntimeError|IndentationError|" \
                r"SyntaxError|ZeroDivisionError|OverflowError|UserWarning|RuntimeWarning)\b"


def _lines(stderr: str) -> list[str]:
    """The lines of stderr, without the progress bars' redrawn lines."""
    return [line.strip() for line in re.split(r"[\r\n]", stderr) if line.strip() and "%|" not in line]


def refused(capsys, argv: list[str], code: int = 2) -> str:
    """Run ``softroll *argv`` here; assert exit ``code`` and one line on stderr; return that line."""
    try:
        result = main(argv)
    except SystemExit as exc:                   # argparse's own errors
        result = exc.code
    lines = _lines(capsys.readouterr().err)
    assert result == code, (result, lines)
    assert len(lines) == 1, lines
    assert "Traceback" not in lines[0] and not re.search(BUILTIN_NAMES, lines[0]), lines[0]
    return lines[0]


@pytest.fixture
def out(tmp_path) -> Path:
    return tmp_path / "new"


def _nothing_written(out: Path) -> None:
    assert not out.exists()


# -------------------------------------------------------------------------- options named as typed
def test_move_time_0_names_the_option_as_typed(capsys, out):
    line = refused(capsys, ["roll", "--engine", "reference", "--move-time", "0", "--out", str(out), "--quiet"])
    assert line.startswith("softroll roll: error: ") and "--move-time" in line, line
    assert "duration must be" not in line, line
    _nothing_written(out)


def test_mu_kinetic_above_mu_static_names_the_bound(capsys, out):
    line = refused(capsys, ["roll", "--set", "mu_kinetic=0.9", "--out", str(out), "--quiet"])
    assert line.startswith("softroll roll: error: ") and "mu_kinetic must be <= mu_static = 0.8" in line, line
    _nothing_written(out)
    line = refused(capsys, ["table1", "--set", "mu_static=0.5", "--out", str(out)])      # the default 0.6 above it
    assert "mu_kinetic must be <= mu_static = 0.5" in line and "mu_kinetic = 0.6" in line, line


def test_a_start_after_the_stop_time_is_refused_naming_both(capsys, out):
    line = refused(capsys, ["roll", "--engine", "reference", "--t-start", "5", "--out", str(out), "--quiet"])
    assert line.startswith("softroll roll: error: --t-start 5 s") and "--stop-time 2 s" in line, line
    _nothing_written(out)
    line = refused(capsys, ["roll", "--t-start", "1", "--stop-time", "0.5", "--out", str(out), "--quiet"])
    assert "--t-start 1 s" in line and "--stop-time 0.5 s" in line, line


def test_values_are_printed_rounded_to_their_meaning(capsys, out):
    line = refused(capsys, ["roll", "--x0", "0.2", "--out", str(out), "--quiet"])
    assert "0.30000000000000004" not in line and re.search(r"--x0 0\.2 .*--travel 0\.1 .*= 0\.3 m", line), line
    assert "0.25 m" in line, line                                 # the bound: the layer's length
    _nothing_written(out)


@pytest.mark.parametrize("command", ["demo", "roll", "convergence", "table1"])
def test_an_unknown_option_gets_the_subcommands_prefix(command, capsys, out):
    line = refused(capsys, [command, "--outt", "x"])
    assert line.startswith(f"softroll {command}: error: unrecognized arguments: --outt x"), line
    assert line.endswith(f"(see softroll {command} --help)"), line


# -------------------------------------------------------------------------- softroll's own error classes
def test_the_indentation_limit_is_a_softroll_error_not_pythons_syntax_error(out, capsys):
    import softroll.softlayer.validity as validity
    from softroll.scenarios import SettleConfig
    from softroll.settle import run_settle

    with pytest.raises(validity.ModelRangeError) as caught:
        run_settle(SettleConfig(weight=1000.0))
    assert type(caught.value).__name__ != "IndentationError"
    assert type(caught.value).__module__ == "softroll.softlayer.validity"
    line = refused(capsys, ["settle", "--weight", "1000", "--out", str(out), "--quiet"], code=1)
    assert line.startswith("softroll settle: failed: ") and "a load of 1000 N sinks the disc" in line, line
    assert not re.search(r"(?<![A-Za-z])IndentationError", line), line


def test_an_internal_error_prints_no_class_name_unless_debug(monkeypatch, capsys):
    import softroll.table1

    def broken(*_, **__):
        raise TypeError("'int' object is not iterable")

    monkeypatch.setattr(softroll.table1, "run_table1", broken)
    line = refused(capsys, ["table1", "--out", "x"], code=1)
    assert line == "softroll table1: failed: internal error: 'int' object is not iterable (--debug shows the traceback)"
    assert main(["--debug", "table1", "--out", "x"]) == 1
    err = capsys.readouterr().err
    assert "Traceback" in err and "TypeError: 'int' object is not iterable" in err


def test_a_plain_runtime_error_and_a_warning_print_no_class_name(monkeypatch, capsys):
    import softroll.table1

    def failing(*_, **__):
        warnings.warn("a word of caution", UserWarning)
        raise RuntimeError("the solver gave up")

    monkeypatch.setattr(softroll.table1, "run_table1", failing)
    assert main(["table1", "--out", "x"]) == 1
    lines = _lines(capsys.readouterr().err)
    assert lines == ["softroll: warning: a word of caution", "softroll table1: failed: the solver gave up"], lines


# -------------------------------------------------------------------------- convergence: its rows explained
def _failing_run_cosim(config, algorithm, step, *args, **kwargs):
    """A co-simulation that warns as the iterative coupling does, then diverges."""
    logging.getLogger("cosim.algorithms.iterative").warning(
        "coupling not converged in 50 iterations at t = 0 s (|r| = 1e-11); accepting the step")
    from softroll.cosim import DivergenceError

    raise DivergenceError(algorithm, 0.01, step, step, "energy created")


def test_convergence_shows_a_bar_labels_failed_rows_and_explains_them_once(softroll_env, monkeypatch, tmp_path, capsys):
    import softroll.convergence

    monkeypatch.setattr(softroll.convergence, "run_cosim", _failing_run_cosim)
    code = main(["convergence", "--algorithms", "jacobi", "--steps", "2e-3,1e-3", "--stop-time", "0.05",
                 "--out", str(tmp_path / "study")])
    captured = capsys.readouterr()
    assert code == 1, captured.err
    assert re.search(r"convergence: +\d+%\|.*\| 2/2 runs", captured.err), captured.err       # a bar over the runs
    rows = [line for line in captured.out.splitlines() if line.startswith("jacobi ")]
    assert len(rows) == 2 and all("nan" not in row and "failed: DivergenceError: jacobi co-simulation diverged"
                                  in row for row in rows), rows
    assert "nan" not in captured.out, captured.out                                        # the table, too
    notes = [line for line in _lines(captured.err) if "accepts the step" in line]
    assert len(notes) == 1, _lines(captured.err)                   # the warning explained once, for two warnings
    assert sum("a failed run" in line for line in captured.out.splitlines()) == 1, captured.out


# -------------------------------------------------------------------------- the files: a bar, not silence
@pytest.mark.slow
def test_roll_shows_a_bar_while_it_writes_its_figures_and_gif(softroll_env, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["roll", "--engine", "reference", "--stop-time", "0.2", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    for name in ("roll_reference_series.csv", "roll_reference_fig6_momentum.png", "roll_reference_fig7_snapshots.png",
                 "roll_reference.gif"):
        assert re.search(rf"writing: +\d+%\|.*\| \[\d\d:\d\d, {re.escape(name)}\]", err), (name, err[-2000:])
    assert re.search(r"writing: 100%\|", err), err[-2000:]
    assert (out / "roll_reference.gif").stat().st_size > 0


@pytest.mark.slow
def test_quiet_shows_no_bar_while_writing(softroll_env, tmp_path, capsys):
    assert main(["roll", "--engine", "reference", "--stop-time", "0.2", "--quiet", "--out", str(tmp_path)]) == 0
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize("study, expected", [
    (None, r"^softroll sweep: error: --vary: vary\.mass\[1\]: mass must be > 0 kg, got 'abc'$"),
    ({"name": "x", "cases": [{"mass": 5.0}, {"nx": "2.5"}]},
     r"^softroll sweep: error: --study .*study\.json: cases\[1\]\.nx: nx must be an integer >= 1, got '2\.5'$"),
    ({"name": "x", "vary": {"mass": [2, "abc"]}},
     r"^softroll sweep: error: --study .*study\.json: vary\.mass\[1\]: mass must be > 0 kg, got 'abc'$")])
def test_a_study_value_that_does_not_parse_names_the_parameter_and_where_it_stands(capsys, tmp_path, out, study,
                                                                                    expected):
    import json
    if study is None:
        argv = ["sweep", "--vary", "mass=2,abc", "--serial", "--out", str(out)]
    else:
        (tmp_path / "study.json").write_text(json.dumps(study))
        argv = ["sweep", "--study", str(tmp_path / "study.json"), "--serial", "--out", str(out)]
    line = refused(capsys, argv)
    assert re.match(expected, line), line
    _nothing_written(out)
